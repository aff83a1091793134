"""The tracking controller's robustness table: every gait under every disturbance, 20 steps each.

Each cell is one closed-loop walk (:func:`biped.control.track.loop.run_tracking`, the same as
``biped track --steps 20`` with the cell's options) on a committed gait file. A cell prints
``20`` when the robot walked all the steps, else the steps completed and the failure's name
(e.g. ``3 impact:land:toe_left``). The disturbances are the issue's bar: 10 % link-mass error
either way, a 0.5 N s hip push either way (an impulse, and the same impulse over 50 ms), and a
1 cm ground step up and down at x = 1 m. The mass rows of a schedule with a take-off (kneed)
start the walk in double support (``--start-phase double_support``): its gait file's first
sample is a take-off whose zero rear-toe force only the nominal masses keep. A cell whose walk raises
(it should not) is recorded as ``error`` with the exception, and the others still run.

A single walk is not a reliable verdict on a gait with thin margins: the closed loop is not bit
for bit reproducible between runs (``bench/determinism.py``: torques of two runs of the same walk
may first differ at ~1.4 s by ~1e-14 N m, a floating-point path that depends on the memory
layout), and a walk near its friction limits amplifies that into a different outcome (the step-robust kneed gait on a 10 % heavier plant walked 20 steps in some
runs and slipped at step 8 in others). ``--repeats N --noise SIGMA`` walks each cell N times
with measurement noise of std SIGMA (m, rad; seeds 0..N-1) and prints ``k/N`` walked.

Each walk uses the gait file's own ``tracking_gains`` (if any) under ``--gain``'s, as ``biped track``.

Cells run in parallel worker processes (``--workers``, default 2 = this machine's cores), so
the wall time per walk is longer than alone; the table does not depend on it.

Run:  python bench/robustness.py [--workers 2] [--steps 20] [--gaits NAME,...] [--cells bar|range|NAME,...]
                                 [--repeats N --noise SIGMA] [--extra NAME=FILE,...] [--gain NAME=VALUE ...]
Writes bench/robustness/robustness.{csv,md} (or --out DIR; e.g. bench/robustness/range for --cells range):
the .md has the cells table, then a per-gait summary (its nominal walks: tracked COT, mean |power|
over the gait's, largest |f_x|/f_z; the cells walked every time); the .png the grid coloured by
the fraction of each cell's walks that walked.
"""

from __future__ import annotations

import argparse
import csv
import statistics
from collections import Counter
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path

import numpy as np

from biped.control.formats.gait import read_gait, tracking_gains
from biped.cli.track import parse_gains
from biped.control.track.loop import Disturbances, TrackOptions, run_tracking
from biped.dynamics.model import load_model
from biped.viz.robustness_figure import robustness_figure
from biped.control.formats.jsonio import atomic_text, write_text_atomic  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent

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


def run_cell(gait_path: str, cell: str, steps: int, seed: int = 0, noise: float = 0.0, gains: tuple = ()) -> dict:
    """One walk of a named cell; the summary figures the table needs."""
    dist, start = CELLS[cell]
    return run_walk(gait_path, cell, dist, start, steps, seed, noise, gains)


def run_walk(gait_path: str, cell: str, dist: dict, start: str | None, steps: int, seed: int = 0,
             noise: float = 0.0, gains: tuple = ()) -> dict:
    """One walk of ``gait_path`` under the disturbances ``dist`` (:class:`Disturbances` fields),
    from phase ``start`` where the schedule has a take-off (see the module docstring); ``cell``
    names it in the returned row."""
    gait = read_gait(ROOT / gait_path)
    phases = load_model(gait.mechanism).mechanism.phases
    start = start if any(p.end.kind == "take_off" for p in phases) else None
    t0 = time.perf_counter()
    row = {"gait": gait_path, "cell": cell, "seed": seed, "noise": noise}
    try:
        rec = run_tracking(gait, TrackOptions(steps=steps, start_phase=start, gains=parse_gains(list(gains), tracking_gains(gait))),
                           Disturbances(**dist, noise=noise, seed=seed))
    except Exception as exc:  # a bench cell must not lose the others' work: recorded, shown as "error"
        return {**row, "steps": 0, "fell": True, "failure": f"error: {exc}", "cot": None, "power_ratio": None,
                "max_friction_ratio": None, "hops": None, "max_held_pull": None, "wall_s": time.perf_counter() - t0}
    s = rec["summary"]
    return {**row, "steps": s["steps_completed"], "fell": s["fell"],
            "failure": s["failure"]["name"] if s["failure"] else "", "cot": s["cot"],
            "power_ratio": s["power_ratio"], "max_friction_ratio": s["max_friction_ratio"],
            "hops": s["hops"], "max_held_pull": s["max_held_pull"], "wall_s": time.perf_counter() - t0}


