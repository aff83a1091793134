"""The tracking controller's robustness table: every gait under every disturbance, 20 steps each.

Each cell is one closed-loop walk (:func:`biped.control.tracking.run_tracking`, the same as
``biped track --steps 20`` with the cell's options) on a committed gait file. A cell prints
``20`` when the robot walked all the steps, else the steps completed and the failure's name
(e.g. ``3 impact:land:toe_left``). The disturbances are the issue's bar: 10 % link-mass error
either way, a 0.5 N s hip push either way (an impulse, and the same impulse over 50 ms), and a
1 cm ground step up and down at x = 1 m. The mass rows of a schedule with a take-off (kneed)
start the walk in double support (``--start-phase double_support``): its gait file's first
sample is a take-off whose zero rear-toe force only the nominal masses keep. A cell whose walk raises
(it should not) is recorded as ``error`` with the exception, and the others still run.

Cells run in parallel worker processes (``--workers``, default 2 = this machine's cores), so
the wall time per walk is longer than alone; the table does not depend on it.

Run:  python bench/robustness.py [--workers 2] [--steps 20] [--gaits NAME,...] [--cells bar|range|NAME,...]
Writes bench/robustness/robustness.{csv,md} (or --out DIR; e.g. bench/robustness/range for --cells range).
"""

from __future__ import annotations

import argparse
import csv
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path

from biped.control.gaitfile import read_gait
from biped.control.tracking import Disturbances, TrackOptions, run_tracking
from biped.dynamics.model import load_model

ROOT = Path(__file__).resolve().parent.parent

# column name -> gait file
GAITS = {
    "kneed": "gaits/kneed.json",
    "kneed robust": "gaits/robust/kneed.json",
    "kneed steep": "gaits/robust/kneed_steep.json",
    "semi_compass": "gaits/semi_compass.json",
    "springy_shin": "gaits/springy_shin.json",
    "springy_shin robust": "gaits/robust/springy_shin.json",
    "semi_telescopic": "gaits/semi_telescopic.json",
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


def run_cell(gait_path: str, cell: str, steps: int) -> dict:
    """One walk; the summary figures the table needs."""
    dist, start = CELLS[cell]
    gait = read_gait(ROOT / gait_path)
    phases = load_model(gait.mechanism).mechanism.phases
    start = start if any(p.end.kind == "take_off" for p in phases) else None
    t0 = time.perf_counter()
    try:
        rec = run_tracking(gait, TrackOptions(steps=steps, start_phase=start), Disturbances(**dist))
    except Exception as exc:  # a bench cell must not lose the others' work: recorded, shown as "error"
        return {"gait": gait_path, "cell": cell, "steps": 0, "fell": True, "failure": f"error: {exc}",
                "cot": None, "power_ratio": None, "max_friction_ratio": None, "hops": None,
                "max_held_pull": None, "wall_s": time.perf_counter() - t0}
    s = rec["summary"]
    return {"gait": gait_path, "cell": cell, "steps": s["steps_completed"], "fell": s["fell"],
            "failure": s["failure"]["name"] if s["failure"] else "", "cot": s["cot"],
            "power_ratio": s["power_ratio"], "max_friction_ratio": s["max_friction_ratio"],
            "hops": s["hops"], "max_held_pull": s["max_held_pull"], "wall_s": time.perf_counter() - t0}


def label(r: dict, steps: int) -> str:
    if r["steps"] >= steps and not r["fell"]:
        return f"**{steps}** (COT {r['cot']:.3g})" if r["cot"] is not None else f"**{steps}**"
    return f"{r['steps']} {r['failure']}".strip()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--steps", type=int, default=20)
    ap.add_argument("--gaits", default=",".join(GAITS), help="comma-separated column names (default all)")
    ap.add_argument("--extra", default="", metavar="NAME=FILE,...",
                    help="more columns: gait files by name (e.g. candidate=/tmp/gait.json)")
    ap.add_argument("--cells", default="bar", help="comma-separated row names, or 'bar' (the issue's disturbances, "
                    "default) or 'range' (larger mass errors and pushes)")
    ap.add_argument("--out", default=str(ROOT / "bench" / "robustness"))
    args = ap.parse_args()
    for item in filter(None, args.extra.split(",")):
        name, eq, path = item.partition("=")
        if not eq or not Path(path).is_file():
            ap.error(f"--extra {item!r}: expected NAME=FILE with an existing gait file")
        GAITS[name] = path
    gaits = [g.strip() for g in args.gaits.split(",") if g.strip()] + [i.partition("=")[0] for i in filter(None, args.extra.split(","))]
    cells = {"bar": list(BAR), "range": list(RANGE)}.get(args.cells) or [c.strip() for c in args.cells.split(",")]
    for g in gaits:
        if g not in GAITS:
            ap.error(f"unknown gait column {g!r}; known: {', '.join(GAITS)}")
    for c in cells:
        if c not in CELLS:
            ap.error(f"unknown cell {c!r}; known: {', '.join(CELLS)}")
    jobs = [(GAITS[g], c) for c in cells for g in gaits]
    t0 = time.perf_counter()
    results: dict[tuple[str, str], dict] = {}
    with ProcessPoolExecutor(max_workers=args.workers) as pool:
        futures = {pool.submit(run_cell, path, c, args.steps): (path, c) for path, c in jobs}
        for n, fut in enumerate(as_completed(futures), 1):
            r = fut.result()
            results[futures[fut]] = r
            print(f"[{n}/{len(jobs)}] {r['gait']:32s} {r['cell']:22s} {label(r, args.steps)}  ({r['wall_s']:.0f} s)",
                  flush=True)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    with open(out / "robustness.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(next(iter(results.values()))))
        w.writeheader()
        for path, c in jobs:
            w.writerow(results[(path, c)])
    lines = ["| | " + " | ".join(f"{g} (`{GAITS[g]}`)" for g in gaits) + " |",
             "|---|" + "---|" * len(gaits)]
    for c in cells:
        lines.append(f"| {c} | " + " | ".join(label(results[(GAITS[g], c)], args.steps) for g in gaits) + " |")
    table = "\n".join(lines)
    (out / "robustness.md").write_text(table + "\n")
    print(table)
    print(f"{len(jobs)} walks in {time.perf_counter() - t0:.0f} s on {args.workers} workers; wrote {out}/robustness.{{csv,md}}")


if __name__ == "__main__":
    main()
