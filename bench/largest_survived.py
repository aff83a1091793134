"""The largest disturbance each gait survives: a bracketing search per disturbance kind.

The robustness table (``bench/robustness.py``) walks fixed magnitudes; this finds, for each gait
and each kind of disturbance, the largest magnitude under which the tracked robot still walks
the 20 steps (one noise-free walk per magnitude, as ``--cells range`` does). For a kind with the
issue's bar value ``b`` (10 % mass, 0.5 N s, 1 cm) it walks b, 2b, 4b, ... up to the kind's cap
until one fails, then bisects between the largest that walked and the smallest that failed
(``--bisections``, default 3: the bracket ends at most b/8 wide); a gait that fails the bar value
itself is bisected between 0 (its nominal walk, which every committed gait completes) and b.

Survival is not monotone in the magnitude for gaits with thin margins (a walk may fail at 0.5 N s
and pass at 0.75): the search reports the largest magnitude it walked whose every smaller
*tried* magnitude walked too (``walked``), and the smallest that failed above it (``failed``,
with its failure); magnitudes it did not try may fail. Each tried magnitude is in the CSV.

Run:  python bench/largest_survived.py [--workers 2] [--gaits NAME,...] [--kinds NAME,...] [--bisections 3]
Writes bench/largest_survived/largest.{csv,md,png} (or --out DIR; the .png is the table as a
coloured grid, each cell's largest magnitude walked over the bar value).
"""

from __future__ import annotations

import argparse
import csv
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path

import numpy as np
from robustness import GAITS, ROOT, run_walk, walked

from biped.viz.robustness_figure import robustness_figure
from biped.control.formats.jsonio import atomic_text, write_text_atomic  # noqa: E402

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


def search(walks: Callable[[float], bool], bar: float, cap: float, bisections: int) -> tuple[float, float | None, list]:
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


def run_search(gait_path: str, kind: str, steps: int, bisections: int) -> dict:
    """One (gait, kind) search in a worker: its result and every walk it made."""
    unit, bar, cap, dist_of, start = KINDS[kind]
    rows: list[dict] = []

    def walks(m: float) -> bool:
        rows.append(run_walk(gait_path, f"{kind} {m:.6g}", dist_of(m), start, steps) | {"magnitude": m})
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
    lines = ["| | " + " | ".join(k for k in kinds) + " |", "|---|" + "---|" * len(kinds)]
    for g in gaits:
        lines.append(f"| {g} (`{GAITS[g]}`) | " + " | ".join(cell_text(results[(GAITS[g], k)]) for k in kinds) + " |")
    return "\n".join(lines)


def render(csv_path: Path, steps: int, bisections: int) -> str:
    """The table of an existing largest.csv (every gait and kind it holds, in GAITS / KINDS
    order), written beside it as largest.md."""
    with open(csv_path, newline="") as f:
        rows = list(csv.DictReader(f))
    for r in rows:
        r["steps"], r["fell"] = int(r["steps"]), r["fell"] == "True"
    groups: dict[tuple[str, str], list[dict]] = {}
    for r in rows:
        groups.setdefault((r["gait"], r["kind"]), []).append(r)
    gaits = [g for g, path in GAITS.items() if any(p == path for p, _ in groups)]
    kinds = [k for k in KINDS if any(kk == k for _, kk in groups)]
    results = {(p, k): result_from_rows(p, k, rs, steps, bisections) for (p, k), rs in groups.items()}
    text = table(gaits, kinds, results)
    write_text_atomic(Path(csv_path).with_name("largest.md"), text + "\n")
    figure(gaits, kinds, results, Path(csv_path).with_name("largest.png"))
    return text


def magnitude_text(r: dict, m: float) -> str:
    """A magnitude of r's kind: ``x0.9`` (the plant's mass scale), ``0.75 N s``, ``1.25 cm``."""
    if r["unit"] == "x":
        return f"x{1.0 - m if r['kind'] == 'lighter' else 1.0 + m:.4g}"
    return f"{m * 100:.3g} cm" if r["unit"] == "m" else f"{m:.3g} {r['unit']}"


