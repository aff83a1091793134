"""Plastic impact maps by invariants, for every touch-down, knee lock and stop strike of the
schedules: J v+ = 0, M (v+ - v-) = J^T Lambda, kinetic energy lost (= the kinetic energy of the
velocity jump), one-sided impulses, and the ImpactError cases."""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest
from states import (
    MECHANISMS,
    TD_JOINTS,
    impact_events,
    lock_state,
    model,
    phase_id,
    project_velocity,
    stop_strike_state,
    toe_velocity,
    touch_down_state,
)

from biped.dynamics.constraints import jacobian_at
from biped.dynamics.hybrid import Tolerances
from biped.dynamics.impact import ImpactError, impact_map, lock_map, release_pulled_toes, touch_down_map
from biped.dynamics.phase import row_names

EVENTS = impact_events()

# Pre-impact states whose touch-down is admissible (every held toe pushed, not pulled). For the
# kneed robot a swing toe coming straight down pulls the old stance toe (see the error test):
# these states have a bent swing knee and the toe moving forward and down.
GOOD_TOUCH_DOWN = {
    "kneed": dict(joints={**TD_JOINTS, "knee_right": 0.6}, toe_velocity_target=(0.4, -0.3)),
    "springy_shin": dict(joints=TD_JOINTS, toe_velocity_target=(0.06, -0.3)),
    "semi_telescopic": dict(joints=TD_JOINTS, toe_velocity_target=(0.06, -0.3)),
    "semi_compass": dict(joints=TD_JOINTS, toe_velocity_target=(0.0, -0.3)),
}


def event_args(bm, k):
    """What the simulator passes to the map of the event that ends phase k."""
    mech = bm.mechanism
    phase = mech.phases[k]
    cset = mech.impact_constraints(k)
    released = tuple(c for c in phase.contacts if c not in cset.contacts)
    stops = tuple(j for j in phase.locked if j.startswith("shin_") and j not in cset.locked)
    return phase, cset, released, stops


def pre_impact(bm, k):
    phase = bm.mechanism.phases[k]
    if phase.end.kind == "touch_down":
        return touch_down_state(bm, k, **GOOD_TOUCH_DOWN[bm.name])
    if len(phase.contacts) == 2:  # a double support that ends at the rear spring's stop
        return stop_strike_state(bm, k, rate=-1.0)
    return lock_state(bm, k, rate=-1.0)


def apply_map(bm, k, q, v):
    """Run the event's map; return (result, the constraint set actually held)."""
    phase, cset, released, stops = event_args(bm, k)
    data = bm.create_data()
    if phase.end.kind == "touch_down":
        return touch_down_map(bm, data, q, v, cset, phase.end.target, released, stops)
    # the plastic map's invariants hold whether or not the held toes are pushed (their sign is
    # the subject of its own tests below), so no impulse check here
    return lock_map(bm, data, q, v, cset, phase.end.target, impulse_tol=np.inf), cset


def check_plastic_impact(bm, q, v_minus, res, held):
    """The invariants every plastic impact must satisfy; returns (M, J)."""
    data = bm.create_data()
    M = pin.crba(bm.model, data, q)
    J = jacobian_at(bm, data, q, held)
    dv = res.v_plus - v_minus
    assert res.rows == tuple(row_names(held))
    assert np.max(np.abs(J @ res.v_plus)) < 1e-10
    assert np.max(np.abs(M @ dv - J.T @ res.impulse)) < 1e-10
    ke0, ke1 = 0.5 * v_minus @ M @ v_minus, 0.5 * res.v_plus @ M @ res.v_plus
    assert res.kinetic_before == pytest.approx(ke0, rel=1e-12)
    assert res.kinetic_after == pytest.approx(ke1, rel=1e-12)
    assert res.energy_loss >= 0.0
    # Kelvin's theorem for a plastic impact: the loss is the kinetic energy of the velocity jump
    assert res.energy_loss == pytest.approx(0.5 * dv @ M @ dv, rel=1e-9, abs=1e-14)
    return M, J


