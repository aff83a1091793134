"""The MuJoCo plant (dynamics/mujoco_plant.py): its interface, sensors, latches, and short walks.

The default suite walks three steps of semi_compass in closed loop on MuJoCo (a few seconds); the
20-step walks of the four default gaits are marked slow.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("mujoco")

from biped.control.formats.gait import read_gait  # noqa: E402
from biped.control.track.loop import TrackOptions, run_tracking  # noqa: E402
from biped.dynamics.model import load_model  # noqa: E402
from biped.dynamics.mujoco_plant import MujocoOptions, MujocoPlant  # noqa: E402
from biped.dynamics.plant import Ground  # noqa: E402
from biped.robots.mechanisms import STOP  # noqa: E402

REPO = Path(__file__).resolve().parents[1]


def _start(mech: str):
    g = read_gait(REPO / "gaits" / f"{mech}.json")
    return load_model(mech), g, g.phases[0].q[0].copy(), g.phases[0].v[0].copy()


def test_interface_and_a_standing_start():
    bm, g, q0, v0 = _start("semi_compass")
    plant = MujocoPlant(bm, q0, v0)
    assert plant.t == 0.0 and plant.step == 0 and plant.failed is None and plant.events == []
    assert np.array_equal(plant.q, q0) and np.array_equal(plant.v, v0)
    meas = plant.measure()
    assert meas.contacts == frozenset({"toe_left"})  # the start phase's toes, until the switches say otherwise
    assert "knee_left" in meas.latched  # the stance knee, locked by the phase and at its stop: latched
    tau = np.zeros(bm.nv)
    tau[bm.motor_indices] = g.phases[0].tau[0][bm.motor_indices]
    plant.advance(tau, 5e-3)
    assert plant.t == pytest.approx(5e-3)
    f = plant.toe_forces()
    assert set(f) == {"toe_left"}
    assert f["toe_left"][1] > 0.5 * bm.total_mass * bm.gravity  # N, up: the ground pushes
    assert np.all(plant.work >= 0) and plant.work.sum() > 0
    with pytest.raises(ValueError, match="torque"):
        plant.advance(np.full(bm.nv, np.nan), 1e-3)


def test_push_is_a_velocity_jump_on_the_hip_and_the_hip_force_is_applied():
    bm, g, q0, v0 = _start("kneed")
    plant = MujocoPlant(bm, q0, v0)
    vx = plant.v[bm.idx("base_x")]
    ev = plant.push(0.5)
    assert ev.kind == "push" and ev.target == "base_x" and plant.events[-1] is ev
    assert plant.v[bm.idx("base_x")] > vx + 0.05  # m/s, the free response (the contact answers over the next steps)
    plant.set_hip_force(3.0)
    assert plant.data.qfrc_applied[bm.idx("base_x")] == 3.0


def test_a_fall_is_a_flag():
    bm, g, q0, v0 = _start("kneed")
    plant = MujocoPlant(bm, q0, v0, MujocoOptions(fall_height=0.2))
    for _ in range(2000):
        plant.advance(np.zeros(bm.nv), 1e-3)  # no torque: the legs fold
        if plant.failed:
            break
    assert plant.failed is not None and plant.failed.name == "fall"
    assert plant.advance(np.zeros(bm.nv), 1e-3) == []


def test_debounced_switches_and_options_are_checked():
    with pytest.raises(ValueError, match="debounce"):
        MujocoOptions(debounce=-1.0)
    bm, g, q0, v0 = _start("kneed")
    q_air = q0.copy()
    q_air[bm.idx("base_z")] += 0.05  # the robot released 5 cm above the ground
    plant = MujocoPlant(bm, q_air, v0)
    assert plant.measure().contacts == frozenset({"toe_left"})  # reported from the phase at first ...
    plant.advance(np.zeros(bm.nv), 2e-3)
    assert plant.measure().contacts == frozenset()  # ... open once the no-load has held 1 ms


def test_ground_step_raises_the_ground():
    bm, g, q0, v0 = _start("kneed")
    plant = MujocoPlant(bm, q0, v0, MujocoOptions(ground=Ground(step_x=10.0, step_height=0.02)))
    assert plant.model.npair == 4


def test_semi_compass_walks_three_steps_on_mujoco():
    """The closed loop (same controller, same record) on the MuJoCo plant: the steps come from the
    plant's own touch-downs, the stance knee's latch engages at its stop and releases at the support
    transfer, and the toes grip (no slip flag, within mu)."""
    g = read_gait(REPO / "gaits" / "semi_compass.json")
    rec = run_tracking(g, TrackOptions(steps=3, plant="mujoco"))
    s = rec["summary"]
    assert s["plant"] == "mujoco" and rec["options"]["plant"] == "mujoco"
    assert s["steps_completed"] == 3 and not s["fell"], s["failure"]
    kinds = [e["kind"] for e in rec["events"]]
    assert kinds.count("touch_down") == 3 and kinds.count("knee_lock") == 3
    assert kinds.count("latch_engage") >= 3 and kinds.count("latch_release") >= 2
    assert "latch_overload" not in kinds
    assert s["max_friction_ratio"] <= s["friction"] + 1e-9
    assert 0.0 < s["max_toe_slip"] < 5e-3  # m: the soft contact's slide at touch-downs (rolling removed)
    assert abs(s["speed"] - s["gait_speed"]) < 0.1 * s["gait_speed"]
    lo, hi = s["latch_torque"]["knee_left"]
    assert lo < 0.0  # the latch pulled the stance knee straight at some instant: a stop could not have


def _straight_swing(monkeypatch, knee_capacity: float):
    """semi_telescopic_step.json from its straight swing (its stance knee pulled at -3.4 to -4.8 N m),
    25 ms open loop on its own torques, the knee latch of ``knee_capacity`` N m."""
    import biped.robots.mechanisms as mm

    g = read_gait(REPO / "gaits" / "robust" / "semi_telescopic_step.json")
    bm = load_model("semi_telescopic")
    own = mm.Mechanism.lock
    monkeypatch.setattr(mm.Mechanism, "lock", lambda self, j: mm.Lock("latch", knee_capacity)
                        if j.startswith("knee_") else own(self, j))
    ph = g.phases[1]
    plant = MujocoPlant(bm, ph.q[0].copy(), ph.v[0].copy(), start_phase=1, t0=float(ph.t[0]))
    tau = np.zeros(bm.nv)
    for k in range(25):
        tau[bm.motor_indices] = ph.tau[min(k, len(ph.tau) - 1)][bm.motor_indices]
        plant.advance(tau, 1e-3)
    return plant


def test_an_overloaded_latch_lets_go_of_a_pull(monkeypatch):
    """A latch lets go (a latch_overload event, not a flag) when its pull exceeds its capacity: the
    straight swing's stance knee needs about -4.7 N m, which a 10 N m latch holds and a 1 N m one does not."""
    held = _straight_swing(monkeypatch, 10.0)
    assert not [e for e in held.events if e.kind == "latch_overload"]
    assert held.latch_torque_range["knee_left"][0] < -3.0  # it pulled
    weak = _straight_swing(monkeypatch, 1.0)
    assert any(e.kind == "latch_overload" and e.target == "knee_left" for e in weak.events)