def walked(r: dict, steps: int) -> bool:
    return r["steps"] >= steps and not r["fell"]


def label(runs: list[dict], steps: int) -> str:
    """One walk: ``**20** (COT c)`` or ``<steps> <failure>``. Repeats: ``k/N`` walked (bold when all
    did), the median COT of those that walked, and the failures of the others."""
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
        row = [label([results[(path, c, seed)] for seed in range(repeats)], steps) for _, path in gaits]
        lines.append(f"| {c} | " + " | ".join(row) + " |")
    return "\n".join(lines)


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
        runs = {c: [results[(path, c, seed)] for seed in range(repeats)] for c in cells}
        row = [f"{name} (`{path}`)", _fmt(gait_cot.get(path), ".4g")]
        if nominal_cols:
            nominal = [r for r in runs["nominal"] if walked(r, steps)]
            ratios = [float(r["max_friction_ratio"]) for r in nominal if r["max_friction_ratio"] not in (None, "")]
            row += [f"{len(nominal)}/{repeats}", _fmt(_median([r["cot"] for r in nominal]), ".3g"),
                    _fmt(_median([r["power_ratio"] for r in nominal]), ".3f"),
                    _fmt(max(ratios) if ratios else None, ".3f")]
        met = sum(all(walked(r, steps) for r in rs) for rs in runs.values())
        n_ok = sum(walked(r, steps) for rs in runs.values() for r in rs)
        row += [f"{met}/{len(cells)}", f"{n_ok}/{len(cells) * repeats}"]
        lines.append("| " + " | ".join(row) + " |")
    return "\n".join(lines)


def gait_cots(gaits: list[tuple[str, str]]) -> dict[str, float]:
    """Each gait file's own COT (Eq. 12), for the files that exist (relative paths from the repository)."""
    out = {}
    for _, path in gaits:
        p = Path(path) if Path(path).is_absolute() else ROOT / path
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
    """robustness.md (:func:`render`) and robustness.png (the grid as a picture) in ``out``; returns the md."""
    text = render(results, gaits, cells, repeats, steps)
    write_text_atomic(out / "robustness.md", text + "\n")
    frac, labels = figure_grid(results, gaits, cells, repeats, steps)
    walks = f"{repeats} walks" if repeats > 1 else "one walk"
    robustness_figure(frac, labels, cells, [name for name, _ in gaits], out / "robustness.png",
                      f"walked {steps} steps ({walks} per cell)")
    return text