@pytest.mark.parametrize("item", EVENTS, ids=phase_id)
def test_impact_invariants(item):
    m, k = item
    bm = model(m)
    q, v = pre_impact(bm, k)
    phase = bm.mechanism.phases[k]
    res, held = apply_map(bm, k, q, v)
    M, J = check_plastic_impact(bm, q, v, res, held)
    assert np.max(np.abs(J @ v)) > 1e-2  # v- violates the new constraints ...
    assert res.energy_loss > 1e-6  # ... so energy is really lost
    if phase.end.kind == "touch_down":
        assert toe_velocity(bm, q, v, phase.end.target)[1] < 0  # the toe comes down
        assert res.toe_impulse(phase.end.target)[1] > 0
        for toe in held.contacts:
            assert res.toe_impulse(toe)[1] >= 0.0
        _, _, released, _ = event_args(bm, k)
        for toe in released:
            assert toe_velocity(bm, q, res.v_plus, toe)[1] >= 0.0
    else:
        j = bm.idx(phase.end.target)
        assert res.lock_impulse(phase.end.target) > 0
        assert abs(res.v_plus[j]) < 1e-12
        _, _, released, _ = event_args(bm, k)
        for toe in released:  # a stop strike that is a take-off: the toe leaves the ground
            assert toe_velocity(bm, q, v, toe)[1] == pytest.approx(0.0, abs=1e-12)
            assert toe_velocity(bm, q, res.v_plus, toe)[1] > 0.0


@pytest.mark.parametrize("item", EVENTS, ids=phase_id)
def test_map_is_a_projection(item):
    """A velocity already on the new constraint manifold goes through unchanged, with no impulse
    and no loss; applying the map twice equals applying it once."""
    m, k = item
    bm = model(m)
    q, v = pre_impact(bm, k)
    _, cset, _, _ = event_args(bm, k)
    data = bm.create_data()
    w = project_velocity(bm, q, v, cset)
    res = impact_map(bm, data, q, w, cset)
    np.testing.assert_allclose(res.v_plus, w, atol=1e-12)
    assert np.max(np.abs(res.impulse)) < 1e-12
    assert abs(res.energy_loss) < 1e-12
    first, held = apply_map(bm, k, q, v)
    again = impact_map(bm, data, q, first.v_plus, held)
    np.testing.assert_allclose(again.v_plus, first.v_plus, atol=1e-12)


def test_touch_down_with_pulling_impulse_raises():
    """kneed: the swing toe coming down onto the ground while moving forward, with the swing knee
    bent 0.3 rad, would need the ground to pull the held old stance toe."""
    bm = model("kneed")
    k = 0
    q, v = touch_down_state(bm, k, toe_velocity_target=(0.3, -0.3))
    phase, cset, released, stops = event_args(bm, k)
    raw = impact_map(bm, bm.create_data(), q, v, cset)
    assert raw.toe_impulse("toe_left")[1] < -0.1  # the impulse really pulls
    check_plastic_impact(bm, q, v, raw, cset)
    with pytest.raises(ImpactError, match="pulling ground impulse"):
        touch_down_map(bm, bm.create_data(), q, v, cset, "toe_right", released, stops)


def test_semi_compass_released_toe_driven_into_ground_raises():
    """semi_compass: at rest on a straight stance leg, the swing toe touching down would drive the
    released old stance toe into the ground (the support transfer does not hold)."""
    bm = model("semi_compass")
    k = 1
    q, v = touch_down_state(bm, k, toe_velocity_target=(0.0, -0.3), rates={"hip_left": 0.0})
    phase, cset, released, stops = event_args(bm, k)
    assert released == ("toe_left",)
    raw = impact_map(bm, bm.create_data(), q, v, cset)
    assert raw.toe_impulse("toe_right")[1] > 0  # not an adhesive impact ...
    assert toe_velocity(bm, q, raw.v_plus, "toe_left")[1] < -1e-3  # ... but the old toe goes down
    with pytest.raises(ImpactError, match="into the ground"):
        touch_down_map(bm, bm.create_data(), q, v, cset, "toe_right", released, stops)
    # the admissible state (stance leg rotating forward) passes
    q2, v2 = touch_down_state(bm, k, **GOOD_TOUCH_DOWN["semi_compass"])
    res, held = touch_down_map(bm, bm.create_data(), q2, v2, cset, "toe_right", released, stops)
    assert toe_velocity(bm, q2, res.v_plus, "toe_left")[1] > 0


