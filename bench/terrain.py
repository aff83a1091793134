"""Uneven ground: each default gait over seeded random ground steps and slopes, with and without
the step-to-step controller.

Each cell is one walk of 20 steps from the gait's touch-down sample (``biped track -m M
--terrain SEED --start-phase <touch-down phase> [--step-to-step]``, or ``--slope DEG``): random
ground steps of seed 0..9 (about one per stride, each step and level within +-1 cm, after one flat
stride; :mod:`biped.control.track.terrain`) and slopes of +-2 degrees (the plant's gravity turned,
the controller unaware). ``off``: the whole-body QP alone; ``on``: with the step-to-step gain of
``bench/stability/<M>.json``. A cell prints the steps walked (``20``), else the steps and the
failure; the last column counts the seeds walked all the way. The walks run on Dask, as the
other benches (:func:`biped.experiments.bench_runs.dask_executor`), each written to terrain.csv
as it returns: the same command again walks only the rest (``--fresh`` starts over).

Run:  python bench/terrain.py [--workers N | --scheduler ADDRESS] [--mechanisms kneed,...] [--seeds 0:10]
                              [--slopes 2,-2] [--modes off,on] [--steps 20] [--gain NAME=VALUE ...] [--fresh]
      python bench/terrain.py --render   (the table of the walks terrain.csv holds, none walked)
Writes bench/terrain/terrain.{csv,json,md} (or --out DIR).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from biped.control.formats.jsonio import write_text_atomic
from biped.experiments.bench_runs import dask_executor
from biped.experiments.terrain import MECHANISMS, MODES, SLOPES, cell_names, run_terrain, terrain_table

ROOT = Path(__file__).resolve().parent.parent


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workers", type=int, default=None, help="local Dask worker processes (default: all cores)")
    ap.add_argument("--scheduler", default=None, metavar="ADDRESS", help="an existing Dask cluster (tcp://host:port)")
    ap.add_argument("--mechanisms", default=",".join(MECHANISMS))
    ap.add_argument("--seeds", default="0:10", help="terrain seeds, START:STOP (default 0:10: seeds 0-9)")
    ap.add_argument("--slopes", default=",".join(f"{a:g}" for a in SLOPES), help="slopes, degrees (+ uphill); '' none")
    ap.add_argument("--modes", default=",".join(MODES))
    ap.add_argument("--steps", type=int, default=20)
    ap.add_argument("--height", type=float, default=0.01, help="m: every ground step and level within +-this")
    ap.add_argument("--gain", action="append", default=[], metavar="NAME=VALUE",
                    help="a controller gain for every walk, as biped track --gain (repeatable)")
    ap.add_argument("--out", default=str(ROOT / "bench" / "terrain"))
    ap.add_argument("--fresh", action="store_true", help="walk every cell again")
    ap.add_argument("--render", action="store_true",
                    help="walk nothing: the table of the walks terrain.csv in --out holds (e.g. of an interrupted run)")
    a = ap.parse_args(argv)
    try:
        lo, hi = (int(x) for x in a.seeds.split(":"))
        slopes = [float(x) for x in a.slopes.split(",") if x.strip()]
    except ValueError:
        ap.error(f"--seeds START:STOP and --slopes A,B,... (numbers), got {a.seeds!r} and {a.slopes!r}")
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    cells = cell_names(range(lo, hi), slopes)
    if a.render:
        import csv

        with open(out / "terrain.csv", newline="") as f:
            rows = [r | {"steps": int(r["steps"]), "asked": int(r["asked"])} for r in csv.DictReader(f)]
        text = terrain_table(rows)
        write_text_atomic(out / "terrain.md", text)
        print(text)
        return 0
    with dask_executor(a.scheduler, a.workers) as ex:
        rows = run_terrain(ex, out / "terrain.csv", a.mechanisms.split(","), cells, a.modes.split(","),
                           steps=a.steps, height=a.height, gains=a.gain, fresh=a.fresh)
    write_text_atomic(out / "terrain.json", json.dumps(rows, indent=1) + "\n")
    text = terrain_table(rows)
    write_text_atomic(out / "terrain.md", text)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
