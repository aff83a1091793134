"""Which instants of a gait's single support can take an impulsive hip push, and of which sign.

At every 1 ms sample of each single-support phase of each gait file, a plant started there takes a
push of +P and, afresh, of -P (:func:`biped.experiments.push_admissibility.scan`; its module
docstring says what each column means and why a free springy shin slips at every instant).
Printed per phase: how many samples survive the forward push, the backward one, and both, and the
failures; the ratio |L_x| / |L_z| of the held ground impulse of the sign that presses the toe (the
cone needs <= mu) and its largest size |L| (N s); where the pressing push fails, how far and how
long the toe would slide were its contact Coulomb friction (an estimate); and, behind a free
springy shin, the shin's largest angle from the vertical (deg).

With ``--walk-every DT`` it then walks each gait closed loop (the robustness bench's walk, the gait
file's tracking gains, no noise) with a push of +P and of -P at t = 1 s + i DT over one step (the
push time of the robustness bench, and the instants after it), ``--walk-steps`` steps each, and
prints each walk's outcome and the count per outcome. With ``--walks-csv FILE`` each walk is
written to FILE as it returns and the same command again walks only the rest.

The scans and the walks run on Dask, as ``biped study`` (``--workers`` local processes, default
all cores, or ``--scheduler``).

Run:  python bench/push_admissibility.py [--impulse P] [GAIT ...]   (default: 0.5 N s, every committed gait file)
      python bench/push_admissibility.py --walk-every 0.02 gaits/robust/semi_telescopic_step.json
"""

from __future__ import annotations

import argparse
import sys

from biped.experiments.bench_runs import dask_executor
from biped.experiments.push_admissibility import SCAN_HEADER, push_times, push_walks, run_scans, scan_line, walk_lines
from biped.robots.paths import committed_gaits


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--impulse", type=float, default=0.5, help="N s, the size of the pushes (both signs)")
    ap.add_argument("gaits", nargs="*", help="gait files (default: gaits/*.json gaits/robust/*.json)")
    ap.add_argument("--walk-every", type=float, default=None, help="s: also walk with pushes this far apart over a step")
    ap.add_argument("--walk-steps", type=int, default=10, help="steps per walk (--walk-every)")
    ap.add_argument("--walks-csv", default=None, metavar="FILE",
                    help="write each walk (--walk-every) to FILE as it returns; a rerun skips the walks it holds")
    ap.add_argument("--fresh", action="store_true", help="walk again the walks --walks-csv holds")
    ap.add_argument("--workers", type=int, default=None, help="local Dask worker processes (default: all cores)")
    ap.add_argument("--scheduler", default=None, metavar="ADDRESS",
                    help="an existing Dask cluster (tcp://host:port); default: a local cluster")
    args = ap.parse_args(argv)
    paths = args.gaits or [str(p) for p in committed_gaits()]
    if args.walk_every is not None:
        try:
            for path in paths:  # a bad --walk-steps is an error before the scans
                push_times(path, args.walk_every, args.walk_steps)
        except ValueError as exc:
            ap.error(str(exc))
    try:
        with dask_executor(args.scheduler, args.workers, progress=None) as executor:
            print(f"pushes of +-{args.impulse:g} N s on the hip at each sample of each single support")
            print(SCAN_HEADER)
            for rows in run_scans(executor, paths, args.impulse):
                for r in rows:
                    print(scan_line(r), flush=True)
            if args.walk_every is not None:
                for path, times, rows in push_walks(executor, paths, args.impulse, args.walk_every, args.walk_steps,
                                                    args.walks_csv, args.fresh):
                    print("\n".join(walk_lines(path, times, rows, args.impulse, args.walk_every, args.walk_steps)),
                          flush=True)
    except KeyboardInterrupt:
        if args.walks_csv:
            print(f"interrupted; the finished walks are in {args.walks_csv}: the same command walks the rest",
                  file=sys.stderr)
        return 130
    except ValueError as exc:  # a results file of other steps, a bad --workers
        print(f"bench/push_admissibility.py: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