@pytest.mark.parametrize("item", [e for e in EVENTS if model(e[0]).mechanism.phases[e[1]].end.kind != "touch_down"],
                         ids=phase_id)
def test_lock_moving_out_of_the_stop_raises(item):
    m, k = item
    bm = model(m)
    phase, cset, _, _ = event_args(bm, k)
    q, v = lock_state(bm, k, rate=+1.0)  # moving away from the stop
    raw = impact_map(bm, bm.create_data(), q, v, cset)
    assert raw.lock_impulse(phase.end.target) < 0
    with pytest.raises(ImpactError, match="out of its stop"):
        lock_map(bm, bm.create_data(), q, v, cset, phase.end.target)


def test_springy_touch_down_holds_a_shin_pulled_beyond_its_stop():
    """springy_shin: a retracting swing leg (toe moving back and down) would be pulled beyond the
    shin's hard stop by the touch-down; the map holds the shin at the stop instead. (The window
    of such states with every impulse pushing is narrow: a slightly faster extension makes the
    rigid leg pull the new toe, an ImpactError.)"""
    bm = model("springy_shin")
    k = [p.name for p in bm.mechanism.phases].index("single_support")
    joints = {**TD_JOINTS, "hip_left": -0.22, "knee_left": 0.22, "knee_right": 0.096}
    q, v = touch_down_state(bm, k, toe_velocity_target=(-0.6, -0.214), joints=joints)
    phase, cset, released, stops = event_args(bm, k)
    assert stops == ("shin_right",) and "shin_right" not in cset.locked
    j = bm.idx("shin_right")
    assert q[j] == 0.0 and v[j] == 0.0
    free = impact_map(bm, bm.create_data(), q, v, cset)
    assert free.v_plus[j] < -1e-3  # the plain map would extend the shin through its stop
    res, held = touch_down_map(bm, bm.create_data(), q, v, cset, "toe_right", released, stops)
    assert held.locked == ("shin_right",) and held.contacts == cset.contacts
    check_plastic_impact(bm, q, v, res, held)
    assert abs(res.v_plus[j]) < 1e-12
    assert res.lock_impulse("shin_right") > 0  # the stop pushes
    for toe in held.contacts:
        assert res.toe_impulse(toe)[1] >= 0
    # the touch-down that compresses the shin keeps it free
    q2, v2 = touch_down_state(bm, k, **GOOD_TOUCH_DOWN["springy_shin"])
    res2, held2 = touch_down_map(bm, bm.create_data(), q2, v2, cset, "toe_right", released, stops)
    assert held2 == cset and res2.v_plus[j] > 0


def test_held_toe_impulse_tolerance_is_the_callers():
    """The strict rule by default (a pulling held-toe impulse is an ImpactError); a caller whose
    held toes sit behind a spring (impulse ~0 by design, the closed loop's drift) may pass a
    tolerance in N s, and the same touch-down is then accepted."""
    from biped.dynamics.impact import ImpactError, event_map

    bm = model("kneed")
    k = next(i for i, p in enumerate(bm.mechanism.phases) if p.end.kind == "touch_down")
    q, v = touch_down_state(bm, k)
    data = bm.create_data()
    with pytest.raises(ImpactError, match="pulling"):
        event_map(bm, data, k, q, v)
    res = event_map(bm, data, k, q, v, impulse_tol=1.0)
    lz = res.toe_impulse("toe_left")[1]
    assert -1.0 < lz < 0.0


