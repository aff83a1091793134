"""Walks over uneven ground: seeded random ground steps and slopes, each default gait, with and
without the step-to-step controller (bench/terrain.py).

A walk (:func:`terrain_walk`) is ``biped track -m M --terrain SEED`` (or ``--slope DEG``) from the
gait's touch-down sample (every toe held: the section the step-to-step controller acts at, as
bench/step_to_step.py), 20 steps; ``mode`` "off" is the whole-body QP alone, "on" the same with
the step-to-step gain of ``bench/stability/<M>.json``. The ground is
:func:`biped.control.track.terrain.random_terrain`'s: a change about once per stride, each step
and every level within +-1 cm, after one flat stride. :func:`run_terrain` walks the grid on an
executor, each row into a resumable CSV (:class:`~biped.experiments.bench_runs.ResultsFile`);
:func:`terrain_table` renders it.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from concurrent.futures import Executor, as_completed
from pathlib import Path

from biped.control.formats.gait import read_gait, tracking_gains
from biped.control.track.loop import Disturbances, TrackOptions, run_tracking
from biped.control.track.return_map import section_phase
from biped.control.track.wbc import parse_gains
from biped.dynamics.model import load_model
from biped.experiments.bench_runs import ResultsFile
from biped.robots.paths import bench_dir, committed_gait

MECHANISMS = ("kneed", "springy_shin", "semi_telescopic", "semi_compass")
MODES = ("off", "on")
SLOPES = (2.0, -2.0)  # degrees, + uphill
FIELDS = ["gait", "cell", "mode", "steps", "asked", "fell", "failure", "t_fail", "distance", "speed", "cot",
          "max_friction_ratio", "step_to_step_max_offset", "cpu_s"]


def cell_names(seeds: Sequence[int], slopes: Sequence[float] = SLOPES) -> list[str]:
    """``seed 0``, ..., ``slope +2 deg``, ...: the table's columns."""
    return [f"seed {s}" for s in seeds] + [f"slope {a:+g} deg" for a in slopes]


def cell_disturbance(cell: str, height: float = 0.01) -> dict:
    """The :class:`Disturbances` fields of a cell name (ValueError naming it if it is none)."""
    kind, _, value = cell.partition(" ")
    try:
        if kind == "seed":
            return {"terrain_seed": int(value), "terrain_height": height}
        if kind == "slope" and value.endswith(" deg"):
            return {"slope": float(value[:-4])}
    except ValueError:
        pass
    raise ValueError(f"unknown terrain cell {cell!r} (expected 'seed N' or 'slope A deg')")


def terrain_walk(mech: str, cell: str, mode: str, steps: int = 20, height: float = 0.01,
                 gains: tuple[str, ...] = ()) -> dict:
    """One walk of the grid: its row (the summary's figures, the failure's name and time)."""
    from biped.experiments.stability import gain_for

    if mode not in MODES:
        raise ValueError(f"mode: 'off' or 'on', got {mode!r}")
    gait = read_gait(committed_gait(mech))
    start = gait.phases[section_phase(load_model(mech))].name
    gain = None
    if mode == "on":
        bench = bench_dir()
        gain = gain_for(gait, bench / "stability" / f"{mech}.json" if bench is not None else None)
    t = time.process_time()
    rec = run_tracking(gait, TrackOptions(steps=steps, start_phase=start, step_to_step=gain,
                                          gains=parse_gains(list(gains), tracking_gains(gait))),
                       Disturbances(**cell_disturbance(cell, height)))
    s = rec["summary"]
    f = s["failure"]
    return {"gait": mech, "cell": cell, "mode": mode, "steps": s["steps_completed"], "asked": steps,
            "fell": s["fell"], "failure": f["name"] if f else "", "t_fail": f["t"] if f else "",
            "distance": s["distance"], "speed": s["speed"], "cot": s["cot"],
            "max_friction_ratio": s["max_friction_ratio"],
            "step_to_step_max_offset": s.get("step_to_step_max_offset", ""), "cpu_s": time.process_time() - t}


def _parse(row: dict) -> dict:
    r = dict(row)
    r["steps"], r["asked"], r["fell"] = int(r["steps"]), int(r["asked"]), r["fell"] == "True"
    return r


def run_terrain(executor: Executor, out_csv: str | Path, mechanisms: Sequence[str] = MECHANISMS,
                cells: Sequence[str] = (), modes: Sequence[str] = MODES, *, steps: int = 20, height: float = 0.01,
                gains: Sequence[str] = (), fresh: bool = False, progress: Callable[[str], None] | None = print,
                walk: Callable[..., dict] = terrain_walk) -> list[dict]:
    """Walk every (mechanism, cell, mode) on ``executor``, each row written to ``out_csv`` as it
    returns; the walks the file holds (of a run with the same steps, height and gains) are not
    walked again. Returns the rows in grid order."""
    for c in cells:
        cell_disturbance(c)
    jobs = [(m, c, mode) for m in mechanisms for mode in modes for c in cells]
    store = ResultsFile(out_csv, FIELDS, lambda r: (r["gait"], r["cell"], r["mode"]), _parse,
                        config={"steps": steps, "terrain_height": height, "gains": list(gains)}, fresh=fresh,
                        order=lambda keys: jobs)
    todo = [j for j in jobs if j not in store]
    if progress:
        progress(f"{len(jobs)} walks, {len(jobs) - len(todo)} already in {out_csv}")
    futures = {executor.submit(walk, m, c, mode, steps, height, tuple(gains)): (m, c, mode) for m, c, mode in todo}
    for n, fut in enumerate(as_completed(futures), len(jobs) - len(todo) + 1):
        r = fut.result()
        store.add(r)
        if progress:
            progress(f"[{n}/{len(jobs)}] {r['gait']:16s} {r['cell']:16s} {r['mode']:3s} {r['steps']}/{r['asked']} "
                     f"{r['failure']}")
    return [store.get(j) for j in jobs]


def terrain_table(rows: list[dict]) -> str:
    """Markdown: rows mechanism x step-to-step, columns the cells (steps walked; ``20`` or the steps
    and the failure), then how many of the random-terrain seeds walked every step."""
    cells = list(dict.fromkeys(r["cell"] for r in rows))
    seeds = [c for c in cells if c.startswith("seed ")]
    head = "| gait | step-to-step | " + " | ".join(cells) + " | seeds walked |"
    lines = [head, "|---|---|" + "---|" * (len(cells) + 1)]
    for m in MECHANISMS:
        for mode in MODES:
            mine = {r["cell"]: r for r in rows if r["gait"] == m and r["mode"] == mode}
            if not mine:
                continue
            out = []
            for c in cells:
                r = mine.get(c)
                out.append("" if r is None else str(r["steps"]) if not r["failure"] else f"{r['steps']} {r['failure']}")
            ok = sum(1 for c in seeds if c in mine and not mine[c]["failure"] and mine[c]["steps"] >= mine[c]["asked"])
            lines.append(f"| {m} | {mode} | " + " | ".join(out) + f" | {ok}/{sum(1 for c in seeds if c in mine)} |")
    return "\n".join(lines) + "\n"
