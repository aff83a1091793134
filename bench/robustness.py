"""The tracking controller's robustness table: every gait under every disturbance, 20 steps each.

Each cell is one closed-loop walk (``biped track --steps 20`` with the cell's options) on a
committed gait file: ``20`` when the robot walked all the steps, else the steps completed and the
failure's name. The cells, the walk and the tables are :mod:`biped.experiments.robustness`'s (its
docstring says what each disturbance is and why the mass rows of a take-off schedule start in
double support); ``--repeats N --noise SIGMA`` walks each cell N times with measurement noise of
std SIGMA (m, rad; seeds 0..N-1) and prints ``k/N`` walked. Each walk uses the gait file's own
``tracking_gains`` (if any) under ``--gain``'s, as ``biped track``.

The walks run on Dask, as ``biped study``: a local cluster of ``--workers`` processes (default
all cores), or the cluster at ``--scheduler``; the wall time per walk depends on the load, the
table does not. Each walk is written to robustness.csv as it returns, so an interrupted run loses
nothing and the same command again walks only the rest (robustness.run.json records the steps,
noise and gains the CSV's walks were made with; another setting is refused, ``--fresh`` starts
over; a CSV without that record is walked afresh).

Run:  python bench/robustness.py [--plant rigid|mujoco] [--workers N | --scheduler ADDRESS] [--steps 20] [--gaits NAME,...] [--cells bar|range|NAME,...]
                                 [--repeats N --noise SIGMA] [--extra NAME=FILE,...] [--gain NAME=VALUE ...] [--fresh]
      python bench/robustness.py --render bench/robustness/robustness.csv   (the tables again, no walks)
Writes bench/robustness/robustness.{csv,md,png} (or --out DIR; e.g. bench/robustness/range for --cells range):
the .md has the cells table, then a per-gait summary (its nominal walks: tracked COT, mean |power|
over the gait's, largest |f_x|/f_z; the cells walked every time); the .png the grid coloured by
the fraction of each cell's walks that walked.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from biped.experiments.bench_runs import dask_executor
from biped.experiments.progress import Progress
from biped.experiments.robustness import BAR, CELLS, GAITS, RANGE, figure_grid, read_results, run_cells, write_outputs

ROOT = Path(__file__).resolve().parent.parent


def write_figure(out: Path, results: dict, gaits: list[tuple[str, str]], cells: list[str], repeats: int,
                 steps: int) -> Path:
    """robustness.png: the grid of the walks (fraction walked per cell)."""
    from biped.viz.robustness_figure import robustness_figure

    frac, labels = figure_grid(results, gaits, cells, repeats, steps)
    walks = f"{repeats} walks" if repeats > 1 else "one walk"
    return robustness_figure(frac, labels, cells, [name for name, _ in gaits], out / "robustness.png",
                             f"walked {steps} steps ({walks} per cell)")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workers", type=int, default=None, help="local Dask worker processes (default: all cores)")
    ap.add_argument("--scheduler", default=None, metavar="ADDRESS",
                    help="an existing Dask cluster (tcp://host:port); default: a local cluster")
    ap.add_argument("--steps", type=int, default=20)
    ap.add_argument("--gaits", default=",".join(GAITS), help="comma-separated column names (default all)")
    ap.add_argument("--extra", default="", metavar="NAME=FILE,...",
                    help="more columns: gait files by name (e.g. candidate=/tmp/gait.json)")
    ap.add_argument("--cells", default="bar", help="comma-separated row names, or 'bar' (the issue's disturbances, "
                    "default) or 'range' (larger mass errors and pushes)")
    ap.add_argument("--repeats", type=int, default=1,
                    help="walks per cell, seeds 0..N-1 of the measurement noise (needs --noise > 0; default 1)")
    ap.add_argument("--noise", type=float, default=0.0, metavar="SIGMA",
                    help="std of the q measurement noise, m and rad (v: 10 x that per s; default 0)")
    ap.add_argument("--gain", action="append", default=[], metavar="NAME=VALUE",
                    help="a controller gain or weight for every walk, as biped track --gain (repeatable)")
    ap.add_argument("--plant", choices=("rigid", "mujoco"), default="rigid",
                    help="the plant the walks run on (default rigid; mujoco: MuJoCo on robots/mjcf, its default "
                    "contact options; default --out bench/robustness_mujoco)")
    ap.add_argument("--out", default=None, help="output directory (default bench/robustness, or "
                    "bench/robustness_mujoco with --plant mujoco)")
    ap.add_argument("--fresh", action="store_true", help="walk every cell again (default: skip the walks "
                    "robustness.csv in --out already holds)")
    ap.add_argument("--render", metavar="CSV", help="only write the table of an existing robustness.csv (beside it)")
    args = ap.parse_args(argv)
    if args.render:
        results, cols, cells, repeats = read_results(Path(args.render))
        text = write_outputs(Path(args.render).parent, results, cols, cells, repeats, args.steps)
        write_figure(Path(args.render).parent, results, cols, cells, repeats, args.steps)
        print(text)
        return 0
    if args.repeats < 1 or (args.repeats > 1 and not args.noise > 0):
        ap.error("--repeats N > 1 needs --noise SIGMA > 0 (the repeats differ by their noise seed)")
    columns = dict(GAITS)
    extras = list(filter(None, args.extra.split(",")))
    for item in extras:
        name, eq, path = item.partition("=")
        if not eq or not Path(path).is_file():
            ap.error(f"--extra {item!r}: expected NAME=FILE with an existing gait file")
        columns[name] = path
    gaits = [g.strip() for g in args.gaits.split(",") if g.strip()] + [i.partition("=")[0] for i in extras]
    gaits = list(dict.fromkeys(gaits))  # an --extra also named in --gaits is one column
    cells = {"bar": list(BAR), "range": list(RANGE)}.get(args.cells) or [c.strip() for c in args.cells.split(",")]
    for g in gaits:
        if g not in columns:
            ap.error(f"unknown gait column {g!r}; known: {', '.join(columns)}")
    for c in cells:
        if c not in CELLS:
            ap.error(f"unknown cell {c!r}; known: {', '.join(CELLS)}")
    from biped.control.track.gains import parse_gains

    try:
        parse_gains(args.gain)  # a bad gain is an error here, not in every walk
    except ValueError as exc:
        ap.error(str(exc))
    out = Path(args.out) if args.out else ROOT / "bench" / ("robustness_mujoco" if args.plant == "mujoco"
                                                            else "robustness")
    t0 = time.perf_counter()
    try:
        with dask_executor(args.scheduler, args.workers, progress=lambda s: print(s, flush=True)) as executor:
            results = run_cells(executor, [columns[g] for g in gaits], cells, out / "robustness.csv", steps=args.steps,
                                repeats=args.repeats, noise=args.noise, gains=args.gain, fresh=args.fresh,
                                progress=Progress("robustness", unit="walks").watch(lambda s: print(s, flush=True)),
                                plant=args.plant)
    except KeyboardInterrupt:
        print(f"interrupted; the finished walks are in {out / 'robustness.csv'}: the same command walks the rest",
              file=sys.stderr)
        return 130
    except ValueError as exc:  # a results file of other settings, a bad --workers
        print(f"bench/robustness.py: {exc}", file=sys.stderr)
        return 2
    cols = [(g, columns[g]) for g in gaits]
    text = write_outputs(out, results, cols, cells, args.repeats, args.steps)
    write_figure(out, results, cols, cells, args.repeats, args.steps)
    print(text)
    print(f"{len(results)} walks in {time.perf_counter() - t0:.0f} s; wrote {out}/robustness.{{csv,md,png}}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
