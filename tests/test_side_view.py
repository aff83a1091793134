"""The side view draws what is there (issue 29): the force arrow starts at the stance toe's pixel,
a swing toe's height is drawn to scale; its videos decode to the frames asked for."""

from __future__ import annotations

import numpy as np
import pytest
from matplotlib.colors import to_rgb

from biped.dynamics.model import load_model
from biped.robots.paths import gaits_dir
from biped.viz import side_view
from biped.viz.trajectory import load_motion, resample_at, still


def _mask(img: np.ndarray, color: str, tol: int = 6) -> np.ndarray:
    rgb = (np.array(to_rgb(color)) * 255).round()
    return np.all(np.abs(img[..., :3].astype(int) - rgb) <= tol, axis=-1)


def _bbox_centre(mask: np.ndarray) -> tuple[float, float]:
    rows, cols = np.nonzero(mask)
    assert len(rows), "colour not found in the image"
    return (cols.min() + cols.max()) / 2, (rows.min() + rows.max()) / 2


@pytest.fixture(scope="module")
def kneed():
    bm = load_model("kneed")
    m = load_motion(gaits_dir() / "kneed.json")
    return bm, m


def _swing_sample(bm, m, z_target: float = 0.025) -> tuple[np.ndarray, float]:
    """A single-support sample of the gait whose swing (right) toe is nearest z_target m up."""
    geo = side_view.Geometry(bm)
    best, best_q, best_z = np.inf, None, 0.0
    for k, q in enumerate(m.q):
        if m.contact["toe_right"][k]:
            continue
        z = geo.pose(q).legs["right"].toe[1]
        if abs(z - z_target) < best:
            best, best_q, best_z = abs(z - z_target), q, z
    return best_q, best_z


def test_force_arrow_is_rooted_at_the_stance_toe_and_the_swing_toe_is_drawn_to_scale(kneed, tmp_path):
    bm, m = kneed
    q, z_swing = _swing_sample(bm, m)
    assert 0.015 < z_swing < 0.04  # the gait lifts the swing toe about 2.5 cm here
    force = np.array([6.0, 38.0])  # N: tilted, so a wrong root would show
    motion = still(bm.name, bm.joint_names, q, contacts=("toe_left",), forces={"toe_left": force})
    png = side_view.side_png(bm, motion, tmp_path / "side.png", size=(960, 540), footsteps_on=False)
    from imageio.v3 import imread

    img = imread(png)
    assert img.shape[:2] == (540, 960)

    # the ground line: the row that is most of the ground line's colour
    px = img[..., :3].astype(int)
    line = (px.max(axis=-1) < 170) & (px.max(axis=-1) - px.min(axis=-1) < 12)  # dark grey
    rows_dark = line.sum(axis=1)
    ground_rows = np.flatnonzero(rows_dark > 0.8 * img.shape[1])
    assert len(ground_rows), "no ground line"
    ground_row = float(np.average(ground_rows, weights=rows_dark[ground_rows]))
    line_bottom = int(ground_rows.max())
    # the scale from the picture itself: the ticks below the line are 0.1 m apart
    below = line[line_bottom + 3]
    tick_cols = np.flatnonzero(below)
    groups = np.split(tick_cols, np.flatnonzero(np.diff(tick_cols) > 2) + 1)
    centres = np.array([g.mean() for g in groups if len(g)])
    px_per_m = float(np.median(np.diff(centres))) / 0.1
    assert 400 < px_per_m < 2000

    # the stance toe and the root of the force arrow: the same pixel column (within 3 px)
    toe_col, toe_row = _bbox_centre(_mask(img, side_view.TOE_COLORS["left"]))
    green = _mask(img, side_view.FORCE_COLOR)
    rows, cols = np.nonzero(green)
    assert len(rows) > 50, "no force arrow drawn"
    shaft = rows > rows.min() + 0.4 * (rows.max() - rows.min())  # leave the head out of the line fit
    a, b = np.polyfit(rows[shaft], cols[shaft], 1)
    root_col = a * toe_row + b
    assert abs(root_col - toe_col) <= 3.0, (root_col, toe_col)
    assert rows.max() >= toe_row - 3  # the shaft reaches down to the toe's centre
    # the arrow leans the way the force does (f_x > 0: its top is to the right)
    assert a < 0
    # the stance toe sits on the ground line
    assert abs(toe_row - ground_row) <= 3

    # the swing toe's height above the ground line, drawn to scale (within 2 px)
    _c, swing_row = _bbox_centre(_mask(img, side_view.TOE_COLORS["right"]))
    assert (ground_row - swing_row) == pytest.approx(z_swing * px_per_m, abs=2.0)


def test_video_mp4_and_gif_decode_to_the_frames_asked_for(kneed, tmp_path):
    import imageio.v3 as iio

    bm, m = kneed
    part = resample_at(m, np.linspace(0.0, 0.2, 41))
    mp4, n = side_view.video(bm, part, tmp_path / "walk.mp4", fps=25.0, size=(320, 180))
    assert n == 6  # 0.2 s at 25 fps, real time: t = 0, 0.04, ..., 0.2
    frames = iio.imread(mp4, plugin="FFMPEG", index=None)
    assert frames.shape == (n, 180, 320, 3)
    gif, n_slow = side_view.video(bm, part, tmp_path / "walk.gif", fps=25.0, speed=0.5, size=(320, 180))
    assert n_slow == 11  # half speed: twice the frames
    props = iio.improps(gif)
    assert props.shape[0] == n_slow and props.shape[1:3] == (180, 320)
    assert iio.imread(gif, index=None).shape[:3] == (n_slow, 180, 320)


def test_filmstrip_and_vector_output(kneed, tmp_path):
    bm, m = kneed
    png = side_view.filmstrip(bm, m, tmp_path / "strip.png", n=5)
    svg = side_view.filmstrip(bm, m, tmp_path / "strip.svg", n=5)
    assert png.stat().st_size > 10_000
    assert svg.read_text().lstrip().startswith("<?xml")


def test_a_telescopic_shin_is_drawn_with_its_spring_and_a_locked_knee_as_a_square():
    bm = load_model("semi_telescopic")
    geo = side_view.Geometry(bm)
    q = np.zeros(len(bm.joint_names))
    q[bm.idx("base_z")] = 0.44
    q[bm.idx("shin_left")] = 0.03  # compressed 3 cm
    pose = geo.pose(q, locked=("knee_left",))
    leg = pose.legs["left"]
    assert leg.tube_end is not None and leg.rod_top is not None
    assert leg.knee_locked and not pose.legs["right"].knee_locked
    # the slider's top rises with the compression; the tube never reaches below the toe
    assert leg.rod_top[1] == pytest.approx(leg.toe[1] + 0.1, abs=1e-9)
    assert leg.tube_end[1] > leg.toe[1]
    assert side_view.Geometry(load_model("kneed")).telescopic is False


def test_cli_show_writes_side_png_video_and_filmstrip(tmp_path, capsys):
    from biped.cli.main import main

    gait = str(gaits_dir() / "semi_compass.json")
    assert main(["show", "--run", gait, "--png", str(tmp_path / "a.png"), "--time", "0.1"]) == 0
    assert main(["show", "--run", gait, "--filmstrip", str(tmp_path / "f.pdf")]) == 0
    out = capsys.readouterr().out
    assert (tmp_path / "a.png").stat().st_size > 5_000 and (tmp_path / "f.pdf").read_bytes()[:4] == b"%PDF"
    assert "wrote" in out
    assert main(["show", "--run", gait, "--video", str(tmp_path / "v.avi")]) == 2
    assert "mp4 or .gif" in capsys.readouterr().err
