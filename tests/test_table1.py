"""Table 1's cells: numbers where numbers belong, the status in its own column."""

from __future__ import annotations

import json

from biped.experiments.table1 import COLUMNS, NOT_YET, STATUS_COLUMNS, baseline_row, ours_row, table


def _numeric_or_empty(row):
    for c in COLUMNS:
        if c in STATUS_COLUMNS or not row.get(c):
            continue
        float(row[c])  # raises for text in a numeric column


def test_numeric_columns_hold_numbers_or_nothing(tmp_path):
    (tmp_path / "kneed_progress.json").write_text(json.dumps({"runs": [{}, {}, {}], "wall_time": 12.3, "final": None}))
    (tmp_path / "semi_compass_progress.json").write_text(json.dumps(
        {"runs": [{}, {}], "wall_time": 5.0, "final": {"cot": 0.95034, "error": 3.1141, "speed": 0.6812}}))
    failed, done, missing = (baseline_row(m, tmp_path) for m in ("kneed", "semi_compass", "springy_shin"))
    assert failed["baseline status"] == "no completed step" and failed["baseline COT"] == "" and failed["baseline runs"] == "2"
    assert done["baseline status"] == "completes a step" and done["baseline COT"] == "0.9503"
    assert done["baseline error"] == "3.11e+00" and done["baseline speed m/s"] == "0.681"
    assert missing["baseline status"] == NOT_YET and missing["baseline COT"] == ""
    assert ours_row("kneed", tmp_path)["ours open-loop replay"] == NOT_YET and ours_row("kneed", tmp_path)["ours COT"] == ""
    rows = table(tmp_path, gaits=tmp_path)
    for r in rows:
        _numeric_or_empty(r)