def figure(gaits: list[str], kinds: list[str], results: dict, path: Path) -> Path:
    """largest.png: kinds down, gaits across, each cell coloured by the largest magnitude walked
    over the kind's bar value (green: the bar or more) and labelled with it."""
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
    return robustness_figure(frac, labels, kinds, gaits, path, "largest disturbance walked (green: the bar or more)")


def cell_text(r: dict) -> str:
    """``**0.75 N s** (fails 0.875 N s: 3 slip:toe_left)``; a mass error as the plant's scale (x0.9)."""
    if r["failed"] is None:
        return f"**>= {magnitude_text(r, r['walked'])}** (the cap)"
    text = f"**{magnitude_text(r, r['walked'])}**" if r["walked"] > 0 else "**none**"
    return text + f" (fails {magnitude_text(r, r['failed'])}: {r['failure']})"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--steps", type=int, default=20)
    ap.add_argument("--gaits", default=",".join(GAITS), help="comma-separated column names of bench/robustness.py")
    ap.add_argument("--kinds", default=",".join(KINDS), help=f"comma-separated, of: {', '.join(KINDS)}")
    ap.add_argument("--bisections", type=int, default=3)
    ap.add_argument("--out", default=str(ROOT / "bench" / "largest_survived"))
    ap.add_argument("--render", default=None, metavar="CSV",
                    help="only write the table of an existing largest.csv (beside it), its searches replayed "
                         "from the recorded walks (with --steps and --bisections)")
    args = ap.parse_args()
    if args.render:
        print(render(Path(args.render), args.steps, args.bisections))
        return
    gaits = [g.strip() for g in args.gaits.split(",") if g.strip()]
    kinds = [k.strip() for k in args.kinds.split(",") if k.strip()]
    for g in gaits:
        if g not in GAITS:
            ap.error(f"unknown gait column {g!r}; known: {', '.join(GAITS)}")
    for k in kinds:
        if k not in KINDS:
            ap.error(f"unknown kind {k!r}; known: {', '.join(KINDS)}")
    if args.bisections < 0:
        ap.error("--bisections must be >= 0")
    t0 = time.perf_counter()
    jobs = [(GAITS[g], k) for k in kinds for g in gaits]
    results: dict[tuple[str, str], dict] = {}
    with ProcessPoolExecutor(max_workers=args.workers) as pool:
        futures = {pool.submit(run_search, path, k, args.steps, args.bisections): (path, k) for path, k in jobs}
        for n, fut in enumerate(as_completed(futures), 1):
            r = fut.result()
            results[futures[fut]] = r
            print(f"[{n}/{len(jobs)}] {r['gait']:36s} {r['kind']:16s} {cell_text(r)}  "
                  f"({len(r['walks'])} walks, {r['wall_s']:.0f} s)", flush=True)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    with atomic_text(out / "largest.csv") as f:
        fields = ["gait", "kind", "magnitude", "steps", "fell", "failure", "cot", "power_ratio", "max_friction_ratio",
                  "hops", "wall_s"]
        w = csv.DictWriter(f, fieldnames=fields, extrasaction="ignore")
        w.writeheader()
        for job in jobs:
            for row in results[job]["walks"]:
                w.writerow({**row, "kind": job[1]})
    text = table(gaits, kinds, results)
    write_text_atomic(out / "largest.md", text + "\n")
    figure(gaits, kinds, results, out / "largest.png")
    print(text)
    walks = sum(len(r["walks"]) for r in results.values())
    print(f"{walks} walks in {time.perf_counter() - t0:.0f} s on {args.workers} workers; wrote {out}/largest.{{csv,md,png}}")


if __name__ == "__main__":
    main()
