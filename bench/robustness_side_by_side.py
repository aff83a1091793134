"""The robustness table on the rigid plant and on MuJoCo side by side (no walks: it reads the CSVs).

The nominal walks per gait (steps, speed, COT, largest friction ratio, MuJoCo's toe slip, torque
saturation) and every disturbance cell as ``rigid / MuJoCo`` (:mod:`biped.experiments.plant_comparison`).

Run:  python bench/robustness_side_by_side.py [--rigid bench/robustness/robustness.csv]
          [--rigid-nominal bench/robustness_mujoco/rigid/robustness.csv] [--mujoco bench/robustness_mujoco/robustness.csv]
          [--out bench/robustness_mujoco/side_by_side.md]
(the walks: python bench/robustness.py; python bench/robustness.py --cells nominal --out bench/robustness_mujoco/rigid;
python bench/robustness.py --plant mujoco)
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from biped.experiments.plant_comparison import compare
from biped.experiments.robustness import BAR

ROOT = Path(__file__).resolve().parent.parent


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rigid", default=str(ROOT / "bench" / "robustness" / "robustness.csv"))
    ap.add_argument("--rigid-nominal", default=str(ROOT / "bench" / "robustness_mujoco" / "rigid" / "robustness.csv"),
                    help="rigid nominal walks that replace --rigid's (default: used when it exists)")
    ap.add_argument("--mujoco", default=str(ROOT / "bench" / "robustness_mujoco" / "robustness.csv"))
    ap.add_argument("--out", default=str(ROOT / "bench" / "robustness_mujoco" / "side_by_side.md"))
    ap.add_argument("--steps", type=int, default=20)
    args = ap.parse_args(argv)
    for name in ("rigid", "mujoco"):
        if not Path(getattr(args, name)).is_file():
            print(f"bench/robustness_side_by_side.py: --{name} {getattr(args, name)}: no such file", file=sys.stderr)
            return 2
    try:
        text = compare(Path(args.rigid), Path(args.mujoco), Path(args.out), list(BAR), args.steps,
                       Path(args.rigid_nominal))
    except (KeyError, ValueError) as exc:
        print(f"bench/robustness_side_by_side.py: not a robustness CSV: {exc}", file=sys.stderr)
        return 2
    print(text)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
