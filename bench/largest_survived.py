"""The largest disturbance each gait survives: a bracketing search per disturbance kind.

The robustness table (``bench/robustness.py``) walks fixed magnitudes; this finds, for each gait
and each kind of disturbance, the largest magnitude under which the tracked robot still walks
the 20 steps (one noise-free walk per magnitude, as ``--cells range`` does). For a kind with the
issue's bar value ``b`` (10 % mass, 0.5 N s, 1 cm) it walks b, 2b, 4b, ... up to the kind's cap
until one fails, then bisects between the largest that walked and the smallest that failed
(``--bisections``, default 3: the bracket ends at most b/8 wide); a gait that fails the bar value
itself is bisected between 0 (its nominal walk, which every committed gait completes) and b.
The search and the table are :mod:`biped.experiments.largest_survived`'s; its docstring says what
the search reports for a gait whose survival is not monotone in the magnitude.

The searches run on Dask, as ``biped study`` (``--workers`` local processes, default all cores,
or ``--scheduler``), in parallel, each one's walks in turn. Each walk is written to largest.csv as
it returns, so an interrupted run loses nothing and the same command again replays the searches
from the walks recorded and walks only the rest (largest.run.json records the steps; other steps
are refused, ``--fresh`` starts over; a CSV without that record is walked afresh).

Run:  python bench/largest_survived.py [--workers N | --scheduler ADDRESS] [--gaits NAME,...] [--kinds NAME,...] [--bisections 3]
                                       [--fresh]
      python bench/largest_survived.py --render bench/largest_survived/largest.csv   (the table again, no walks)
Writes bench/largest_survived/largest.{csv,md,png} (or --out DIR; the .png is the table as a
coloured grid, each cell's largest magnitude walked over the bar value).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from biped.experiments.bench_runs import dask_executor
from biped.experiments.largest_survived import (
    FIGURE_TITLE,
    KINDS,
    figure_grid,
    read_results,
    run_searches,
    write_outputs,
)
from biped.experiments.progress import Progress
from biped.experiments.robustness import GAITS

ROOT = Path(__file__).resolve().parent.parent


def write_figure(out: Path, gaits: list[str], kinds: list[str], results: dict) -> Path:
    """largest.png: kinds down, gaits across, each cell coloured by the largest magnitude walked
    over the kind's bar value (green: the bar or more) and labelled with it."""
    from biped.viz.robustness_figure import robustness_figure

    frac, labels = figure_grid(gaits, kinds, results)
    return robustness_figure(frac, labels, kinds, gaits, out / "largest.png", FIGURE_TITLE,
                             key="largest walked / the bar (capped at 1)")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workers", type=int, default=None, help="local Dask worker processes (default: all cores)")
    ap.add_argument("--scheduler", default=None, metavar="ADDRESS",
                    help="an existing Dask cluster (tcp://host:port); default: a local cluster")
    ap.add_argument("--steps", type=int, default=20)
    ap.add_argument("--gaits", default=",".join(GAITS), help="comma-separated column names of bench/robustness.py")
    ap.add_argument("--kinds", default=",".join(KINDS), help=f"comma-separated, of: {', '.join(KINDS)}")
    ap.add_argument("--bisections", type=int, default=3)
    ap.add_argument("--out", default=str(ROOT / "bench" / "largest_survived"))
    ap.add_argument("--fresh", action="store_true", help="walk every search again (default: replay the searches "
                    "from the walks largest.csv in --out already holds, and walk only the rest)")
    ap.add_argument("--render", default=None, metavar="CSV",
                    help="only write the table of an existing largest.csv (beside it), its searches replayed "
                         "from the recorded walks (with --steps and --bisections)")
    args = ap.parse_args(argv)
    if args.render:
        gaits, kinds, results = read_results(Path(args.render), args.steps, args.bisections)
        text = write_outputs(Path(args.render).parent, gaits, kinds, results)
        write_figure(Path(args.render).parent, gaits, kinds, results)
        print(text)
        return 0
    gaits = [g.strip() for g in args.gaits.split(",") if g.strip()]
    kinds = [k.strip() for k in args.kinds.split(",") if k.strip()]
    for g in gaits:
        if g not in GAITS:
            ap.error(f"unknown gait column {g!r}; known: {', '.join(GAITS)}")
    for k in kinds:
        if k not in KINDS:
            ap.error(f"unknown kind {k!r}; known: {', '.join(KINDS)}")
    if args.bisections < 0:
        ap.error("--bisections must be >= 0")
    out = Path(args.out)
    t0 = time.perf_counter()
    try:
        with dask_executor(args.scheduler, args.workers, progress=lambda s: print(s, flush=True)) as executor:
            results = run_searches(executor, [GAITS[g] for g in gaits], kinds, out / "largest.csv", steps=args.steps,
                                   bisections=args.bisections, fresh=args.fresh,
                                   progress=Progress("largest_survived", unit="searches").watch(lambda s: print(s, flush=True)))
    except KeyboardInterrupt:
        print(f"interrupted; the finished walks are in {out / 'largest.csv'}: the same command walks the rest",
              file=sys.stderr)
        return 130
    except ValueError as exc:  # a results file of other steps, a bad --workers
        print(f"bench/largest_survived.py: {exc}", file=sys.stderr)
        return 2
    text = write_outputs(out, gaits, kinds, results)
    write_figure(out, gaits, kinds, results)
    print(text)
    walks = sum(len(r["walks"]) for r in results.values())
    print(f"{walks} walks in {time.perf_counter() - t0:.0f} s; wrote {out}/largest.{{csv,md,png}}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
