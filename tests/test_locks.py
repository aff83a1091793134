"""Locks that say what they are (issue 27): the sign convention of a lock's force, the NLP's lock
rows, the gait checker's lock violations and the rigid plant's release of a lock that cannot hold."""

import dataclasses
import math

import numpy as np
import pinocchio as pin
import pytest

from biped.control.formats.gait import read_gait
from biped.control.formats.gait_check import lock_forces, lock_violations
from biped.dynamics.model import load_model
from biped.dynamics.phase import forward_dynamics
from biped.robots.mechanisms import STOP, ConstraintSet, Lock, ScheduleError, schedule_from_dict


def with_locks(bm, **locks):
    """``bm`` whose schedule declares these locks (family -> Lock) instead of its own."""
    return dataclasses.replace(bm, mechanism=dataclasses.replace(bm.mechanism, locks=tuple(sorted(locks.items()))))


def test_a_stop_only_pushes_and_a_latch_also_holds_a_pull_up_to_its_capacity():
    assert STOP.force_bounds() == (0.0, math.inf)
    assert Lock("latch", 5.0).force_bounds() == (-5.0, math.inf)
    assert STOP.violation(0.3) == 0.0 and STOP.violation(-0.3) == pytest.approx(0.3)
    assert Lock("latch", 5.0).violation(-4.9) == 0.0 and Lock("latch", 5.0).violation(-5.5) == pytest.approx(0.5)
    assert Lock("latch", 5.0).violation(50.0) == 0.0  # a push is the stop's under the latch


def test_a_latch_needs_a_capacity_and_a_stop_has_none():
    raw = {"mechanism": "semi_compass", "phase": [{"name": "a", "contacts": ["toe_left"], "locked": [],
                                                   "motors": [], "end": {"event": "touch_down",
                                                                         "target": "toe_right"}}]}
    names, toes = ("base_x", "base_z", "hip_left", "knee_left", "hip_right", "knee_right"), ("toe_left", "toe_right")
    with pytest.raises(ScheduleError, match="locks.knee.capacity: required"):
        schedule_from_dict({**raw, "locks": {"knee": {"kind": "latch"}}}, names, toes, "s")
    with pytest.raises(ScheduleError, match="locks.knee.capacity: a stop only pushes"):
        schedule_from_dict({**raw, "locks": {"knee": {"kind": "stop", "capacity": 1.0}}}, names, toes, "s")


@pytest.mark.parametrize("path", ["gaits/springy_shin.json", "gaits/robust/semi_telescopic_step.json",
                                  "gaits/semi_compass.json"])
def test_the_lock_force_is_the_force_the_joint_needs_to_stay_on_its_stop(path):
    """The sign convention by an independent derivation: with one lock row removed, the free
    joint's acceleration a_free and the lock's force f satisfy f = -a_free / G, where G > 0 is the
    joint's inverse effective inertia in the remaining constraint set (the Schur complement of the
    KKT system). So f > 0 (a stop pushing) is exactly the case where the joint, let go, would move
    into its stop (q < 0, through the limit) and f < 0 (a pull) where it would leave it."""
    from biped.control.formats.gait import model_for_gait
    from biped.dynamics.constraints import constraint_jacobian

    gait = read_gait(path)
    bm = model_for_gait(load_model(gait.mechanism), gait)
    data = bm.create_data()
    checked = 0
    for p, ph in enumerate(gait.phases):
        cset = bm.mechanism.phases[p].constraints
        nc = 2 * len(cset.contacts)
        for k in range(0, len(ph.t), 40):
            q, v, tau = ph.q[k], ph.v[k], ph.tau[k]  # forward_dynamics adds the springs
            locked = forward_dynamics(bm, data, q, v, tau, cset)
            for i, j in enumerate(cset.locked):
                rest = ConstraintSet(cset.contacts, tuple(x for x in cset.locked if x != j))
                free = forward_dynamics(bm, data, q, v, tau, rest)
                # G = e_j^T (M^-1 - M^-1 J^T (J M^-1 J^T)^-1 J M^-1) e_j on the remaining rows
                pin.computeAllTerms(bm.model, data, q, v)
                Minv = np.linalg.inv(data.M)
                J = constraint_jacobian(bm, data, rest)
                P = Minv - (Minv @ J.T @ np.linalg.solve(J @ Minv @ J.T, J @ Minv) if len(J) else 0.0)
                G = P[bm.idx(j), bm.idx(j)]
                assert G > 0
                f, a = locked.forces[nc + i], free.qdd[bm.idx(j)]
                assert f == pytest.approx(-a / G, rel=1e-6, abs=1e-8)
                checked += 1
    assert checked >= 10


