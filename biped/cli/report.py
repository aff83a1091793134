"""``biped report``: build the report folder with its index page (see :mod:`biped.viz.report`).

    biped report --out DIR [-m M ...] [--no-snapshots] [--gaits DIR] [--baseline-dir DIR]
                 [--runs PATH ... | --track-steps N] [--bench DIR] [--params FILE] [--allow-missing-gaits]

The gaits default to the committed ones (installed with the package), the baseline's progress
files and the benches' grids to the repository's ``bench/`` when the package runs from a source
checkout. Prints one line per artefact (and per input that is not available, with the reason);
exit 0 when ``DIR/index.html`` is written, 2 on bad input: among it a gait folder holding none of
the mechanisms' gait files (``--allow-missing-gaits`` builds the report without them).
"""

from __future__ import annotations

import re
from pathlib import Path

from biped.cli._common import add_alias, add_json, add_params, add_progress, emit
from biped.robots.generate import MECHANISMS


def register(subparsers) -> None:
    """Add ``report`` to an ``argparse`` subparsers object."""
    p = subparsers.add_parser("report",
                              help="every figure, animation and Table 1 in one folder (index.html)")
    p.add_argument("--out", required=True, metavar="DIR", help="report folder (index.html and its files)")
    p.add_argument("--mechanism", "-m", nargs="+", action="extend", default=None, choices=MECHANISMS, metavar="M",
                   help=f"mechanisms to show, one or more (-m kneed semi_compass, or -m kneed -m semi_compass; "
                        f"default all: {' '.join(MECHANISMS)})")
    add_alias(p, "--mechanisms", "--mechanism/-m", "mechanism", nargs="+", choices=MECHANISMS, metavar="M")
    p.add_argument("--no-snapshots", action="store_true", help="no Chromium PNG snapshots (the HTML animations stay)")
    p.add_argument("--gaits", default=None, metavar="DIR",
                   help="folder of the gait files <mechanism>.json (default: the committed gaits)")
    p.add_argument("--allow-missing-gaits", action="store_true",
                   help="build the report even when the gait folder holds none of the mechanisms' gait files")
    p.add_argument("--baseline-dir", default=None, metavar="DIR",
                   help="folder of the baseline's <mechanism>_progress.json (default: the repository's bench/baseline)")
    p.add_argument("--runs", nargs="+", default=None, metavar="PATH",
                   help="biped-track/1 run records, or folders searched for them (default runs in the working "
                        "directory, if it exists)")
    p.add_argument("--track-steps", type=int, default=None, metavar="N",
                   help="run biped track for N steps per mechanism instead of looking for records")
    p.add_argument("--bench", default=None, metavar="DIR",
                   help="folder of the robustness benches' committed grids (default: the repository's bench)")
    p.add_argument("--fps", type=float, default=60.0, help="frame rate of the HTML animations (default 60)")
    add_params(p)
    add_json(p)
    add_progress(p)
    p.set_defaults(func=run)


def _by_mechanism(say, mechanisms: list[str]):
    """The report's log lines (``[mechanism] ...``) to ``say``, with a ``[k/N] mechanisms done``
    line (the progress meter's count) each time the report moves on to the next mechanism."""
    seen: list[str] = []

    def feed(line: str) -> None:
        m = re.match(r"^\[(\w+)\] ", line)
        if m and m[1] in mechanisms and m[1] not in seen:
            seen.append(m[1])
            say(f"[{len(seen) - 1}/{len(mechanisms)}] mechanisms done; now {m[1]}")
        say(line)

    return feed


def run(args) -> int:
    from biped.cli._common import reporter, writable
    from biped.robots.paths import MissingInput, gaits_dir
    from biped.viz.report import build_report

    writable(args.out, "--out", folder=True)
    mechanisms = list(dict.fromkeys(args.mechanism or MECHANISMS))

    if args.runs is not None and args.track_steps is not None:
        raise ValueError("give --runs DIR or --track-steps N, not both")
    for entry in args.runs or ():
        if not Path(entry).exists():
            raise MissingInput(f"--runs {entry}: no such file or folder")
    gaits = Path(args.gaits) if args.gaits is not None else gaits_dir()
    if not any((gaits / f"{m}.json").is_file() for m in mechanisms) and not args.allow_missing_gaits:
        raise MissingInput(f"no gait file of {', '.join(mechanisms)} in {gaits} (give --gaits DIR, or "
                           "--allow-missing-gaits to build the report without them)")
    for option, value in (("--baseline-dir", args.baseline_dir), ("--bench", args.bench)):
        if value is not None and not Path(value).is_dir():
            raise MissingInput(f"{option} {value}: no such folder")
    log = reporter(args, "report", total=len(mechanisms), unit="mechanisms")
    report = build_report(args.out, mechanisms=mechanisms, gaits=gaits, baseline_dir=args.baseline_dir,
                          runs=args.runs if args.runs is not None else "runs", track_steps=args.track_steps,
                          bench=args.bench if args.bench is not None else True,
                          snapshots=not args.no_snapshots, params=args.params, fps=args.fps,
                          progress=_by_mechanism(log, mechanisms))
    log(f"[{len(mechanisms)}/{len(mechanisms)}] mechanisms done")
    index = Path(report.out) / "index.html"
    print(f"open {index}")
    emit(args, {"out": str(report.out), "index": str(index), "mechanisms": mechanisms})
    return 0
