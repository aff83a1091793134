"""experiments/robustness.py (bench/robustness.py's tables): the cell labels and the per-gait summary on
walks with a known outcome; the resumable run of the cells."""

import numpy as np
import pytest

from biped.experiments import robustness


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


def test_the_summary_counts_cells_walked_every_time_and_takes_medians_of_the_nominal_walks_that_walked():
    gaits = [("a", "a.json"), ("b", "b.json")]
    text = robustness.summary_table(_results(), gaits, ["nominal", "mass x0.9"], 3, 20, {"a.json": 0.1})
    rows = [line.split(" | ") for line in text.splitlines()[2:]]
    a, b = rows
    # a: nominal 3/3, median COT 0.11, median power 1.2, largest ratio 0.75; x0.9 walked 2 of 3
    assert a[1:] == ["0.1", "3/3", "0.11", "1.200", "0.750", "1/2", "5/6 |"]
    # b: the failed nominal walk is left out of the medians and the ratio; no gait COT given
    assert b[1:] == ["–", "2/3", "0.06", "1.060", "0.900", "1/2", "5/6 |"]


def test_a_table_without_a_nominal_row_has_no_nominal_columns():
    results = {k: v for k, v in _results().items() if k[1] != "nominal"}
    lines = robustness.summary_table(results, [("a", "a.json")], ["mass x0.9"], 3, 20).splitlines()
    assert lines[0] == "| gait | gait COT | cells walked every time | walks walked |"
    assert lines[2].split(" | ")[1:] == ["–", "0/1", "2/3 |"]


def test_the_cell_label_gives_walked_repeats_median_cot_and_failures():
    runs = [_results()[("a.json", "mass x0.9", s)] for s in range(3)]
    assert robustness.label(runs, 20) == "2/3 (COT 0.2); 3 slip:toe_left"
    assert robustness.label(runs[:1], 20) == "**20** (COT 0.2)"


def test_the_figure_grid_holds_each_cells_fraction_walked_and_its_most_common_failure():
    frac, labels = robustness.figure_grid(_results(), [("a", "a.json"), ("b", "b.json"), ("c", "c.json")],
                                     ["nominal", "mass x0.9"], 3, 20)
    assert frac[:, :2].tolist() == [[1.0, 2 / 3], [2 / 3, 1.0]]
    assert np.isnan(frac[:, 2]).all()  # a gait without walks: not run
    assert labels[0][:2] == ["3/3", "2/3\nscuff"] and labels[1][:2] == ["2/3\nslip", "3/3"]


def test_failure_kinds_drop_the_toe_and_the_impact_prefix():
    assert [robustness.failure_kind(n) for n in ("slip:toe_left", "impact:touch_down", "impact:land:toe_right",
                                              "push_slip", "joint_limit:shin_right:upper")] == [
        "slip", "touch_down", "land", "push_slip", "joint_limit"]


def test_the_cells_are_written_as_each_walk_returns_and_a_rerun_walks_only_the_rest(tmp_path):
    """On a thread pool with a fake walk: robustness.csv holds every walk in the order cells, gaits,
    seeds, its columns the walk's row; cut to its first walks (an interrupted run) the rerun walks
    only the others and writes the same file, which --render reads back as the run's table; other
    gains are refused, fresh starts over."""
    import csv
    from concurrent.futures import ThreadPoolExecutor

    calls = []

    def walk(path, cell, steps, seed, noise, gains):
        calls.append((path, cell, seed))
        n = steps if cell == "nominal" or seed else 3
        return _walk(path, cell, seed, n, 0.1 if n == steps else None, 1.1, 0.5, "" if n == steps else "slip") | {
            "noise": noise, "hops": 0, "max_held_pull": 0.0, "wall_s": 2.0}

    gaits, cells, out = ["a.json", "b.json"], ["nominal", "mass x0.9"], tmp_path / "robustness.csv"
    kw = dict(steps=20, repeats=2, noise=1e-5, progress=None, walk=walk)
    with ThreadPoolExecutor(2) as pool:
        results = robustness.run_cells(pool, gaits, cells, out, **kw)
    full = out.read_text()
    rows = list(csv.DictReader(full.splitlines()))
    assert list(rows[0]) == robustness.WALK_FIELDS
    assert [(r["cell"], r["gait"], int(r["seed"])) for r in rows] == [
        (c, g, s) for c in cells for g in gaits for s in range(2)]
    back, cols, back_cells, repeats = robustness.read_results(out, names={"a": "a.json", "b": "b.json"})
    assert (cols, back_cells, repeats) == ([("a", "a.json"), ("b", "b.json")], cells, 2)
    assert robustness.table(back, cols, cells, 2, 20) == robustness.table(results, cols, cells, 2, 20)

    out.write_text("".join(full.splitlines(keepends=True)[:3]))  # the header and two walks
    calls.clear()
    with ThreadPoolExecutor(2) as pool:
        robustness.run_cells(pool, gaits, cells, out, **kw)
        assert len(calls) == 6 and out.read_text() == full
        with pytest.raises(ValueError, match="another gains"):
            robustness.run_cells(pool, gaits, cells, out, **kw, gains=["kp_base=10"])
        calls.clear()
        robustness.run_cells(pool, gaits, cells, out, **kw, fresh=True)
        assert len(calls) == 8


