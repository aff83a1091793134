"""biped.viz: loading and resampling motions, the meshcat scene and its exports, figures, CLI.

No network: the meshcat server runs on 127.0.0.1 and the HTML is checked to load nothing from
outside; the browser test renders with the local headless Chromium (skipped without it).
"""

from __future__ import annotations

import argparse
import base64
import copy
import json
import re

import numpy as np
import pytest

from biped.control.formats.sim_record import write_sim_record
from biped.dynamics.model import load_model
from biped.viz.trajectory import (
    GAIT_SCHEMA,
    Motion,
    TrajectoryError,
    frame_times,
    load_motion,
    motion_from_dict,
    resample,
    still,
)

MECH = "springy_shin"


# ---------------------------------------------------------------- fixtures
@pytest.fixture(scope="module")
def bm():
    return load_model(MECH)


@pytest.fixture(scope="module")
def sim(bm):
    """The springy_shin demonstration step, simulated (1-2 s)."""
    from biped.control.open_loop.keyframe_pd import KeyframePD, load_demo_step
    from biped.dynamics.replay import simulate

    ctrl = KeyframePD(bm, load_demo_step(bm))
    return simulate(bm, *ctrl.initial_state(), ctrl, steps=1)


@pytest.fixture(scope="module")
def record(sim, tmp_path_factory):
    """A real run record (biped-sim/1) of that step."""
    return write_sim_record(sim, tmp_path_factory.mktemp("run") / "run.json")


@pytest.fixture(scope="module")
def scene(bm):
    """One meshcat scene (its own server subprocess on 127.0.0.1) for the module; closed after."""
    from biped.viz.meshcat_view import RobotScene

    with RobotScene(bm, timeout=30.0) as sc:
        yield sc
    assert sc.vis.window.server_proc.poll() is not None  # the server is gone


def synthetic(nq=8, joints=None) -> dict:
    """A two-segment biped-sim/1 record, q linear in t, with an event at t = 0.1 s (v jumps)."""
    joints = joints or load_model(MECH).joint_names
    nq = len(joints)
    t1 = [0.0, 0.05, 0.1]
    t2 = [0.1, 0.2]

    def q_of(t):
        return [0.1 * k + (k + 1) * t for k in range(nq)]

    return {
        "schema": "biped-sim/1", "mechanism": MECH, "joints": list(joints), "motors": ["hip_left"],
        "segments": [
            {"step": 0, "phase": "single_support", "contacts": ["toe_left"], "locked": [],
             "rows": ["toe_left.x", "toe_left.z"], "t": t1, "q": [q_of(t) for t in t1],
             "v": [[1.0] * nq for _ in t1], "tau": [[0.5] * nq for _ in t1],
             "forces": [[1.0, 40.0], [2.0, 40.0], [3.0, 40.0]]},
            {"step": 0, "phase": "double_support", "contacts": ["toe_left", "toe_right"], "locked": ["shin_right"],
             "rows": ["toe_left.x", "toe_left.z", "toe_right.x", "toe_right.z", "shin_right"], "t": t2,
             "q": [q_of(t) for t in t2], "v": [[-1.0] * nq for _ in t2], "tau": [[0.0] * nq for _ in t2],
             "forces": [[0.0, 20.0, -1.0, 20.0, 5.0], [0.0, 10.0, -2.0, 30.0, 5.0]]},
        ],
    }


# ---------------------------------------------------------------- trajectory
def test_run_record_loads_with_its_forces_and_phases(record, bm):
    rec = json.loads(record.read_text())
    m = load_motion(record)
    assert m.mechanism == MECH and m.joints == bm.joint_names
    assert len(m) == sum(len(s["t"]) for s in rec["segments"])
    assert np.all(np.diff(m.t) >= 0)
    assert set(m.forces) == {"toe_left", "toe_right"} and m.forces["toe_left"].shape == (len(m), 2)
    # the stance toe carries about the robot's weight at the first instant; the swing toe nothing
    weight = bm.total_mass * bm.gravity
    assert 0.3 * weight < m.forces["toe_left"][0, 1] < 3 * weight
    assert not m.contact["toe_right"][0] and np.all(m.forces["toe_right"][~m.contact["toe_right"]] == 0)
    # segments of one phase (split by stop strikes) are one span; spans follow the schedule
    names = [p.name for p in m.phases]
    assert len(names) == len(set(names))
    assert set(names) <= {ph.name for ph in bm.mechanism.phases}


