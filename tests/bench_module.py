"""Loading a script of ``bench/`` as a module, for the tests of its pure functions."""

import contextlib
import importlib.util
import sys
from pathlib import Path

BENCH = Path(__file__).resolve().parent.parent / "bench"


@contextlib.contextmanager
def bench_module(name: str, alias: str):
    """``bench/<name>.py`` imported under ``alias``, with ``bench/`` on sys.path while in use (a
    script may import its sibling, as largest_survived.py imports robustness.py)."""
    sys.path.insert(0, str(BENCH))
    try:
        spec = importlib.util.spec_from_file_location(alias, BENCH / f"{name}.py")
        mod = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(mod)
        yield mod
    finally:
        sys.path.remove(str(BENCH))
