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
