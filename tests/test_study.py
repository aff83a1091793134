"""Design studies (biped study): grid parsing, wave ordering and warm starts, the result store's
resume, failed points kept; a local Dask cluster running the real task."""

from __future__ import annotations

import csv
import io
import json
import threading
from concurrent.futures import ThreadPoolExecutor

import pytest

from biped.experiments.study import (
    Grid,
    Point,
    ResultStore,
    StudySpec,
    choose_start,
    make_grid,
    ordered,
    parent,
    parse_range,
    run_on_dask,
    run_study,
    seed_box,
    seed_location,
    solve_point,
    wave,
)
from biped.robots.params import load_params

PARAMS = load_params()


# ---- grid ------------------------------------------------------------------------------------

def test_ranges_include_both_ends_and_a_single_value_is_one_point():
    assert parse_range("0.3:1.2:10", "speed") == pytest.approx([0.3 + 0.1 * i for i in range(10)])
    assert parse_range("0.6", "speed") == (0.6,)
    assert parse_range("2000:2000:1", "stiffness") == (2000.0,)


@pytest.mark.parametrize("text, msg", [
    ("1:2", "expected start:stop:count"), ("a:b:3", "expected start:stop:count"), ("0.5:0.7:x", "expected"),
    ("0.3:0.2:3", "start must be below stop"), ("0.3:0.3:2", "start must be below stop"),
    ("0:1:3", "finite and positive"), ("-1", "finite and positive"), ("nan", "finite and positive"),
    ("1:2:0", "count must be at least 1"), ("1:2:1", "a count of 1 needs start == stop"),
])
def test_bad_ranges_are_refused_naming_the_option(text, msg):
    with pytest.raises(ValueError, match=f"--speed: .*{msg}"):
        parse_range(text, "speed")


def test_stiffness_is_refused_for_a_mechanism_without_springs_and_defaults_to_the_robots():
    with pytest.raises(ValueError, match="--stiffness: kneed has no springs"):
        make_grid("kneed", False, "500:8000:12", "0.6", 2000.0)
    assert make_grid("kneed", False, None, "0.5:0.7:3", 2000.0).stiffness == (None,)
    g = make_grid("springy_shin", True, None, "0.6", 2000.0)
    assert g.stiffness == (2000.0,) and g.shape == (1, 1)
    assert make_grid("springy_shin", True, "500:8000:12", "0.3:1.2:10", 2000.0).shape == (12, 10)


def test_a_grid_stiffness_reaches_the_model_and_nothing_else_changes():
    from biped.dynamics.model import load_model
    from biped.robots.variants import variant

    p = variant(PARAMS, stiffness=750.0)
    assert [s.stiffness for s in load_model("springy_shin", p).springs] == [750.0, 750.0]
    assert p.springy_shin.stroke == PARAMS.springy_shin.stroke and p.thigh == PARAMS.thigh
    assert variant(PARAMS, stiffness=None) is PARAMS


def test_cli_refuses_stiffness_without_springs_with_exit_2(capsys, tmp_path):
    from biped.cli.main import main

    assert main(["study", "-m", "semi_compass", "--stiffness", "1000", "--out", str(tmp_path)]) == 2
    assert "semi_compass has no springs" in capsys.readouterr().err
    assert main(["study", "-m", "kneed", "--speed", "1:2", "--out", str(tmp_path)]) == 2
    assert main(["study", "-m", "kneed", "--nlp-option", "bogus=1", "--out", str(tmp_path)]) == 2
    assert main(["study", "-m", "kneed", "--stages", "min_cot", "--accept", "feasible=1e-8:1e-5",
                 "--out", str(tmp_path)]) == 2
    assert "not among the stages run" in capsys.readouterr().err
    assert main(["study", "-m", "kneed", "--stage-substeps", "min_cot", "--out", str(tmp_path)]) == 2
    assert "--stage-substeps: expected NAME=VALUE" in capsys.readouterr().err
    assert main(["study", "-m", "semi_compass", "--gait", "gaits/kneed.json", "--out", str(tmp_path)]) == 2
    assert "--gait gaits/kneed.json: not a start for semi_compass" in capsys.readouterr().err


