"""The robustness table on both plants side by side: the rigid plant's walks beside MuJoCo's.

Reads two robustness CSVs (:mod:`biped.experiments.robustness`, ``bench/robustness.py`` and
``bench/robustness.py --plant mujoco``) and writes one markdown page:

- the nominal walks per gait, rigid plant | MuJoCo: steps walked, speed (m/s), tracked COT, the
  largest |f_x|/f_z of a loaded toe, MuJoCo's largest toe slip (mm; the rigid plant's held toes do
  not move) and the fraction of control ticks with a motor at its torque limit. A CSV written
  before the walks recorded speed and saturation shows "–" there;
- the disturbance cells, each ``rigid / MuJoCo`` (the cell labels of :func:`~biped.experiments.robustness.label`;
  "not run" where a CSV lacks the walk).

Used by ``bench/robustness_side_by_side.py``.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from biped.control.formats.jsonio import write_text_atomic
from biped.experiments.robustness import GAITS, label, read_results, walked


def _num(r: dict | None, key: str, scale: float = 1.0, spec: str = ".3g") -> str:
    if r is None:
        return "–"
    v = r.get(key)
    if v in (None, ""):
        return "–"
    return format(float(v) * scale, spec)


def nominal_row(r: dict | None, steps: int, mujoco: bool) -> list[str]:
    """steps, speed, COT, max friction ratio, [toe slip mm,] saturation % of one nominal walk."""
    if r is None:
        return ["not run"] + ["–"] * (5 if mujoco else 4)
    head = [f"**{r['steps']}**" if walked(r, steps) else f"{r['steps']} {r['failure']}".strip(),
            _num(r, "speed"), _num(r, "cot"), _num(r, "max_friction_ratio", spec=".3f")]
    if mujoco:
        head.append(_num(r, "max_toe_slip", 1e3, ".2f"))
    return head + [_num(r, "torque_saturation", 100.0, ".1f")]


def render(rigid: dict, mujoco: dict, gaits: Sequence[tuple[str, str]], cells: Sequence[str], steps: int) -> str:
    """The page: the nominal table, then the cells table ``rigid / MuJoCo``."""
    head = ["gait", "rigid: steps", "speed m/s", "COT", "max \\|f_x\\|/f_z", "saturated %",
            "MuJoCo: steps", "speed m/s", "COT", "max \\|f_x\\|/f_z", "toe slip mm", "saturated %"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for name, path in gaits:
        lines.append("| " + " | ".join([f"{name} (`{path}`)",
                                        *nominal_row(rigid.get((path, "nominal", 0)), steps, False),
                                        *nominal_row(mujoco.get((path, "nominal", 0)), steps, True)]) + " |")
    lines += ["", "| rigid / MuJoCo | " + " | ".join(name for name, _ in gaits) + " |", "|---|" + "---|" * len(gaits)]
    for c in cells:
        row = []
        for _, path in gaits:
            a, b = rigid.get((path, c, 0)), mujoco.get((path, c, 0))
            row.append(f"{label([a], steps) if a else 'not run'} / {label([b], steps) if b else 'not run'}")
        lines.append(f"| {c} | " + " | ".join(row) + " |")
    return "\n".join(lines)


def compare(rigid_csv: Path, mujoco_csv: Path, out: Path, cells: Sequence[str], steps: int = 20,
            rigid_nominal_csv: Path | None = None) -> str:
    """Write ``out`` (markdown) from the two CSVs; ``rigid_nominal_csv`` (optional) replaces the
    rigid CSV's nominal walks (e.g. walks that recorded speed and saturation). Returns the text."""
    rigid, _, _, _ = read_results(rigid_csv)
    if rigid_nominal_csv is not None and rigid_nominal_csv.is_file():
        extra, _, _, _ = read_results(rigid_nominal_csv)
        rigid.update({k: v for k, v in extra.items() if k[1] == "nominal"})
    mujoco, _, _, _ = read_results(mujoco_csv)
    gaits = [(name, path) for name, path in GAITS.items()]
    text = render(rigid, mujoco, gaits, cells, steps)
    write_text_atomic(out, text + "\n")
    return text


__all__ = ["compare", "nominal_row", "render"]
