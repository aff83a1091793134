"""Where users wait: every row of the performance issue's table, now beside its target.

Prints, after the machine's reference workload (:func:`biped.experiments.timing.reference_workload`;
compare ratios measured in one run, the VM's speed varies by up to 2x between days):

1. the closed loop, ``biped track -m kneed --steps 10``: simulated time / wall time (x real time)
   on the rigid plant and on the MuJoCo plant (targets >= 2x and >= 10x);
2. the constrained forward dynamics and the impact map per call against the raw Pinocchio calls
   they wrap (crba, nonLinearEffects, computeJointJacobians, forwardKinematics), kneed's two phases
   (target: within 2x of the raw calls), and the two as they were before the compiled solver, timed
   in the same run (:func:`biped.experiments.timing.forward_dynamics_before`);
3. the controller tick, state in -> torque out, p50 and p99 of that closed loop (targets 60 / 150 us);
4. with ``--solves``: the ``scripts/make_gaits.sh`` kneed and semi_compass lines from a cold start
   (targets 20 s and 15 s) and whether they reproduce the committed files (COT to 1e-9);
5. with ``--study``: the 3-point springy_shin study of the issue (target 60 s);
6. the robustness benches: not run here (tens of minutes); the row says how to time them.

Run:  python bench/bench_speed.py [--steps 10] [--solves] [--study]
"""

from __future__ import annotations

import argparse
import json
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from biped.control.formats.gait import read_gait
from biped.control.track.loop import TrackOptions, run_tracking
from biped.experiments.timing import dynamics_call_times, reference_workload
from biped.robots.paths import committed_gait

ROOT = Path(__file__).resolve().parents[1]


def row(what: str, now: str, target: str) -> None:
    print(f"| {what} | {now} | {target} |", flush=True)


def closed_loop(steps: int, plant: str) -> tuple[float, float, dict]:
    """(x real time, wall s, summary) of a kneed walk of ``steps`` steps on ``plant``."""
    gait = read_gait(committed_gait("kneed"))
    t0 = time.perf_counter()
    rec = run_tracking(gait, TrackOptions(steps=steps, plant=plant))
    wall = time.perf_counter() - t0
    s = rec["summary"]
    return s["duration"] / wall, wall, s


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--steps", type=int, default=10, help="steps of the closed-loop walks (default 10)")
    ap.add_argument("--solves", action="store_true", help="also time the cold make_gaits lines (about 2 min)")
    ap.add_argument("--study", action="store_true", help="also time the 3-point study (minutes)")
    args = ap.parse_args()
    print(f"python {platform.python_version()}, machine {platform.machine()}")
    print(f"reference workload (crba + nle + jacobians + kinematics, kneed): {reference_workload():.2f} us\n")
    print("| what | now | target |")
    print("|---|---|---|")
    for plant, target in (("rigid", ">= 2x real time"), ("mujoco", ">= 10x real time")):
        try:
            speed, wall, s = closed_loop(args.steps, plant)
        except ImportError as exc:  # a plant whose package is missing
            row(f"closed loop, kneed {args.steps} steps, {plant} plant", f"not run ({exc})", target)
            continue
        row(f"closed loop, kneed {args.steps} steps, {plant} plant",
            f"{s['duration']:.2f} s walked in {wall:.1f} s wall: {speed:.2f}x real time", target)
        if plant == "rigid":
            tick = s
    for r in dynamics_call_times("kneed"):
        phase, raw, fd, im = r["phase"], r["raw"], r["forward_dynamics"], r["impact_map"]
        fd0, im0 = r["forward_dynamics_before"], r["impact_map_before"]
        row(f"kneed {phase}: forward dynamics / impact map per call",
            f"{fd:.1f} / {im:.1f} us against {raw:.1f} us raw ({fd / raw:.1f}x / {im / raw:.1f}x); before the "
            f"compiled solver, in this run: {fd0:.1f} / {im0:.1f} us ({fd0 / raw:.1f}x / {im0 / raw:.1f}x)",
            "within 2x of raw")
    row("controller tick p50 / p99 (rigid walk above)", f"{tick['tick_us_p50']:.1f} / {tick['tick_us_p99']:.1f} us",
        "<= 60 / 150 us")
    if args.solves:  # the script's own lines, rerun and compared as bench/regenerate_gaits.py does
        from biped.experiments.regenerate import option, regenerate_line, script_lines

        lines = {option(a, "--out"): a for a in script_lines(ROOT / "scripts" / "make_gaits.sh")}
        for label, committed, target in (("kneed", "gaits/kneed.json", "<= 20 s, reproduces the file"),
                                         ("semi_compass", "gaits/semi_compass.json", "<= 15 s, reproduces the file")):
            with tempfile.TemporaryDirectory() as tmp:
                r = regenerate_line(lines[committed], ROOT, tmp)
            if r["status"] == "failed":
                row(f"make_gaits.sh {label} line, cold", f"failed: {r['error']}", target)
                continue
            row(f"make_gaits.sh {label} line, cold", f"{r['wall_s']:.1f} s; COT {r['cot_line']:.4f} vs the file's "
                f"{r['cot_file']:.4f}: {'reproduces' if r['reproduces'] else 'does not reproduce'}", target)
    if args.study:
        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.perf_counter()
            subprocess.run([sys.executable, "-m", "biped.cli.main", "study", "-m", "springy_shin", "--stiffness",
                            "1500:2500:3", "--speed", "0.6:0.6:1", "--out", tmp, "--no-plots"], capture_output=True)
            wall = time.perf_counter() - t0
            points = {p["point"]: p for p in json.loads((Path(tmp) / "study.json").read_text())["points"]} \
                if (Path(tmp) / "study.json").is_file() else {}
        own = points.get("k2000_c0.6", {})
        seed_cot = read_gait(committed_gait("springy_shin")).cot
        row("biped study springy_shin, the seed's own point (2000 N/m, 0.6 m/s)",
            f"{own.get('wall_time') or float('nan'):.1f} s, COT {own.get('cot') or float('nan'):.5f} "
            f"(seed {seed_cot:.5f}), {own.get('iterations')} iterations", "<= 5 s, the seed's optimum")
        row("biped study springy_shin, 3 points", f"{wall:.0f} s", "<= 60 s")
    for name in ("robustness", "largest_survived"):
        row(f"bench/{name}.py", f"not run by this bench (tens of minutes): `time python bench/{name}.py`",
            "1/5 of its wall time before the speed-up")


if __name__ == "__main__":
    main()
