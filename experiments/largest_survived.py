"""The largest disturbance each gait survives: a bracketing search per disturbance kind.

The robustness table (:mod:`biped.experiments.robustness`) walks fixed magnitudes; this finds, for
each gait and each kind of disturbance (:data:`KINDS`), the largest magnitude under which the
tracked robot still walks the 20 steps (one noise-free walk per magnitude, as the range cells do).
For a kind with the issue's bar value ``b`` (10 % mass, 0.5 N s, 1 cm) it walks b, 2b, 4b, ... up
to the kind's cap until one fails, then bisects between the largest that walked and the smallest
that failed (``bisections``, 3 in the bench: the bracket ends at most b/8 wide); a gait that fails
the bar value itself is bisected between 0 (its nominal walk, which every committed gait
completes) and b.

Survival is not monotone in the magnitude for gaits with thin margins (a walk may fail at 0.5 N s
and pass at 0.75): the search reports the largest magnitude it walked whose every smaller
*tried* magnitude walked too (``walked``), and the smallest that failed above it (``failed``,
with its failure); magnitudes it did not try may fail. Each tried magnitude is a row of
``largest.csv``.

:func:`search` is the search on any walk; :func:`run_searches` runs every (gait, kind) search on an
executor one walk at a time (each walk written to ``largest.csv`` as it returns; a rerun replays
the searches from the walks recorded and walks only the rest); :func:`result_from_rows` replays one
from a CSV's rows (``--render``), :func:`table` is ``largest.md`` and :func:`figure_grid` the grid
the bench draws as ``largest.png`` (:mod:`biped.viz.robustness_figure`). Used by
``bench/largest_survived.py``.
"""

from __future__ import annotations

import csv
import time
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_COMPLETED, Executor, wait
from pathlib import Path

import numpy as np

from biped.control.formats.jsonio import write_text_atomic
from biped.experiments.bench_runs import ResultsFile, parse_walk
from biped.experiments.robustness import GAITS, run_walk, walked

# kind -> (unit, bar value, cap, magnitude -> Disturbances fields, start phase of a take-off schedule)
KINDS: dict[str, tuple[str, float, float, Callable[[float], dict], str | None]] = {
    "lighter": ("x", 0.1, 0.4, lambda m: {"mass_scale": 1.0 - m}, "double_support"),
    "heavier": ("x", 0.1, 0.8, lambda m: {"mass_scale": 1.0 + m}, "double_support"),
    "push + / 50 ms": ("N s", 0.5, 4.0, lambda p: {"push_time": 1.0, "push_impulse": p, "push_duration": 0.05}, None),
    "push - / 50 ms": ("N s", 0.5, 4.0, lambda p: {"push_time": 1.0, "push_impulse": -p, "push_duration": 0.05}, None),
    "push + impulse": ("N s", 0.5, 4.0, lambda p: {"push_time": 1.0, "push_impulse": p}, None),
    "push - impulse": ("N s", 0.5, 4.0, lambda p: {"push_time": 1.0, "push_impulse": -p}, None),
    "step up": ("m", 0.01, 0.08, lambda h: {"ground_step_x": 1.0, "ground_step_height": h}, None),
    "step down": ("m", 0.01, 0.08, lambda h: {"ground_step_x": 1.0, "ground_step_height": -h}, None),
}


# the columns of largest.csv: a walk's row (:func:`walk_magnitude`)
FIELDS = ["gait", "kind", "magnitude", "steps", "fell", "failure", "cot", "power_ratio", "max_friction_ratio",
          "hops", "wall_s"]
FIGURE_TITLE = "largest disturbance walked (green: the bar or more)"


def search(walks: Callable[[float], bool], bar: float, cap: float,
           bisections: int) -> tuple[float, float | None, list]:
    """(walked, failed, tried): the bracketing search of the module docstring. ``walks(m)`` is one
    walk at magnitude m > 0; magnitude 0 is taken as walked. ``failed`` is None when the cap walked.
    ``tried``: [(magnitude, walked)] in the order walked."""
    if not (0.0 < bar <= cap):
        raise ValueError(f"need 0 < bar ({bar}) <= cap ({cap})")
    tried: list[tuple[float, bool]] = []

    def ok(m: float) -> bool:
        tried.append((m, walks(m)))
        return tried[-1][1]

    lo, hi, m = 0.0, None, bar
    while hi is None:
        if ok(m):
            lo = m
            if m >= cap:
                return lo, None, tried
            m = min(2.0 * m, cap)
        else:
            hi = m
    for _ in range(bisections):
        mid = 0.5 * (lo + hi)
        if ok(mid):
            lo = mid
        else:
            hi = mid
    return lo, hi, tried


def walk_magnitude(gait_path: str, kind: str, magnitude: float, steps: int) -> dict:
    """One walk of the gait file at ``gait_path`` under the disturbance ``kind`` of size
    ``magnitude`` (:func:`~biped.experiments.robustness.run_walk`); its row has the kind and the
    magnitude too."""
    _, _, _, dist_of, start = KINDS[kind]
    row = run_walk(gait_path, f"{kind} {magnitude:.6g}", dist_of(magnitude), start, steps)
    return row | {"kind": kind, "magnitude": magnitude}


