"""The ``biped`` command: the parser, built from one module per subcommand (``biped.cli.<name>``:
``register(subparsers)`` adds its arguments, ``run(args)`` calls the library and prints), and
the mapping of errors to exit codes.

Inputs the package ships (the committed gaits, the URDFs) are found from the installed package,
not the working directory; relative output paths are the working directory's.
"""

from __future__ import annotations

import argparse
import importlib
import signal
import sys

SUBCOMMANDS = ("info", "urdf", "simulate", "optimize", "track", "stability", "baseline", "study", "show", "figures",
               "report")

EXIT_CODES = """\
exit codes:
  0    ok
  1    a flagged result: a fall, a failed replay, a study point or baseline that did not converge
  2    bad input: an unknown mechanism, a malformed or missing file, inconsistent options
  2    ... or an output that cannot be written (a folder, a file in the path, no permission, a full disk)
  3    solver failure (IPOPT did not converge; rerun the same command to resume)
  130  interrupted (Ctrl-C or SIGTERM; one line says what was saved and how to resume)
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
    if isinstance(exc, OSError) and exc.filename is not None:  # a file that cannot be read or written
        return 2, f"biped: error: {exc.filename}: {exc.strerror or exc}"
    return None


def _terminate(signum, frame):
    raise KeyboardInterrupt  # SIGTERM ends a command as Ctrl-C does: its cleanup runs, exit 130


def _interrupted() -> int:
    from biped.cli._common import interrupt_note

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # a second Ctrl-C must not cut the message short
    note = interrupt_note()
    print("biped: interrupted" + (f"; {note}" if note else ""), file=sys.stderr, flush=True)
    return 130


def main(argv: list[str] | None = None) -> int:
    import threading

    previous = previous_int = None
    if threading.current_thread() is threading.main_thread():
        previous = signal.signal(signal.SIGTERM, _terminate)
        previous_int = signal.getsignal(signal.SIGINT)
    try:
        try:
            args = build_parser().parse_args(argv)
            return args.func(args)
        except KeyboardInterrupt:
            return _interrupted()
        except Exception as exc:  # noqa: BLE001 - mapped to an exit code, or re-raised
            mapped = _exit_code(exc)
            if mapped is None:
                raise
            print(mapped[1], file=sys.stderr)
            for note in getattr(exc, "__notes__", ()):
                print(f"  {note}", file=sys.stderr)
            return mapped[0]
    except KeyboardInterrupt:  # during the error report itself
        return _interrupted()
    finally:
        from biped.cli import _common

        _common.set_interrupt_note(None)
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)
            signal.signal(signal.SIGINT, previous_int)


if __name__ == "__main__":
    sys.exit(main())
