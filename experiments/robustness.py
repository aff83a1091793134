"""The tracking controller's robustness table: every gait under every disturbance, 20 steps each.

Each cell is one closed-loop walk (:func:`biped.control.track.loop.run_tracking`, the same as
``biped track --steps 20`` with the cell's options) on a gait file. A cell prints ``20`` when the
robot walked all the steps, else the steps completed and the failure's name (e.g.
``3 impact:land:toe_left``). The disturbances (:data:`CELLS`) are the issue's bar (:data:`BAR`):
10 % link-mass error either way, a 0.5 N s hip push either way (an impulse, and the same impulse
over 50 ms), and a 1 cm ground step up and down at x = 1 m; :data:`RANGE` goes beyond it. The mass
rows of a schedule with a take-off (kneed) start the walk in double support
(``start_phase="double_support"``): its gait file's first sample is a take-off whose zero rear-toe
force only the nominal masses keep. A walk that raises (it should not) is a row whose failure is
``error: <the exception>``, and the others still run.

A single walk is not a reliable verdict on a gait with thin margins: the closed loop is not bit
for bit reproducible between runs (``bench/determinism.py``), and a walk near its friction limits
amplifies that into a different outcome; repeats walk each cell N times with measurement noise
(seeds 0..N-1) and a cell then reads ``k/N`` walked. Each walk uses the gait file's own
``tracking_gains`` (if any) under the given ``NAME=VALUE`` gains, as ``biped track``.

:func:`run_cells` walks the cells on an executor (:func:`biped.experiments.bench_runs.dask_executor`),
each walk written to ``robustness.csv`` as it returns (a rerun skips it); :func:`write_outputs`
writes ``robustness.md`` (the cells table, then a per-gait summary: its nominal walks' tracked COT,
mean |power| over the gait's, largest |f_x|/f_z; the cells walked every time);
:func:`figure_grid` is the grid the bench draws as ``robustness.png`` (:mod:`biped.viz.robustness_figure`).
Used by ``bench/robustness.py``.
"""

from __future__ import annotations

import csv
import statistics
import time
from collections import Counter
from collections.abc import Callable, Sequence
from concurrent.futures import Executor, as_completed
from pathlib import Path

import numpy as np

from biped.control.formats.jsonio import write_text_atomic
from biped.experiments.bench_runs import ResultsFile, parse_walk

# column name -> gait file
GAITS = {
    "kneed": "gaits/kneed.json",
    "kneed robust": "gaits/robust/kneed.json",
    "kneed steep": "gaits/robust/kneed_steep.json",
    "kneed push-ready": "gaits/robust/kneed_push_ready.json",
    "semi_compass": "gaits/semi_compass.json",
    "semi_compass step": "gaits/robust/semi_compass_step.json",
    "springy_shin": "gaits/springy_shin.json",
    "springy_shin robust": "gaits/robust/springy_shin.json",
    "springy_shin step": "gaits/robust/springy_shin_step.json",
    "semi_telescopic": "gaits/semi_telescopic.json",
    "semi_telescopic mass": "gaits/robust/semi_telescopic_mass.json",
    "semi_telescopic step": "gaits/robust/semi_telescopic_step.json",
}

# row name -> (disturbances, start phase)
CELLS = {
    "nominal": ({}, None),
    "mass x1.1": ({"mass_scale": 1.1}, "double_support"),
    "mass x0.9": ({"mass_scale": 0.9}, "double_support"),
    "push +0.5 N s": ({"push_time": 1.0, "push_impulse": 0.5}, None),
    "push -0.5 N s": ({"push_time": 1.0, "push_impulse": -0.5}, None),
    "push +0.5 N s / 50 ms": ({"push_time": 1.0, "push_impulse": 0.5, "push_duration": 0.05}, None),
    "push -0.5 N s / 50 ms": ({"push_time": 1.0, "push_impulse": -0.5, "push_duration": 0.05}, None),
    "step +1 cm": ({"ground_step_x": 1.0, "ground_step_height": 0.01}, None),
    "step -1 cm": ({"ground_step_x": 1.0, "ground_step_height": -0.01}, None),
}
# beyond the bar, for the largest error each gait survives (--cells range or by name)
RANGE = {
    "mass x0.8": ({"mass_scale": 0.8}, "double_support"),
    "mass x0.85": ({"mass_scale": 0.85}, "double_support"),
    "mass x1.15": ({"mass_scale": 1.15}, "double_support"),
    "mass x1.2": ({"mass_scale": 1.2}, "double_support"),
    "push +1.0 N s / 50 ms": ({"push_time": 1.0, "push_impulse": 1.0, "push_duration": 0.05}, None),
    "push -1.0 N s / 50 ms": ({"push_time": 1.0, "push_impulse": -1.0, "push_duration": 0.05}, None),
}
BAR = tuple(CELLS)
CELLS.update(RANGE)


