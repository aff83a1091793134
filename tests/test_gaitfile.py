"""Gait files (biped-gait/1): round trip, validation naming the field, claims recomputed."""

import copy
import json
from functools import lru_cache
from pathlib import Path

import numpy as np
import pytest

from biped.control.formats.gait import (
    SCHEMA,
    GaitFileError,
    check_claims,
    file_stiffness,
    gait_from_dict,
    gait_from_result,
    model_for_gait,
    read_gait,
    recompute_error,
    spring_mismatch,
    tracking_gains,
    write_gait,
)
from biped.control.open_loop.keyframe_pd import KeyframePD, load_demo_step
from biped.dynamics.model import load_model
from biped.dynamics.periodicity import periodic_error, relabelled_end_state
from biped.dynamics.replay import simulate


@lru_cache(maxsize=None)
def demo_gait():
    bm = load_model("semi_compass")  # a demo step that completes (see test_cli.COMPLETE)
    ctl = KeyframePD(bm, load_demo_step(bm))
    q, v = ctl.initial_state()
    res = simulate(bm, q, v, ctl, steps=1)
    assert res.steps_completed == 1
    return bm, res, gait_from_result(bm, res, "robots/urdf/semi_compass.urdf")


def raw():
    return copy.deepcopy(demo_gait()[2].to_dict())


def test_round_trip_keeps_every_field(tmp_path):
    bm, res, g = demo_gait()
    path = write_gait(g, tmp_path / "g.json")
    g2 = read_gait(path)
    assert g2.to_dict() == json.loads(json.dumps(g.to_dict()))
    assert json.loads(path.read_text())["schema"] == SCHEMA
    check_claims(g2, bm.total_mass)


def test_claims_match_the_simulation():
    bm, res, g = demo_gait()
    # energy by the trapezoid rule over 1 ms samples vs the simulator's integrated Eq. 11
    assert g.energy == pytest.approx(res.total_work, rel=2e-3)
    assert g.stride >= 0.05 and g.velocity == pytest.approx(g.stride / g.period)  # the demo search accepts >= 5 cm
    assert g.cot == pytest.approx(g.energy / (bm.total_mass * bm.gravity * g.stride))
    assert [p.name for p in g.phases] == [p.name for p in bm.mechanism.phases]
    assert [p.locked for p in g.phases] == [p.locked for p in bm.mechanism.phases]


def test_a_tampered_claim_is_caught():
    bm, _res, g = demo_gait()
    d = raw()
    d["cot"] *= 0.97  # e.g. a smoothed |power| that under-reports the exact COT
    with pytest.raises(GaitFileError, match="cot"):
        check_claims(gait_from_dict(d), bm.total_mass)
    d = raw()
    d["phases"][0]["tau"][10][2] += 0.5
    with pytest.raises(GaitFileError, match="energy"):
        check_claims(gait_from_dict(d), bm.total_mass)


@pytest.mark.parametrize("edit,field", [
    (lambda d: d.update(schema="biped-gait/0"), "schema"),
    (lambda d: d.pop("stride"), "stride"),
    (lambda d: d.update(cot=float("nan")), "cot"),
    (lambda d: d.update(actuated=["hip_left", "elbow"]), "actuated"),
    (lambda d: d.update(springs=[{"joint": "nope", "stiffness": 2000.0, "rest": 0.0, "damping": 0.0}]),
     r"springs\[0\].joint"),
    (lambda d: d.update(springs=[{"joint": "knee_left", "rest": 0.0, "damping": 0.0}]), r"springs\[0\]"),
    (lambda d: d["phases"][0].pop("tau"), r"phases\[0\] \(single_support_kneed\).tau"),
    (lambda d: d["phases"][0]["q"][3].append(0.0), r"phases\[0\] \(single_support_kneed\).q"),
    (lambda d: d["phases"][0]["locked"].append("wrist"), "locked"),
    (lambda d: d["phases"][0]["tau"][5].__setitem__(0, 1.0), "unactuated"),
    (lambda d: d["phases"][0]["t"].__setitem__(5, d["phases"][0]["t"][4]), "increase"),
    (lambda d: [d["phases"][0][k].pop(5) for k in ("t", "q", "v", "tau")], "1 ms"),
    (lambda d: d.update(phases=[]), "phases"),
    (lambda d: d.update(tracking_gains=[0.2]), "tracking_gains"),
    (lambda d: d.update(tracking_gains={"friction_margin": None}), r"tracking_gains\.friction_margin"),
    (lambda d: d.update(tracking_gains={"friction_margin": float("nan")}), r"tracking_gains\.friction_margin"),
    # the friction margins: a fraction of mu in [0, 1) once read, in the convention the file names
    (lambda d: d.update(cone_margins="absolute"), "cone_margins"),
    (lambda d: d.update(tracking_gains={"friction_margin": 0.9}), r"tracking_gains\.friction_margin.*absolute"),
    (lambda d: d.update(tracking_gains={"friction_margin": 1.0}, cone_margins="relative"),
     r"tracking_gains\.friction_margin"),
    (lambda d: d.update(tracking_gains={"friction_margin": "tight"}), r"tracking_gains\.friction_margin"),
    (lambda d: d.update(tracking_gains={"impulse_margin": 0.02}, cone_margins="relative"),
     r"tracking_gains\.impulse_margin.*impulse_friction_margin"),
    (lambda d: d.update(tracking_gains={"impulse_friction_margin": 0.02}), r"tracking_gains\.impulse_friction_margin"),
])
def test_malformed_files_name_the_field(edit, field):
    d = raw()
    edit(d)
    with pytest.raises(GaitFileError, match=field):
        gait_from_dict(d)


