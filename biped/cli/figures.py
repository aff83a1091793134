"""``biped figures --run FILE --out DIR [--format png|svg|pdf] [--dpi N] [--params FILE]``: the paper's
figures of a run, one file each (PNG by default; SVG or PDF are vector files a paper can print).

The stick diagram with the CoM path, the motor torques, the thigh phase portrait and the ground
forces against the friction cone; prints their paths. For a tracked walk (``biped-track/1``,
``biped track``): the joints against their reference, the tracking errors, the ground forces
against the friction cone and the per-tick compute histogram (:mod:`biped.viz.tracking_figures`).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from biped.cli._common import add_alias, add_json, add_params, emit


def register(subparsers) -> None:
    p = subparsers.add_parser("figures", help="write the paper's figures of a run (PNG, SVG or PDF)")
    add_params(p)
    p.add_argument("--run", default=None, metavar="FILE",  # required: checked in run (its old spelling --gait counts)
                   help="run record (biped-sim/1 or biped-track/1) or gait file (biped-gait/1)")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder")
    p.add_argument("--format", choices=("png", "svg", "pdf"), default="png",
                   help="file format: png (default) or the vector formats svg, pdf")
    add_alias(p, "--gait", "--run (it takes any run record or gait file)", "run", metavar="FILE")
    add_json(p)
    p.add_argument("--dpi", type=float, default=None, help="resolution of PNG output (default 120; 300 for print)")
    p.set_defaults(func=run)


def run(args) -> int:
    from biped.cli._common import writable
    from biped.cli.show import _motion_and_model

    if args.run is None:
        raise ValueError("--run FILE is required (the run record or gait file to draw)")
    writable(args.out, "--out", folder=True)
    from biped.viz.figures import set_output, write_all
    from biped.viz.tracking_figures import is_track_file

    set_output(args.format, args.dpi)
    try:
        if is_track_file(args.run):  # a biped-track/1 record: the tracked-walk figures
            from biped.viz.tracking_figures import load_track, missing_figures
            from biped.viz.tracking_figures import write_all as write_tracking

            r = load_track(args.run)  # as viz.tracking_figures.figures_command, and the JSON summary
            paths = write_tracking(args.run, Path(args.out))
            for path in paths:
                print(path)
            missing = {f"{r.mechanism}_{name}.png": reason for name, reason in missing_figures(r).items()}
            for name, reason in missing.items():
                print(f"not written: {name}: {reason}")
            emit(args, {"run": args.run, "wrote": [str(p) for p in paths], "not_written": missing})
            return 0

        motion, bm = _motion_and_model(argparse.Namespace(params=args.params, run=args.run, mechanism=None))
        paths = write_all(motion, Path(args.out), bm=bm)
        for path in paths:
            print(path)
        emit(args, {"run": args.run, "mechanism": bm.name, "wrote": [str(p) for p in paths]})
        return 0
    finally:
        set_output("png")