# the columns of robustness.csv: a walk's row (:func:`run_walk`)
WALK_FIELDS = ["gait", "cell", "seed", "noise", "steps", "fell", "failure", "cot", "power_ratio",
               "max_friction_ratio", "hops", "max_held_pull", "wall_s", "plant", "speed", "max_toe_slip",
               "torque_saturation"]


def gait_file(path: str | Path) -> Path:
    """A gait column's file: ``gaits/<name>`` is the committed file (in the installed package,
    wherever it lives: the name the tables and CSVs record), any other path as given."""
    from biped.robots.paths import gaits_dir

    p = Path(path)
    if not p.is_absolute() and p.parts[:1] == ("gaits",):
        return gaits_dir().joinpath(*p.parts[1:])
    return p


def run_cell(gait_path: str, cell: str, steps: int, seed: int = 0, noise: float = 0.0,
             gains: tuple = (), plant: str = "rigid") -> dict:
    """One walk of a named cell on ``plant`` ("rigid" or "mujoco"); the summary figures the table needs."""
    dist, start = CELLS[cell]
    return run_walk(gait_path, cell, dist, start, steps, seed, noise, gains, plant=plant)


def run_walk(gait_path: str, cell: str, dist: dict, start: str | None, steps: int, seed: int = 0,
             noise: float = 0.0, gains: tuple = (), plant: str = "rigid", contact=None) -> dict:
    """One walk of ``gait_path`` under the disturbances ``dist`` (fields of
    :class:`~biped.control.track.loop.Disturbances`), from phase ``start`` where the schedule has a
    take-off (see the module docstring), measurement noise of std ``noise`` (seed ``seed``), the
    gait file's tracking gains under ``gains`` (``NAME=VALUE`` strings), on ``plant`` ("rigid" or
    "mujoco", with ``contact``: :class:`biped.robots.mjcf.ContactOptions`, None = its defaults);
    ``cell`` names it in the returned row (:data:`WALK_FIELDS`)."""
    from biped.control.formats.gait import read_gait, tracking_gains
    from biped.control.track.gains import parse_gains
    from biped.control.track.loop import Disturbances, TrackOptions, run_tracking
    from biped.dynamics.model import load_model

    gait = read_gait(gait_file(gait_path))
    phases = load_model(gait.mechanism).mechanism.phases
    start = start if any(p.end.kind == "take_off" for p in phases) else None
    t0 = time.perf_counter()
    row = {"gait": gait_path, "cell": cell, "seed": seed, "noise": noise, "plant": plant}
    try:
        extra = {"contact": contact} if contact is not None else {}
        opts = TrackOptions(steps=steps, start_phase=start, gains=parse_gains(list(gains), tracking_gains(gait)),
                            plant=plant, **extra)
        rec = run_tracking(gait, opts, Disturbances(**dist, noise=noise, seed=seed))
    except Exception as exc:  # a bench cell must not lose the others' work: recorded, shown as "error"
        return {**row, "steps": 0, "fell": True, "failure": f"error: {exc}", "cot": None, "power_ratio": None,
                "max_friction_ratio": None, "hops": None, "max_held_pull": None,
                "wall_s": time.perf_counter() - t0, "speed": None, "max_toe_slip": None, "torque_saturation": None}
    s = rec["summary"]
    return {**row, "steps": s["steps_completed"], "fell": s["fell"],
            "failure": s["failure"]["name"] if s["failure"] else "", "cot": s["cot"],
            "power_ratio": s["power_ratio"], "max_friction_ratio": s["max_friction_ratio"],
            "hops": s["hops"], "max_held_pull": s["max_held_pull"], "wall_s": time.perf_counter() - t0,
            "speed": s["speed"], "max_toe_slip": s["max_toe_slip"], "torque_saturation": s["torque_saturation"]}


def walked(r: dict, steps: int) -> bool:
    """The walk completed ``steps`` steps without falling."""
    return r["steps"] >= steps and not r["fell"]


def label(runs: list[dict], steps: int) -> str:
    """One walk: ``**20** (COT c)`` or ``<steps> <failure>``. Repeats: ``k/N`` walked (bold when all
    did), the median COT of those that walked, and the failures of the others."""
    if not runs:
        return ""
    if len(runs) == 1:
        r = runs[0]
        if walked(r, steps):
            return f"**{steps}** (COT {r['cot']:.3g})" if r["cot"] is not None else f"**{steps}**"
        return f"{r['steps']} {r['failure']}".strip()
    ok = [r for r in runs if walked(r, steps)]
    text = f"{len(ok)}/{len(runs)}"
    text = f"**{text}**" if len(ok) == len(runs) else text
    cots = [r["cot"] for r in ok if r["cot"] is not None]
    if cots:
        text += f" (COT {statistics.median(cots):.3g})"
    fails = Counter(f"{r['steps']} {r['failure']}".strip() for r in runs if not walked(r, steps))
    return text + ("; " + ", ".join(f + (f" ×{n}" if n > 1 else "") for f, n in fails.items()) if fails else "")


