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

from biped.cli._common import add_params


def register(subparsers) -> None:
    p = subparsers.add_parser("figures", help="write the paper's figures of a run as PNG files")
    add_params(p)
    p.add_argument("--run", required=True, metavar="FILE",
                   help="run record (biped-sim/1 or biped-track/1) or gait file (biped-gait/1)")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder")
    p.add_argument("--format", choices=("png", "svg", "pdf"), default="png",
                   help="file format: png (default) or the vector formats svg, pdf")
    p.add_argument("--dpi", type=float, default=None, help="resolution of PNG output (default 120; 300 for print)")
    p.set_defaults(func=run)


def run(args) -> int:
    from biped.cli._common import writable
    from biped.cli.show import _motion_and_model

    writable(args.out, "--out", folder=True)
    from biped.viz.figures import set_output, write_all
    from biped.viz.tracking_figures import figures_command, is_track_file

    set_output(args.format, args.dpi)
    try:
        if is_track_file(args.run):  # a biped-track/1 record: the tracked-walk figures
            return figures_command(args.run, Path(args.out))

        motion, bm = _motion_and_model(argparse.Namespace(params=args.params, run=args.run, mechanism=None))
        for path in write_all(motion, Path(args.out), bm=bm):
            print(path)
        return 0
    finally:
        set_output("png")
