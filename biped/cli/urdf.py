"""``biped urdf [--out DIR]``: regenerate the four URDF files from a parameter file."""

from __future__ import annotations

from pathlib import Path

from biped.cli._common import add_common, add_json, emit


def register(subparsers) -> None:
    from biped.robots.generate import URDF_DIR

    p = subparsers.add_parser("urdf", help="regenerate the URDF files from a parameter file")
    add_common(p, mechanism=False)
    p.add_argument("--out", default=str(URDF_DIR), metavar="DIR",
                   help="output folder (default: the package's robots/urdf)")
    add_json(p)
    p.set_defaults(func=run)


def run(args) -> int:
    from biped.cli._common import writable
    from biped.robots.generate import write_all
    from biped.robots.params import load_params

    params = load_params(args.params)
    writable(args.out, "--out", folder=True)
    paths = write_all(params, Path(args.out))
    for path in paths:
        print(path)
    emit(args, {"wrote": [str(p) for p in paths]})
    return 0