def test_a_study_solves_the_seed_gaits_own_nlp_unless_told_otherwise():
    from biped.experiments.study_setup import nlp_options as _nlp_options
    from biped.experiments.study_setup import seed_options

    seed = {"options": {"speed": 0.6, "segments": 10, "substeps": 8, "friction_margin": 0.1, "not_a_field": 1}}
    assert seed_options(seed) == {"friction_margin": 0.1}
    assert seed_options(None) == {} and seed_options({"velocity": 0.6}) == {}
    assert _nlp_options(["friction_margin=0.02"], seed_options(seed)) == {"friction_margin": 0.02}
    with pytest.raises(ValueError, match="--nlp-option: expected NAME=VALUE"):
        _nlp_options(["speed=0.7"])


# ---- ordering and warm starts ----------------------------------------------------------------

def test_waves_start_beside_the_seed_and_every_parent_is_one_wave_earlier():
    g = Grid((500.0, 1000.0, 2000.0, 4000.0), (0.4, 0.5, 0.6, 0.7, 0.8))
    loc = seed_location(g, 2000.0, 0.55)
    assert loc == pytest.approx((2.0, 1.5))
    box = seed_box(loc)
    plan = ordered(g, loc)
    assert {p.index for p in plan[:2]} == {(2, 1), (2, 2)}  # the two bracketing the seed, wave 0
    assert [wave(p.index, box) for p in plan] == sorted(wave(p.index, box) for p in plan)
    for p in plan:
        par = parent(p.index, box)
        if wave(p.index, box) == 0:
            assert par is None
        else:
            assert wave(par, box) == wave(p.index, box) - 1
            assert sum(abs(a - b) for a, b in zip(par, p.index)) == 1  # a grid neighbour
    # a seed outside the grid is clamped: the wave-0 point is the nearest corner
    assert seed_box(seed_location(g, 9000.0, 2.0)) == ((3, 3), (4, 4))


def test_a_point_starts_from_its_parent_else_the_nearest_converged_else_cold():
    g = Grid((None,), (0.4, 0.5, 0.6, 0.7, 0.8))
    loc = (0.0, 2.0)
    box = seed_box(loc)
    p = g.point((0, 4))
    ok, bad = {"status": "converged"}, {"status": "failed"}
    assert choose_start(p, box, loc, {(0, 3): ok}, True) == ("point", (0, 3))
    # parent failed: the nearest converged one
    assert choose_start(p, box, loc, {(0, 3): bad, (0, 2): ok, (0, 1): ok}, True) == ("point", (0, 2))
    # nothing converged: the seed gait, or cold without one
    assert choose_start(p, box, loc, {(0, 3): bad, (0, 2): bad}, True) == ("seed", None)
    assert choose_start(p, box, loc, {(0, 3): bad, (0, 2): bad}, False) == ("cold", None)
    assert choose_start(g.point((0, 2)), box, loc, {}, True) == ("seed", None)


# ---- orchestration with a stand-in task -------------------------------------------------------

def fake_task(fail_speeds=(), calls=None):
    """A cheap stand-in of solve_point: 'COT' = (speed - 0.6)^2 + k / 1e5; the gait is a stub
    mapping that records which gait it was warm-started from."""
    lock = threading.Lock()

    def task(mechanism, params, speed, warm, options, checkpoint_dir):
        k = params["springy_shin"]["stiffness"]
        with lock:
            if calls is not None:
                calls.append((speed, None if warm is None else warm.get("made_at")))
        if any(abs(speed - s) < 1e-9 for s in fail_speeds):
            return {"status": "failed", "reason": "stand-in: did not converge", "wall_time": 0.0, "worker": "t",
                    "gait": None}
        return {"status": "converged", "reason": "", "cot": (speed - 0.6) ** 2 + k / 1e5, "error": 1e-9,
                "stride": 0.25, "period": 0.25 / speed, "peak_torque": 5.0, "wall_time": 0.0, "worker": "t",
                "gait": {"made_at": [k, speed], "velocity": speed}}

    return task


def _spec(grid, seed=True, options=None):
    gait = {"velocity": 0.6, "springs": [], "made_at": "seed"} if seed else None
    return StudySpec("springy_shin", PARAMS, grid, seed_gait=gait, seed_source="seed.json" if seed else "cold",
                     options=options or {"segments": 4})


