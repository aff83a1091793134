"""Atomic file writes and output-path checks, at the lowest layer so every package can use them
(the URDF generator here, the gait files, records, checkpoints, study store, report and figures
above it). The public entry point is :mod:`biped.control.formats.jsonio`, which re-exports these
with the strict-JSON writer; ``robots`` (which imports nothing above it) uses this module itself.

:func:`write_bytes_atomic` writes into a temporary file in the target's own folder, flushes and
fsyncs it, then renames it over the target (``os.replace``, atomic on POSIX): a reader, or a run
killed mid-write, sees the old file whole or the new file whole, never a truncated one. A target
that exists and is not a regular file (a folder, a device such as ``/dev/full``, a socket) is
refused: renaming over it would replace the device node or fail half-way.

:func:`check_writable` answers, before any work starts, whether a path can be written: every
problem is an :class:`OutputError` (a ``ValueError``: the command line's one-line error, exit 2)
naming the path and the reason.
"""

from __future__ import annotations

import errno
import os
import shutil
import tempfile
from pathlib import Path


class OutputError(ValueError):
    """An output path cannot be written (the message names it and why)."""


def _nearest_existing(path: Path) -> Path:
    p = path
    while not p.exists() and p != p.parent:
        p = p.parent
    return p


def check_writable(path: str | Path, what: str = "output", folder: bool = False, overwrite: bool = True) -> Path:
    """``path`` if a file (``folder``: a folder) can be written there, else OutputError: the path is
    a folder (a file expected) or a file (a folder expected) or not a regular file (a device), a
    component of its parent is a file, the nearest existing folder is not writable, or its disk
    has no space left. ``overwrite=False``: an existing file is an error too. Creates nothing."""
    path = Path(path)
    label = f"{what} {path}" if what else str(path)
    if folder:
        if path.exists() and not path.is_dir():
            raise OutputError(f"{label}: exists and is not a folder")
        base = path
    else:
        if path.is_dir():
            raise OutputError(f"{label}: is a folder, expected a file name")
        if path.exists() and not path.is_file():
            raise OutputError(f"{label}: exists and is not a regular file (a device or socket is never overwritten)")
        if path.is_file() and not overwrite:
            raise OutputError(f"{label}: exists (give --force to overwrite it, or another --out)")
        base = path.parent
    existing = _nearest_existing(base if str(base) else Path("."))
    if not existing.is_dir():
        raise OutputError(f"{label}: {existing} is a file, not a folder")
    if not os.access(existing, os.W_OK | os.X_OK):
        raise OutputError(f"{label}: the folder {existing} is not writable")
    try:
        if shutil.disk_usage(existing).free == 0:
            raise OutputError(f"{label}: no space left on the disk of {existing}")
    except OSError:
        pass
    return path


def _describe(exc: OSError) -> str:
    if exc.errno == errno.ENOSPC:
        return "no space left on the device"
    return exc.strerror or str(exc)


def _mode(path: Path) -> int:
    try:
        return path.stat().st_mode & 0o777
    except OSError:
        umask = os.umask(0)
        os.umask(umask)
        return 0o666 & ~umask


def write_bytes_atomic(path: str | Path, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically (temporary file in the same folder, fsync, rename).
    Any failure (no space, no permission, a folder or device in the way) is an OutputError naming
    the path; the old file, if any, is left as it was and no temporary file stays behind."""
    path = Path(path)
    if path.exists() and not path.is_file():
        raise OutputError(f"cannot write {path}: exists and is not a regular file")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    except OSError as exc:
        raise OutputError(f"cannot write {path}: {_describe(exc)}") from exc
    try:
        with os.fdopen(fd, "wb") as fh:
            os.fchmod(fd, _mode(path))  # mkstemp makes 0600: the old file's mode, else 0666 less the umask
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException as exc:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        if isinstance(exc, OSError):
            raise OutputError(f"cannot write {path}: {_describe(exc)}") from exc
        raise
    return path


def write_text_atomic(path: str | Path, text: str) -> Path:
    """Write ``text`` (UTF-8) to ``path`` atomically (:func:`write_bytes_atomic`)."""
    return write_bytes_atomic(path, text.encode("utf-8"))


__all__ = ["OutputError", "check_writable", "write_bytes_atomic", "write_text_atomic"]
