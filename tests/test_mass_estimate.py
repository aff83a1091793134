"""The online mass-scale estimate (control/mass_estimate.py) against an independent computation:
the constrained forward dynamics of a robot whose masses and inertias are scaled, which the
estimator never sees (it is given the nominal M, h, the torque and the velocity change)."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from states import all_phases, generic_torque, model, phase_id, phase_state

from biped.control.track.mass_estimate import MassScaleEstimator
from biped.dynamics.model import load_model
from biped.dynamics.phase import forward_dynamics
from biped.robots.params import load_params
from biped.robots.variants import variant

LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
SINGLE = [item for item in all_phases() if len(model(item[0]).mechanism.phases[item[1]].contacts) == 1]
DT = 1e-3  # s


def _regressor(bm, cset, q, v):
    """Nominal M, h (N m, N), the stance toe's x-z Jacobian and the free joint indices at (q, v)."""
    data = bm.create_data()
    M = pin.crba(bm.model, data, q).copy()
    h = pin.nonLinearEffects(bm.model, data, q, v).copy()
    pin.computeJointJacobians(bm.model, data, q)
    pin.updateFramePlacements(bm.model, data)
    J = pin.getFrameJacobian(bm.model, data, bm.toe_frame[cset.contacts[0]], LWA)[0:3:2].copy()
    free = np.array([i for i, j in enumerate(bm.joint_names) if not j.startswith("base_") and j not in cset.locked])
    return M, h, J, free


@pytest.mark.parametrize("scale", [0.8, 1.25])
@pytest.mark.parametrize("item", SINGLE, ids=phase_id)
def test_the_estimate_is_the_scale_of_the_robot_whose_accelerations_it_sees(item, scale):
    """Fed the exact accelerations of the robot with every mass and inertia x scale (its contact
    force and lock torques unknown to the estimator), the estimate is that scale."""
    m, k = item
    bm, cset, q, v = phase_state(m, k)
    tau = generic_torque(bm, bm.mechanism.phases[k])
    heavy = load_model(m, variant(load_params(), mass_scale=scale))
    qdd = forward_dynamics(heavy, heavy.create_data(), q, v, tau, cset).qdd
    nominal = forward_dynamics(bm, bm.create_data(), q, v, tau, cset).qdd
    assert np.max(np.abs(qdd - nominal)) > 1e-3  # the scale shows in the motion
    M, h, J, free = _regressor(bm, cset, q, v)
    est = MassScaleEstimator(bm.idx("base_x"), bm.idx("base_z"), rate=2.0, dt=DT)
    for _ in range(200):
        est.hold("k", M, h, J, free, tau, bm.spring_force(q, v), v)
        s = est.update("k", v + DT * qdd)
    assert s == pytest.approx(scale, rel=1e-9)


def test_the_estimate_waits_for_a_tenth_of_its_time_constant_ignores_a_changed_key_and_is_clipped():
    bm, cset, q, v = phase_state("kneed", 0)
    tau = generic_torque(bm, bm.mechanism.phases[0])
    light = load_model("kneed", variant(load_params(), mass_scale=0.3))  # beyond the clip at 0.5
    qdd = forward_dynamics(light, light.create_data(), q, v, tau, cset).qdd
    M, h, J, free = _regressor(bm, cset, q, v)
    spring = bm.spring_force(q, v)
    # 0.5 s, every tick sampled: it moves after 50 samples (with every=4, 12.5)
    est = MassScaleEstimator(bm.idx("base_x"), bm.idx("base_z"), rate=2.0, dt=DT, every=1)
    for i in range(49):
        est.hold("k", M, h, J, free, tau, spring, v)
        assert est.update("k", v + DT * qdd) == 1.0
    est.hold("k", M, h, J, free, tau, spring, v)
    assert est.update("another phase", v + DT * qdd) == 1.0  # not a pair: not used
    est.drop()
    assert est.update("k", v + DT * qdd) == 1.0  # nothing held
    for _ in range(5):
        est.hold("k", M, h, J, free, tau, spring, v)
        s = est.update("k", v + DT * qdd)
    assert s == 0.5


def test_one_tick_in_every_is_sampled():
    est = MassScaleEstimator(0, 1, rate=2.0, dt=DT, every=4)
    assert [est.wants() for _ in range(9)] == [False, False, False, True] * 2 + [False]
    assert est.min_weight == pytest.approx(12.5)  # samples: a tenth of 0.5 s at 250 Hz


@pytest.mark.parametrize("rate", [0.0, -1.0, float("nan"), float("inf")])
def test_a_bad_rate_is_refused(rate):
    with pytest.raises(ValueError, match="mass_rate"):
        MassScaleEstimator(0, 1, rate=rate, dt=DT)


@pytest.mark.parametrize("every", [0, 2.5])
def test_a_bad_sampling_is_refused(every):
    with pytest.raises(ValueError, match="one tick in every"):
        MassScaleEstimator(0, 1, rate=2.0, dt=DT, every=every)


def test_the_controller_refuses_a_bad_sampling_gain_naming_it():
    from pathlib import Path

    from biped.control.formats.gait import read_gait
    from biped.control.track.reference import GaitReference
    from biped.control.track.wbc import WBCGains, WholeBodyController

    bm = load_model("kneed")
    ref = GaitReference(bm, read_gait(Path(__file__).resolve().parents[1] / "gaits" / "kneed.json"))
    with pytest.raises(ValueError, match="mass_sample_every"):
        WholeBodyController(bm, ref, WBCGains(mass_rate=2.0, mass_sample_every=0))
    with pytest.raises(ValueError, match="mass_rate"):
        WholeBodyController(bm, ref, WBCGains(mass_rate=-1.0))
