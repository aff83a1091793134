"""MuJoCo's contact stiffness and timestep swept: where each default gait stops walking.

Each point walks a default gait (``gaits/<mechanism>.json``) 20 steps closed loop on the MuJoCo
plant with the toe-ground ``solref`` time constant and MuJoCo's timestep set
(:mod:`biped.experiments.mujoco_sweep`: the points, the stop time constant raised where MuJoCo
needs it, the tables). The walks run on Dask (``--workers``, ``--scheduler``) and are written to
mujoco_sweep.csv as they return: an interrupted run loses nothing and the same command walks the rest.

Run:  python bench/mujoco_sweep.py [--workers N | --scheduler ADDRESS] [--steps 20] [--gaits NAME,...]
                                   [--timeconsts 0.002,0.005,0.01,0.02] [--timesteps 0.0005,0.001,0.002,0.00025]
                                   [--out DIR] [--fresh]
      python bench/mujoco_sweep.py --render   (the tables again from the CSV, no walks)
Writes bench/mujoco_sweep/mujoco_sweep.{csv,json,md} (or --out DIR).
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

from biped.experiments.bench_runs import dask_executor
from biped.experiments.mujoco_sweep import (
    GAITS,
    TIMECONSTS,
    TIMESTEPS,
    read_rows,
    run_sweep,
    sweep_points,
    write_outputs,
)

ROOT = Path(__file__).resolve().parent.parent


def _floats(ap: argparse.ArgumentParser, name: str, text: str) -> tuple[float, ...]:
    try:
        values = tuple(float(x) for x in text.split(",") if x.strip())
    except ValueError:
        ap.error(f"{name}: expected comma-separated numbers (s), got {text!r}")
    if not values or not all(math.isfinite(x) and x > 0 for x in values):
        ap.error(f"{name}: expected positive numbers (s), got {text!r}")
    return values


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workers", type=int, default=None, help="local Dask worker processes (default: all cores)")
    ap.add_argument("--scheduler", default=None, metavar="ADDRESS", help="an existing Dask cluster (tcp://host:port)")
    ap.add_argument("--steps", type=int, default=20)
    ap.add_argument("--gaits", default=",".join(GAITS), help="comma-separated mechanisms (default all four)")
    ap.add_argument("--timeconsts", default=",".join(map(str, TIMECONSTS)), help="contact solref time constants, s")
    ap.add_argument("--timesteps", default=",".join(map(str, TIMESTEPS)), help="MuJoCo timesteps, s")
    ap.add_argument("--out", default=str(ROOT / "bench" / "mujoco_sweep"))
    ap.add_argument("--fresh", action="store_true", help="walk every point again")
    ap.add_argument("--render", action="store_true", help="only write the tables of the existing mujoco_sweep.csv")
    args = ap.parse_args(argv)
    if args.steps < 1:
        ap.error(f"--steps: must be at least 1, got {args.steps}")
    names = [g.strip() for g in args.gaits.split(",") if g.strip()]
    for g in names:
        if g not in GAITS:
            ap.error(f"--gaits: unknown mechanism {g!r}; known: {', '.join(GAITS)}")
    gaits = [GAITS[g] for g in names]
    tcs, dts = _floats(ap, "--timeconsts", args.timeconsts), _floats(ap, "--timesteps", args.timesteps)
    out = Path(args.out)
    csv_path = out / "mujoco_sweep.csv"
    if args.render:
        if not csv_path.is_file():
            print(f"bench/mujoco_sweep.py: {csv_path}: no such file (run the sweep first)", file=sys.stderr)
            return 2
        print(write_outputs(out, read_rows(csv_path), gaits, tcs, dts, args.steps))
        return 0
    t0 = time.perf_counter()
    try:
        with dask_executor(args.scheduler, args.workers, progress=lambda s: print(s, flush=True)) as executor:
            rows = run_sweep(executor, gaits, sweep_points(tcs, dts), csv_path, steps=args.steps, fresh=args.fresh,
                             progress=lambda s: print(s, flush=True))
    except KeyboardInterrupt:
        print(f"interrupted; the finished walks are in {csv_path}: the same command walks the rest", file=sys.stderr)
        return 130
    except ValueError as exc:
        print(f"bench/mujoco_sweep.py: {exc}", file=sys.stderr)
        return 2
    print(write_outputs(out, rows, gaits, tcs, dts, args.steps))
    print(f"{len(rows)} walks in {time.perf_counter() - t0:.0f} s; wrote {out}/mujoco_sweep.{{csv,json,md}}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
