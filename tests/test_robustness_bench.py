"""bench/robustness.py: the cell labels and the per-gait summary on walks with a known outcome."""

import numpy as np
import pytest
from bench_module import bench_module


@pytest.fixture(scope="module")
def bench():
    with bench_module("robustness", "robustness_bench") as mod:
        yield mod


def _walk(path, cell, seed, steps, cot=None, power=None, friction=None, failure=""):
    return {"gait": path, "cell": cell, "seed": seed, "steps": steps, "fell": steps < 20, "failure": failure,
            "cot": cot, "power_ratio": power, "max_friction_ratio": friction}


def _results():
    walks = [
        _walk("a.json", "nominal", 0, 20, 0.10, 1.10, 0.70),
        _walk("a.json", "nominal", 1, 20, 0.12, 1.30, 0.75),
        _walk("a.json", "nominal", 2, 20, 0.11, 1.20, 0.72),
        _walk("a.json", "mass x0.9", 0, 20, 0.2, 1.5, 0.7),
        _walk("a.json", "mass x0.9", 1, 3, failure="slip:toe_left"),
        _walk("a.json", "mass x0.9", 2, 20, 0.2, 1.5, 0.7),
        _walk("b.json", "nominal", 0, 4, failure="scuff:toe_right"),
        _walk("b.json", "nominal", 1, 20, 0.05, 1.05, 0.6),
        _walk("b.json", "nominal", 2, 20, 0.07, 1.07, 0.9),
        _walk("b.json", "mass x0.9", 0, 20, 0.3, 1.1, 0.5),
        _walk("b.json", "mass x0.9", 1, 20, 0.3, 1.1, 0.5),
        _walk("b.json", "mass x0.9", 2, 20, 0.3, 1.1, 0.5),
    ]
    return {(w["gait"], w["cell"], w["seed"]): w for w in walks}


def test_the_summary_counts_cells_walked_every_time_and_takes_medians_of_the_nominal_walks_that_walked(bench):
    gaits = [("a", "a.json"), ("b", "b.json")]
    text = bench.summary_table(_results(), gaits, ["nominal", "mass x0.9"], 3, 20, {"a.json": 0.1})
    rows = [line.split(" | ") for line in text.splitlines()[2:]]
    a, b = rows
    # a: nominal 3/3, median COT 0.11, median power 1.2, largest ratio 0.75; x0.9 walked 2 of 3
    assert a[1:] == ["0.1", "3/3", "0.11", "1.200", "0.750", "1/2", "5/6 |"]
    # b: the failed nominal walk is left out of the medians and the ratio; no gait COT given
    assert b[1:] == ["–", "2/3", "0.06", "1.060", "0.900", "1/2", "5/6 |"]


def test_a_table_without_a_nominal_row_has_no_nominal_columns(bench):
    results = {k: v for k, v in _results().items() if k[1] != "nominal"}
    lines = bench.summary_table(results, [("a", "a.json")], ["mass x0.9"], 3, 20).splitlines()
    assert lines[0] == "| gait | gait COT | cells walked every time | walks walked |"
    assert lines[2].split(" | ")[1:] == ["–", "0/1", "2/3 |"]


def test_the_cell_label_gives_walked_repeats_median_cot_and_failures(bench):
    runs = [_results()[("a.json", "mass x0.9", s)] for s in range(3)]
    assert bench.label(runs, 20) == "2/3 (COT 0.2); 3 slip:toe_left"
    assert bench.label(runs[:1], 20) == "**20** (COT 0.2)"


def test_the_figure_grid_holds_each_cells_fraction_walked_and_its_most_common_failure(bench):
    frac, labels = bench.figure_grid(_results(), [("a", "a.json"), ("b", "b.json"), ("c", "c.json")],
                                     ["nominal", "mass x0.9"], 3, 20)
    assert frac[:, :2].tolist() == [[1.0, 2 / 3], [2 / 3, 1.0]]
    assert np.isnan(frac[:, 2]).all()  # a gait without walks: not run
    assert labels[0][:2] == ["3/3", "2/3\nscuff"] and labels[1][:2] == ["2/3\nslip", "3/3"]


def test_failure_kinds_drop_the_toe_and_the_impact_prefix(bench):
    assert [bench.failure_kind(n) for n in ("slip:toe_left", "impact:touch_down", "impact:land:toe_right",
                                              "push_slip", "joint_limit:shin_right:upper")] == [
        "slip", "touch_down", "land", "push_slip", "joint_limit"]