def test_the_dask_executor_checks_its_settings_first_and_starts_no_cluster_until_a_walk_is_submitted():
    from biped.experiments.bench_runs import dask_executor

    with pytest.raises(ValueError, match="--workers sizes the local cluster"):
        with dask_executor("tcp://127.0.0.1:1", workers=2, progress=None):
            pass
    with pytest.raises(ValueError, match="at least 1"):
        with dask_executor(workers=0, progress=None):
            pass
    lines = []
    with dask_executor("tcp://127.0.0.1:1", progress=lines.append):  # nothing submitted: never connects
        pass
    assert lines == []


def test_a_mujoco_run_passes_its_plant_to_every_walk_records_it_and_refuses_a_rigid_rerun(tmp_path):
    """--plant mujoco: each walk is asked for plant="mujoco", robustness.run.json records the plant
    (a rigid rerun into the same file is refused, not mixed), and a table of a partial run says
    "not run" for the cells it lacks."""
    from concurrent.futures import ThreadPoolExecutor

    plants = []

    def walk(path, cell, steps, seed, noise, gains, plant="rigid"):
        plants.append(plant)
        return _walk(path, cell, seed, steps, 0.1, 1.0, 0.5) | {"noise": noise, "hops": 0, "max_held_pull": 0.0,
                                                               "wall_s": 1.0, "plant": plant}

    out = tmp_path / "robustness.csv"
    with ThreadPoolExecutor(1) as pool:
        results = robustness.run_cells(pool, ["a.json"], ["nominal"], out, steps=20, progress=None, walk=walk,
                                       plant="mujoco")
        assert plants == ["mujoco"]
        with pytest.raises(ValueError, match="another plant"):
            robustness.run_cells(pool, ["a.json"], ["nominal"], out, steps=20, progress=None, walk=walk)
    text = robustness.table(results, [("a", "a.json")], ["nominal", "mass x0.9"], 1, 20)
    assert "| nominal | **20** (COT 0.1) |" in text and "| mass x0.9 | not run |" in text
    row = robustness.summary_table(results, [("a", "a.json")], ["nominal", "mass x0.9"], 1, 20).split("\n")[2]
    assert row.split("|")[-3].strip() == "1/2"  # the cell not run is not a walked one


def test_the_side_by_side_table_puts_each_plants_walk_in_its_columns(tmp_path):
    """experiments/plant_comparison.py on two small CSVs: the nominal row has the rigid walk's figures
    and MuJoCo's (toe slip in mm, saturation in %), a cell reads rigid / MuJoCo, a walk missing from
    one CSV reads "not run", a figure a CSV did not record reads "–"."""
    import csv

    from biped.experiments import plant_comparison

    path = robustness.GAITS["kneed"]

    def write(name, rows):
        f = tmp_path / name
        with open(f, "w", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=robustness.WALK_FIELDS, extrasaction="ignore")
            w.writeheader()
            for r in rows:
                w.writerow(r)
        return f

    base = {"seed": 0, "noise": 0.0, "power_ratio": 1.0, "hops": 0, "max_held_pull": 0.0, "wall_s": 1.0}
    rigid = write("rigid.csv", [base | {"gait": path, "cell": "nominal", "steps": 20, "fell": False, "failure": "",
                                        "cot": 0.09, "max_friction_ratio": 0.7},
                                base | {"gait": path, "cell": "mass x0.9", "steps": 0, "fell": True,
                                        "failure": "slip:toe_right", "cot": ""}])
    mujoco = write("mujoco.csv", [base | {"gait": path, "cell": "nominal", "steps": 20, "fell": False, "failure": "",
                                          "cot": 0.1, "max_friction_ratio": 0.8, "speed": 0.6,
                                          "max_toe_slip": 0.00207, "torque_saturation": 0.037, "plant": "mujoco"}])
    text = plant_comparison.compare(rigid, mujoco, tmp_path / "side.md", ["nominal", "mass x0.9"])
    row = next(ln for ln in text.splitlines() if ln.startswith("| kneed (`"))
    assert row.split(" | ")[1:] == ["**20**", "–", "0.09", "0.700", "–", "**20**", "0.6", "0.1", "0.800", "2.07",
                                    "3.7 |"]
    assert "| mass x0.9 | 0 slip:toe_right / not run |" in text
    assert (tmp_path / "side.md").read_text() == text + "\n"
