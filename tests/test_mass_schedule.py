"""A multi-mass gait file's members: validated on load, blended by the mass estimate, and tracked
at the controller's estimate. (That each exported member is a gait of its own robot, replayed
open loop on it: ``tests/test_multi_plant.py``'s slow coupled solve.)"""

import copy
import json
from pathlib import Path

import numpy as np
import pytest

from biped.control.formats.gait import GaitFileError, gait_from_dict, member_gaits, member_record, read_gait
from biped.control.optimize.multi_plant import mass_scaled_models
from biped.control.track.mass_schedule import MassScheduledReference, mass_schedule
from biped.control.track.reference import GaitReference
from biped.control.track.wbc import WBCGains, WholeBodyController
from biped.dynamics.model import load_model

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def two_member_file():
    """gaits/semi_telescopic.json with a made-up x1.2 member (its torques x1.2, the base 1 mm
    lower): a file of the right structure, not a gait of the heavier robot."""
    raw = json.loads((ROOT / "gaits" / "semi_telescopic.json").read_text())
    g = gait_from_dict(raw)
    heavy = copy.deepcopy(g)
    iz = g.joints.index("base_z")
    for p in heavy.phases:
        p.tau = 1.2 * p.tau
        p.q = p.q.copy()
        p.q[:, iz] -= 1e-3
    raw["members"] = [member_record(heavy, 1.2)]
    return raw


def test_members_are_validated_on_load_naming_the_field(two_member_file):
    g = gait_from_dict(two_member_file)
    scales = [s for s, _ in member_gaits(g)]
    assert scales == [1.0, 1.2]
    assert np.array_equal(member_gaits(g)[1][1].phases[0].tau, 1.2 * g.phases[0].tau)
    for change, field in [
        (lambda m: m.update(mass_scale=1.0), r"members\[0\]: mass_scale"),
        (lambda m: m.update(mass_scale=-1.0), r"members\[0\]: mass_scale"),
        (lambda m: m.pop("cot"), r"members\[0\]: cot"),
        (lambda m: m["phases"].pop(), r"members\[0\]: phases"),
        (lambda m: m["phases"][0].update(q=[[0.0]]), r"members\[0\]: phases\[0\] \(\w+\)\.q"),
        (lambda m: m["phases"][1]["tau"][0].__setitem__(0, 1.0), r"members\[0\]: phases\[1\] \(\w+\)\.tau"),
    ]:
        raw = copy.deepcopy(two_member_file)
        change(raw["members"][0])
        with pytest.raises(GaitFileError, match=field):
            gait_from_dict(raw)
    raw = copy.deepcopy(two_member_file)
    raw["members"] = {"mass_scale": 1.2}
    with pytest.raises(GaitFileError, match="members: expected a list"):
        gait_from_dict(raw)


def test_the_schedule_blends_the_members_linearly_in_the_mass_scale(two_member_file):
    g = gait_from_dict(two_member_file)
    bm = load_model("semi_telescopic")
    sched = MassScheduledReference(bm, g)
    nominal = sched.at(1.0)
    assert nominal is sched.nominal and nominal.mass_scale == 1.0
    heavy_model = mass_scaled_models(bm, [1.2])[0]
    heavy = GaitReference(heavy_model, member_gaits(g)[1][1])  # the member's own reference on its robot
    at_member = sched.at(1.2)
    assert at_member.mass_scale == pytest.approx(1.2)
    for k in range(len(g.phases)):
        assert np.allclose(at_member.table[k], heavy.table[k], rtol=0, atol=1e-12)
        mid = sched.at(1.1).table[k]
        assert np.allclose(mid, 0.5 * (nominal.table[k] + heavy.table[k]), rtol=0, atol=1e-12)
    # the base 1 mm lower in the member: the blend's stance toe and hip phase variable follow
    iz = bm.idx("base_z")
    assert sched.at(1.1).table[0][0, iz] == pytest.approx(nominal.table[0][0, iz] - 0.5e-3, abs=1e-12)
    assert sched.at(1.1).stance_toe[0][1] == pytest.approx(nominal.stance_toe[0][1] - 0.5e-3, abs=1e-12)
    # outside the members: the nearest one, its own scale recorded (the controller scales by s / it)
    assert sched.at(1.5) is sched.at(1.2) and sched.at(0.8) is nominal
    assert sched.at(1.1001) is sched.at(1.1)  # cached per 1/400 of s
    assert mass_schedule(bm, g, mass_rate=0.0) is None
    assert mass_schedule(bm, read_gait(ROOT / "gaits" / "semi_telescopic.json"), mass_rate=2.0) is None


def test_the_controller_tracks_the_members_blend_at_its_estimate(two_member_file):
    g = gait_from_dict(two_member_file)
    bm = load_model("semi_telescopic")
    sched = MassScheduledReference(bm, g)
    with pytest.raises(ValueError, match="mass_rate"):
        WholeBodyController(bm, sched.nominal, WBCGains(), schedule=sched)
    ctrl = WholeBodyController(bm, sched.nominal, WBCGains(mass_rate=2.0), schedule=sched)
    q, v = sched.nominal.initial_state()
    contacts = frozenset({"toe_left"})
    ctrl.compute(0.0, q, v, contacts, frozenset())
    ctrl._mass.update = lambda key, v: 1.1  # the estimate has reached x1.1
    ctrl.after_tick()
    assert ctrl.ref is sched.at(1.1) and ctrl.tracker.ref is ctrl.ref
    assert ctrl._stance_ref[0] == pytest.approx(list(sched.at(1.1).stance_toe[0]))
    tau = ctrl.compute(1e-3, q, v, contacts, frozenset())
    assert ctrl.info.ok and np.all(np.isfinite(tau))


@pytest.mark.parametrize("name", ["semi_telescopic_mass", "semi_telescopic_step"])
def test_each_member_of_a_committed_multi_mass_gait_is_a_gait_of_its_robot(name):
    """Every member of gaits/robust/NAME.json, replayed open loop on the robot
    with its link masses (the hybrid simulator detecting the events), completes the step at the
    member's phase times with its stride: the member's samples are that robot's dynamics. The
    members share the phase times and differ in their passive motion (the springs do not scale)."""
    from biped.control.open_loop.gait import GaitReplay
    from biped.dynamics.replay import simulate

    g = read_gait(ROOT / "gaits" / "robust" / f"{name}.json")
    members = member_gaits(g)
    assert [s for s, _ in members] == [0.9, 1.0, 1.1]
    bm = load_model("semi_telescopic")
    ix, iz = bm.idx("base_x"), bm.idx("base_z")
    for (s, mg), robot in zip(members, mass_scaled_models(bm, [s for s, _ in members])):
        replay = GaitReplay(robot, mg)
        res = simulate(robot, *replay.initial_state(), replay, steps=1)
        assert res.steps_completed == 1 and not res.flags, (s, res.flags)
        ends = [e.t for e in res.events if not e.kind.startswith("stop_")]
        assert ends == pytest.approx([p.t[-1] for p in mg.phases], abs=1e-3), s
        st = res.stacked()
        assert st["q"][-1, ix] - st["q"][0, ix] == pytest.approx(mg.stride, rel=5e-3), s
    light, _, heavy = (m for _, m in members)
    for a, b in zip(light.phases, heavy.phases):
        assert a.t[-1] - a.t[0] == pytest.approx(b.t[-1] - b.t[0], abs=1e-6)
    assert np.max(np.abs(light.phases[0].q[:, iz] - heavy.phases[0].q[:, iz])) > 1e-4
