"""Arguments and checks shared by the subcommands: ``--params``/``--mechanism``, the output-path
check every command with an output runs before its work (:func:`writable`), and the line an
interrupted command prints (:func:`set_interrupt_note`)."""

from __future__ import annotations

from pathlib import Path

from biped.robots.generate import MECHANISMS

_INTERRUPT_NOTE: str | None = None


def add_params(p) -> None:
    p.add_argument("--params", default=None, metavar="FILE", help="robot parameter file (TOML; default TARMER)")


def add_mechanism(p, default: str | None = "kneed", help: str = "leg mechanism (default kneed)") -> None:
    p.add_argument("--mechanism", "-m", default=default, choices=MECHANISMS, help=help)


def add_common(p, mechanism: bool = True) -> None:
    """``--params FILE`` and (``mechanism``) ``--mechanism/-m NAME``."""
    add_params(p)
    if mechanism:
        add_mechanism(p)


def writable(path: str | Path | None, option: str = "--out", folder: bool = False,
             overwrite: bool = True) -> Path | None:
    """``path`` (None passes) if a file (``folder``: a folder) can be written there, else an
    OutputError (exit 2) naming ``option``, the path and the reason: a folder where a file is
    expected, a file in its parent path, a device, a folder without write permission, a full
    disk; ``overwrite=False``: an existing file too. Run before any long computation, so a bad
    ``--out`` costs nothing (:func:`biped.control.formats.jsonio.check_writable`)."""
    if path is None:
        return None
    from biped.robots.atomic import check_writable

    return check_writable(path, option, folder=folder, overwrite=overwrite)


def set_interrupt_note(note: str | None) -> None:
    """What an interrupt (Ctrl-C, SIGTERM) of the running command leaves and how to resume: printed
    after ``biped: interrupted;`` (e.g. "the last iterate is in .checkpoints: run the same command
    again to resume"). None: nothing was saved."""
    global _INTERRUPT_NOTE
    _INTERRUPT_NOTE = note


def interrupt_note() -> str | None:
    return _INTERRUPT_NOTE