@pytest.mark.parametrize("mech", ["springy_shin", "semi_telescopic"])
def test_a_grounded_springy_shin_striking_its_stop_would_pull_its_toe(mech):
    """The rear spring reaching its stop in double support while the leg still extends: the stop
    jerks the grounded lower shin up, so holding the rear toe would need a negative normal
    impulse (the ground would have to pull), an ImpactError, linear in the velocity. The
    schedule's event releases that toe instead (the strike is the rear leg's take-off): the map
    on the front toe and the lock is admissible and the released toe leaves the ground."""
    from biped.dynamics.impact import event_map
    from biped.robots.mechanisms import ConstraintSet

    bm = model(mech)
    k = next(i for i, p in enumerate(bm.mechanism.phases) if p.end.kind == "joint_stop")
    phase = bm.mechanism.phases[k]
    rear = "toe_" + phase.end.target.split("_", 1)[1]
    cset = bm.mechanism.impact_constraints(k)
    assert rear in phase.contacts and rear not in cset.contacts  # the schedule releases it
    held = ConstraintSet(cset.contacts + (rear,), cset.locked)
    data = bm.create_data()
    q, v = stop_strike_state(bm, k, rate=-0.3)
    assert np.max(np.abs(jacobian_at(bm, data, q, phase.constraints) @ v)) < 1e-12  # a real double support
    with pytest.raises(ImpactError, match=f"lock of {phase.end.target} needs a pulling ground impulse"):
        lock_map(bm, data, q, v, held, phase.end.target)
    fast = lock_map(bm, data, q, v, held, phase.end.target, impulse_tol=np.inf).toe_impulse(rear)[1]
    slow = lock_map(bm, data, q, 1e-3 * v, held, phase.end.target, impulse_tol=np.inf).toe_impulse(rear)[1]
    assert fast < -0.1 and slow == pytest.approx(1e-3 * fast, rel=1e-6)
    # the schedule's map: the rear toe released, lifting; the lock pushes; energy is lost
    res = event_map(bm, data, k, q, v, impulse_tol=np.inf)
    check_plastic_impact(bm, q, v, res, cset)
    assert res.lock_impulse(phase.end.target) > 0 and res.energy_loss > 0
    vx, vz = toe_velocity(bm, q, res.v_plus, rear)
    assert vz > 0.1 * 0.3  # the lower shin moves up with the leg
    # the front toe sits behind its own free spring: only its lower shin's swing loads it
    front = cset.contacts[0]
    assert np.linalg.norm(res.toe_impulse(front)) < 1e-2 * abs(fast)
    # a robot moving down into the ground as the spring strikes: the released toe would not lift
    falling = v.copy()
    falling[bm.idx("base_z")] -= 1.0
    with pytest.raises(ImpactError, match=f"would drive {rear} into the ground"):
        event_map(bm, data, k, q, falling, impulse_tol=np.inf)


@pytest.mark.parametrize("item", [e for e in EVENTS if model(e[0]).mechanism.phases[e[1]].end.kind != "touch_down"],
                         ids=phase_id)
def test_a_strikes_lock_impulse_has_the_sign_of_its_rate_into_the_stop(item):
    """Knee lock and stop strike: with the other held rows still before the impact, J v- is the
    strike rate alone, so the lock impulse is -[(J M^-1 J^T)^-1]_jj x rate, positive exactly when
    the joint moves into its stop (the gait NLP's rate row stands for it, no second row)."""
    m, k = item
    bm = model(m)
    phase = bm.mechanism.phases[k]
    cset = bm.mechanism.impact_constraints(k)
    data = bm.create_data()
    for rate in (-0.7, -0.05, 0.05, 0.7):
        if len(phase.contacts) == 2:
            q, v = stop_strike_state(bm, k, rate)
        else:
            q, v = lock_state(bm, k, rate)
        lam = impact_map(bm, data, q, v, cset).lock_impulse(phase.end.target)
        assert np.sign(lam) == -np.sign(rate) and abs(lam) > 1e-4 * abs(rate)