def run_search(gait_path: str, kind: str, steps: int, bisections: int) -> dict:
    """One (gait, kind) search in one process: its result and every walk it made."""
    unit, bar, cap, _, _ = KINDS[kind]
    rows: list[dict] = []

    def walks(m: float) -> bool:
        rows.append(walk_magnitude(gait_path, kind, m, steps))
        return walked(rows[-1], steps)

    t0 = time.perf_counter()
    lo, hi, _ = search(walks, bar, cap, bisections)
    fail = next((r for r in rows if r["magnitude"] == hi), None)
    return {"gait": gait_path, "kind": kind, "unit": unit, "walked": lo, "failed": hi,
            "failure": f"{fail['steps']} {fail['failure']}" if fail else "", "walks": rows,
            "wall_s": time.perf_counter() - t0}


def result_from_rows(gait_path: str, kind: str, rows: list[dict], steps: int, bisections: int) -> dict:
    """The search's result for (gait, kind) re-derived from its recorded walks (a CSV's rows,
    ``magnitude``, ``steps``, ``fell``, ``failure``): the search is replayed with each walk's
    outcome looked up; a magnitude the rows do not hold is a ValueError."""
    unit, bar, cap, _, _ = KINDS[kind]
    by_m = {round(float(r["magnitude"]), 12): r for r in rows}

    def walks(m: float) -> bool:
        r = by_m.get(round(m, 12))
        if r is None:
            raise ValueError(f"{gait_path} {kind}: no recorded walk at magnitude {m:g}")
        return walked(r, steps)

    lo, hi, tried = search(walks, bar, cap, bisections)
    fail = by_m.get(round(hi, 12)) if hi is not None else None
    return {"gait": gait_path, "kind": kind, "unit": unit, "walked": lo, "failed": hi,
            "failure": f"{fail['steps']} {fail['failure']}" if fail else "",
            "walks": [by_m[round(m, 12)] for m, _ in tried], "wall_s": 0.0}


def table(gaits: list[str], kinds: list[str], results: dict) -> str:
    """largest.md: a row per gait (column names of :data:`GAITS`), a column per kind."""
    lines = ["| | " + " | ".join(k for k in kinds) + " |", "|---|" + "---|" * len(kinds)]
    for g in gaits:
        cells = " | ".join(cell_text(results[(GAITS[g], k)]) for k in kinds)
        lines.append(f"| {g} (`{GAITS[g]}`) | {cells} |")
    return "\n".join(lines)


def read_results(csv_path: str | Path, steps: int, bisections: int) -> tuple[list[str], list[str], dict]:
    """(gaits, kinds, results) of an existing largest.csv: every gait and kind it holds, in
    :data:`GAITS` / :data:`KINDS` order, each search replayed from its recorded walks
    (:func:`result_from_rows`)."""
    with open(csv_path, newline="") as f:
        rows = [parse_walk(r) for r in csv.DictReader(f)]
    groups: dict[tuple[str, str], list[dict]] = {}
    for r in rows:
        groups.setdefault((r["gait"], r["kind"]), []).append(r)
    gaits = [g for g, path in GAITS.items() if any(p == path for p, _ in groups)]
    kinds = [k for k in KINDS if any(kk == k for _, kk in groups)]
    results = {(p, k): result_from_rows(p, k, rs, steps, bisections) for (p, k), rs in groups.items()}
    return gaits, kinds, results


def write_outputs(out: str | Path, gaits: list[str], kinds: list[str], results: dict) -> str:
    """largest.md (:func:`table`) in ``out``; returns its text. (largest.png, the grid of
    :func:`figure_grid`, is the bench's, drawn by :mod:`biped.viz.robustness_figure`.)"""
    text = table(gaits, kinds, results)
    write_text_atomic(Path(out) / "largest.md", text + "\n")
    return text


def render(csv_path: str | Path, steps: int, bisections: int) -> str:
    """The table of an existing largest.csv (:func:`read_results`), written beside it as largest.md."""
    gaits, kinds, results = read_results(csv_path, steps, bisections)
    return write_outputs(Path(csv_path).parent, gaits, kinds, results)


def magnitude_text(r: dict, m: float) -> str:
    """A magnitude of r's kind: ``x0.9`` (the plant's mass scale), ``0.75 N s``, ``1.25 cm``."""
    if r["unit"] == "x":
        return f"x{1.0 - m if r['kind'] == 'lighter' else 1.0 + m:.4g}"
    return f"{m * 100:.3g} cm" if r["unit"] == "m" else f"{m:.3g} {r['unit']}"


