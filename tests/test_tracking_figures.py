"""biped.viz.tracking_figures: the figures of a tracked walk (biped-track/1), their validation, the CLI.

The record is a real one: one step of the committed kneed gait walked by ``run_tracking`` (about
1-2 s). The per-joint figure needs ``ticks.q`` / ``ticks.q_ref``, which ``biped track`` does not
record yet; it is tested on that record with the two fields added.
"""

from __future__ import annotations

import copy
import json
from pathlib import Path

import matplotlib.image as mpimg
import numpy as np
import pytest

from biped.viz.tracking_figures import (
    TICK_MEDIAN_TARGET_US,
    TICK_P99_TARGET_US,
    TrackRecordError,
    draw_compute_histogram,
    is_track_file,
    joint_tracking,
    load_track,
    missing_figures,
    track_from_dict,
    write_all,
)

GAIT = Path(__file__).resolve().parents[1] / "gaits" / "kneed.json"


@pytest.fixture(scope="module")
def record() -> dict:
    from biped.control.formats.gait import read_gait
    from biped.control.track.loop import TrackOptions, run_tracking

    return run_tracking(read_gait(GAIT), TrackOptions(steps=1))


@pytest.fixture(scope="module")
def record_file(record, tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("track") / "kneed_track.json"
    path.write_text(json.dumps(record))
    return path


def without_joints(record: dict) -> dict:
    """The record as older `biped track` versions wrote it: no per-tick q / q_ref."""
    rec = copy.deepcopy(record)
    rec["ticks"].pop("q", None)
    rec["ticks"].pop("q_ref", None)
    return rec


def with_joints(record: dict) -> dict:
    """The record plus per-tick q and q_ref (smooth made-up curves; q = q_ref + a small offset)."""
    rec = copy.deepcopy(record)
    t = np.asarray(rec["ticks"]["t"])
    nq = len(rec["joints"])
    q_ref = np.sin(np.outer(t, np.arange(1, nq + 1)))
    rec["ticks"]["q_ref"] = q_ref.tolist()
    rec["ticks"]["q"] = (q_ref + 0.01).tolist()
    return rec


def decodable_png(path: Path, min_px: int = 200) -> np.ndarray:
    assert path.is_file() and path.stat().st_size > 1000
    img = mpimg.imread(path)
    assert img.ndim == 3 and min(img.shape[:2]) >= min_px
    assert float(np.ptp(img[..., :3])) > 0.1  # not a blank canvas
    return img


def test_record_loads_with_its_arrays(record, record_file):
    r = load_track(record_file)
    n = len(record["ticks"]["t"])
    assert len(r) == n and r.forces.shape == (n, 2, 2) and r.tick_us.shape == (n,)
    assert r.friction == record["summary"]["friction"] and r.q.shape == (n, len(r.joints))
    # the recorded joint error is the largest motor-joint |q - q_ref| of each tick
    motors = [r.joints.index(m) for m in record["motors"]]
    np.testing.assert_allclose(np.abs(r.q - r.q_ref)[:, motors].max(axis=1), r.err_joint, atol=1e-12)
    assert [e[1] for e in r.events][:2] == ["touch_down", "take_off"]
    assert any(r.contact()["toe_left"]) and is_track_file(record_file)
    assert not is_track_file(GAIT)  # a gait file is not a tracking record


def test_write_all_draws_what_the_record_holds(record, record_file, tmp_path):
    paths = write_all(record_file, tmp_path)
    assert [p.name for p in paths] == ["kneed_track_joints.png", "kneed_track_actuation.png", "kneed_track_power.png",
                                       "kneed_track_errors.png", "kneed_track_ground_forces.png",
                                       "kneed_track_compute.png"]
    for p in paths:
        decodable_png(p)
    old = track_from_dict(without_joints(record))
    assert [p.name for p in write_all(old, tmp_path / "old")][0] == "kneed_track_errors.png"
    assert "ticks.q" in missing_figures(old)["track_joints"]
    # a record without the motor torques has no torque / rate / power figure, and says so
    no_tau = copy.deepcopy(record)
    no_tau["ticks"].pop("tau")
    assert set(missing_figures(no_tau)) == {"track_actuation", "track_power"}


def test_actuation_against_the_limits_and_the_cot_of_each_step(record, record_file):
    from biped.viz.tracking_figures import actuation

    a = actuation(record_file)
    n = len(record["ticks"]["t"])
    assert a.tau.shape == a.rate.shape == (n, len(record["motors"]))
    assert a.torque_limit == 10.0 and a.velocity_limit == 20.0
    assert np.all(np.abs(a.tau) <= a.torque_limit + 1e-9)
    steps = a.step_cot()
    assert steps and all(np.isfinite(c) and c > 0 for *_, c in steps)
    # the steps' work adds up to the walk's COT (the same Eq. 12 on the whole walk)
    work = sum(w for _, w, _, _ in steps)
    dist = sum(d for _, _, d, _ in steps)
    s = record["summary"]
    assert work / (a.mass * a.gravity * dist) == pytest.approx(s["cot"], rel=0.1)


def test_joint_figure_with_per_joint_positions(record, tmp_path):
    rec = with_joints(record)
    r = track_from_dict(rec)
    assert r.q.shape == (len(r), len(r.joints)) and not missing_figures(rec)
    names = [p.name for p in write_all(rec, tmp_path)]
    assert names[0] == "kneed_track_joints.png"
    decodable_png(tmp_path / names[0])
    with pytest.raises(TrackRecordError, match="ticks.q"):
        joint_tracking(without_joints(record), tmp_path / "x.png")


def test_compute_histogram_marks_the_targets():
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots()
    draw_compute_histogram(ax, {"tick": np.array([90.0, 100.0, 120.0, 400.0]), "QP": np.array([20.0, 30.0])})
    xs = sorted(float(line.get_xdata()[0]) for line in ax.lines)
    assert xs == [TICK_MEDIAN_TARGET_US, TICK_P99_TARGET_US] == [100.0, 300.0]
    labels = [t.get_text() for t in ax.legend().get_texts()]
    assert any("tick: median 110 \u00b5s" in s and "max 400 \u00b5s" in s and "n = 4" in s for s in labels)
    plt.close(fig)


@pytest.mark.parametrize("edit, field", [
    (lambda r: r["ticks"]["tick_us"].pop(), r"ticks\.tick_us: expected \d+ entries"),
    (lambda r: r["summary"].pop("friction"), r"summary\.friction: required field is missing"),
    (lambda r: r["ticks"]["forces"].__setitem__(3, [[1.0, 2.0]]), r"ticks\.forces\[3\]: expected 2 x 2 numbers"),
    (lambda r: r["ticks"]["err_joint"].__setitem__(5, "x"), r"ticks\.err_joint\[5\]"),
    (lambda r: r.__setitem__("schema", "biped-sim/1"), r"schema: expected 'biped-track/1'"),
    (lambda r: r["ticks"].__setitem__("q", r["ticks"]["q_ref"]) or r["ticks"].pop("q_ref"), r"ticks\.q_ref: required"),
    (lambda r: r["events"][0].pop("t"), r"events\[0\]\.t: required field is missing"),
])
def test_bad_record_names_the_field(record, edit, field):
    rec = with_joints(record)
    edit(rec)
    with pytest.raises(TrackRecordError, match=field):
        track_from_dict(rec, source="run.json")


def test_cli_figures_of_a_tracking_record(record_file, tmp_path, capsys):
    from biped.cli.main import main

    assert main(["figures", "--run", str(record_file), "--out", str(tmp_path / "figs")]) == 0
    out = capsys.readouterr().out.splitlines()
    assert sum(line.endswith(".png") and Path(line).is_file() for line in out) == 6
    old = tmp_path / "old.json"
    old.write_text(json.dumps(without_joints(json.loads(record_file.read_text()))))
    assert main(["figures", "--run", str(old), "--out", str(tmp_path / "figs_old")]) == 0
    assert any(line.startswith("not written: kneed_track_joints.png") for line in capsys.readouterr().out.splitlines())
    bad = json.loads(record_file.read_text())
    bad["ticks"]["qp_solve_us"] = bad["ticks"]["qp_solve_us"][:-2]
    (tmp_path / "bad.json").write_text(json.dumps(bad))
    assert main(["figures", "--run", str(tmp_path / "bad.json"), "--out", str(tmp_path)]) == 2
    assert "bad.json: ticks.qp_solve_us: expected" in capsys.readouterr().err


def test_a_tracked_walk_is_a_motion_to_show(record):
    from biped.viz.trajectory import TrajectoryError, motion_from_dict

    m = motion_from_dict(record, source="run.json")
    assert m.mechanism == "kneed" and len(m) == len(record["ticks"]["t"])
    np.testing.assert_array_equal(m.q, np.asarray(record["ticks"]["q"]))
    f = np.asarray(record["ticks"]["forces"])
    np.testing.assert_array_equal(m.forces["toe_left"], f[:, record["toes"].index("toe_left")])
    with pytest.raises(TrajectoryError, match="ticks.q"):
        motion_from_dict(without_joints(record), source="run.json")


def test_show_takes_a_gait_by_its_own_flag():
    from biped.cli.main import build_parser

    args = build_parser().parse_args(["show", "--gait", "gaits/kneed.json", "--html", "x.html"])
    assert args.run == "gaits/kneed.json"
