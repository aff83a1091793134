"""Writing files safely: one atomic writer for every file the project writes, strict JSON.

:func:`write_text_atomic` writes into a temporary file in the target's own folder, flushes and
fsyncs it, then renames it over the target (``os.replace``, atomic on POSIX): a reader, or a run
killed mid-write, sees the old file whole or the new file whole, never a truncated one.
:func:`write_json` does the same for a JSON document, written strictly: non-finite floats (NaN,
inf), which strict JSON parsers reject, are written as ``null`` (the field's documentation says
what a null means).
"""

from __future__ import annotations

import json
import math
import os
import tempfile
from pathlib import Path
from typing import Any


def strict(obj: Any) -> Any:
    """``obj`` with every non-finite float (NaN, +-inf) replaced by None, numpy scalars and arrays
    as Python numbers and lists; dicts, lists and tuples walked."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: strict(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [strict(v) for v in obj]
    if hasattr(obj, "tolist") and callable(obj.tolist):  # numpy arrays and scalars
        return strict(obj.tolist())
    return obj


def write_text_atomic(path: str | Path, text: str) -> Path:
    """Write ``text`` to ``path`` atomically (temporary file in the same folder, fsync, rename)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise
    return path


def write_json(path: str | Path, obj: Any) -> Path:
    """Write ``obj`` as strict JSON (one line) to ``path`` atomically."""
    return write_text_atomic(path, json.dumps(strict(obj), allow_nan=False))


__all__ = ["strict", "write_json", "write_text_atomic"]
