"""The MuJoCo model (robots/mjcf.py) against the Pinocchio model: the same robot, two libraries.

At random states of every mechanism MuJoCo's joint-space mass matrix (``mj_fullM``), bias forces
(``qfrc_bias`` = C v + g, springs excluded), spring forces (``qfrc_spring``) and toe sites equal
Pinocchio's (``pin.crba``, ``pin.nonLinearEffects``, ``BipedModel.spring_force``,
``BipedModel.toe_position``) to 1e-10 relative (measured: ~3e-16). And the integrator conserves
a passive swing's energy: a leg swinging in the air (torso held, no contact, no damping, no limits)
over 0.5 s keeps its energy to 1e-6 of its swing energy (~0.5 J) with RK4 at 0.5 ms (measured: 1e-10
relative for the kneed leg, 4e-7 with the springy shin oscillating at 141 rad/s), where implicitfast
drifts by 3e-3 and 1.2e-2.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

mujoco = pytest.importorskip("mujoco")

from biped.dynamics.model import load_model  # noqa: E402
from biped.robots.mjcf import ContactOptions, mjcf_string  # noqa: E402

ALL = ("kneed", "springy_shin", "semi_telescopic", "semi_compass")
REL = 1e-10


def _models(mech: str):
    bm = load_model(mech)
    m = mujoco.MjModel.from_xml_string(mjcf_string(bm.params, mech))
    return bm, m, mujoco.MjData(m)


def _random_state(bm, rng):
    lo = np.maximum(bm.lower_limit, -1.0)
    hi = np.minimum(bm.upper_limit, 1.0)
    return rng.uniform(lo, hi), rng.normal(0.0, 2.0, bm.nv)


@pytest.mark.parametrize("mech", ALL)
def test_same_joints_in_the_same_order(mech):
    bm, m, _ = _models(mech)
    assert tuple(m.joint(i).name for i in range(m.njnt)) == bm.joint_names
    assert m.nq == m.nv == bm.nv
    assert [m.actuator(i).name for i in range(m.nu)] == list(bm.motors)
    assert np.allclose(m.actuator_ctrlrange, [[-bm.torque_limit, bm.torque_limit]] * m.nu)
    assert abs(m.body_mass.sum() - bm.total_mass) < 1e-12


@pytest.mark.parametrize("mech", ALL)
def test_mass_matrix_bias_toes_and_springs_equal_pinocchio(mech):
    bm, m, d = _models(mech)
    data = bm.create_data()
    rng = np.random.default_rng(27)
    M = np.zeros((m.nv, m.nv))
    for _ in range(20):
        q, v = _random_state(bm, rng)
        d.qpos[:], d.qvel[:] = q, v
        mujoco.mj_forward(m, d)
        try:
            mujoco.mj_fullM(m, d, M)  # MuJoCo >= 3.3: (model, data, dst)
        except TypeError:
            mujoco.mj_fullM(m, M, d.qM)  # earlier: (model, dst, qM)
        Mp = pin.crba(bm.model, data, q)
        Mp = np.triu(Mp) + np.triu(Mp, 1).T
        h = pin.nonLinearEffects(bm.model, data, q, v)
        assert np.abs(M - Mp).max() <= REL * np.abs(Mp).max()
        assert np.abs(d.qfrc_bias - h).max() <= REL * np.abs(h).max()
        for toe in ("toe_left", "toe_right"):
            p = bm.toe_position(data, q, toe)
            assert np.abs(d.site(toe).xpos[[0, 2]] - p).max() <= REL * np.abs(p).max()
        f = bm.spring_force(q, v)
        assert np.abs(d.qfrc_spring - f).max() <= REL * max(np.abs(f).max(), 1.0)
        if bm.springs:
            assert np.abs(f).max() > 0  # the springs were compressed: the comparison is not vacuous


def _swing_energy_drift(mech: str, integrator: str) -> tuple[float, float]:
    """(max |E(t) - E(0)|, swing energy) of a leg swinging for 0.5 s with the torso held in the air."""
    bm = load_model(mech)
    text = mjcf_string(bm.params, mech, ContactOptions(integrator=integrator))
    lines = [ln for ln in text.splitlines() if 'name="base_x"' not in ln and 'name="base_z"' not in ln]
    text = "\n".join(lines).replace('<body name="torso">', '<body name="torso" pos="0 0 1">')
    m = mujoco.MjModel.from_xml_string(text)
    m.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONSTRAINT  # no contact, limit or latch
    m.opt.enableflags |= mujoco.mjtEnableBit.mjENBL_ENERGY
    d = mujoco.MjData(m)
    names = [m.joint(i).name for i in range(m.njnt)]
    d.qpos[names.index("hip_right")], d.qpos[names.index("knee_right")] = 0.6, 1.0
    d.qvel[names.index("hip_right")] = -3.0
    if "shin_right" in names:
        d.qpos[names.index("shin_right")] = 0.01
    mujoco.mj_forward(m, d)
    e0 = float(d.energy.sum())
    lowest = e0
    drift = 0.0
    while d.time < 0.5 - 1e-12:
        mujoco.mj_step(m, d)
        mujoco.mj_forward(m, d)  # the energy of the state reached
        drift = max(drift, abs(float(d.energy.sum()) - e0))
        lowest = min(lowest, float(d.energy[0]))
    return drift, e0 - lowest  # the swing's energy: its energy above its lowest potential


@pytest.mark.parametrize("mech", ["kneed", "springy_shin"])
def test_passive_swing_conserves_energy(mech):
    drift, scale = _swing_energy_drift(mech, "RK4")
    assert scale > 0.1  # J: a real swing (~0.5 J)
    assert drift <= 1e-6 * scale, (drift, scale)


def test_implicitfast_drifts_where_rk4_does_not():
    """Why RK4 (robots/mjcf.py, ContactOptions): the first-order integrator loses the swing's energy."""
    drift_rk4, scale = _swing_energy_drift("kneed", "RK4")
    drift_implicit, _ = _swing_energy_drift("kneed", "implicitfast")
    assert drift_implicit > 1e3 * max(drift_rk4, 1e-15)
    assert drift_implicit > 1e-4 * scale