@pytest.mark.parametrize("mech", ["springy_shin", "semi_telescopic"])
@pytest.mark.parametrize("impulse_tol", [1e-9, 1e-3])
def test_release_pulled_toes_solves_the_unilateral_impact(mech, impulse_tol):
    """Both toes held through the rear spring's stop strike: the rear toe would be pulled (the test
    above). The unilateral solution releases it, and every toe ends either held with a pushing
    impulse or released and lifting (complementarity), in a plastic impact on the held set. Where
    the front toe's own ~1e-4 N s is within the tolerance it stays held, and the result is the
    schedule's map, which releases the rear toe by design (an independent construction)."""
    from biped.dynamics.impact import event_map
    from biped.robots.mechanisms import ConstraintSet

    bm = model(mech)
    k = next(i for i, p in enumerate(bm.mechanism.phases) if p.end.kind == "joint_stop")
    phase = bm.mechanism.phases[k]
    rear = "toe_" + phase.end.target.split("_", 1)[1]
    cset = bm.mechanism.impact_constraints(k)
    both = ConstraintSet(cset.contacts + (rear,), cset.locked)
    data = bm.create_data()
    q, v = stop_strike_state(bm, k, rate=-0.3)
    res = release_pulled_toes(bm, data, q, v, both, impulse_tol=impulse_tol)
    assert rear not in res.held_toes
    held = ConstraintSet(res.held_toes, both.locked)
    check_plastic_impact(bm, q, v, res, held)
    for toe in both.contacts:
        if toe in res.held_toes:
            assert res.toe_impulse(toe)[1] >= -impulse_tol
        else:
            assert toe_velocity(bm, q, res.v_plus, toe)[1] >= 0.0
    front = cset.contacts[0]
    schedule = event_map(bm, data, k, q, v, impulse_tol=np.inf)
    if abs(schedule.toe_impulse(front)[1]) <= impulse_tol:
        assert res.held_toes == (front,)
        assert np.max(np.abs(res.v_plus - schedule.v_plus)) < 1e-12
    # the strict map of the same set is an error, as before
    with pytest.raises(ImpactError, match="pulling"):
        lock_map(bm, data, q, v, both, phase.end.target)


