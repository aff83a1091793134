"""The demonstration controller: leg inverse kinematics and the demo-step files."""

import numpy as np
import pytest

from biped.control.open_loop.keyframe_pd import DemoStepError, KeyframePD, leg_ik, load_demo_step
from biped.dynamics.model import load_model
from biped.robots.generate import MECHANISMS


def _fk(thigh, shin, hip, knee):
    return (thigh * np.sin(hip) + shin * np.sin(hip - knee), -thigh * np.cos(hip) - shin * np.cos(hip - knee))


@pytest.mark.parametrize("hip,knee", [(0.0, 0.3), (0.4, 1.2), (-0.3, 0.05), (0.2, 2.0)])
def test_leg_ik_inverts_the_planar_leg(hip, knee):
    x, z = _fk(0.22, 0.22, hip, knee)
    h, k, ok = leg_ik(0.22, 0.22, x, z)
    assert ok and h == pytest.approx(hip, abs=1e-9) and k == pytest.approx(knee, abs=1e-9)


def test_leg_ik_out_of_reach_points_the_straight_leg_at_the_target():
    h, k, ok = leg_ik(0.22, 0.22, 0.3, -0.5)
    assert not ok and k == 0.0 and h == pytest.approx(np.arctan2(0.3, 0.5))


@pytest.mark.parametrize("mech", MECHANISMS)
def test_every_mechanism_has_a_valid_demo_step(mech):
    bm = load_model(mech)
    demo = load_demo_step(bm)
    ctl = KeyframePD(bm, demo)
    q, v = ctl.initial_state()
    data = bm.create_data()
    assert abs(bm.toe_position(data, q, "toe_left")[1]) < 1e-12
    tau = ctl(0.0, q, v, bm.mechanism.phases[0], 0)
    assert np.all(np.abs(tau) <= bm.torque_limit)
    assert np.all(tau[[bm.idx("base_x"), bm.idx("base_z")]] == 0.0)


def test_demo_step_errors_name_the_field(tmp_path):
    bm = load_model("kneed")
    bad = tmp_path / "bad.toml"
    bad.write_text('[initial]\njoints = { hip_left = 0.1, base_x = 0.3 }\n')
    with pytest.raises(DemoStepError, match="initial.joints.base_x"):
        load_demo_step(bm, bad)
    bad.write_text('[initial]\njoints = { hip_left = 0.1 }\n[phase.single_support.shin_left]\nkeys=[[0,0]]\nkp=1\nkd=1\n')
    with pytest.raises(DemoStepError, match="phase.single_support.shin_left"):
        load_demo_step(bm, bad)
    bad.write_text('[initial]\njoints = { hip_left = 0.1 }\n[phase.single_support.hip_left]\nkeys=[[0.2,0],[0.1,1]]\nkp=1\nkd=1\n')
    with pytest.raises(DemoStepError, match="keys"):
        load_demo_step(bm, bad)
    bad.write_text('[initial]\njoints = { hip_left = 0.1 }\n[phase.flight.hip_left]\nkeys=[[0,0]]\nkp=1\nkd=1\n')
    with pytest.raises(DemoStepError, match="phase.flight"):
        load_demo_step(bm, bad)
    with pytest.raises(DemoStepError, match="no such"):
        load_demo_step(bm, tmp_path / "missing.toml")
