"""experiments/mujoco_sweep.py (bench/mujoco_sweep.py): the points MuJoCo can take, the resumable
run of the sweep, and its tables, on walks with a known outcome; one real point (slow)."""

import json

import pytest

from biped.experiments import mujoco_sweep as sweep


def test_a_point_below_twice_the_timestep_is_not_a_mujoco_setting_and_the_stops_follow_the_timestep():
    assert sweep.contact_options(0.002, 0.002) is None  # 2 ms < 2 x 2 ms
    c = sweep.contact_options(0.005, 0.002)
    assert c.solref == (0.005, 1.0) and c.timestep == 0.002 and c.stop_solref == (0.004, 1.0)
    d = sweep.contact_options(0.002, 0.0005)
    assert d.stop_solref == (sweep.STOP_TIMECONST, 1.0) and d.solref == (0.002, 1.0)
    pts = sweep.sweep_points((0.002, 0.02), (0.0005, 0.002))
    assert pts == [(0.002, 0.0005), (0.02, 0.0005), (0.02, 0.002)]
    with pytest.raises(ValueError, match="below 2 x timestep"):
        sweep.run_point("gaits/kneed.json", 0.002, 0.002, 1)


def _row(gait, tc, dt, steps, failure=""):
    return {"timeconst": tc, "timestep": dt, "stop_timeconst": max(0.002, 2 * dt), "gait": gait, "cell": "nominal",
            "seed": 0, "noise": 0.0, "steps": steps, "fell": steps < 20, "failure": failure,
            "cot": 0.1 if steps == 20 else None, "wall_s": 1.0, "plant": "mujoco"}


def test_the_sweep_is_written_as_it_walks_a_rerun_walks_only_the_rest_and_the_tables_say_where_it_stopped(tmp_path):
    from concurrent.futures import ThreadPoolExecutor

    calls = []

    def walk(gait, tc, dt, steps):
        calls.append((gait, tc, dt))
        return _row(gait, tc, dt, 20 if tc < 0.01 else 3, "" if tc < 0.01 else "slip:toe_left")

    gaits, tcs, dts = ["a.json"], (0.002, 0.02), (0.0005, 0.002)
    out = tmp_path / "mujoco_sweep.csv"
    with ThreadPoolExecutor(1) as pool:
        rows = sweep.run_sweep(pool, gaits, sweep.sweep_points(tcs, dts), out, steps=20, progress=None, walk=walk)
        assert len(calls) == 3 and len(rows) == 3
        calls.clear()
        again = sweep.run_sweep(pool, gaits, sweep.sweep_points(tcs, dts), out, steps=20, progress=None, walk=walk)
        assert calls == [] and set(again) == set(rows)
    back = sweep.read_rows(out)
    assert set(back) == set(rows)
    text = sweep.write_outputs(tmp_path, back, gaits, tcs, dts, 20)
    assert "| 0.5 ms | **20** (COT 0.1) | 3 slip:toe_left |" in text
    assert "| 2 ms | n/a | 3 slip:toe_left |" in text
    assert "| `a.json` | 1/3 |" in text
    doc = json.loads((tmp_path / "mujoco_sweep.json").read_text())
    assert doc["schema"] == "biped-mujoco-sweep/1" and len(doc["rows"]) == 3
    assert [(r["timestep"], r["timeconst"]) for r in doc["rows"]] == [(0.0005, 0.002), (0.0005, 0.02), (0.002, 0.02)]


def test_the_bench_refuses_bad_settings_in_one_line(capsys):
    from importlib import util

    with pytest.raises(SystemExit) as exc:
        spec = util.spec_from_file_location("mujoco_sweep_bench", "bench/mujoco_sweep.py")
        mod = util.module_from_spec(spec)
        spec.loader.exec_module(mod)
        mod.main(["--timesteps", "0,x"])
    assert exc.value.code == 2
    assert "--timesteps" in capsys.readouterr().err


@pytest.mark.slow
def test_one_point_walks_on_mujoco():
    """The default contact (2 ms, 0.5 ms) walks semi_compass's default gait 2 steps on MuJoCo."""
    r = sweep.run_point("gaits/semi_compass.json", 0.002, 0.0005, 2)
    assert r["steps"] == 2 and not r["fell"] and r["plant"] == "mujoco" and r["max_toe_slip"] < 5e-3