def figure_grid(gaits: list[str], kinds: list[str], results: dict) -> tuple[np.ndarray, list[list[str]]]:
    """largest.png's grid: kinds down, gaits across, each cell the largest magnitude walked over
    the kind's bar value (capped at 1: green, the bar or more; NaN: not searched) and its label."""
    frac = np.full((len(kinds), len(gaits)), np.nan)
    labels = [["" for _ in gaits] for _ in kinds]
    for i, k in enumerate(kinds):
        bar = KINDS[k][1]
        for j, g in enumerate(gaits):
            r = results.get((GAITS[g], k))
            if r is None:
                continue
            frac[i, j] = min(r["walked"] / bar, 1.0)
            text = magnitude_text(r, r["walked"]) if r["walked"] > 0 else "none"
            labels[i][j] = f">= {text}" if r["failed"] is None else text
    return frac, labels


def cell_text(r: dict) -> str:
    """``**0.75 N s** (fails 0.875 N s: 3 slip:toe_left)``; a mass error as the plant's scale (x0.9)."""
    if r["failed"] is None:
        return f"**>= {magnitude_text(r, r['walked'])}** (the cap)"
    text = f"**{magnitude_text(r, r['walked'])}**" if r["walked"] > 0 else "**none**"
    return text + f" (fails {magnitude_text(r, r['failed'])}: {r['failure']})"


class _Unwalked(Exception):
    """The replayed search needs a walk not recorded yet."""

    def __init__(self, magnitude: float):
        self.magnitude = magnitude


def walk_key(row: dict) -> tuple[str, str, float]:
    """A walk's key in largest.csv: (gait file, kind, magnitude to 12 decimals)."""
    return row["gait"], row["kind"], round(float(row["magnitude"]), 12)


def next_magnitude(rows: Sequence[dict], kind: str, steps: int, bisections: int) -> float | None:
    """The magnitude the (gait, kind) search walks next given its recorded ``rows``, or None when
    they finish it (the search replayed, :func:`result_from_rows`)."""
    _, bar, cap, _, _ = KINDS[kind]
    by_m = {round(float(r["magnitude"]), 12): r for r in rows}

    def walks(m: float) -> bool:
        r = by_m.get(round(m, 12))
        if r is None:
            raise _Unwalked(m)
        return walked(r, steps)

    try:
        search(walks, bar, cap, bisections)
    except _Unwalked as need:
        return need.magnitude
    return None


def run_searches(executor: Executor, gaits: Sequence[str], kinds: Sequence[str], out_csv: str | Path, *,
                 steps: int = 20, bisections: int = 3, fresh: bool = False,
                 progress: Callable[[str], None] | None = print,
                 walk: Callable[..., dict] = walk_magnitude) -> dict[tuple[str, str], dict]:
    """Every (kind, gait file) search on ``executor``, one walk at a time (``walk(path, kind,
    magnitude, steps)``, :func:`walk_magnitude`; the searches in parallel, each one's walks in
    turn), each walk written to ``out_csv`` as it returns, the rows grouped by search in the
    order walked (:class:`~biped.experiments.bench_runs.ResultsFile`: a rerun with the same steps
    replays the searches from the walks it holds and walks only the rest; ``fresh`` starts over).
    Returns each search's result (:func:`result_from_rows`; ``wall_s`` the sum of its walks')."""
    for k in kinds:
        if k not in KINDS:
            raise ValueError(f"unknown kind {k!r}; known: {', '.join(KINDS)}")
    if bisections < 0:
        raise ValueError("bisections must be >= 0")
    jobs = [(path, k) for k in kinds for path in gaits]
    store = ResultsFile(out_csv, FIELDS, walk_key, parse_walk, config={"steps": steps}, fresh=fresh,
                        order=lambda keys: [key for job in jobs for key in keys if key[:2] == job])
    results: dict[tuple[str, str], dict] = {}
    running: dict = {}

    def rows_of(job: tuple[str, str]) -> list[dict]:
        return [r for key, r in store.rows.items() if key[:2] == job]

    def advance(job: tuple[str, str]) -> None:
        rows = rows_of(job)
        m = next_magnitude(rows, job[1], steps, bisections)
        if m is not None:
            running[executor.submit(walk, job[0], job[1], m, steps)] = job
            return
        r = result_from_rows(job[0], job[1], rows, steps, bisections)
        r["wall_s"] = sum(float(w["wall_s"]) for w in r["walks"] if w.get("wall_s") not in (None, ""))
        results[job] = r
        if progress:
            progress(f"[{len(results)}/{len(jobs)}] {r['gait']:36s} {r['kind']:16s} {cell_text(r)}  "
                     f"({len(r['walks'])} walks, {r['wall_s']:.0f} s)")

    if progress:
        progress(f"{len(jobs)} searches, {len(store.rows)} walks already in {out_csv}")
    for job in jobs:
        advance(job)
    while running:
        done, _ = wait(list(running), return_when=FIRST_COMPLETED)
        for fut in done:
            job = running.pop(fut)
            store.add(fut.result())
            advance(job)
    return {job: results[job] for job in jobs}


__all__ = ["FIELDS", "FIGURE_TITLE", "KINDS", "cell_text", "figure_grid", "magnitude_text", "next_magnitude",
           "read_results", "render", "result_from_rows", "run_search", "run_searches", "search", "table",
           "walk_key", "walk_magnitude", "write_outputs"]