def table(results: dict, gaits: list[tuple[str, str]], cells: list[str], repeats: int, steps: int) -> str:
    """The markdown table: one column per (name, gait file), one row per cell."""
    lines = ["| | " + " | ".join(f"{name} (`{path}`)" for name, path in gaits) + " |",
             "|---|" + "---|" * len(gaits)]
    for c in cells:
        row = [label(_runs(results, path, c, repeats), steps) or "not run" for _, path in gaits]
        lines.append(f"| {c} | " + " | ".join(row) + " |")
    return "\n".join(lines)


def _runs(results: dict, path: str, cell: str, repeats: int) -> list[dict]:
    """The walks of one cell that the results hold (a partial run's cells may have fewer, or none)."""
    return [results[k] for k in ((path, cell, seed) for seed in range(repeats)) if results.get(k) is not None]


def _median(values: list) -> float | None:
    values = [float(v) for v in values if v not in (None, "")]
    return statistics.median(values) if values else None


def _fmt(value: float | None, spec: str) -> str:
    return "–" if value is None else format(value, spec)


def summary_table(results: dict, gaits: list[tuple[str, str]], cells: list[str], repeats: int, steps: int,
                  gait_cot: dict[str, float] | None = None) -> str:
    """One row per gait: its own COT (``gait_cot``, by file), its nominal walks (how many walked,
    their median tracked COT, median mean |power| over the gait's, the largest |f_x|/f_z any of
    them reached; these four columns only when ``cells`` has the nominal row), and how many of the
    table's cells it walked in every repeat and how many walks walked in all."""
    gait_cot = gait_cot or {}
    nominal_cols = "nominal" in cells
    head = ["gait", "gait COT"]
    if nominal_cols:
        head += ["nominal walked", "tracked COT", "mean \\|power\\| / gait's", "max \\|f_x\\|/f_z"]
    head += ["cells walked every time", "walks walked"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for name, path in gaits:
        runs = {c: _runs(results, path, c, repeats) for c in cells}
        row = [f"{name} (`{path}`)", _fmt(gait_cot.get(path), ".4g")]
        if nominal_cols:
            nominal = [r for r in runs["nominal"] if walked(r, steps)]
            ratios = [float(r["max_friction_ratio"]) for r in nominal if r["max_friction_ratio"] not in (None, "")]
            row += [f"{len(nominal)}/{repeats}", _fmt(_median([r["cot"] for r in nominal]), ".3g"),
                    _fmt(_median([r["power_ratio"] for r in nominal]), ".3f"),
                    _fmt(max(ratios) if ratios else None, ".3f")]
        met = sum(bool(rs) and all(walked(r, steps) for r in rs) for rs in runs.values())
        n_ok = sum(walked(r, steps) for rs in runs.values() for r in rs)
        row += [f"{met}/{len(cells)}", f"{n_ok}/{len(cells) * repeats}"]
        lines.append("| " + " | ".join(row) + " |")
    return "\n".join(lines)


def gait_cots(gaits: list[tuple[str, str]]) -> dict[str, float]:
    """Each gait file's own COT (Eq. 12), for the files that exist (:func:`gait_file`)."""
    from biped.control.formats.gait import read_gait

    out = {}
    for _, path in gaits:
        p = gait_file(path)
        if p.is_file():
            out[path] = read_gait(p).cot
    return out


def render(results: dict, gaits: list[tuple[str, str]], cells: list[str], repeats: int, steps: int) -> str:
    """robustness.md: the cells table, then the per-gait summary."""
    return (table(results, gaits, cells, repeats, steps) + "\n\n"
            + summary_table(results, gaits, cells, repeats, steps, gait_cots(gaits)))


def failure_kind(name: str) -> str:
    """A failure's kind for a figure label: ``slip:toe_left`` -> ``slip``, ``impact:touch_down`` ->
    ``touch_down``, ``impact:land:toe_right`` -> ``land``."""
    parts = name.split(":")
    return parts[1] if parts[0] == "impact" and len(parts) > 1 else parts[0]


def figure_grid(results: dict, gaits: list[tuple[str, str]], cells: list[str], repeats: int,
                steps: int) -> tuple[np.ndarray, list[list[str]]]:
    """The fraction of each cell's walks that walked (cells x gaits) and each cell's label:
    ``k/N``, and below it the most common failure's kind when some walk failed."""
    frac = np.full((len(cells), len(gaits)), np.nan)
    labels = [["" for _ in gaits] for _ in cells]
    for i, c in enumerate(cells):
        for j, (_, path) in enumerate(gaits):
            runs = [results[(path, c, seed)] for seed in range(repeats) if (path, c, seed) in results]
            if not runs:
                continue
            ok = sum(walked(r, steps) for r in runs)
            frac[i, j] = ok / len(runs)
            fails = Counter(failure_kind(r["failure"]) for r in runs if not walked(r, steps))
            labels[i][j] = f"{ok}/{len(runs)}" + (f"\n{fails.most_common(1)[0][0]}" if fails else "")
    return frac, labels


def write_outputs(out: Path, results: dict, gaits: list[tuple[str, str]], cells: list[str], repeats: int,
                  steps: int) -> str:
    """robustness.md (:func:`render`) in ``out``; returns its text. (robustness.png, the grid of
    :func:`figure_grid`, is the bench's, drawn by :mod:`biped.viz.robustness_figure`.)"""
    text = render(results, gaits, cells, repeats, steps)
    write_text_atomic(Path(out) / "robustness.md", text + "\n")
    return text


def read_results(path: Path, names: dict[str, str] | None = None) -> tuple[dict, list[tuple[str, str]], list[str], int]:
    """A written robustness.csv back as (results, gaits, cells, repeats), for ``--render``: the
    gaits and cells in the order of their first walk, each gait named by ``names`` (column name
    -> file, default :data:`GAITS`) or else by its path."""
    results, gaits, cells = {}, [], []
    names = {v: k for k, v in (GAITS if names is None else names).items()}
    with open(path, newline="") as f:
        for r in csv.DictReader(f):
            r = parse_walk(r)
            results[(r["gait"], r["cell"], r["seed"])] = r
            if (names.get(r["gait"], r["gait"]), r["gait"]) not in gaits:
                gaits.append((names.get(r["gait"], r["gait"]), r["gait"]))
            if r["cell"] not in cells:
                cells.append(r["cell"])
    return results, gaits, cells, 1 + max(seed for _, _, seed in results)


def walk_key(row: dict) -> tuple[str, str, int]:
    """A walk's key in the results: (gait file, cell, seed)."""
    return row["gait"], row["cell"], int(row["seed"])


def run_cells(executor: Executor, gaits: Sequence[str], cells: Sequence[str], out_csv: str | Path, *, steps: int = 20,
              repeats: int = 1, noise: float = 0.0, gains: Sequence[str] = (), fresh: bool = False,
              progress: Callable[[str], None] | None = print, walk: Callable[..., dict] = run_cell,
              plant: str = "rigid") -> dict:
    """Walk every (cell, gait file, seed) on ``executor`` (``walk(path, cell, steps, seed, noise,
    gains)``, :func:`run_cell`, with ``plant=`` when it is not "rigid"), each row written to
    ``out_csv`` as it returns, cells first, then
    gaits, then seeds (:class:`~biped.experiments.bench_runs.ResultsFile`: the walks it already
    holds, of a run with the same steps, noise and gains, are not walked again; ``fresh`` starts
    over). Returns the results by (gait file, cell, seed), this run's walks only."""
    for c in cells:
        if c not in CELLS:
            raise ValueError(f"unknown cell {c!r}; known: {', '.join(CELLS)}")
    jobs = [(path, c, seed) for c in cells for path in gaits for seed in range(repeats)]
    config = {"steps": steps, "noise": noise, "gains": list(gains)} | ({"plant": plant} if plant != "rigid" else {})
    store = ResultsFile(out_csv, WALK_FIELDS, walk_key, parse_walk, config=config, fresh=fresh,
                        order=lambda keys: jobs)
    todo = [j for j in jobs if j not in store]
    if progress:
        progress(f"{len(jobs)} walks, {len(jobs) - len(todo)} already in {out_csv}")
    kw = {"plant": plant} if plant != "rigid" else {}
    futures = {executor.submit(walk, path, c, steps, seed, noise, tuple(gains), **kw): (path, c, seed)
               for path, c, seed in todo}
    for n, fut in enumerate(as_completed(futures), len(jobs) - len(todo) + 1):
        r = fut.result()
        store.add(r)
        if progress:
            progress(f"[{n}/{len(jobs)}] {r['gait']:32s} {r['cell']:22s} seed {r['seed']}  {label([r], steps)}"
                     f"  ({r['wall_s']:.0f} s)")
    return {j: store.get(j) for j in jobs}


__all__ = ["BAR", "CELLS", "GAITS", "RANGE", "WALK_FIELDS", "failure_kind", "figure_grid", "gait_cots", "gait_file",
           "label", "read_results", "render", "run_cell", "run_cells", "run_walk", "summary_table", "table", "walk_key",
           "walked", "write_outputs"]
