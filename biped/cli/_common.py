"""Arguments and checks shared by the subcommands: the options of the convention
(docs/cli-conventions.md: ``--params``, ``-m/--mechanism``, ``--gait`` and its deprecated
spellings, ``--json``, ``--quiet``/``--progress``) and the mechanism taken from a gait file, the output-path
check every command with an output runs before its work (:func:`writable`), and the line an
interrupted command prints (:func:`set_interrupt_note`)."""

from __future__ import annotations

import argparse
import contextlib
import sys
from pathlib import Path

from biped.robots.generate import MECHANISMS

_INTERRUPT_NOTE: str | None = None


def add_params(p) -> None:
    p.add_argument("--params", default=None, metavar="FILE", help="robot parameter file (TOML; default TARMER)")


def add_mechanism(p, default: str | None = "kneed", help: str = "leg mechanism (default kneed)") -> None:
    p.add_argument("--mechanism", "-m", default=default, choices=MECHANISMS, help=help)


FROM_GAIT = "leg mechanism (default: the --gait file's, else kneed; given with --gait, it must be the file's)"
FROM_START = "leg mechanism (default: the --gait file's, else kneed)"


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


# --- the convention (docs/cli-conventions.md): one name for one thing in every subcommand --------

class Deprecated(argparse.Action):
    """An old spelling of an option (hidden from the help): stores into the new option's ``dest``
    and says once on stderr what the option is called now."""

    def __init__(self, option_strings, dest, new: str = "", **kw):
        kw.setdefault("default", argparse.SUPPRESS)
        super().__init__(option_strings, dest, help=argparse.SUPPRESS, **kw)
        self.new = new

    def __call__(self, parser, namespace, values, option_string=None):
        print(f"biped: {option_string} is now {self.new}; the old name still works", file=sys.stderr)
        setattr(namespace, self.dest, values)


def add_alias(p, old: str, new: str, dest: str, **kw) -> None:
    """``old`` as a hidden, deprecated spelling of the option ``new`` (same ``dest``)."""
    p.add_argument(old, dest=dest, action=Deprecated, new=new, **kw)


def add_gait(p, help: str, metavar: str = "FILE", old: tuple[str, ...] = (), group=None) -> None:
    """``--gait FILE``: the one gait file a command reads (``old``: its former spellings, kept as
    deprecated aliases)."""
    (group or p).add_argument("--gait", default=None, metavar=metavar, help=help)
    for name in old:
        add_alias(p, name, "--gait", "gait", metavar=metavar)


def add_json(p) -> None:
    p.add_argument("--json", action="store_true",
                   help="print a machine-readable summary, one JSON object, on stdout (the human text goes to stderr)")


def add_progress(p) -> None:
    """``--quiet`` and ``--progress`` (the progress line, :mod:`biped.experiments.progress`)."""
    p.add_argument("--quiet", "-q", action="store_true",
                   help="no progress line and no running log (the summary and errors are still printed)")
    p.add_argument("--progress", action="store_true",
                   help="print the progress line (stage, done/total, elapsed, ETA) on stderr even when stderr is "
                        "not a terminal or with --json (default: only on a terminal; BIPED_PROGRESS=1 forces it too)")


def gait_mechanism(path) -> str | None:
    """The ``mechanism`` a gait (or run) file names, or None for a file that cannot be read or
    names none (the command's own reader then reports it, with its message)."""
    import json

    try:
        doc = json.loads(Path(path).read_text())
    except (OSError, UnicodeDecodeError, ValueError):
        return None
    mech = doc.get("mechanism") if isinstance(doc, dict) else None
    return mech if mech in MECHANISMS else None


def resolve_mechanism(args, gait, default: str | None = "kneed", strict: bool = True) -> str | None:
    """The mechanism of a command: ``-m`` if given, else the gait file's (``gait``: a path or None),
    else ``default``; stored back in ``args.mechanism``. Given both and they differ (``strict``):
    a ValueError (one line, exit 2). ``strict=False`` (optimize: a springy mechanism may start
    from its rigid-shin relative) leaves the check to the command."""
    file_mech = gait_mechanism(gait) if gait not in (None, "demo", "cold") else None
    given = args.mechanism
    if given is not None and file_mech is not None and given != file_mech and strict:
        raise ValueError(f"--mechanism {given} but {gait} is a {file_mech} gait (drop --mechanism: the file's is used)")
    args.mechanism = given or file_mech or default
    return args.mechanism


def reporter(args, what: str, total: int | None = None, unit: str = ""):
    """The running log of a long command as a progress callback: each line on stdout (stderr with
    ``--json``; dropped with ``--quiet``), and the progress line on stderr
    (:class:`biped.experiments.progress.Progress`: on a terminal, or ``--progress``; never with
    ``--quiet``; not with ``--json`` unless ``--progress``)."""
    from biped.experiments.progress import Progress

    quiet = getattr(args, "quiet", False)
    on = False if quiet else True if getattr(args, "progress", False) else False if getattr(args, "json", False) \
        else None
    say = None if quiet else (lambda s: print(s, flush=True))
    return Progress(what, total, unit, on=on).watch(say)


def emit(args, result: dict) -> None:
    """The command's machine-readable summary: printed by :func:`biped.cli.main.main` as one JSON
    object on stdout when ``--json`` is given."""
    args.json_result = result


def json_text(result: dict) -> str:
    """One line of strict JSON (NaN and infinities as null, paths and numpy scalars as plain values)."""
    import json
    import math

    def clean(x):
        if isinstance(x, dict):
            return {str(k): clean(v) for k, v in x.items()}
        if isinstance(x, (list, tuple)):
            return [clean(v) for v in x]
        if isinstance(x, Path):
            return str(x)
        if hasattr(x, "tolist") and not isinstance(x, (str, bytes)):  # a numpy scalar or array
            return clean(x.tolist())
        if isinstance(x, float) and not math.isfinite(x):
            return None
        if x is None or isinstance(x, (str, int, float, bool)):
            return x
        return str(x)

    return json.dumps(clean(result), allow_nan=False)


def add_viz(p) -> None:
    """``--viz``: the run streamed to a live meshcat viewer (:func:`live_view`)."""
    p.add_argument("--viz", action="store_true",
                   help="stream the run to a live meshcat viewer while it runs (prints the URL; closed at the end)")


@contextlib.contextmanager
def live_view(on: bool, mechanism: str, distance: float):
    """With ``on`` (``--viz``): a meshcat server on 127.0.0.1 (its URL printed) and the
    :class:`biped.viz.meshcat_view.LiveRun` a run streams to (the ground over ``distance`` m ahead),
    closed when the run ends; else None."""
    if not on:
        yield None
        return
    from biped.dynamics.model import load_model
    from biped.viz.meshcat_view import LiveRun, RobotScene

    with RobotScene(load_model(mechanism)) as scene:  # starts the server (it prints its URL)
        print(f"  live view: open {scene.url()} (it closes when the run ends)", flush=True)
        live = LiveRun(scene, distance=distance)
        yield live
        print(f"  live view: {live.frames} frames shown", flush=True)
