"""The spectral radii of every default gait's return map: open loop, closed loop, with the step-to-step controller.

Reads bench/stability/<mechanism>.json (``biped stability -m <mechanism> --out bench/stability/<mechanism>.json``;
then any other file there, e.g. one with controller gains, ``biped stability --gain ...``;
schema ``biped-stability/1``) and writes bench/stability/stability.md: per gait the section's
dimension, the spectral radius of the open-loop replay's map, of the closed loop (plant + QP, at its
fixed point), of the closed loop with the step-to-step controller (its own map; in brackets the
radius its design predicted, eig(A - B K)), and the largest multipliers.

Run:  python bench/stability_table.py
"""

from __future__ import annotations

import json
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
GAITS = ("kneed", "springy_shin", "semi_telescopic", "semi_compass")


def _r(block: dict | None, pred: bool = False) -> str:
    if not block:
        return "not computed"
    if block.get("spectral_radius") is None:
        why = block.get("error") or "; ".join(c["error"] for c in block.get("failed_columns", []))[:80]
        return f"failed ({why})"
    out = f"{block['spectral_radius']:.3f}"
    if pred and block.get("predicted_radius") is not None:
        out += f" ({block['predicted_radius']:.3f})"
    return out


def main() -> None:
    lines = ["| gait | section (positions + rates) | open loop | closed loop | step-to-step (predicted) | "
             "closed-loop moduli | fixed point: iterations' last change |",
             "|---|---|---|---|---|---|---|"]
    here = ROOT / "bench" / "stability"
    paths = [here / f"{m}.json" for m in GAITS] + sorted(p for p in here.glob("*.json") if p.stem not in GAITS)
    for path in paths:
        if not path.is_file():
            continue
        d = json.loads(path.read_text())
        m = d["mechanism"] + "".join(f" (--gain {g})" for g in d.get("gain_options") or [])
        sec = d["section"]
        c = d.get("closed_loop") or {}
        mod = ", ".join(f"{x:.3g}" for x in (c.get("moduli") or [])[:3])
        it = c.get("fixed_point_iterations") or []
        last = f"{it[-1]:.1e} ({len(it)})" if it and isinstance(it[-1], float) else (str(it[-1]) if it else "")
        lines.append(f"| {m} | {sec['phase_name']}: {sec['dim_q']} + {sec['dim_v']} | {_r(d.get('open_loop'))} | "
                     f"{_r(c)} | {_r(d.get('step_to_step'), pred=True)} | {mod} | {last} |")
    out = ROOT / "bench" / "stability" / "stability.md"
    out.write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
