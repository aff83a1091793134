"""biped track --viz: the walk streamed to a live meshcat viewer while it runs."""

from __future__ import annotations

import re

import numpy as np
import pytest

from biped.cli.main import main
from biped.dynamics.model import load_model
from biped.viz.meshcat_view import LiveRun


class FakeScene:
    def __init__(self, bm):
        self.bm, self.shown, self.aims, self.views = bm, [], [], []

    def follow_run(self, q0, x_range):
        self.views.append((np.array(q0), x_range))

    def display(self, q, forces):
        self.shown.append((np.array(q), forces))

    def aim_at_hip(self, q):
        self.aims.append(float(q[self.bm.idx("base_x")]))


def test_live_run_shows_a_frame_per_period_of_simulated_time_and_follows_the_hip():
    bm = load_model("kneed")
    scene = FakeScene(bm)
    live = LiveRun(scene, distance=2.0, fps=25.0, realtime=False)
    q = np.zeros(bm.nv)
    ix = bm.idx("base_x")
    for k in range(1001):  # 1 s of 1 kHz ticks, the hip moving at 0.5 m/s
        q[ix] = 0.3 + 0.5 * k * 1e-3
        live(k * 1e-3, q, {"toe_left": (1.0, 20.0)})
    assert live.frames == len(scene.shown) == 26  # t = 0, 0.04, ..., 1.0 s
    assert scene.aims == sorted(scene.aims) and scene.aims[0] == pytest.approx(0.3)
    assert len(scene.views) == 1 and scene.views[0][1] == pytest.approx((-0.7, 3.3))  # the walk ahead, + 1 m
    assert np.allclose(scene.shown[0][1]["toe_left"], (1.0, 20.0))
    with pytest.raises(ValueError, match="frame rate"):
        LiveRun(scene, distance=1.0, fps=0.0)


def test_track_viz_streams_to_a_meshcat_server_and_closes_it(tmp_path, capsys):
    out = tmp_path / "t.json"
    assert main(["track", "--steps", "1", "--viz", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert re.search(r"live view: open http://127\.0\.0\.1:\d+", text), text
    frames = int(re.search(r"live view: (\d+) frames shown", text)[1])
    assert 5 <= frames <= 40  # one step (~0.4 s) at 30 frames per simulated second
    assert out.is_file()


def test_live_run_is_never_faster_than_real_time():
    import time

    bm = load_model("kneed")
    live = LiveRun(FakeScene(bm), distance=1.0, fps=50.0)
    q = np.zeros(bm.nv)
    t0 = time.perf_counter()
    for k in range(301):  # 0.3 s simulated, computed at once
        live(k * 1e-3, q, {})
    assert time.perf_counter() - t0 >= 0.28 and live.frames == 16


def test_live_run_shows_a_replays_segments():
    from biped.control.formats.gait import read_gait
    from biped.control.open_loop.gait import GaitReplay
    from biped.dynamics.replay import simulate
    from biped.robots.paths import committed_gait

    bm = load_model("semi_compass")
    scene = FakeScene(bm)
    live = LiveRun(scene, distance=0.3, realtime=False)
    rp = GaitReplay(bm, read_gait(committed_gait("semi_compass")))
    res = simulate(bm, *rp.initial_state(), rp, steps=1, observer=live.segment)
    assert live.frames >= 9 and res.steps_completed == 1
    # the stance toe's ground force is shown: positive normal force on the toe in contact
    first = res.segments[0]
    shown = scene.shown[0][1]
    assert set(shown) == set(first.contacts) and all(f[1] > 0 for f in shown.values())


def test_simulate_viz_streams_to_a_meshcat_server(tmp_path, capsys):
    out = tmp_path / "s.json"
    assert main(["simulate", "-m", "semi_compass", "--viz", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert re.search(r"live view: open http://127\.0\.0\.1:\d+", text), text
    assert int(re.search(r"live view: (\d+) frames shown", text)[1]) >= 5
