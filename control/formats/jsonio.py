"""Writing files safely: one atomic writer for every file the project writes, strict JSON.

:func:`write_bytes_atomic` and :func:`write_text_atomic` (implemented at the lowest layer,
:mod:`biped.robots.atomic`, so the URDF generator uses the same code) write into a temporary file
in the target's own folder, flush and fsync it, then rename it over the target (``os.replace``,
atomic on POSIX): a reader, or a run killed mid-write, sees the old file whole or the new file
whole, never a truncated one. A failure is an :class:`OutputError` naming the path.
:func:`write_json` does the same for a JSON document, written strictly: non-finite floats (NaN,
inf), which strict JSON parsers reject, are written as ``null`` (the field's documentation says
what a null means). :func:`save_figure` writes a matplotlib figure the same way (rendered into
memory, then written atomically). :func:`check_writable` checks an output path before the work.
"""

from __future__ import annotations

import contextlib
import io
import json
import math
from pathlib import Path
from typing import Any

from biped.robots.atomic import OutputError, check_writable, write_bytes_atomic, write_text_atomic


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


def dumps(obj: Any, **kw) -> str:
    """``obj`` as strict JSON text (non-finite floats as null; ``json.dumps`` keywords, e.g. indent)."""
    return json.dumps(strict(obj), allow_nan=False, **kw)


def write_json(path: str | Path, obj: Any, **kw) -> Path:
    """Write ``obj`` as strict JSON (one line, or ``json.dumps`` keywords such as indent) to ``path`` atomically."""
    return write_text_atomic(path, dumps(obj, **kw))


@contextlib.contextmanager
def atomic_text(path: str | Path):
    """``with atomic_text(path) as f:`` a text buffer (``newline=""``, for ``csv``) written to
    ``path`` atomically when the block ends without an error (nothing written otherwise)."""
    buf = io.StringIO(newline="")
    yield buf
    write_text_atomic(path, buf.getvalue())


def save_figure(fig, path: str | Path, **savefig_kw) -> Path:
    """``fig.savefig`` to ``path`` atomically: rendered into memory (format from the suffix), then
    written by :func:`write_bytes_atomic`."""
    path = Path(path)
    buf = io.BytesIO()
    fmt = savefig_kw.pop("format", None) or (path.suffix[1:] or "png")
    fig.savefig(buf, format=fmt, **savefig_kw)
    return write_bytes_atomic(path, buf.getvalue())


__all__ = ["OutputError", "atomic_text", "check_writable", "dumps", "save_figure", "strict", "write_bytes_atomic",
           "write_json",
           "write_text_atomic"]
