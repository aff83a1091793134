"""Re-simulation and path checks of gait files, on a gait whose samples are the simulator's own."""

import copy
from functools import lru_cache

import numpy as np
import pytest

from biped.control.formats.gait import gait_from_dict, gait_from_result
from biped.control.formats.gait_check import path_violations, resimulate_from, resimulation_error
from biped.control.open_loop.keyframe_pd import KeyframePD, load_demo_step
from biped.dynamics.model import load_model
from biped.dynamics.replay import simulate


@lru_cache(maxsize=None)
def demo_gait():
    """An open-loop step of semi_compass whose torque IS linear between its 1 ms samples.

    The demo's PD torques are recorded on the sample grid, then the step is simulated again
    open loop with exactly their linear interpolation, so the file's interpolation is the
    applied torque. (semi_compass has no springs, hence no stop modes inside a phase, which a
    gait file does not record yet.)"""
    bm = load_model("semi_compass")
    ctl = KeyframePD(bm, load_demo_step(bm))
    q, v = ctl.initial_state()
    st = simulate(bm, q, v, ctl, steps=1).stacked()
    keep = np.concatenate([[True], np.diff(st["t"]) > 0])
    # knots on the 1 ms grid only (the recording's event instants would add kinks between samples)
    t_grid = np.arange(0.0, st["t"][-1] + 0.1, 1e-3)
    tau_grid = np.array([np.interp(t_grid, st["t"][keep], st["tau"][keep][:, j]) for j in range(bm.nv)]).T

    def open_loop(t, q, v, phase, step):
        return np.array([np.interp(t, t_grid, tau_grid[:, j]) for j in range(bm.nv)])

    res = simulate(bm, q, v, open_loop, steps=1)
    assert res.steps_completed == 1
    return bm, res, gait_from_result(bm, res, "robots/urdf/semi_compass.urdf")


def test_a_simulated_step_re_simulates_within_the_bounds():
    bm, _res, g = demo_gait()
    err = resimulation_error(bm, g, every=60)
    assert err.position < 1e-4 and err.velocity < 1e-3
    # across the knee lock (impact map) too: start 10 ms before the kneed swing ends
    p = 0
    k = len(g.phases[p].t) - 11
    dq, dv = resimulate_from(bm, g, p, k, horizon=0.02)
    assert dq < 1e-4 and dv < 1e-3


def test_a_file_whose_torques_are_not_the_applied_ones_fails_re_simulation():
    bm, _res, g = demo_gait()
    d = copy.deepcopy(g.to_dict())
    tau = np.asarray(d["phases"][0]["tau"])
    tau[:, bm.idx("hip_right")] += 1.0  # 1 N m off on one motor
    d["phases"][0]["tau"] = tau.tolist()
    dq, dv = resimulate_from(bm, gait_from_dict(d), 0, 50, horizon=0.02)
    assert dv > 1e-3


def test_path_constraints_hold_on_the_simulated_step():
    bm, _res, g = demo_gait()
    viol = path_violations(bm, g)
    assert set(viol) == {"normal_force", "friction_cone", "toe_height", "torque", "rate", "joint_range"}
    assert viol["normal_force"] == 0.0 and viol["torque"] == 0.0
    assert viol["friction_cone"] < 1e-6 and viol["toe_height"] < 1e-9


def test_path_check_sees_a_toe_through_the_ground():
    bm, _res, g = demo_gait()
    d = copy.deepcopy(g.to_dict())
    q = np.asarray(d["phases"][0]["q"])
    q[100, bm.idx("base_z")] -= 0.3  # the whole robot 30 cm lower: the swing toe under the ground
    d["phases"][0]["q"] = q.tolist()
    assert path_violations(bm, gait_from_dict(d))["toe_height"] > 0.05


def _springy_gait_with(key, value):
    """The committed springy_shin gait with one field of both springs changed."""
    from biped.control.formats.gait import read_gait

    d = read_gait("gaits/springy_shin.json").to_dict()
    for s in d["springs"]:
        s[key] = value
    return gait_from_dict(copy.deepcopy(d))


def test_a_file_of_another_stiffness_is_checked_with_the_file_s_stiffness():
    from biped.control.formats.gait import model_with_stiffness, read_gait

    bm = load_model("springy_shin")
    g, g3 = read_gait("gaits/springy_shin.json"), _springy_gait_with("stiffness", 3000.0)
    bm3 = model_with_stiffness(bm, 3000.0)
    # the check runs the file's springs, whichever model it is handed
    assert resimulate_from(bm, g3, 0, 0) == resimulate_from(bm3, g3, 0, 0)
    assert path_violations(bm, g3) == path_violations(bm3, g3)
    # and they matter: the same samples under the stiffness they were made with re-simulate closer
    assert sum(resimulate_from(bm, g3, 0, 0)) > 10 * sum(resimulate_from(bm, g, 0, 0))


def test_a_file_whose_springs_differ_otherwise_is_refused_naming_the_field():
    from biped.control.formats.gait import GaitFileError

    bm = load_model("springy_shin")
    with pytest.raises(GaitFileError, match=r"springs\[0\]\.damping"):
        path_violations(bm, _springy_gait_with("damping", 1.0))
