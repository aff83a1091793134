"""Table 1 of the paper side by side with the baseline (the paper's method) and our method.

    python bench/table1.py [--baseline-dir bench/baseline] [--gaits gaits] [--out bench]

Per mechanism: the paper's COT and error (its Table 1), the baseline's figures from
``<baseline-dir>/<mechanism>_progress.json`` (its best point re-simulated at full accuracy; the
baseline is run with ``biped baseline`` when the file is missing), and ours from
``<gaits>/<mechanism>.json`` (fields cot, error, velocity, stride, period and the phase
durations; "not yet" when the file is missing). Printed, and written as ``<out>/table1.md`` and
``<out>/table1.csv``. Nothing here is typed in except the paper's column and its references.
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
MECHANISMS = ("kneed", "springy_shin", "semi_telescopic", "semi_compass")
PAPER = {  # Table 1 of Dadashzadeh et al.: (COT, error), all at 0.6 m/s
    "kneed": (0.6658, 0.19), "springy_shin": (4.267, 1.3129),
    "semi_telescopic": (1.0945, 0.0032), "semi_compass": (0.9146, 0.00006),
}
REFERENCES = {"human": 0.3, "ASIMO": 3.2, "Delft": 5.3, "MIT": 10.5}  # COT, the paper's Table 1
COLUMNS = ("mechanism", "paper COT", "paper error", "baseline COT", "baseline error", "baseline speed m/s",
           "baseline runs", "baseline wall s", "ours COT", "ours error", "ours speed m/s", "ours stride m",
           "ours period s", "ours phases s")
NOT_YET = "not yet"


def _g(x, fmt=".4g"):
    return NOT_YET if x is None else format(x, fmt)


def baseline_row(mech: str, directory: Path) -> dict:
    path = directory / f"{mech}_progress.json"
    if not path.is_file():
        from biped.control.cli import main

        print(f"{path} is missing: running biped baseline -m {mech} ...", flush=True)
        main(["baseline", "-m", mech, "--out", str(directory)])
    if not path.is_file():
        return {"baseline COT": NOT_YET, "baseline error": NOT_YET, "baseline speed m/s": NOT_YET,
                "baseline runs": NOT_YET, "baseline wall s": NOT_YET}
    doc = json.loads(path.read_text())
    fin = doc.get("final")
    runs, wall = len(doc["runs"]) - 1, doc["wall_time"]
    if not fin:
        no = "no completed step"
        return {"baseline COT": no, "baseline error": no, "baseline speed m/s": no,
                "baseline runs": str(runs), "baseline wall s": f"{wall:.0f}"}
    return {"baseline COT": _g(fin["cot"]), "baseline error": _g(fin["error"]),
            "baseline speed m/s": _g(fin["speed"], ".3f"), "baseline runs": str(runs),
            "baseline wall s": f"{wall:.0f}"}


def ours_row(mech: str, directory: Path) -> dict:
    path = directory / f"{mech}.json"
    if not path.is_file():
        return {k: NOT_YET for k in COLUMNS if k.startswith("ours")}
    g = json.loads(path.read_text())
    phases = "; ".join(f"{p['name']} {p['t'][-1] - p['t'][0]:.4f}" for p in g["phases"])
    return {"ours COT": _g(g["cot"]), "ours error": _g(g["error"], ".2e"), "ours speed m/s": _g(g["velocity"], ".3f"),
            "ours stride m": _g(g["stride"]), "ours period s": _g(g["period"]), "ours phases s": phases}


def table(baseline_dir: Path, gaits: Path) -> list[dict]:
    rows = []
    for m in MECHANISMS:
        cot, err = PAPER[m]
        rows.append({"mechanism": m, "paper COT": f"{cot:g}", "paper error": f"{err:g}",
                     **baseline_row(m, baseline_dir), **ours_row(m, gaits)})
    for name, cot in REFERENCES.items():
        rows.append({k: "" for k in COLUMNS} | {"mechanism": f"{name} (reference)", "paper COT": f"{cot:g}"})
    return rows


def markdown(rows: list[dict]) -> str:
    lines = ["| " + " | ".join(COLUMNS) + " |", "|" + "---|" * len(COLUMNS)]
    lines += ["| " + " | ".join(r[c] for c in COLUMNS) + " |" for r in rows]
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--baseline-dir", default=str(ROOT / "bench" / "baseline"))
    ap.add_argument("--gaits", default=str(ROOT / "gaits"))
    ap.add_argument("--out", default=str(ROOT / "bench"))
    args = ap.parse_args(argv)
    rows = table(Path(args.baseline_dir), Path(args.gaits))
    text = markdown(rows)
    print(text)
    out = Path(args.out)
    (out / "table1.md").write_text(
        "Table 1 (paper) beside the paper's method on our models (baseline) and our method; "
        "written by `python bench/table1.py`.\n\n" + text)
    with open(out / "table1.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=COLUMNS)
        w.writeheader()
        w.writerows(rows)
    print(f"wrote {out / 'table1.md'}, {out / 'table1.csv'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