def _csv(path):
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def test_a_study_warm_starts_each_point_from_its_parent_and_writes_every_row(tmp_path):
    g = Grid((1000.0, 2000.0), (0.5, 0.6, 0.7))
    calls, lines = [], []
    with ThreadPoolExecutor(2) as ex:
        rows = run_study(_spec(g), tmp_path, ex, task=fake_task(calls=calls), progress=lines.append)
    assert len(rows) == 6 and all(r["status"] == "converged" for r in rows.values())
    assert ("seed" in [w for _, w in calls]) and len(calls) == 6
    # each point's task saw its own stiffness (the stand-in's COT carries k / 1e5)
    assert rows["k1000_c0.6"]["cot"] == pytest.approx(0.01) and rows["k2000_c0.6"]["cot"] == pytest.approx(0.02)
    table = _csv(tmp_path / "study.csv")
    assert len(table) == 6 and {r["point"] for r in table} == {p.id for p in g.points()}
    by = {r["point"]: r for r in table}
    assert by["k2000_c0.6"]["start"] == "seed.json"
    assert by["k2000_c0.7"]["start"] == "k2000_c0.6" and by["k1000_c0.6"]["start"] == "k2000_c0.6"
    assert by["k1000_c0.7"]["start"] in ("k2000_c0.7", "k1000_c0.6")
    assert all((tmp_path / "gaits" / f"{p.id}.json").is_file() for p in g.points())
    done = [s for s in lines if s.startswith("[")]
    assert len(done) == 6 and done[-1].startswith("[6/6]") and "COT" in done[-1] and "wall" in done[-1]
    assert json.loads((tmp_path / "study.json").read_text())["points"][0]["point"] == "k1000_c0.5"


def test_failed_points_are_kept_and_their_children_start_from_the_nearest_converged(tmp_path):
    g = Grid((2000.0,), (0.4, 0.5, 0.6, 0.7))
    with ThreadPoolExecutor(1) as ex:
        rows = run_study(_spec(g), tmp_path, ex, task=fake_task(fail_speeds=(0.5,)), progress=None)
    by = {r["point"]: r for r in _csv(tmp_path / "study.csv")}
    assert len(by) == 4
    assert by["k2000_c0.5"]["status"] == "failed" and "did not converge" in by["k2000_c0.5"]["reason"]
    assert by["k2000_c0.5"]["cot"] == ""
    assert not (tmp_path / "gaits" / "k2000_c0.5.json").exists()
    assert by["k2000_c0.4"]["status"] == "converged" and by["k2000_c0.4"]["start"] == "k2000_c0.6"
    assert rows["k2000_c0.4"]["status"] == "converged"


def test_a_crash_keeps_finished_rows_and_a_rerun_skips_them(tmp_path):
    g = Grid((2000.0,), (0.4, 0.5, 0.6, 0.7, 0.8))

    def crash_after_two(line):
        if line.startswith("[2/"):
            raise KeyboardInterrupt

    with ThreadPoolExecutor(1) as ex, pytest.raises(KeyboardInterrupt):
        run_study(_spec(g), tmp_path, ex, task=fake_task(), progress=crash_after_two)
    table = _csv(tmp_path / "study.csv")
    assert len(table) == 5 and sum(r["status"] == "converged" for r in table) == 2
    assert sum(r["status"] == "pending" for r in table) == 3
    calls = []
    with ThreadPoolExecutor(1) as ex:
        rows = run_study(_spec(g), tmp_path, ex, task=fake_task(calls=calls), progress=None)
    assert len(calls) == 3 and len(rows) == 5
    assert all(r["status"] == "converged" for r in _csv(tmp_path / "study.csv"))
    # nothing left: a third run computes nothing; failed points are retried only on request
    calls.clear()
    with ThreadPoolExecutor(1) as ex:
        run_study(_spec(g), tmp_path, ex, task=fake_task(calls=calls), progress=None)
    assert calls == []


