"""The ``biped`` command: the parser, built from one module per subcommand (``biped.cli.<name>``:
``register(subparsers)`` adds its arguments, ``run(args)`` calls the library and prints), and
the mapping of errors to exit codes.

Inputs the package ships (the committed gaits, the URDFs) are found from the installed package,
not the working directory; relative output paths are the working directory's.
"""

from __future__ import annotations

import argparse
import importlib
import sys

SUBCOMMANDS = ("info", "urdf", "simulate", "optimize", "track", "baseline", "study", "show", "figures", "report")

EXIT_CODES = """\
exit codes:
  0    ok
  1    a flagged result: a fall, a failed replay, a study point or baseline that did not converge
  2    bad input: an unknown mechanism, a malformed or missing file, inconsistent options
  3    solver failure (IPOPT did not converge; rerun the same command to resume)
  130  interrupted (Ctrl-C)
"""


def build_parser() -> argparse.ArgumentParser:
    from biped import __version__

    ap = argparse.ArgumentParser(
        prog="biped", epilog=EXIT_CODES, formatter_class=argparse.RawDescriptionHelpFormatter,
        description="Planar biped robots with four leg mechanisms (kneed, springy_shin, semi_telescopic,\n"
                    "semi_compass): models, gait optimization, simulation, closed-loop tracking, figures.\n"
                    "Every command takes --params FILE (a robot parameter file; default TARMER); see\n"
                    "biped COMMAND --help.")
    ap.add_argument("--version", action="version", version=f"biped {__version__}")
    sub = ap.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name in SUBCOMMANDS:
        importlib.import_module(f"biped.cli.{name}").register(sub)
    return ap


def _exit_code(exc: BaseException) -> tuple[int, str] | None:
    """(exit code, one-line message) of an error the command line reports without a traceback."""
    solve = sys.modules.get("biped.control.optimize.solve")  # loaded if an optimization ran
    if solve is not None and isinstance(exc, solve.OptimizationFailed):
        return 3, f"biped: {getattr(exc, 'what', 'optimization')} failed: {exc}"
    if isinstance(exc, (ValueError, KeyError, NotImplementedError)):  # ParamsError, GaitFileError, MissingInput, ...
        return 2, f"biped: error: {exc}"
    return None


def main(argv: list[str] | None = None) -> int:
    try:
        args = build_parser().parse_args(argv)
        return args.func(args)
    except KeyboardInterrupt:
        print("biped: interrupted", file=sys.stderr)
        return 130
    except Exception as exc:  # noqa: BLE001 - mapped to an exit code, or re-raised
        mapped = _exit_code(exc)
        if mapped is None:
            raise
        print(mapped[1], file=sys.stderr)
        for note in getattr(exc, "__notes__", ()):
            print(f"  {note}", file=sys.stderr)
        return mapped[0]


if __name__ == "__main__":
    sys.exit(main())