@pytest.mark.parametrize("mech", ["kneed", "semi_compass", "springy_shin", "semi_telescopic"])
def test_push_response_is_the_held_push_per_newton_second_by_an_independent_derivation(mech):
    """The held impulse is the Schur-complement solution -(J M^-1 J^T)^-1 J M^-1 e_x (not the
    KKT solve the map uses), restricted to the toe's rows, and the free toe's vertical velocity is
    Pinocchio's frame velocity at the velocity the push gives with only the phase's locked joints
    held, M^-1 e_x - M^-1 Jl^T (Jl M^-1 Jl^T)^-1 Jl M^-1 e_x (a locked knee stays locked: before,
    the free velocity ignored the locks); the plant's push of P N s puts P times the held impulse
    on the toe, and a push that pulls the toe releases it, which the plant accepts iff it rises."""
    from states import single_support_state

    from biped.dynamics.impact import push_response
    from biped.dynamics.plant import Plant, PlantOptions

    bm = model(mech)
    cset = bm.mechanism.phases[0].constraints
    q, v = single_support_state(bm, cset)
    data = bm.create_data()
    r = push_response(bm, data, q, cset, "toe_left")
    M = pin.crba(bm.model, data, q)
    e = np.zeros(bm.nv)
    e[bm.idx("base_x")] = 1.0
    J = jacobian_at(bm, data, q, cset)
    Minv_e = np.linalg.solve(M, e)
    lam = -np.linalg.solve(J @ np.linalg.solve(M, J.T), J @ Minv_e)
    rows = row_names(cset)
    i = rows.index("toe_left.x")
    assert r.held == pytest.approx(lam[i: i + 2], abs=1e-12)
    v_free = Minv_e
    if cset.locked:
        Jl = np.zeros((len(cset.locked), bm.nv))
        for r_, j in enumerate(cset.locked):
            Jl[r_, bm.idx(j)] = 1.0
        v_free = Minv_e - np.linalg.solve(M, Jl.T) @ np.linalg.solve(Jl @ np.linalg.solve(M, Jl.T), Jl @ Minv_e)
    pin.forwardKinematics(bm.model, data, q, v_free)
    pin.updateFramePlacements(bm.model, data)
    vel = pin.getFrameVelocity(bm.model, data, bm.toe_frame["toe_left"], pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
    assert r.free_vz == pytest.approx(vel.linear[2], abs=1e-12)
    plant = Plant(bm, q, v)
    ev = plant.push(0.3)
    if r.held[1] > 0 and r.friction_ratio() <= bm.friction:
        assert plant.failed is None
        assert ev.impulse[i: i + 2] == pytest.approx(0.3 * r.held, abs=1e-12)
    pull = -0.3 if r.held[1] > 0 else 0.3  # the sign whose held impulse would pull the toe
    released = Plant(bm, q, v, PlantOptions(tol=Tolerances(hop_tol=0.0)))  # every release a hop: none held back as negligible
    released.push(pull)
    assert (released.failed is None) == (pull * r.free_vz >= 0.0)
    if released.failed is not None:
        assert released.failed.name == "push"
    with pytest.raises(ValueError, match="toe_right"):
        push_response(bm, data, q, cset, "toe_right")


def test_push_response_predicts_the_plants_verdict_on_impulsive_pushes_through_a_stance():
    """On single-support samples of two committed kneed gaits, the configuration-only response
    says what the plant's push of +-0.5 N s does: a forward push holds the toe iff its held impulse
    is inside the cone (else ``push_slip``), and a backward one (which would pull) hops iff the
    free toe rises (else the release drives it into the ground: ``push``). The robust gait is
    push-ready through its stance; the step-robust one is not past its first tenth."""
    from pathlib import Path

    from biped.control.formats.gait import read_gait
    from biped.dynamics.impact import push_response
    from biped.dynamics.plant import Plant

    root = Path(__file__).resolve().parents[1] / "gaits" / "robust"
    bm = model("kneed")
    data = bm.create_data()
    seen = set()
    for name in ("kneed.json", "kneed_steep.json"):
        ph = read_gait(root / name).phases[0]
        assert ph.name == "single_support" and ph.contacts == ("toe_left",)
        cset = bm.mechanism.phases[0].constraints
        for k in np.linspace(5, len(ph.t) - 40, 8).astype(int):
            q, v = ph.q[k], ph.v[k]
            r = push_response(bm, data, q, cset, "toe_left")
            assert r.held[1] > 0  # a forward push loads a stance toe below the hip
            fwd = Plant(bm, q, v)
            fwd.push(0.5)
            holds = r.friction_ratio() <= bm.friction
            assert (fwd.failed is None) == holds and (holds or fwd.failed.name == "push_slip")
            back = Plant(bm, q, v)
            back.push(-0.5)
            lifts = r.free_vz <= 0.0
            assert (back.failed is None) == lifts and (lifts or back.failed.name == "push")
            seen.add((name, holds, lifts))
    assert ("kneed.json", True, True) in seen and ("kneed_steep.json", False, False) in seen


@pytest.mark.parametrize("name", ["springy_shin.json", "robust/springy_shin.json", "robust/springy_shin_step.json",
                                  "semi_telescopic.json", "robust/semi_telescopic_mass.json",
                                  "robust/semi_telescopic_step.json"])
def test_behind_a_free_spring_the_push_that_presses_the_toe_slips_at_every_instant(name):
    """A stance toe behind a free springy shin: the spring passes no impulse along the shin (the
    lower shin's axial momentum stays zero while its toe is held), so a hip impulse's ground
    impulse on the toe is perpendicular to the shin's axis (the toe's velocity per unit of
    compression rate, a Jacobian column) and |L_x| / |L_z| = cot(angle from the vertical), > mu
    for every walking posture: at every single-support sample of the committed springy gaits
    the sign of push that presses the toe needs a ground impulse outside the cone, and the
    plant's push of 0.5 N s of that sign ends in ``push_slip`` (on a subsample), so no instant
    can take an impulsive push of either sign (``bench/push_admissibility.py``; the kneed
    push-ready gait can at every instant, the test below)."""
    from pathlib import Path

    from biped.control.formats.gait import read_gait
    from biped.dynamics.impact import push_response
    from biped.dynamics.plant import Plant

    g = read_gait(Path(__file__).resolve().parents[1] / "gaits" / name)
    bm = model(g.mechanism)
    data = bm.create_data()
    frame = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
    checked = 0
    for k, phase in enumerate(bm.mechanism.phases):
        if phase.contacts != ("toe_left",):
            continue
        cset = phase.constraints
        assert "shin_left" not in cset.locked
        ph = g.phases[k]
        for i, q in enumerate(ph.q):
            r = push_response(bm, data, q, cset, "toe_left")
            a = pin.getFrameJacobian(bm.model, data, bm.toe_frame["toe_left"], frame)[0:3:2, bm.idx("shin_left")]
            a = a / np.linalg.norm(a)
            assert abs(r.held @ a) <= 1e-12 * np.linalg.norm(r.held)
            assert abs(a[1]) > math.cos(math.radians(30))  # the shin within 30 deg of the vertical
            ratio = abs(r.held[0]) / abs(r.held[1])
            assert ratio == pytest.approx(abs(a[1] / a[0]), rel=1e-9) and ratio > 2 * bm.friction
            if i % 25 == 0:
                v = impact_map(bm, data, q, ph.v[i], cset).v_plus  # the samples hold the contact to ~1e-6 m/s
                plant = Plant(bm, q, v, start_phase=k)
                plant.advance(ph.tau[i], 0.0)  # the gait's torque held (step 0: canonical names)
                plant.push(0.5 if r.held[1] > 0 else -0.5)
                assert plant.failed is not None and plant.failed.name == "push_slip"
            checked += 1
    assert checked > 200


def test_the_committed_push_ready_gait_is_push_ready_at_every_single_support_sample():
    """gaits/robust/kneed_push_ready.json (``--push-ready 0.05``: the rows hold at the nodes
    inside 0.95 mu) stays push-ready between the nodes too: at every 1 ms sample of its single
    support a forward hip impulse is held inside the plant's cone mu and a backward one lifts the
    toe (the free toe rises)."""
    from pathlib import Path

    from biped.control.formats.gait import read_gait
    from biped.dynamics.impact import push_response

    bm = model("kneed")
    data = bm.create_data()
    g = read_gait(Path(__file__).resolve().parents[1] / "gaits" / "robust" / "kneed_push_ready.json")
    assert g.extra["options"]["push_ready"] == 0.05
    ph = g.phases[0]
    cset = bm.mechanism.phases[0].constraints
    assert ph.contacts == cset.contacts == ("toe_left",) and len(ph.q) > 200
    for q in ph.q:
        r = push_response(bm, data, q, cset, "toe_left")
        assert r.friction_ratio() < bm.friction and r.free_vz < 0.0


@pytest.mark.parametrize("mech", MECHANISMS)
def test_impact_map_equals_the_implementation_before_the_compiled_solver(mech):
    """The impact map on the set's prepared KKT matrix (PhaseSolver.impact) gives the numbers of the
    implementation before it (numpy's solve on a new matrix; experiments/timing.py keeps it) bit for bit."""
    from biped.experiments.timing import impact_map_before

    bm = model(mech)
    data = bm.create_data()
    rng = np.random.default_rng(7)
    mech_ = bm.mechanism
    for k in range(len(mech_.phases)):
        for cset in (mech_.phases[k].constraints, mech_.impact_constraints(k)):
            q = rng.uniform(-0.5, 0.5, bm.nv)
            vm = rng.standard_normal(bm.nv)
            res = impact_map(bm, data, q, vm, cset)
            v_plus, impulse, ke0, ke1 = impact_map_before(bm, data, q, vm, cset)
            assert np.array_equal(res.v_plus, v_plus) and np.array_equal(res.impulse, impulse)
            assert (res.kinetic_before, res.kinetic_after) == (ke0, ke1)