def test_a_latch_holds_any_push(monkeypatch):
    """The push is the joint limit's under the latch: semi_compass's stance knee pushed at up to
    ~0.9 N m through its first 60 ms stays latched with a capacity of 0.05 N m."""
    import biped.robots.mechanisms as mm

    bm, g, q0, v0 = _start("semi_compass")
    lock = mm.Lock("latch", 0.05)
    monkeypatch.setattr(mm.Mechanism, "lock", lambda self, j: lock if j.startswith("knee_") else STOP)
    plant = MujocoPlant(bm, q0, v0)
    tau = np.zeros(bm.nv)
    for k in range(60):
        tau[bm.motor_indices] = g.phases[0].tau[min(k, len(g.phases[0].tau) - 1)][bm.motor_indices]
        plant.advance(tau, 1e-3)
    assert plant.latch_torque_range["knee_left"][1] > 10 * lock.capacity
    assert plant.latch_torque_range["knee_left"][0] > -lock.capacity  # no pull over the capacity here
    assert not [e for e in plant.events if e.kind == "latch_overload"]


@pytest.mark.slow
@pytest.mark.parametrize("mech", ["kneed", "springy_shin", "semi_telescopic", "semi_compass"])
def test_default_gaits_walk_20_steps_on_mujoco(mech):
    g = read_gait(REPO / "gaits" / f"{mech}.json")
    rec = run_tracking(g, TrackOptions(steps=20, plant="mujoco"))
    s = rec["summary"]
    assert s["steps_completed"] == 20 and not s["fell"], s["failure"]
    assert s["max_toe_slip"] < 5e-3