def test_forces_and_spans_of_a_synthetic_record():
    m = motion_from_dict(synthetic())
    assert len(m) == 5
    np.testing.assert_allclose(m.forces["toe_left"][:, 1], [40, 40, 40, 20, 10])
    np.testing.assert_allclose(m.forces["toe_right"][:, 0], [0, 0, 0, -1, -2])  # zero before contact
    assert m.contact["toe_right"].tolist() == [False, False, False, True, True]
    assert [(p.name, p.t0, p.t1) for p in m.phases] == [("single_support", 0.0, 0.1), ("double_support", 0.1, 0.2)]
    assert m.boundaries() == [(0.1, "double_support")]
    assert m.motors == ("hip_left",)


@pytest.fixture(scope="module")
def gait_dict(bm, sim):
    """A real gait file (biped.control.formats.gait) made from the simulated step."""
    from biped.control.formats.gait import gait_from_result

    d = gait_from_result(bm, sim, urdf=f"robots/urdf/{MECH}.urdf").to_dict()
    # the viewer does not check a gait's claimed figures; a demo step that loses ground has no COT
    return {k: (0.0 if isinstance(v, float) and not np.isfinite(v) else v) for k, v in d.items()}


def test_gait_file_schema_is_accepted(gait_dict, bm, tmp_path):
    gait = copy.deepcopy(gait_dict)
    n1 = len(gait["phases"][-1]["t"])
    gait["phases"][-1]["rows"] = ["toe_right.x", "toe_right.z"]
    gait["phases"][-1]["forces"] = [[1.0, 7.0]] * n1
    path = tmp_path / "gait.json"
    path.write_text(json.dumps(gait))
    m = load_motion(path)
    assert m.schema == GAIT_SCHEMA and m.joints == bm.joint_names and m.motors == bm.motors
    assert len(m) == sum(len(p["t"]) for p in gait["phases"])
    assert [p.name for p in m.phases] == [p["name"] for p in gait["phases"]]
    assert np.all(m.forces["toe_right"][-n1:] == [1.0, 7.0]) and np.all(m.forces["toe_right"][:-n1] == 0)
    assert len(resample(m)) > 10


def test_gait_file_errors_name_the_field(gait_dict):
    gait = copy.deepcopy(gait_dict)
    gait["phases"][0].pop("contacts")
    with pytest.raises(TrajectoryError, match=r"g\.json: phases\[0\] \(\w+\)\W+contacts"):
        motion_from_dict(gait, source="g.json")
    gait.pop("phases")
    with pytest.raises(TrajectoryError, match="g.json: phases"):
        motion_from_dict(gait, source="g.json")


def _broken(edit):
    rec = synthetic()
    edit(rec)
    return rec


@pytest.mark.parametrize("edit, field", [
    (lambda r: r.pop("schema"), "schema: required field is missing"),
    (lambda r: r.update(schema="biped-sim/9"), "schema: unknown schema 'biped-sim/9'"),
    (lambda r: r.pop("mechanism"), "mechanism: required field is missing"),
    (lambda r: r.update(joints="base_x"), "joints: must be a list of strings"),
    (lambda r: r.pop("segments"), "segments: required field is missing"),
    (lambda r: r.update(segments=[]), "segments: must be a non-empty list"),
    (lambda r: r["segments"][1]["q"][1].pop(), "segments[1].q[1]: expected 8 numbers (one per joint), got 7"),
    (lambda r: r["segments"][0]["v"][2].__setitem__(3, "fast"), "segments[0].v[2][3]: not a finite number"),
    (lambda r: r["segments"][0]["tau"].pop(), "segments[0].tau: expected 3 samples"),
    (lambda r: r["segments"][0]["t"].__setitem__(2, 0.01), "segments[0].t[2]: time goes back"),
    (lambda r: r["segments"][1]["t"].__setitem__(0, 0.09), "segments[1].t[0]: starts at 0.09 s"),
    (lambda r: r["segments"][1]["forces"][0].pop(), "segments[1].forces[0]: expected 5 numbers (one per row)"),
    (lambda r: r["segments"][0].pop("rows"), "segments[0].rows: required field is missing"),
    (lambda r: r["segments"][0].pop("contacts"), "segments[0].contacts: required field is missing"),
])
def test_malformed_records_name_the_bad_field(edit, field):
    with pytest.raises(TrajectoryError) as exc:
        motion_from_dict(_broken(edit), source="run.json")
    assert str(exc.value).startswith("run.json: ") and field in str(exc.value)