def read_results(path: Path) -> tuple[dict, list[tuple[str, str]], list[str], int]:
    """A written robustness.csv back as (results, gaits, cells, repeats), for --render."""
    results, gaits, cells = {}, [], []
    names = {v: k for k, v in GAITS.items()}
    with open(path, newline="") as f:
        for r in csv.DictReader(f):
            r["steps"], r["seed"] = int(r["steps"]), int(r["seed"])
            r["fell"] = r["fell"] == "True"
            r["cot"] = float(r["cot"]) if r["cot"] else None
            results[(r["gait"], r["cell"], r["seed"])] = r
            if (names.get(r["gait"], r["gait"]), r["gait"]) not in gaits:
                gaits.append((names.get(r["gait"], r["gait"]), r["gait"]))
            if r["cell"] not in cells:
                cells.append(r["cell"])
    return results, gaits, cells, 1 + max(seed for _, _, seed in results)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--steps", type=int, default=20)
    ap.add_argument("--gaits", default=",".join(GAITS), help="comma-separated column names (default all)")
    ap.add_argument("--extra", default="", metavar="NAME=FILE,...",
                    help="more columns: gait files by name (e.g. candidate=/tmp/gait.json)")
    ap.add_argument("--cells", default="bar", help="comma-separated row names, or 'bar' (the issue's disturbances, "
                    "default) or 'range' (larger mass errors and pushes)")
    ap.add_argument("--repeats", type=int, default=1,
                    help="walks per cell, seeds 0..N-1 of the measurement noise (needs --noise > 0; default 1)")
    ap.add_argument("--noise", type=float, default=0.0, metavar="SIGMA",
                    help="std of the q measurement noise, m and rad (v: 10 x that per s; default 0)")
    ap.add_argument("--gain", action="append", default=[], metavar="NAME=VALUE",
                    help="a controller gain or weight for every walk, as biped track --gain (repeatable)")
    ap.add_argument("--out", default=str(ROOT / "bench" / "robustness"))
    ap.add_argument("--render", metavar="CSV", help="only write the table of an existing robustness.csv (beside it)")
    args = ap.parse_args()
    if args.render:
        results, cols, cells, repeats = read_results(Path(args.render))
        text = write_outputs(Path(args.render).parent, results, cols, cells, repeats, args.steps)
        print(text)
        return
    if args.repeats < 1 or (args.repeats > 1 and not args.noise > 0):
        ap.error("--repeats N > 1 needs --noise SIGMA > 0 (the repeats differ by their noise seed)")
    for item in filter(None, args.extra.split(",")):
        name, eq, path = item.partition("=")
        if not eq or not Path(path).is_file():
            ap.error(f"--extra {item!r}: expected NAME=FILE with an existing gait file")
        GAITS[name] = path
    gaits = [g.strip() for g in args.gaits.split(",") if g.strip()] + [i.partition("=")[0] for i in filter(None, args.extra.split(","))]
    gaits = list(dict.fromkeys(gaits))  # an --extra also named in --gaits is one column
    cells = {"bar": list(BAR), "range": list(RANGE)}.get(args.cells) or [c.strip() for c in args.cells.split(",")]
    for g in gaits:
        if g not in GAITS:
            ap.error(f"unknown gait column {g!r}; known: {', '.join(GAITS)}")
    for c in cells:
        if c not in CELLS:
            ap.error(f"unknown cell {c!r}; known: {', '.join(CELLS)}")
    jobs = [(GAITS[g], c, seed) for c in cells for g in gaits for seed in range(args.repeats)]
    t0 = time.perf_counter()
    results: dict[tuple[str, str, int], dict] = {}
    with ProcessPoolExecutor(max_workers=args.workers) as pool:
        parse_gains(args.gain)  # a bad gain is an error here, not in every worker
        futures = {pool.submit(run_cell, path, c, args.steps, seed, args.noise, tuple(args.gain)): (path, c, seed)
                   for path, c, seed in jobs}
        for n, fut in enumerate(as_completed(futures), 1):
            r = fut.result()
            results[futures[fut]] = r
            print(f"[{n}/{len(jobs)}] {r['gait']:32s} {r['cell']:22s} seed {r['seed']}  {label([r], args.steps)}"
                  f"  ({r['wall_s']:.0f} s)", flush=True)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    with atomic_text(out / "robustness.csv") as f:
        w = csv.DictWriter(f, fieldnames=list(next(iter(results.values()))))
        w.writeheader()
        for job in jobs:
            w.writerow(results[job])
    text = write_outputs(out, results, [(g, GAITS[g]) for g in gaits], cells, args.repeats, args.steps)
    print(text)
    print(f"{len(jobs)} walks in {time.perf_counter() - t0:.0f} s on {args.workers} workers; wrote {out}/robustness.{{csv,md,png}}")


if __name__ == "__main__":
    main()