def test_every_committed_gait_keeps_its_locks_within_their_declaration():
    """scripts/check_locks.py over the committed files: a stop only pushes, a latch within its capacity."""
    import glob

    files = sorted(glob.glob("gaits/*.json") + glob.glob("gaits/robust/*.json") + glob.glob("gaits/seeds/*.json"))
    assert len(files) == 17
    for f in files:
        gait = read_gait(f)
        assert lock_violations(load_model(gait.mechanism), gait) == [], f


def test_the_checker_names_the_joint_the_phase_and_the_force_of_a_stop_that_pulls():
    """semi_telescopic_step.json's swing shin is pulled onto its stop late in the kneed swing
    (about -1.9 N): with the shin declared a stop, the checker reports it at its worst sample; with
    a knee latch of 1 N m, the stance knee's -4.8 N m pull of the straight swing too."""
    gait = read_gait("gaits/robust/semi_telescopic_step.json")
    bm = load_model("semi_telescopic")
    forces = lock_forces(bm, gait)
    shin = forces[("single_support_kneed", "shin_right")]
    stop_shin = with_locks(bm, knee=Lock("latch", 10.0), shin=STOP)
    (v,) = lock_violations(stop_shin, gait)
    assert (v.phase, v.joint, v.kind, v.bound) == ("single_support_kneed", "shin_right", "stop", 0.0)
    assert v.force == pytest.approx(shin.min()) and v.force < -1.0
    assert "shin_right" in v.message() and "single_support_kneed" in v.message() and f"{v.force:+.4g}" in v.message()
    weak = lock_violations(with_locks(bm, knee=Lock("latch", 1.0), shin=Lock("latch", 5.0)), gait)
    knees = {(x.phase, x.joint) for x in weak}
    assert ("single_support_straight", "knee_left") in knees
    assert all(x.force < -1.0 and x.bound == -1.0 for x in weak)
    straight = forces[("single_support_straight", "knee_left")]
    assert [x.force for x in weak if x.phase == "single_support_straight" and x.joint == "knee_left"] == [
        pytest.approx(straight.min())]


def _nlp(bm, **kw):
    from biped.control.optimize.nlp import GaitNLP, TranscriptionOptions

    return GaitNLP(bm, TranscriptionOptions(segments=4, substeps=1, **{"lock_limits": True, **kw}))


def test_the_nlp_has_a_lock_row_per_locked_joint_and_node_with_the_declared_bounds():
    bm = load_model("semi_telescopic")
    nlp = _nlp(bm)
    blocks = [b for b in nlp.row_blocks if b.family == "lock"]
    for p, ph in enumerate(nlp.phases):
        mine = [b for b in blocks if b.phase == ph.name]
        assert [b.node for b in mine] == list(range(5))
        for b in mine:
            assert b.names == [f"lock[{ph.name},{b.node}].{j}" for j in ph.locked]
            assert b.lower.tolist() == [bm.mechanism.lock(j).force_bounds()[0] for j in ph.locked]
            assert np.all(np.isinf(b.upper))
    stop = _nlp(with_locks(bm, knee=Lock("latch", 10.0), shin=STOP))
    lower = {n: lo for b in stop.row_blocks if b.family == "lock" for n, lo in zip(b.names, b.lower)}
    assert lower["lock[single_support_kneed,0].shin_right"] == 0.0
    assert lower["lock[single_support_kneed,0].knee_left"] == -10.0
    assert not [b for b in _nlp(bm, lock_limits=False).row_blocks if b.family == "lock"]
    from biped.control.optimize.nlp import GaitNLP, TranscriptionOptions

    default = GaitNLP(bm, TranscriptionOptions(segments=4, substeps=1))  # off unless asked
    assert not [b for b in default.row_blocks if b.family == "lock"]
    assert not [b for b in _nlp(load_model("kneed")).row_blocks if b.family == "lock"]  # nothing locked