def test_unreadable_files_are_trajectory_errors(tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(TrajectoryError, match="bad.json: not JSON"):
        load_motion(bad)
    with pytest.raises(TrajectoryError, match="cannot read"):
        load_motion(tmp_path / "missing.json")
    bad.write_text("[1, 2]")
    with pytest.raises(TrajectoryError, match="must hold a JSON object"):
        load_motion(bad)


def test_resample_is_uniform_and_linear():
    m = motion_from_dict(synthetic())
    r = resample(m, fps=60)
    np.testing.assert_allclose(np.diff(r.t), 1 / 60)
    assert r.t[0] == 0.0 and r.t[-1] <= 0.2 + 1e-12 and len(r) == 13  # 0 .. 12/60 = 0.2 s
    nq = len(m.joints)
    expect = np.array([[0.1 * k + (k + 1) * t for k in range(nq)] for t in r.t])
    np.testing.assert_allclose(r.q, expect, atol=1e-12)  # q is linear in t: interpolation is exact
    # forces interpolate too; after the event (t > 0.1) the second segment's values
    k = int(np.argmin(np.abs(r.t - 0.15)))
    assert r.t[k] == pytest.approx(0.15)
    assert r.forces["toe_left"][k, 1] == pytest.approx(15.0)
    assert r.forces["toe_right"][k, 0] == pytest.approx(-1.5)
    assert np.all(r.v[r.t < 0.1 - 1e-12] == 1.0) and np.all(r.v[r.t > 0.1 + 1e-12] == -1.0)


def test_resample_at_an_event_takes_the_value_after_it():
    m = motion_from_dict(synthetic())
    q, forces = m.at(0.1)
    v = resample(m, fps=10).v  # frames 0, 0.1, 0.2: the middle one is the event instant
    assert v[1, 0] == -1.0  # v after the event map, not before
    assert forces["toe_right"][1] == pytest.approx(20.0)
    assert frame_times(0.0, 0.5, 4).tolist() == [0.0, 0.25, 0.5]
    with pytest.raises(ValueError):
        frame_times(0.0, 1.0, 0)


def test_still_motion(bm):
    q = np.zeros(bm.nv)
    m = still(bm.name, bm.joint_names, q, contacts=("toe_left",))
    assert len(m) == 1 and m.duration == 0.0
    r = resample(m)
    assert len(r) == 1 and np.all(r.q == 0)


# ---------------------------------------------------------------- meshcat scene
def test_arrow_transforms_scale_with_the_force():
    from biped.viz.meshcat_view import arrow_transforms

    toe = np.array([0.2, -0.1, 0.0])
    shaft, head = arrow_transforms(toe, np.array([3.0, 4.0]), scale=0.01)
    # the shaft's local y axis (the unit cylinder) becomes the force direction times |f| scale
    np.testing.assert_allclose(shaft[:3, 1], [0.03, 0.0, 0.04], atol=1e-12)
    np.testing.assert_allclose(shaft[:3, 3], toe)
    np.testing.assert_allclose(head[:3, 3], toe + [0.03, 0.0, 0.04], atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(shaft[:3, 0]), 1.0)  # the thickness is unscaled
    hidden, _ = arrow_transforms(toe, np.zeros(2))
    assert np.abs(hidden[:3, :3]).max() < 1e-5


def _commands(html: str) -> list[dict]:
    import umsgpack

    blobs = re.findall(r'fetch\("data:application/octet-binary;base64,([A-Za-z0-9+/=]+)"\)', html)
    return [umsgpack.unpackb(base64.b64decode(b)) for b in blobs]


def test_static_html_is_self_contained_and_holds_the_animation(scene, record, tmp_path):
    m = load_motion(record)
    out = scene.write_html(tmp_path / "step.html", m, fps=60)
    html = out.read_text()
    # nothing is loaded from elsewhere: no script src, no http(s) src/href, fetches are data: URLs
    assert "<script src" not in html.lower()
    assert not re.search(r"""(src|href)\s*=\s*["']?\s*(https?:)?//""", html, re.I)
    assert not re.search(r'fetch\(\s*["\'](?!data:)', html)
    assert "MeshCat.Viewer" in html and len(html) > 100_000  # the viewer script is inlined
    cmds = _commands(html)
    anims = [c for c in cmds if c["type"] == "set_animation"]
    assert len(anims) == 1 and anims[0]["options"]["repetitions"] == float("inf")
    clips = {a["path"]: a["clip"] for a in anims[0]["animations"]}
    n_frames = len(resample(m, 60))
    thigh = clips["/meshcat/biped/visuals/thigh_left_0"]
    assert thigh["fps"] == 60
    pos = next(tr for tr in thigh["tracks"] if tr["name"] == ".position")
    assert len(pos["keys"]) == n_frames and pos["keys"][-1]["time"] == n_frames - 1
    # each key is the thigh's placement from the model's kinematics at that frame
    import pinocchio as pin

    from biped.viz.meshcat_view import visual_model

    gm = visual_model(scene.bm)
    gd, data = gm.createData(), scene.bm.create_data()
    frames = resample(m, 60)
    for k in (0, n_frames // 2, n_frames - 1):
        pin.forwardKinematics(scene.bm.model, data, frames.q[k])
        pin.updateGeometryPlacements(scene.bm.model, data, gm, gd)
        np.testing.assert_allclose(pos["keys"][k]["value"], gd.oMg[gm.getGeometryId("thigh_left_0")].translation,
                                   atol=1e-9)
    assert np.ptp([k["value"][0] for k in pos["keys"]]) > 0.01  # it moves
    # force arrows are animated with their scale (hidden = tiny scale while a toe is off the ground)
    arrow = clips["/meshcat/forces/toe_right/shaft"]
    scale = next(tr for tr in arrow["tracks"] if tr["name"] == ".scale")
    lengths = [k["value"][1] for k in scale["keys"]]
    assert min(lengths) < 1e-5 and max(lengths) > 0.01
    objects = {c["path"] for c in cmds if c["type"] == "set_object"}
    assert "/meshcat/ground/plane" in objects and "/meshcat/biped/visuals/toe_left_0" in objects


def test_live_play_runs_through_the_frames(scene, record):
    m = load_motion(record)
    seen = []
    shown = scene.play(m, fps=30, loop=True, speed=50.0, pause=0.0, max_loops=2,
                       on_frame=lambda k, t: seen.append(t))
    assert shown == 2 * len(resample(m, 30)) and seen[0] == 0.0


def test_display_rejects_a_wrong_state(scene):
    from biped.dynamics.model import StateError

    with pytest.raises(StateError):
        scene.display(np.zeros(3))


# ---------------------------------------------------------------- browser snapshot
def _colour_fraction(img: np.ndarray, rgb, tol: float = 0.2) -> float:
    """Fraction of pixels whose colour, normalised to unit brightness, is near rgb's."""
    px = img[..., :3].reshape(-1, 3).astype(float)
    norm = px / np.maximum(px.sum(axis=1, keepdims=True), 1e-6)
    ref = np.asarray(rgb, dtype=float) / np.sum(rgb)
    return float(np.mean(np.linalg.norm(norm - ref, axis=1) < tol * 0.5))


def test_snapshot_png_shows_the_robot_with_headless_chromium(scene, record, tmp_path):
    from matplotlib.image import imread

    from biped.viz.snapshot import find_chromium, render_html, snapshot

    if find_chromium() is None:
        pytest.skip("chromium not installed: apt-get install chromium")
    m = load_motion(record)
    png = snapshot(scene, tmp_path / "robot.png", m, t=0.2, size=(480, 270))
    img = imread(png)
    assert img.shape[:2] == (270, 480)
    blue = _colour_fraction(img, (0.2, 0.4, 0.8))
    red = _colour_fraction(img, (0.8, 0.3, 0.2))
    assert blue > 0.002 and red > 0.002, (blue, red)  # both legs are in the picture
    # the same scene without the robot has neither colour: the pixels are the robot's
    scene.vis["biped"].set_property("visible", False)
    try:
        empty = imread(render_html(scene.static_html(), tmp_path / "empty.png", size=(480, 270)))
    finally:
        scene.vis["biped"].set_property("visible", True)
    assert _colour_fraction(empty, (0.2, 0.4, 0.8)) < 0.1 * blue
    assert _colour_fraction(empty, (0.8, 0.3, 0.2)) < 0.1 * red
    assert empty.std() > 0.01  # not a blank page: the ground and background are drawn
    assert np.abs(img - empty).mean() > 0.005


# ---------------------------------------------------------------- figures
def _check_png(path, min_bytes=10_000):
    from matplotlib.image import imread

    assert path.is_file() and path.stat().st_size > min_bytes
    img = imread(path)
    assert img.ndim == 3 and img[..., :3].var() > 1e-3  # not a uniform picture


def test_figures_write_non_empty_pngs(record, tmp_path, bm):
    from biped.viz import figures

    paths = figures.write_all(record, tmp_path, bm=bm)
    assert [p.name for p in paths] == [f"{MECH}_{k}.png" for k in figures.FIGURES]
    for p in paths:
        _check_png(p)


def test_figures_take_simple_arrays_and_motions(tmp_path, bm):
    import matplotlib.pyplot as plt

    from biped.viz import figures

    m = motion_from_dict(synthetic())
    out = figures.ground_forces(m, tmp_path / "forces.png", mu=0.8)
    _check_png(out, 5_000)
    fig, ax = plt.subplots()
    t = np.linspace(0, 1, 50)
    figures.draw_torques(ax, t, {"hip_left": np.sin(t), "knee_right": np.cos(t)}, [(0.5, "double_support")], 10.0)
    figures.draw_phase_portrait(ax, np.r_[t, t[-1]], np.r_[t, 1.0], np.r_[np.cos(t), 0.0], "hip_left")
    plt.close(fig)
    pts = figures.leg_points(bm, np.tile(np.r_[0.0, 0.45, np.zeros(bm.nv - 2)], (2, 1)))
    assert pts["toe_left"][0, 1] == pytest.approx(0.45 - 0.44)  # straight legs: 0.22 + 0.22 m below the hip
    with pytest.raises(TrajectoryError, match="do not match"):
        figures.model_for(motion_from_dict(synthetic(joints=load_model("kneed").joint_names)), bm)


# ---------------------------------------------------------------- CLI
@pytest.fixture(scope="module")
def parser():
    from biped.cli import figures, show

    ap = argparse.ArgumentParser(prog="biped")
    sub = ap.add_subparsers(dest="command", required=True)
    show.register(sub)
    figures.register(sub)
    return ap


def _run(parser, argv):
    args = parser.parse_args(argv)
    return args.func(args)


def test_cli_figures_prints_the_paths(parser, record, tmp_path, capsys):
    assert _run(parser, ["figures", "--run", str(record), "--out", str(tmp_path / "figs")]) == 0
    out = capsys.readouterr().out.split()
    assert len(out) == 5 and all(p.endswith(".png") and (tmp_path / "figs").joinpath(p.split("/")[-1]).is_file()
                                 for p in out)
    assert any(p.endswith("_filmstrip.png") for p in out)
    # vector output for a paper
    assert _run(parser, ["figures", "--run", str(record), "--out", str(tmp_path / "vec"), "--format", "pdf"]) == 0
    pdfs = capsys.readouterr().out.split()
    assert len(pdfs) == 5 and all(p.endswith(".pdf") and open(p, "rb").read(4) == b"%PDF" for p in pdfs)
    from biped.viz import figures

    figures.set_output("png")


def test_cli_show_writes_html_of_a_run_and_of_the_demo_state(parser, record, tmp_path, capsys):
    assert _run(parser, ["show", "--run", str(record), "--html", str(tmp_path / "run.html")]) == 0
    assert _run(parser, ["show", "--mechanism", "kneed", "--html", str(tmp_path / "still.html")]) == 0
    out = capsys.readouterr().out
    assert "run.html" in out and "still.html" in out and "visiting" not in out  # meshcat's banner is muted
    anims = [c for c in _commands((tmp_path / "run.html").read_text()) if c["type"] == "set_animation"]
    assert len(anims) == 1
    assert not [c for c in _commands((tmp_path / "still.html").read_text()) if c["type"] == "set_animation"]
    # titled by what it shows; play button and time slider in view without opening a menu
    run_html, still_html = (tmp_path / "run.html").read_text(), (tmp_path / "still.html").read_text()
    title = re.search(r"<title>(.*?)</title>", run_html).group(1)
    assert title.startswith("springy_shin simulated step") and "MeshCat" not in title
    assert 'id="biped-play"' in run_html and 'id="biped-slider"' in run_html
    assert re.search(r"<title>springy_shin standing", still_html) or "<title>kneed standing" in still_html
    assert 'id="biped-slider"' not in still_html  # nothing to play


def test_cli_show_errors(parser, record, tmp_path):
    with pytest.raises(ValueError, match="is a springy_shin run, not kneed"):
        _run(parser, ["show", "--run", str(record), "-m", "kneed", "--html", str(tmp_path / "x.html")])
    with pytest.raises(ValueError, match="outside the motion"):
        _run(parser, ["show", "--run", str(record), "--time", "9", "--png", str(tmp_path / "x.png")])
    bad = tmp_path / "bad.json"
    rec = synthetic()
    rec["segments"][0]["q"][0] = [0.0]
    bad.write_text(json.dumps(rec))
    with pytest.raises(TrajectoryError, match=r"segments\[0\]\.q\[0\]"):
        _run(parser, ["figures", "--run", str(bad), "--out", str(tmp_path)])
    with pytest.raises(SystemExit):
        parser.parse_args(["show", "--size", "big"])


def test_motion_is_a_plain_dataclass():
    m = motion_from_dict(synthetic())
    assert isinstance(m, Motion) and copy.copy(m).mechanism == MECH


def test_a_gait_file_is_shown_with_the_ground_forces_of_its_samples():
    """Gait files store no forces; show / figures compute them from the phase dynamics: the
    stance toe carries the robot's weight on average over the step, inside the friction cone."""
    import argparse

    from biped.cli.show import _motion_and_model

    motion, bm = _motion_and_model(argparse.Namespace(params=None, run="gaits/semi_compass.json", mechanism=None))
    f = motion.forces["toe_left"]
    assert np.all(f[:, 1] >= -1e-9) and np.all(np.abs(f[:, 0]) <= bm.friction * f[:, 1] + 1e-9)
    weight = bm.total_mass * bm.gravity
    assert 0.5 * weight < float(np.mean(f[:, 1])) < 1.5 * weight


def test_the_ground_force_figure_takes_mu_from_the_motion_own_robot(tmp_path, monkeypatch):
    """A record of a robot with mu = 0.5 is drawn against its own cone, not the default robot's 0.8;
    a record that does not say its mu (and no model given) is an error naming the field."""
    import dataclasses
    from pathlib import Path

    from biped.viz import figures
    from biped.viz.trajectory import TrajectoryError, motion_from_dict

    data = json.loads((Path(__file__).resolve().parents[1] / "gaits" / "semi_compass.json").read_text())
    data["friction"] = 0.5
    m = motion_from_dict(data, "low-mu")
    assert m.friction == 0.5
    titles = []
    monkeypatch.setattr(figures, "_save", lambda fig, path: titles.append(fig.axes[0].get_title()) or Path(path))
    figures.ground_forces(m, tmp_path / "f.png")
    assert "$\\mu$ = 0.5)" in titles[0]
    with pytest.raises(TrajectoryError, match="friction"):
        figures.ground_forces(dataclasses.replace(m, friction=None), tmp_path / "g.png")