def test_a_folder_of_another_study_is_refused(tmp_path):
    g = Grid((2000.0,), (0.6,))
    with ThreadPoolExecutor(1) as ex:
        run_study(_spec(g), tmp_path, ex, task=fake_task(), progress=None)
        with pytest.raises(ValueError, match="holds a study with another options"):
            run_study(_spec(g, options={"segments": 6}), tmp_path, ex, task=fake_task(), progress=None)


def test_store_writes_are_atomic_and_records_round_trip(tmp_path):
    store = ResultStore(tmp_path)
    store.save({"point": "c0.6", "status": "converged"}, {"velocity": 0.6})
    assert store.load() == {"c0.6": {"point": "c0.6", "status": "converged"}}
    assert json.loads(store.gait_path("c0.6").read_text()) == {"velocity": 0.6}
    assert not list(tmp_path.rglob("*.tmp"))
    assert Point((0, 0), None, 0.55).id == "c0.55" and Point((0, 0), 500.0, 0.3).id == "k500_c0.3"


def test_plots_mark_failed_points_as_heat_maps_and_as_curves(tmp_path):
    from biped.viz.study_figures import write_study_figures

    for grid, name in ((Grid((1000.0, 2000.0), (0.5, 0.6, 0.7)), "study_heatmaps.png"),
                       (Grid((2000.0,), (0.5, 0.6, 0.7)), "study_speed_curves.png")):
        out = tmp_path / name
        with ThreadPoolExecutor(1) as ex:
            run_study(_spec(grid), out, ex, task=fake_task(fail_speeds=(0.7,)), progress=None)
        paths = write_study_figures(out / "study.json", out)
        assert [p.name for p in paths] == [name] and paths[0].stat().st_size > 10_000


# ---- the real task on a Dask local cluster -----------------------------------------------------

def test_a_dask_local_cluster_runs_the_real_task(tmp_path):
    """One worker process runs solve_point itself (the default task) on a tiny NLP: the
    semi_compass feasibility stage on 2 segments per phase, from the kinematic guess."""
    spec = StudySpec("semi_compass", PARAMS, Grid((None,), (0.6,)), options={
        "segments": 2, "stages": ["feasible"], "check": False})
    rows = run_on_dask(spec, tmp_path, workers=1, progress=None)
    row = rows["c0.6"]
    assert row["start"] == "cold" and row["worker"].startswith("tcp://")
    assert row["status"] == "converged", row["reason"]
    from biped.control.formats.gait import read_gait

    gait = read_gait(tmp_path / "gaits" / "c0.6.json")
    assert gait.velocity == pytest.approx(0.6, rel=1e-6) and row["cot"] == pytest.approx(gait.cot)
    assert 0 < row["peak_torque"] <= 10.0 + 1e-6


def test_a_point_runs_its_stages_with_at_least_the_studys_substeps():
    """``substeps`` raises every stage's RK4 substeps (as ``biped optimize --substeps``): the
    exported gait records the finer integrator it was solved with."""
    from biped.experiments.study import solve_point

    out = solve_point("semi_compass", PARAMS.as_dict(), 0.6, None, {"segments": 2, "stages": ["feasible"], "check": False,
                                                           "substeps": 5})
    assert out["status"] == "converged", out["reason"]
    assert out["gait"]["substeps"] == 5
    # a single stage's own substeps and acceptance point (as ``biped optimize --stage-substeps,
    # --accept``), recorded in the gait
    out = solve_point("semi_compass", PARAMS.as_dict(), 0.6, None,
                      {"segments": 2, "stages": ["feasible"], "check": False, "substeps": 5,
                       "stage_substeps": {"feasible": 2}, "accept": {"feasible": [1e-6, 1e-2]}})
    assert out["status"] == "converged", out["reason"]
    assert out["gait"]["stage_settings"] == [{"name": "feasible", "substeps": 2, "accept": [1e-6, 1e-2]}]
    assert any("acceptance point" in line for line in out["log"])


def _instant_task(mechanism, params, speed, warm, options, checkpoint_dir):
    return {"status": "converged", "cot": speed, "error": 0.0, "wall_time": 0.0, "worker": "w", "gait": {"v": speed}}