def test_the_nlp_lock_rows_are_the_lock_forces_of_the_node_states():
    """At a gait's nodes (its guess) the rows' values are the checker's lock forces there."""
    from biped.control.optimize.initial_guess import guess_from_gait

    gait = read_gait("gaits/semi_compass.json")
    bm = load_model("semi_compass")
    nlp = _nlp(bm)
    z = guess_from_gait(nlp, gait)
    data = bm.create_data()
    for b in (b for b in nlp.row_blocks if b.family == "lock"):
        p = [ph.name for ph in nlp.phases].index(b.phase)
        x = z[nlp.X_idx[p][b.node]]
        u = z[nlp.U_idx[p][b.node]]
        tau = nlp.full_tau(p, u) + nlp.spring_tau(x[: nlp.nv], None)
        cs = nlp.phases[p].constraints
        want = forward_dynamics(bm, data, x[: nlp.nv], x[nlp.nv:], tau, cs).forces[2 * len(cs.contacts):]
        assert np.allclose(b.values(z), want, atol=1e-9)


def _open_loop(bm, gait, t_end):
    """The rigid plant driven by the gait file's torques (1 ms zero-order hold) from its first sample."""
    from biped.dynamics.plant import Plant

    ph = gait.phases[0]
    plant = Plant(bm, ph.q[0], ph.v[0])
    events = []
    while plant.failed is None and plant.t < t_end:
        g = gait.phases[plant.k]
        i = min(int(np.searchsorted(g.t, plant.t)), len(g.t) - 1)
        events += plant.advance(g.tau[i], 1e-3)
    return plant, events


def test_the_rigid_plant_lets_a_pulling_stop_go_and_holds_it_again_at_its_stop():
    """semi_telescopic_step.json open loop on the rigid plant: with the shin declared a stop, its
    lock lets go where the gait pulls the swing shin (a lock_release event, shin free), and the
    lower shin strikes its stop again (a stop_strike, held again); with the declared 5 N latch it
    holds through the kneed swing."""
    gait = read_gait("gaits/robust/semi_telescopic_step.json")
    bm = load_model("semi_telescopic")
    t_release = float(gait.phases[0].t[lock_forces(bm, gait)[("single_support_kneed", "shin_right")].argmin()])
    stop = with_locks(bm, knee=Lock("latch", 10.0), shin=STOP)
    plant, events = _open_loop(stop, gait, t_release + 0.03)
    kinds = [(e.kind, e.target) for e in events]
    assert ("lock_release", "shin_right") in kinds
    i = kinds.index(("lock_release", "shin_right"))
    assert ("stop_strike", "shin_right") in kinds[i:]
    assert events[i].t < t_release  # the force crosses 0 before its worst sample
    _, held = _open_loop(bm, gait, t_release + 0.03)
    assert not [e for e in held if e.kind in ("lock_release", "latch_slip")]


def test_a_latch_past_its_capacity_slips_on_the_rigid_plant():
    """semi_telescopic_step.json's stance knee is pulled at -3.4 to -4.8 N m through the straight
    swing: a 1 N m knee latch slips there (a latch_slip event of knee_left)."""
    gait = read_gait("gaits/robust/semi_telescopic_step.json")
    bm = with_locks(load_model("semi_telescopic"), knee=Lock("latch", 1.0), shin=Lock("latch", 5.0))
    t_straight = float(gait.phases[1].t[0])
    _, events = _open_loop(bm, gait, t_straight + 0.01)
    slips = [e for e in events if e.kind == "latch_slip"]
    assert slips and slips[0].target == "knee_left" and slips[0].phase_before in (
        "single_support_kneed", "single_support_straight")
