"""The ``biped`` command: the parser, built from one module per subcommand (``biped.cli.<name>``:
``register(subparsers)`` adds its arguments, ``run(args)`` calls the library and prints), and
the mapping of errors to exit codes.

Inputs the package ships (the committed gaits, the URDFs) are found from the installed package,
not the working directory; relative output paths are the working directory's.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import os
import shutil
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


HELP_WIDTH = 62  # a subcommand's one-line help fits an 80-column terminal after its 16-column name


class _TopHelp(argparse.RawDescriptionHelpFormatter):
    """The top-level help: every subcommand's name and its one-line help on one line."""

    def __init__(self, prog):
        super().__init__(prog, max_help_position=16, width=max(80, min(shutil.get_terminal_size().columns, 120)))

    def add_arguments(self, actions):
        self._action_max_length = max(self._action_max_length, 14)  # "    stability" and its help on one line
        super().add_arguments(actions)


def build_parser() -> argparse.ArgumentParser:
    from biped import __version__

    ap = argparse.ArgumentParser(
        prog="biped", epilog=EXIT_CODES,
        formatter_class=_TopHelp,
        description="Planar biped robots with four leg mechanisms (kneed, springy_shin, semi_telescopic,\n"
                    "semi_compass): models, gait optimization, simulation, closed-loop tracking, figures.\n"
                    "One convention in every command (docs/cli-conventions.md): --params FILE (a robot\n"
                    "parameter file; default TARMER), -m/--mechanism NAME (else the --gait file's),\n"
                    "--gait FILE (the gait read), --out, --json (one JSON object on stdout), --seed N,\n"
                    "--quiet/--progress on the long ones; see biped COMMAND --help.")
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


@contextlib.contextmanager
def _stdout_to_stderr():
    """Everything written to stdout goes to stderr: Python's prints, and at the file-descriptor
    level what a C library prints (IPOPT's banner), so that stdout holds only the JSON object."""
    sys.stdout.flush()
    try:
        saved = os.dup(1)
        os.dup2(2, 1)
    except OSError:  # no file descriptors 1 and 2 (an embedding host): Python's prints only
        saved = None
    try:
        with contextlib.redirect_stdout(sys.stderr):
            yield
    finally:
        sys.stderr.flush()
        if saved is not None:
            os.dup2(saved, 1)
            os.close(saved)


def _print_json(stdout, args, code: int, error: str | None = None) -> int:
    """With ``--json``: the command's summary (:func:`biped.cli._common.emit`) as one JSON object
    on ``stdout``, with ``command``, ``exit_code`` and, on an error, its line; returns ``code``."""
    if args is None or not getattr(args, "json", False):
        return code
    from biped.cli._common import json_text

    doc = {"command": args.command, "exit_code": code}
    if error is not None:
        doc["error"] = error.removeprefix("biped: ")
    doc.update(getattr(args, "json_result", None) or {})
    print(json_text(doc), file=stdout, flush=True)
    return code


def main(argv: list[str] | None = None) -> int:
    import threading

    previous = previous_int = None
    if threading.current_thread() is threading.main_thread():
        previous = signal.signal(signal.SIGTERM, _terminate)
        previous_int = signal.getsignal(signal.SIGINT)
    args = None
    stdout = sys.stdout
    try:
        try:
            args = build_parser().parse_args(argv)
            if not getattr(args, "json", False):
                return args.func(args)
            with _stdout_to_stderr():  # --json: stdout holds the one JSON object
                code = args.func(args)
            return _print_json(stdout, args, code)
        except KeyboardInterrupt:
            return _print_json(stdout, args, _interrupted(), "interrupted")
        except Exception as exc:  # noqa: BLE001 - mapped to an exit code, or re-raised
            mapped = _exit_code(exc)
            if mapped is None:
                raise
            print(mapped[1], file=sys.stderr)
            for note in getattr(exc, "__notes__", ()):
                print(f"  {note}", file=sys.stderr)
            return _print_json(stdout, args, mapped[0], mapped[1])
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