def test_an_existing_cluster_is_used_by_its_scheduler_address(tmp_path):
    from distributed import LocalCluster

    spec = StudySpec("kneed", PARAMS, Grid((None,), (0.5, 0.6)), options={"segments": 4})
    with LocalCluster(n_workers=1, processes=False, dashboard_address=":0") as cluster:
        with pytest.raises(ValueError, match="--workers sizes the local cluster"):
            run_on_dask(spec, tmp_path, scheduler=cluster.scheduler_address, workers=2, progress=None)
        lines = []
        rows = run_on_dask(spec, tmp_path, scheduler=cluster.scheduler_address, progress=lines.append,
                           task=_instant_task)
    assert sorted(rows) == ["c0.5", "c0.6"] and "1 workers" in lines[0]


@pytest.mark.slow
def test_a_tiny_real_study_on_two_dask_workers_converges_and_resumes(tmp_path):
    """kneed at 0.55 and 0.65 m/s, both warm-started from gaits/kneed.json (0.6 m/s, wave 0),
    6 segments per phase, on a local cluster of 2 workers."""
    seed = json.loads(open("gaits/kneed.json").read())
    spec = StudySpec("kneed", PARAMS, Grid((None,), (0.55, 0.65)), seed_gait=seed, seed_source="gaits/kneed.json",
                     options={"segments": 6})
    lines = []
    rows = run_on_dask(spec, tmp_path, workers=2, progress=lines.append)
    assert {r["status"] for r in rows.values()} == {"converged"}, [r["reason"] for r in rows.values()]
    for r in rows.values():
        assert r["start"] == "gaits/kneed.json" and r["error"] < 1e-6 and r["cot"] > 0
    assert len({r["worker"] for r in rows.values()}) == 2  # the two points ran side by side
    from biped.control.formats.gait import read_gait

    for pid, r in rows.items():
        assert read_gait(tmp_path / "gaits" / f"{pid}.json").velocity == pytest.approx(r["speed"], rel=1e-6)
    # a rerun finds both finished and computes nothing
    def never(*a):
        raise AssertionError("a finished point was recomputed")

    again = run_on_dask(spec, tmp_path, workers=1, progress=None, task=never)
    assert again == rows


def test_solve_point_reports_a_bad_warm_start_as_a_failed_point():
    res = solve_point("semi_compass", PARAMS.as_dict(), 0.6, {"schema": "nonsense"}, {"segments": 2})
    assert res["status"] == "failed" and "GaitFileError" in res["reason"] and res["gait"] is None


def test_a_study_seeded_with_a_co_optimized_gait_keeps_its_stiffness_axis():
    """A seed whose options co-optimized the stiffness does not make every grid point optimize it
    (the stiffness is the study's axis), and --nlp-option cannot turn it on either."""
    from biped.experiments.study_setup import nlp_options as _nlp_options
    from biped.experiments.study_setup import seed_options

    seed = {"options": {"stiffness_bounds": [500.0, 8000.0], "friction_margin": 0.1}}
    assert seed_options(seed) == {"friction_margin": 0.1}
    with pytest.raises(ValueError, match="--nlp-option: expected NAME=VALUE"):
        _nlp_options(["stiffness_bounds=500"])


def test_a_study_says_what_is_running_while_no_point_finishes(tmp_path, monkeypatch):
    """A heartbeat line while the points run (every HEARTBEAT s), and the progress meter reads it."""
    import time

    import biped.experiments.study as study
    from biped.experiments.progress import Progress

    monkeypatch.setattr(study, "HEARTBEAT", 0.05)
    inner = fake_task()

    def slow(*args):
        time.sleep(0.3)
        return inner(*args)

    g = Grid((2000.0,), (0.6,))
    lines = []
    meter = Progress("study", unit="points", on=True, interval=0.0, stream=io.StringIO())
    with ThreadPoolExecutor(1) as ex:
        run_study(_spec(g), tmp_path, ex, task=slow, progress=meter.watch(lines.append))
    beats = [s for s in lines if s.strip().startswith("running: k2000_c0.6; 0/1 finished")]
    assert len(beats) >= 1, lines  # ~5 at 0.05 s beats over a 0.3 s point (fewer on a loaded machine)
    assert any("0/1 points" in s for s in meter.printed)