def test_a_file_without_cone_margins_has_absolute_controller_margins_converted_when_read():
    """The files written before the relative convention (no ``cone_margins``) asked for the QP's cone
    mu - margin: read, friction_margin 0.2 at mu 0.8 is the relative 0.25 (0.6 either way) and
    impulse_margin 0.02 the impulse_friction_margin 0.025; a file marked ``"cone_margins":
    "relative"`` (as biped optimize --tracking-gain writes) is read as it is."""
    d = raw()
    assert d["friction"] == 0.8
    d["tracking_gains"] = {"friction_margin": 0.2, "impulse_margin": 0.02, "kp": 300.0, "phase_variable": "time"}
    old = tracking_gains(gait_from_dict(copy.deepcopy(d)))
    assert old == {"friction_margin": 0.25, "impulse_friction_margin": pytest.approx(0.025, abs=1e-15),
                   "kp": 300.0, "phase_variable": "time"}
    assert old["friction_margin"] == 0.2 / 0.8 and old["impulse_friction_margin"] == 0.02 / 0.8
    d["tracking_gains"] = {"friction_margin": 0.25, "impulse_friction_margin": 0.025}
    d["cone_margins"] = "relative"
    assert tracking_gains(gait_from_dict(d)) == {"friction_margin": 0.25, "impulse_friction_margin": 0.025}
    # the committed step-ready semi_compass gait is marked: its 0.6 mu cone is 0.25 relative
    step = read_gait(Path(__file__).resolve().parents[1] / "gaits" / "robust" / "semi_compass_step.json")
    assert step.extra["cone_margins"] == "relative" and tracking_gains(step) == {"friction_margin": 0.25}
    assert step.friction * (1 - 0.25) == step.friction - 0.2  # the cone it held before, exactly


def test_read_errors(tmp_path):
    with pytest.raises(GaitFileError, match="no such"):
        read_gait(tmp_path / "none.json")
    bad = tmp_path / "bad.json"
    bad.write_text("{ not json")
    with pytest.raises(GaitFileError, match="JSON"):
        read_gait(bad)


def test_error_is_recomputed_from_the_samples():
    bm, _res, g = demo_gait()
    assert recompute_error(g, bm) == pytest.approx(g.error)
    assert g.error > 0.1  # the demo step is not periodic


def test_relabelling_twice_is_a_double_stride_shift_after_a_take_off():
    """kneed ends on a take-off (no impulse): relabelling twice returns the state, base_x moved
    back by two strides."""
    bm = load_model("kneed")
    rng = np.random.default_rng(1)
    q, v = rng.standard_normal(bm.nv), rng.standard_normal(bm.nv)
    q1, v1 = relabelled_end_state(bm, q, v, 0.3)
    q2, v2 = relabelled_end_state(bm, q1, v1, 0.3)
    e = np.zeros(bm.nv)
    e[bm.idx("base_x")] = 0.6
    np.testing.assert_allclose(q2, q - e, atol=1e-15)
    np.testing.assert_allclose(v2, v, atol=1e-15)
    assert periodic_error(bm, q1, v1, q, v, 0.3) == pytest.approx(0.0, abs=1e-14)


def _springy(stiffness=None):
    g = read_gait("gaits/springy_shin.json")
    if stiffness is not None:
        for s, k in zip(g.springs, np.broadcast_to(stiffness, len(g.springs))):
            s["stiffness"] = float(k)
    return g


def test_a_gait_s_model_has_the_file_s_springs():
    bm = load_model("springy_shin")
    assert model_for_gait(bm, _springy()) is bm and spring_mismatch(bm, _springy()) is None
    g = _springy(4500.0)
    assert "springs[0].stiffness" in spring_mismatch(bm, g)
    m = model_for_gait(bm, g)
    assert [s.stiffness for s in m.springs] == [4500.0, 4500.0] and spring_mismatch(m, g) is None
    assert m.total_mass == bm.total_mass and m.joint_names == bm.joint_names
    with pytest.raises(GaitFileError, match=r"springs\[\*\]\.stiffness"):
        file_stiffness(_springy([3000.0, 4000.0]))
    # a rigid mechanism's file has no springs: nothing to change
    kneed = load_model("kneed")
    assert model_for_gait(kneed, read_gait("gaits/kneed.json")) is kneed
