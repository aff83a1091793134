"""Do the committed gaits come out of their ``scripts/make_gaits.sh`` lines?

Each ``biped optimize`` line of the script names the committed file it writes (``--out``). Run
again with today's code, its output is compared with that file: the COT, the stride, the phase
structure and the samples (``q``, ``v``, ``tau`` of every node).

- :func:`script_lines`: the script's optimize lines, continuation lines joined, as argument lists.
- :func:`compare_gaits`: a regenerated gait against the committed one (a dict of differences).
- :func:`regenerate_line`: one line rerun into a scratch folder and compared (one bench row).

The lines run as the script's own chain would with the committed inputs: a line warm-started from
another committed file reads that file, not its regenerated twin, so every row tests one line.
"""

from __future__ import annotations

import shlex
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from biped.control.formats.gait import Gait, read_gait

#: a regenerated gait "reproduces" its file when its COT is within this relative difference and
#: every sample within SAMPLE_TOL (the solver's own tolerances are 1e-8 to 1e-9)
COT_RTOL = 1e-6
SAMPLE_TOL = 1e-5


def script_lines(script: str | Path) -> list[list[str]]:
    """The ``biped optimize`` lines of a shell script file (:func:`optimize_lines` of its text)."""
    return optimize_lines(Path(script).read_text(), str(script))


def optimize_lines(text: str, source: str = "<script>") -> list[list[str]]:
    """The ``biped optimize`` lines of a shell script's text, each as its arguments after
    ``optimize`` (comments skipped, backslash continuations joined). Raises ValueError for a line
    without ``--out`` (then it names no committed file)."""
    joined, cur = [], ""
    for raw in text.splitlines():
        line = raw.rstrip()
        if not cur and (not line.strip() or line.lstrip().startswith("#")):
            continue
        if line.endswith("\\"):
            cur += line[:-1] + " "
            continue
        joined.append(cur + line)
        cur = ""
    out = []
    for line in joined:
        words = shlex.split(line, comments=True)
        if words[:2] != ["biped", "optimize"]:
            continue
        args = words[2:]
        if "--out" not in args:
            raise ValueError(f"{source}: a biped optimize line without --out: {line.strip()[:80]}")
        out.append(args)
    return out


def option(args: list[str], name: str) -> str | None:
    """The value of ``name`` in an argument list (the last one given), or None."""
    val = None
    for i, a in enumerate(args):
        if a == name and i + 1 < len(args):
            val = args[i + 1]
        elif a.startswith(name + "="):
            val = a.split("=", 1)[1]
    return val


def compare_gaits(line: Gait, committed: Gait) -> dict[str, Any]:
    """Differences of a regenerated gait from its committed file: the COT's relative difference,
    the strides (m), whether the phases have the same names, contacts and node counts, and the
    largest sample difference over ``q``, ``v`` (rad, m, rad/s, m/s) and ``tau`` (N m) when they do.
    ``reproduces``: COT within :data:`COT_RTOL` and samples within :data:`SAMPLE_TOL`."""
    cot_rel = abs(line.cot - committed.cot) / max(abs(committed.cot), 1e-12)
    same_shape = [(p.name, p.contacts, p.q.shape) for p in line.phases] == \
        [(p.name, p.contacts, p.q.shape) for p in committed.phases]
    sample = None
    if same_shape:
        sample = max(float(np.max(np.abs(getattr(a, f) - getattr(b, f))))
                     for a, b in zip(line.phases, committed.phases) for f in ("t", "q", "v", "tau"))
    return {"cot_line": line.cot, "cot_file": committed.cot, "cot_rel": cot_rel,
            "stride_line": line.stride, "stride_file": committed.stride, "same_phases": same_shape,
            "max_sample_diff": sample,
            "reproduces": bool(same_shape and cot_rel <= COT_RTOL and sample is not None and sample <= SAMPLE_TOL)}


def regenerate_line(args: list[str], root: str | Path, scratch: str | Path,
                    timeout: float | None = None) -> dict[str, Any]:
    """Run one optimize line (``args``, as :func:`script_lines` gives it) from ``root`` with its
    output and checkpoints redirected under ``scratch``, and compare the result with the committed
    file the line names. The row: ``out`` (the committed path), ``status`` (``reproduces``,
    ``differs`` or ``failed``), ``wall_s``, ``iterations`` and :func:`compare_gaits`'s fields."""
    root, scratch = Path(root), Path(scratch)
    committed = option(args, "--out")
    assert committed is not None
    target = scratch / committed
    target.parent.mkdir(parents=True, exist_ok=True)
    run = list(args)
    i = len(run) - 1 - run[::-1].index("--out")
    run[i + 1] = str(target)
    run += ["--checkpoint-dir", str(scratch / "checkpoints" / Path(committed).stem), "--force"]
    row: dict[str, Any] = {"out": committed, "line": "biped optimize " + shlex.join(args)}
    t0 = time.perf_counter()
    try:
        proc = subprocess.run([sys.executable, "-m", "biped.cli.main", "optimize", *run], cwd=root,
                              capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        return row | {"status": "failed", "wall_s": time.perf_counter() - t0, "error": f"over {timeout} s"}
    row["wall_s"] = time.perf_counter() - t0
    if proc.returncode != 0 or not target.is_file():
        err = (proc.stderr.strip().splitlines() or ["no output"])[-1]
        return row | {"status": "failed", "error": f"exit {proc.returncode}: {err}"}
    new, old = read_gait(target), read_gait(root / committed)
    row["iterations"] = new.extra.get("iterations")
    row |= compare_gaits(new, old)
    row["status"] = "reproduces" if row["reproduces"] else "differs"
    return row


__all__ = ["COT_RTOL", "SAMPLE_TOL", "compare_gaits", "optimize_lines", "option", "regenerate_line", "script_lines"]