@pytest.mark.slow
@pytest.mark.parametrize("name", ["semi_telescopic_mass", "semi_telescopic_step"])
def test_semi_telescopic_knee_needs_its_latch(monkeypatch, name):
    """gaits/robust/semi_telescopic_{mass,step}.json: the stance knee is pulled straight through the
    straight swing (about -5 N m); declared as stops the knee folds and the walk fails."""
    import biped.robots.mechanisms as mm

    g = read_gait(REPO / "gaits" / "robust" / f"{name}.json")
    rec = run_tracking(g, TrackOptions(steps=6, plant="mujoco"))
    assert rec["summary"]["steps_completed"] == 6
    assert min(a for a, _ in rec["summary"]["latch_torque"].values()) < -4.0
    monkeypatch.setattr(mm.Mechanism, "lock", lambda self, j: mm.STOP)
    from biped.dynamics import mujoco_plant

    mujoco_plant._compiled.cache_clear()
    rec = run_tracking(g, TrackOptions(steps=6, plant="mujoco"))
    assert rec["summary"]["steps_completed"] < 6
    mujoco_plant._compiled.cache_clear()


def test_open_loop_replay_on_mujoco_writes_a_sim_record(tmp_path):
    """biped simulate --plant mujoco: the gait's torques open loop on MuJoCo, a biped-sim/1 record."""
    from biped.control.formats.sim_record import write_sim_record
    from biped.control.open_loop.gait import GaitReplay
    from biped.dynamics.mujoco_replay import simulate_mujoco
    from biped.viz.trajectory import load_motion

    bm, g, q0, v0 = _start("semi_compass")
    res = simulate_mujoco(bm, q0, v0, GaitReplay(bm, g), steps=1)
    assert res.steps_completed == 1 and not res.fell
    assert [s.phase for s in res.segments] == ["single_support_kneed", "single_support_straight"]
    assert [e.kind for e in res.events if e.kind in ("knee_lock", "touch_down")] == ["knee_lock", "touch_down"]
    assert res.segments[0].rows == ("toe_left.x", "toe_left.z") and res.segments[0].forces[5, 1] > 0
    path = write_sim_record(res, tmp_path / "sim.json")
    assert load_motion(path) is not None


def test_track_command_takes_the_plant(tmp_path, capsys):
    """biped track --plant mujoco: the record and the printed summary say which plant walked."""
    import json

    from biped.cli.main import main

    out = tmp_path / "run.json"
    code = main(["track", "-m", "semi_compass", "--steps", "1", "--plant", "mujoco", "--out", str(out)])
    assert code == 0
    rec = json.loads(out.read_text())
    assert rec["summary"]["plant"] == "mujoco" and rec["options"]["contact"]["integrator"] == "RK4"
    assert "on the mujoco plant" in capsys.readouterr().out


def test_a_switch_reports_only_a_change_that_holds():
    from biped.dynamics.mujoco_plant import _Switch

    sw = _Switch(False, 0.0)
    assert not sw.update(True, 1e-4, 1e-3) and not sw.state  # a bounce ...
    assert not sw.update(False, 5e-4, 1e-3) and not sw.state  # ... shorter than the debounce: nothing
    assert not sw.update(True, 1e-3, 1e-3)
    assert sw.update(True, 2e-3, 1e-3) and sw.state and sw.since == 1e-3  # held 1 ms: closed, since its first load
