"""The step-to-step controller under the disturbances of issue 28: each default gait, with and without it.

Every walk starts at the gait's touch-down sample (every toe held: the section the controller acts
at; a take-off start has kneed's swing toe still down), 20 steps, with one disturbance: none, link
masses x0.9 and x1.1 (the controller unaware), a 0.5 N s hip impulse either way at t = 1 s, a 1 cm
ground step up and down at x = 1 m, measurement noise of 1e-4 m / rad (seed 0). ``off`` is the
whole-body QP alone, ``on`` the same with the step-to-step gain of ``bench/stability/<M>.json``
(``biped stability``). A cell prints the steps walked (``20``), else the steps and the failure.

Run:  python bench/step_to_step.py [--gaits kneed,...] [--modes off,on] [--workers 2] [--steps 20] [--gain NAME=VALUE]
      python bench/step_to_step.py --merge A.json,B.json   (one table of walks already run)
Writes bench/step_to_step/walks.json and walks.md.
"""

from __future__ import annotations

import argparse
import json
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

from biped.control.formats.gait import read_gait, tracking_gains
from biped.control.track.loop import Disturbances, TrackOptions, run_tracking
from biped.control.track.return_map import section_phase
from biped.control.track.wbc import parse_gains
from biped.dynamics.model import load_model
from biped.experiments.stability import gain_for

ROOT = Path(__file__).resolve().parent.parent
GAITS = ("kneed", "springy_shin", "semi_telescopic", "semi_compass")
CELLS = {
    "nominal": {},
    "mass x0.9": {"mass_scale": 0.9},
    "mass x1.1": {"mass_scale": 1.1},
    "push +0.5 N s": {"push_time": 1.0, "push_impulse": 0.5},
    "push -0.5 N s": {"push_time": 1.0, "push_impulse": -0.5},
    "step +1 cm": {"ground_step_x": 1.0, "ground_step_height": 0.01},
    "step -1 cm": {"ground_step_x": 1.0, "ground_step_height": -0.01},
    "noise 1e-4": {"noise": 1e-4},
}


def walk(mech: str, cell: str, mode: str, steps: int, gain_items: tuple[str, ...] = (), suffix: str = "") -> dict:
    gait = read_gait(ROOT / "gaits" / f"{mech}.json")
    start = gait.phases[section_phase(load_model(mech))].name
    gain = gain_for(gait, ROOT / "bench" / "stability" / f"{mech}{suffix}.json") if mode == "on" else None
    t = time.process_time()
    gains = parse_gains(list(gain_items), tracking_gains(gait))
    rec = run_tracking(gait, TrackOptions(steps=steps, start_phase=start, step_to_step=gain, gains=gains),
                       Disturbances(**CELLS[cell]))
    s = rec["summary"]
    f = s["failure"]
    return {"gait": mech, "cell": cell, "mode": mode + "".join(f" {g}" for g in gain_items), "steps": s["steps_completed"], "asked": steps,
            "failure": f["name"] if f else None, "t_fail": f["t"] if f else None,
            "max_offset": s.get("step_to_step_max_offset"), "updates": s.get("step_to_step_updates"),
            "update_us_p50": rec.get("step_to_step", {}).get("update_us_p50"),
            "tick_us_p50": s["tick_us_p50"], "tick_us_p99": s["tick_us_p99"], "qp_failures": s["qp_failures"],
            "max_friction_ratio": s["max_friction_ratio"], "cot": s["cot"], "cpu_s": time.process_time() - t}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--gaits", default=",".join(GAITS))
    ap.add_argument("--modes", default="off,on")
    ap.add_argument("--cells", default=",".join(CELLS))
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--steps", type=int, default=20)
    ap.add_argument("--out", default=str(ROOT / "bench" / "step_to_step"))
    ap.add_argument("--gain", action="append", default=[], metavar="NAME=VALUE",
                    help="a WBCGains field over the gait file's own gains, as biped track --gain (the step-to-step "
                         "gain is the committed one, designed with the default gains)")
    ap.add_argument("--suffix", default="", help="the gain file bench/stability/<gait><SUFFIX>.json (e.g. one "
                    "designed with the --gain options: biped stability --gain ...)")
    ap.add_argument("--merge", default=None, metavar="A.json,B.json",
                    help="walk nothing: merge these walks.json files into --out's table")
    a = ap.parse_args()
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    if a.merge:
        for f in a.merge.split(","):
            rows += json.loads(Path(f).read_text())
    else:
        jobs = [(g, c, m, a.steps, tuple(a.gain), a.suffix) for g in a.gaits.split(",") for c in a.cells.split(",")
                for m in a.modes.split(",")]
        with ProcessPoolExecutor(a.workers) as ex:
            for r in ex.map(walk, *zip(*jobs)):
                rows.append(r)
                print(f"{r['gait']:<16} {r['cell']:<14} {r['mode']:<3} {r['steps']:>2}/{r['asked']} "
                      f"{r['failure'] or ''} offset {r['max_offset']}", flush=True)
    (out / "walks.json").write_text(json.dumps(rows, indent=1))
    lines = table(rows)
    (out / "walks.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


def table(rows: list[dict]) -> list[str]:
    """Rows gait x mode, columns the cells: the steps walked, else the steps and the failure."""
    cells = [c for c in CELLS if any(r["cell"] == c for r in rows)]
    lines = ["| gait | step-to-step | " + " | ".join(cells) + " |", "|---|---|" + "---|" * len(cells)]
    for g in GAITS:
        modes = dict.fromkeys(r["mode"] for r in rows if r["gait"] == g)
        for m in sorted(modes, key=lambda m: (len(m.split()), m.split()[0] != "off")):
            mine = {r["cell"]: r for r in rows if r["gait"] == g and r["mode"] == m}
            if not mine:
                continue
            out = []
            for c in cells:
                r = mine.get(c)
                out.append("" if r is None else str(r["steps"]) if r["failure"] is None else f"{r['steps']} {r['failure']}")
            lines.append(f"| {g} | {m} | " + " | ".join(out) + " |")
    return lines


if __name__ == "__main__":
    main()
