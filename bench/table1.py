"""Table 1 of the paper side by side with the baseline (the paper's method) and our method.

    python bench/table1.py [--baseline-dir bench/baseline] [--gaits gaits] [--out bench]

Per mechanism: the paper's COT and error (its Table 1), the baseline's figures from
``<baseline-dir>/<mechanism>_progress.json`` (its best point re-simulated at full accuracy; the
baseline is run with ``biped baseline`` when the file is missing), and ours from
``<gaits>/<mechanism>.json`` (fields cot, error, velocity, stride, period and the phase
durations; "not yet" when the file is missing). Printed, and written as ``<out>/table1.md`` and
``<out>/table1.csv``. The rows are built by :mod:`biped.experiments.table1` (shared with ``biped report``).
"""

from __future__ import annotations

import argparse
import csv
import sys
from pathlib import Path

from biped.control.formats.jsonio import atomic_text, write_text_atomic  # noqa: E402
from biped.experiments.table1 import COLUMNS, markdown, table

ROOT = Path(__file__).resolve().parents[1]


def _run_baseline(mech: str, directory: Path) -> None:
    from biped.cli.main import main

    print(f"{directory / (mech + '_progress.json')} is missing: running biped baseline -m {mech} ...", flush=True)
    main(["baseline", "-m", mech, "--out", str(directory)])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--baseline-dir", default=str(ROOT / "bench" / "baseline"))
    ap.add_argument("--gaits", default=str(ROOT / "gaits"))
    ap.add_argument("--out", default=str(ROOT / "bench"))
    args = ap.parse_args(argv)
    rows = table(Path(args.baseline_dir), Path(args.gaits), run_missing=_run_baseline)
    text = markdown(rows)
    print(text)
    out = Path(args.out)
    write_text_atomic(out / "table1.md",
        "Table 1 (paper) beside the paper's method on our models (baseline) and our method; "
        "written by `python bench/table1.py`.\n\n" + text)
    with atomic_text(out / "table1.csv") as f:
        w = csv.DictWriter(f, fieldnames=COLUMNS)
        w.writeheader()
        w.writerows(rows)
    print(f"wrote {out / 'table1.md'}, {out / 'table1.csv'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
