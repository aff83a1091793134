"""The flat examples in examples/ run and print what they promise."""

import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def run(*args: str) -> str:
    out = subprocess.run([sys.executable, *args], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    return out.stdout


def test_replay_example_completes_the_step_with_the_files_cot():
    text = run("examples/replay_gait.py", "gaits/semi_compass.json")
    assert "knee_lock" in text and "touch_down" in text
    last = text.strip().splitlines()[-1]
    assert "1 step, flags []" in last
    m = re.search(r"COT ([0-9.]+) \(file ([0-9.]+)\)", last)
    cot, file_cot = float(m.group(1)), float(m.group(2))
    assert abs(cot - file_cot) < 2e-3 * file_cot + 1e-4


def test_track_example_walks_with_a_mass_mismatch():
    last = run("examples/track_gait.py", "gaits/semi_compass.json", "2").strip().splitlines()[-1]
    assert "2/2 steps, fell False" in last and "QP failures 0" in last


def test_push_example_holds_the_push_ready_gait_and_slips_the_springy_one():
    """The push-ready kneed gait at mid-stance keeps its toe on a forward push and lets it go (a hop)
    on a backward one; behind springy_shin's free spring a push of one sign slips."""
    lines = run("examples/push_gait.py", "gaits/robust/kneed_push_ready.json").strip().splitlines()
    assert lines[-2] == "push +0.5 N s: held" and lines[-1].startswith("push -0.5 N s: the toe lets go")
    text = run("examples/push_gait.py", "gaits/springy_shin.json", "0.5", "0.5")
    assert "push_slip" in text
