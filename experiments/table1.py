"""Rows of Table 1: the paper's figures beside the baseline (the paper's method) and our gaits.

Used by ``python bench/table1.py`` (which writes ``bench/table1.md`` and ``.csv``) and by
``biped report`` (the table of its index page). Per mechanism: the paper's COT and error (its
Table 1, all at 0.6 m/s), the baseline's figures from ``<baseline_dir>/<mechanism>_progress.json``
(its best point re-simulated at full accuracy) and ours from ``<gaits>/<mechanism>.json``
(fields ``cot``, ``error``, ``velocity`` m/s, ``stride`` m, ``period`` s and the phase durations,
s) with its open-loop replay through the hybrid simulator (``biped simulate``: "step completes",
or the flag that ends it, e.g. an impact whose held toe would be pulled). A missing file gives
the status :data:`NOT_YET` and empty numeric cells; every cell outside :data:`STATUS_COLUMNS` is a
number or empty (``table1.csv`` reads back as numbers), at one precision per kind of figure.
Nothing here is typed in except the paper's column and its references.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Callable

MECHANISMS = ("kneed", "springy_shin", "semi_telescopic", "semi_compass")
PAPER = {  # Table 1 of Dadashzadeh et al.: (COT, error), all at 0.6 m/s
    "kneed": (0.6658, 0.19), "springy_shin": (4.267, 1.3129),
    "semi_telescopic": (1.0945, 0.0032), "semi_compass": (0.9146, 0.00006),
}
REFERENCES = {"human": 0.3, "ASIMO": 3.2, "Delft": 5.3, "MIT": 10.5}  # COT, the paper's Table 1
COLUMNS = ("mechanism", "paper COT", "paper error", "baseline status", "baseline COT", "baseline error",
           "baseline speed m/s", "baseline runs", "baseline wall s", "ours COT", "ours error", "ours speed m/s",
           "ours stride m", "ours period s", "ours phases s", "ours open-loop replay")
#: the status cell of a figure whose input file is missing (its numeric cells are empty)
NOT_YET = "not yet"
#: the columns that hold text: every other cell is a number or empty (a CSV reader gets numbers)
STATUS_COLUMNS = ("mechanism", "baseline status", "ours phases s", "ours open-loop replay")


def _g(x, fmt=".4g"):
    """A number in the table's precision: COT, stride and period to 4 significant digits, errors as
    .2e, speeds .3f (m/s); None an empty cell."""
    return "" if x is None else format(x, fmt)


def baseline_row(mech: str, directory: Path | None, run_missing: Callable[[str, Path], None] | None = None) -> dict:
    """The baseline cells of one mechanism; ``run_missing(mech, directory)`` is called first when
    the progress file is missing (``bench/table1.py`` runs ``biped baseline`` there). ``directory``
    None: no baseline folder (every cell :data:`NOT_YET`)."""
    path = Path(directory) / f"{mech}_progress.json" if directory is not None else Path()
    if directory is not None and not path.is_file() and run_missing is not None:
        run_missing(mech, Path(directory))
    if not path.is_file():
        return {"baseline status": NOT_YET, "baseline COT": "", "baseline error": "", "baseline speed m/s": "",
                "baseline runs": "", "baseline wall s": ""}
    doc = json.loads(path.read_text())
    fin = doc.get("final")
    runs, wall = len(doc["runs"]) - 1, doc["wall_time"]
    if not fin:
        return {"baseline status": "no completed step", "baseline COT": "", "baseline error": "",
                "baseline speed m/s": "", "baseline runs": str(runs), "baseline wall s": f"{wall:.0f}"}
    return {"baseline status": "completes a step", "baseline COT": _g(fin["cot"]),
            "baseline error": _g(fin["error"], ".2e"), "baseline speed m/s": _g(fin["speed"], ".3f"),
            "baseline runs": str(runs), "baseline wall s": f"{wall:.0f}"}


def ours_row(mech: str, directory: Path | None = None) -> dict:
    """Our cells of one mechanism, from its gait file in ``directory`` (None: the committed gaits,
    :func:`biped.robots.paths.gaits_dir`)."""
    from biped.robots.paths import gaits_dir

    path = Path(directory if directory is not None else gaits_dir()) / f"{mech}.json"
    if not path.is_file():
        return {k: "" for k in COLUMNS if k.startswith("ours")} | {"ours open-loop replay": NOT_YET}
    g = json.loads(path.read_text())
    phases = "; ".join(f"{p['name']} {p['t'][-1] - p['t'][0]:.4f}" for p in g["phases"])
    return {"ours COT": _g(g["cot"]), "ours error": _g(g["error"], ".2e"), "ours speed m/s": _g(g["velocity"], ".3f"),
            "ours stride m": _g(g["stride"]), "ours period s": _g(g["period"]), "ours phases s": phases,
            "ours open-loop replay": replay_cell(mech, path)}


def replay_cell(mech: str, path: Path) -> str:
    """The gait file replayed open loop for one step: "step completes" or its first flag."""
    from biped.control.formats.gait import model_for_gait, read_gait
    from biped.control.open_loop.gait import GaitReplay
    from biped.dynamics.model import load_model
    from biped.dynamics.replay import simulate

    gait = read_gait(path)
    bm = model_for_gait(load_model(mech), gait)
    ctl = GaitReplay(bm, gait)
    res = simulate(bm, *ctl.initial_state(), ctl, steps=1)
    if res.steps_completed == 1 and not res.flags:
        return "step completes"
    f = res.flags[0]
    return f"flagged at {f.t:.4f} s: {f.name}"


def table(baseline_dir: Path | None, gaits: Path | None = None,
          run_missing: Callable[[str, Path], None] | None = None) -> list[dict]:
    """All rows (one per mechanism, then the paper's reference COTs), each a dict over :data:`COLUMNS`;
    ``gaits`` None: the committed gaits, ``baseline_dir`` None: no baseline figures."""
    rows = []
    for m in MECHANISMS:
        cot, err = PAPER[m]
        rows.append({"mechanism": m, "paper COT": f"{cot:g}", "paper error": f"{err:g}",
                     **baseline_row(m, baseline_dir, run_missing), **ours_row(m, gaits)})
    for name, cot in REFERENCES.items():
        rows.append({k: "" for k in COLUMNS} | {"mechanism": f"{name} (reference)", "paper COT": f"{cot:g}"})
    return rows


def markdown(rows: list[dict]) -> str:
    lines = ["| " + " | ".join(COLUMNS) + " |", "|" + "---|" * len(COLUMNS)]
    lines += ["| " + " | ".join(r[c] for c in COLUMNS) + " |" for r in rows]
    return "\n".join(lines) + "\n"
