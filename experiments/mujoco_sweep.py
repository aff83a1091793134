"""MuJoCo's contact stiffness and timestep swept: where each default gait stops walking.

Each point is one closed-loop walk on the MuJoCo plant (:func:`biped.experiments.robustness.run_walk`
with ``plant="mujoco"``, the nominal cell, 20 steps by default) of a default gait
(``gaits/<mechanism>.json``) with the toe-ground contact's ``solref`` time constant ``timeconst``
(s; dampratio 1) and MuJoCo's ``timestep`` (s) set, every other contact option at its default
(:class:`biped.robots.mjcf.ContactOptions`: 2 ms and 0.5 ms are the defaults). MuJoCo needs a time
constant of at least 2 x timestep (below it would stiffen it silently; ContactOptions refuses):

- a point whose contact ``timeconst`` is below 2 x ``timestep`` is not walked (``n/a`` in the tables);
- the joint stops and latches (``stop_solref``, 2 ms by default) keep their time constant unless it
  is below 2 x ``timestep``; there it is raised to 2 x ``timestep`` (the row's ``stop_timeconst``).

:func:`run_sweep` walks the points on an executor (:func:`biped.experiments.bench_runs.dask_executor`),
each written to ``mujoco_sweep.csv`` as it returns (a rerun walks only the rest);
:func:`write_outputs` writes ``mujoco_sweep.json`` (the rows) and ``mujoco_sweep.md`` (per gait, a
table timestep x time constant, then where each gait stops walking). Used by ``bench/mujoco_sweep.py``.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Sequence
from concurrent.futures import Executor, as_completed
from pathlib import Path

from biped.control.formats.jsonio import write_text_atomic
from biped.experiments.bench_runs import ResultsFile, parse_walk
from biped.experiments.robustness import WALK_FIELDS, run_walk, walked

GAITS = {m: f"gaits/{m}.json" for m in ("kneed", "semi_compass", "springy_shin", "semi_telescopic")}
TIMECONSTS = (0.002, 0.005, 0.01, 0.02)  # s, the toe-ground solref time constant
TIMESTEPS = (0.5e-3, 1e-3, 2e-3, 0.25e-3)  # s, MuJoCo's step (walked in this order: the finest is the slowest)
STOP_TIMECONST = 0.002  # s, ContactOptions' stop_solref default
SWEEP_FIELDS = ["timeconst", "timestep", "stop_timeconst", *WALK_FIELDS]


def contact_options(timeconst: float, timestep: float):
    """The ContactOptions of a point, or None where MuJoCo cannot take it (timeconst < 2 timestep)."""
    from biped.robots.mjcf import ContactOptions

    if timeconst < 2 * timestep - 1e-15:
        return None
    stop = max(STOP_TIMECONST, 2 * timestep)
    return ContactOptions(solref=(timeconst, 1.0), stop_solref=(stop, 1.0), timestep=timestep)


def sweep_points(timeconsts: Sequence[float] = TIMECONSTS, timesteps: Sequence[float] = TIMESTEPS
                 ) -> list[tuple[float, float]]:
    """The (timeconst, timestep) points MuJoCo can take, timestep by timestep."""
    return [(tc, dt) for dt in timesteps for tc in timeconsts if contact_options(tc, dt) is not None]


def run_point(gait_path: str, timeconst: float, timestep: float, steps: int) -> dict:
    """One walk of the default gait at one point (the nominal cell); its row (:data:`SWEEP_FIELDS`)."""
    contact = contact_options(timeconst, timestep)
    if contact is None:
        raise ValueError(f"timeconst {timeconst} s is below 2 x timestep {timestep} s: not a MuJoCo setting")
    row = run_walk(gait_path, "nominal", {}, None, steps, plant="mujoco", contact=contact)
    return {"timeconst": timeconst, "timestep": timestep, "stop_timeconst": contact.stop_solref[0], **row}


def _key(row: dict) -> tuple[str, float, float]:
    return row["gait"], float(row["timeconst"]), float(row["timestep"])


def _parse(row: dict) -> dict:
    r = parse_walk(row)
    for k in ("timeconst", "timestep", "stop_timeconst"):
        r[k] = float(r[k])
    return r


def run_sweep(executor: Executor, gaits: Sequence[str], points: Sequence[tuple[float, float]], out_csv: str | Path,
              *, steps: int = 20, fresh: bool = False, progress: Callable[[str], None] | None = print,
              walk: Callable[..., dict] = run_point) -> dict:
    """Walk every (point, gait) on ``executor`` (``walk(path, timeconst, timestep, steps)``), each row
    written to ``out_csv`` as it returns (:class:`~biped.experiments.bench_runs.ResultsFile`; a rerun
    of the same steps skips the walks it holds). Returns the rows by (gait, timeconst, timestep)."""
    jobs = [(g, float(tc), float(dt)) for tc, dt in points for g in gaits]
    store = ResultsFile(out_csv, SWEEP_FIELDS, _key, _parse, config={"steps": steps, "plant": "mujoco"},
                        fresh=fresh, order=lambda keys: jobs)
    todo = [j for j in jobs if j not in store]
    if progress:
        progress(f"{len(jobs)} walks, {len(jobs) - len(todo)} already in {out_csv}")
    futures = {executor.submit(walk, g, tc, dt, steps): (g, tc, dt) for g, tc, dt in todo}
    for n, fut in enumerate(as_completed(futures), len(jobs) - len(todo) + 1):
        r = fut.result()
        store.add(r)
        if progress:
            progress(f"[{n}/{len(jobs)}] {r['gait']:28s} timeconst {r['timeconst'] * 1e3:g} ms  timestep "
                     f"{r['timestep'] * 1e3:g} ms  {cell_label(r, steps)}  ({float(r['wall_s']):.0f} s)")
    return {j: store.get(j) for j in jobs if store.get(j) is not None}


def cell_label(r: dict | None, steps: int) -> str:
    if r is None:
        return "not run"
    if walked(r, steps):
        return f"**{steps}** (COT {r['cot']:.3g})" if r["cot"] is not None else f"**{steps}**"
    return f"{r['steps']} {r['failure']}".strip()


def read_rows(path: str | Path) -> dict:
    """A written mujoco_sweep.csv back as rows by (gait, timeconst, timestep)."""
    import csv

    with open(path, newline="") as f:
        return {_key(r): r for r in (_parse(row) for row in csv.DictReader(f))}


def render(rows: dict, gaits: Sequence[str], timeconsts: Sequence[float], timesteps: Sequence[float],
           steps: int) -> str:
    """mujoco_sweep.md: per gait a table (rows: timestep, columns: contact time constant), then the
    summary of where each gait stops walking."""
    out = []
    dts = sorted(timesteps)
    for g in gaits:
        head = " | ".join(f"{tc * 1e3:g} ms" for tc in timeconsts)
        out += [f"### `{g}`", "", f"| timestep \\ solref timeconst | {head} |", "|---|" + "---|" * len(timeconsts)]
        for dt in dts:
            cells = []
            for tc in timeconsts:
                if contact_options(tc, dt) is None:
                    cells.append("n/a")
                else:
                    cells.append(cell_label(rows.get((g, float(tc), float(dt))), steps))
            out.append(f"| {dt * 1e3:g} ms | " + " | ".join(cells) + " |")
        out.append("")
    out += ["### Where each gait stops walking", "",
            "| gait | walked (of the points run) | the points where it did not walk |", "|---|---|---|"]
    for g in gaits:
        run = [(tc, dt) for dt in dts for tc in timeconsts if (g, float(tc), float(dt)) in rows]
        fails = [(tc, dt) for tc, dt in run if not walked(rows[(g, float(tc), float(dt))], steps)]
        where = "; ".join(f"{tc * 1e3:g} ms / {dt * 1e3:g} ms: {cell_label(rows[(g, float(tc), float(dt))], steps)}"
                          for tc, dt in fails) or "none"
        out.append(f"| `{g}` | {len(run) - len(fails)}/{len(run)} | {where} |")
    return "\n".join(out)


def write_outputs(out: str | Path, rows: dict, gaits: Sequence[str], timeconsts: Sequence[float],
                  timesteps: Sequence[float], steps: int) -> str:
    """mujoco_sweep.json (the rows, in the order gait, timestep, timeconst) and mujoco_sweep.md in ``out``."""
    out = Path(out)
    keys = sorted(rows, key=lambda k: (list(gaits).index(k[0]) if k[0] in gaits else len(gaits), k[2], k[1]))
    doc = {"schema": "biped-mujoco-sweep/1", "steps": steps, "timeconsts": list(timeconsts),
           "timesteps": list(timesteps), "rows": [{k: rows[key].get(k) for k in SWEEP_FIELDS} for key in keys]}
    write_text_atomic(out / "mujoco_sweep.json", json.dumps(doc, indent=1) + "\n")
    text = render(rows, gaits, timeconsts, timesteps, steps)
    write_text_atomic(out / "mujoco_sweep.md", text + "\n")
    return text


__all__ = ["GAITS", "SWEEP_FIELDS", "STOP_TIMECONST", "TIMECONSTS", "TIMESTEPS", "cell_label", "contact_options",
           "read_rows", "render", "run_point", "run_sweep", "sweep_points", "write_outputs"]
