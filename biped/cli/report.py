"""``biped report``: build the report folder with its index page (see :mod:`biped.viz.report`).

    biped report --out DIR [--mechanisms M ...] [--no-snapshots] [--gaits DIR] [--baseline-dir DIR]
                 [--runs DIR | --track-steps N] [--bench DIR] [--params FILE]

Prints one line per artefact (and per input that is not available, with the reason); exit 0
when ``DIR/index.html`` is written, 2 on bad input.
"""

from __future__ import annotations

from pathlib import Path

from biped.robots.generate import MECHANISMS


def register(subparsers) -> None:
    """Add ``report`` to an ``argparse`` subparsers object."""
    p = subparsers.add_parser("report", help="build every figure, animation and Table 1 into one folder with index.html")
    p.add_argument("--out", required=True, metavar="DIR", help="report folder (index.html and its files)")
    p.add_argument("--mechanisms", nargs="+", default=list(MECHANISMS), choices=MECHANISMS, metavar="M",
                   help=f"mechanisms to show (default all: {' '.join(MECHANISMS)})")
    p.add_argument("--no-snapshots", action="store_true", help="no Chromium PNG snapshots (the HTML animations stay)")
    p.add_argument("--gaits", default="gaits", metavar="DIR", help="folder of the gait files <mechanism>.json (default gaits)")
    p.add_argument("--baseline-dir", default="bench/baseline", metavar="DIR",
                   help="folder of the baseline's <mechanism>_progress.json (default bench/baseline)")
    p.add_argument("--runs", default=None, metavar="DIR",
                   help="folder searched for biped-track/1 run records (default runs, if it exists)")
    p.add_argument("--track-steps", type=int, default=None, metavar="N",
                   help="run biped track for N steps per mechanism instead of looking for records")
    p.add_argument("--bench", default="bench", metavar="DIR",
                   help="folder of the robustness benches' committed grids (default bench)")
    p.add_argument("--fps", type=float, default=60.0, help="frame rate of the HTML animations (default 60)")
    p.add_argument("--params", default=None, metavar="FILE", help="robot parameter file (TOML; default TARMER)")
    p.set_defaults(func=cmd_report)


def cmd_report(args) -> int:
    from biped.viz.report import build_report

    if args.runs is not None and args.track_steps is not None:
        raise ValueError("give --runs DIR or --track-steps N, not both")
    if args.runs is not None and not Path(args.runs).is_dir():
        raise ValueError(f"--runs {args.runs}: no such folder")
    report = build_report(args.out, mechanisms=args.mechanisms, gaits=args.gaits, baseline_dir=args.baseline_dir,
                          runs=args.runs if args.runs is not None else "runs", track_steps=args.track_steps,
                          bench=args.bench,
                          snapshots=not args.no_snapshots, params=args.params, fps=args.fps,
                          progress=lambda s: print(s, flush=True))
    print(f"open {Path(report.out) / 'index.html'}")
    return 0
