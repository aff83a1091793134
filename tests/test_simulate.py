"""Integration invariants and the hybrid simulator.

- Passive phases (zero torque, zero damping) conserve kinetic + gravity + spring energy, and the
  exact (non-stabilized) constrained dynamics keep the toes on their anchors and the locks held.
- The hybrid simulator: a real take-off in double support, falls flagged (never raised), event
  records consistent with the maps, relabelling of a step, Eq. 11 work, JSON round trip.
"""

from __future__ import annotations

import dataclasses
import json
from functools import lru_cache

import numpy as np
import pinocchio as pin
import pytest
from scipy.integrate import solve_ivp
from states import (
    DS_JOINTS,
    JOINTS,
    RATES,
    all_phases,
    budgeted,
    double_support_state,
    energy,
    model,
    phase_id,
    single_support_state,
    toe_velocity,
    touch_down_state,
    zero_torque_budgeted,
)

from biped.control.formats.sim_record import sim_record, write_sim_record
from biped.dynamics.constraints import anchors_of, constraint_residual, jacobian_at
from biped.dynamics.hybrid import Tolerances
from biped.dynamics.phase import forward_dynamics
from biped.dynamics.replay import SimOptions, SimResult, simulate

PHASES = all_phases()
T_PASSIVE = 1.0  # s


# ---- passive phases: energy and constraint drift ---------------------------------------------

def undamped(bm):
    """The same model with every spring damper set to zero (the passive invariant needs it)."""
    return dataclasses.replace(bm, springs=tuple(dataclasses.replace(s, damping=0.0) for s in bm.springs))


@lru_cache(maxsize=None)
def passive_run(m: str, k: int):
    """Integrate phase k alone (no events) for 1 s from a consistent state, zero torque.

    Returns (t, E, toe residual, lock residual) along the integrator's own steps."""
    bm = undamped(model(m))
    cset = bm.mechanism.phases[k].constraints
    if len(cset.contacts) == 1:
        q0, v0 = single_support_state(bm, cset)
    else:
        q0, v0 = double_support_state(bm, cset)
    data = bm.create_data()
    n = bm.nv
    zero = np.zeros(n)

    def rhs(t, x):
        return np.concatenate([x[n:], forward_dynamics(bm, data, x[:n], x[n:], zero, cset).qdd])

    sol = solve_ivp(budgeted(rhs), (0.0, T_PASSIVE), np.concatenate([q0, v0]), method="DOP853",
                    rtol=1e-11, atol=1e-11)
    assert sol.status == 0, sol.message
    anchors = anchors_of(bm, data, q0, cset)
    E = np.array([energy(bm, data, x[:n], x[n:]) for x in sol.y.T])
    res = np.array([constraint_residual(bm, data, x[:n], cset, anchors) for x in sol.y.T])
    nt = 2 * len(cset.contacts)
    return sol.t, E, res[:, :nt], res[:, nt:], sol.y


@pytest.mark.parametrize("item", PHASES, ids=phase_id)
def test_passive_phase_conserves_energy(item):
    m, k = item
    t, E, _, _, y = passive_run(*item)
    assert t[-1] == pytest.approx(T_PASSIVE)
    drift = np.max(np.abs(E - E[0])) / abs(E[0])
    assert drift < 1e-6, f"relative energy drift {drift:.2e}"
    # the run is not trivial: kinetic and potential energy are exchanged
    bm = model(m)
    n = bm.nv
    data = bm.create_data()
    ke = [0.5 * x[n:] @ pin.crba(bm.model, data, x[:n]) @ x[n:] for x in y.T[:: max(1, len(t) // 50)]]
    assert max(ke) - min(ke) > 0.05


@pytest.mark.parametrize("item", PHASES, ids=phase_id)
def test_passive_phase_keeps_its_constraints(item):
    t, _, toe_res, lock_res, _ = passive_run(*item)
    assert np.max(np.abs(toe_res)) < 1e-6
    if lock_res.size:
        assert np.max(np.abs(lock_res)) < 1e-6


def test_energy_check_sees_damping():
    """The energy invariant is not vacuous: with shin damping it is violated."""
    bm = model("springy_shin")
    bm = dataclasses.replace(bm, springs=tuple(dataclasses.replace(s, damping=5.0) for s in bm.springs))
    cset = bm.mechanism.phases[0].constraints
    q0, v0 = single_support_state(bm, cset)
    data = bm.create_data()
    n = bm.nv

    def rhs(t, x):
        return np.concatenate([x[n:], forward_dynamics(bm, data, x[:n], x[n:], np.zeros(n), cset).qdd])

    sol = solve_ivp(budgeted(rhs), (0.0, 0.2), np.concatenate([q0, v0]), method="DOP853", rtol=1e-10, atol=1e-10)
    E = np.array([energy(bm, data, x[:n], x[n:]) for x in sol.y.T])
    assert np.max(np.abs(E - E[0])) / abs(E[0]) > 1e-4
    assert np.all(np.diff(E) <= 1e-9)  # damping only removes energy


# ---- hybrid simulator: a real take-off ---------------------------------------------------------

TAKE_OFF_T = 0.05  # s, the rear toe's normal force is driven to zero at this time
TAKE_OFF_RATIO = 0.3  # f_x / f_z of the rear toe, inside the friction cone (mu = 0.8)


def take_off_setup():
    """kneed double support, the body moving forward over the front (right) leg, and a torque
    that unloads the rear (left) toe linearly in time while keeping its force inside the
    friction cone. The forces are affine in the torque, so the torque is solved at each call.
    (A passive or constant-torque unloading slips first: see the slip test below.)"""
    bm = model("kneed")
    cset = bm.mechanism.phases[1].constraints
    q0, v0 = double_support_state(bm, cset, rates={"hip_left": -1.0, "hip_right": -1.0})
    data = bm.create_data()
    mot = bm.motor_indices
    f0 = forward_dynamics(bm, data, q0, v0, np.zeros(bm.nv), cset).toe_force(cset, "toe_left")[1]

    def torque(t, q, v, phase, step):
        tau = np.zeros(bm.nv)
        if step == 1:  # a constant torque in the next step (canonical names: physical hip_right, knee_left)
            tau[bm.idx("hip_left")] = 0.3
            tau[bm.idx("knee_right")] = 0.5
            return tau
        if phase.name != "double_support":
            return tau
        base = forward_dynamics(bm, data, q, v, tau, cset).forces[:2]
        B = np.zeros((2, len(mot)))
        for i, j in enumerate(mot):
            e = np.zeros(bm.nv)
            e[j] = 1.0
            B[:, i] = forward_dynamics(bm, data, q, v, e, cset).forces[:2] - base
        fz = f0 * (1.0 - t / TAKE_OFF_T)
        tau[mot] = np.linalg.lstsq(B, np.array([TAKE_OFF_RATIO * fz, fz]) - base, rcond=None)[0]
        return tau

    return bm, cset, q0, v0, torque, f0


@lru_cache(maxsize=None)
def take_off_run(steps: int) -> tuple:
    bm, cset, q0, v0, torque, f0 = take_off_setup()
    opts = SimOptions(sample_dt=1e-4)
    res = simulate(bm, q0, v0, budgeted(torque), steps=steps, start_phase=1, options=opts)
    return res, (bm, cset, q0, v0, torque, f0)


def test_take_off_ends_double_support():
    res, (bm, cset, q0, v0, torque, f0) = take_off_run(1)
    assert v0[bm.idx("base_x")] > 0.01  # moving forward
    assert f0 > 5.0  # the rear toe starts loaded
    assert not res.flags, res.flags
    ev = res.events[0]
    assert (ev.kind, ev.target, ev.step) == ("take_off", "toe_left", 0)
    assert (ev.phase_before, ev.phase_after) == ("double_support", "single_support")
    assert ev.t == pytest.approx(TAKE_OFF_T, abs=1e-9)
    np.testing.assert_array_equal(ev.v_plus, ev.v_minus)  # no impulse at a take-off
    assert ev.impulse.size == 0 and ev.energy_loss == 0.0
    seg = res.segments[0]
    assert seg.phase == "double_support" and seg.contacts == ("toe_left", "toe_right")
    iz = seg.rows.index("toe_left.z")
    fz = seg.forces[:, iz]
    assert np.all(fz[:-1] > 0)  # loaded until the event ...
    assert abs(fz[-1]) < 1e-6  # ... and unloaded at it
    assert seg.t[-1] == ev.t
    # the recorded forces are the dynamics' forces: they follow the prescribed unloading
    np.testing.assert_allclose(fz, f0 * (1 - seg.t / TAKE_OFF_T), atol=1e-8)
    np.testing.assert_allclose(seg.forces[:, seg.rows.index("toe_left.x")], TAKE_OFF_RATIO * fz, atol=1e-8)
    # recompute the force at the event state independently of the recording
    q_e, v_e = seg.q[-1], seg.v[-1]
    f_e = forward_dynamics(bm, bm.create_data(), q_e, v_e, torque(ev.t, q_e, v_e, bm.mechanism.phases[1], 0), cset)
    assert abs(f_e.toe_force(cset, "toe_left")[1]) < 1e-6
    assert f_e.toe_force(cset, "toe_right")[1] > 0
    # the constraint held through the phase
    anchors = anchors_of(bm, bm.create_data(), q0, cset)
    assert np.max(np.abs(constraint_residual(bm, bm.create_data(), q_e, cset, anchors))) < 1e-8
    # bookkeeping
    assert res.steps_completed == 1 and not res.fell
    assert res.t_end == ev.t
    q_sw, v_sw = bm.swap_state(q_e, v_e)
    np.testing.assert_allclose(res.q_end, q_sw)
    np.testing.assert_allclose(res.v_end, v_sw)
    assert np.all(np.diff(seg.t) > 0)
    assert res.work.shape == (len(bm.motors),) and np.all(res.work > 0)


def test_unloading_with_tangential_force_is_a_slip_not_a_take_off():
    """With a constant rear-knee torque the rear toe unloads while still pushed sideways: the
    friction cone (|f_x| <= mu f_z) is left before f_z reaches zero, so the run is flagged as a
    slip of the rear toe (never raised, no take-off)."""
    bm = model("kneed")
    cset = bm.mechanism.phases[1].constraints
    q0, v0 = double_support_state(bm, cset, rates={"hip_left": -1.0, "hip_right": -1.0})

    def torque(t, q, v, phase, step):
        tau = np.zeros(bm.nv)
        tau[bm.idx("knee_left")] = -0.5
        return tau

    res = simulate(bm, q0, v0, budgeted(torque), steps=1, start_phase=1)
    assert not res.events
    assert [f.name for f in res.flags] == ["slip:toe_left"]
    seg = res.segments[-1]
    fx, fz = seg.forces[-1, seg.rows.index("toe_left.x")], seg.forces[-1, seg.rows.index("toe_left.z")]
    assert fz > 0.1  # still loaded ...
    assert abs(bm.friction * fz - abs(fx)) < 1e-6  # ... but on the cone's edge
    assert res.flags[0].t == seg.t[-1] and res.steps_completed == 0


def test_json_round_trip(tmp_path):
    res, (bm, *_rest) = take_off_run(1)
    d = sim_record(res)
    assert d["schema"] == "biped-sim/1" and d["mechanism"] == "kneed"
    assert d["joints"] == list(bm.joint_names) and d["motors"] == list(bm.motors)
    assert d["steps_completed"] == 1 and d["fell"] is False and d["flags"] == []
    assert [e["kind"] for e in d["events"]] == ["take_off"]
    assert len(d["segments"]) == len(res.segments)
    s0 = d["segments"][0]
    assert np.asarray(s0["q"]).shape == res.segments[0].q.shape
    assert np.asarray(s0["forces"]).shape == res.segments[0].forces.shape
    text = json.dumps(d)
    assert json.loads(text) == d
    path = write_sim_record(res, tmp_path / "out" / "run.json")
    back = json.loads(path.read_text())
    assert back == d
    np.testing.assert_array_equal(np.asarray(back["segments"][0]["forces"]), res.segments[0].forces)
    np.testing.assert_array_equal(np.asarray(back["work"]), res.work)


def test_second_step_is_relabelled():
    """Two steps: after the take-off the legs are relabelled. Step 1 applies a constant stance-hip
    torque and a swing-knee flexion torque, so the lifted toe rises and single support runs until
    the robot falls; all records of step 1 are in physical names, the work included."""
    res, (bm, *_rest) = take_off_run(2)
    kinds = [(e.kind, e.target, e.step) for e in res.events]
    assert kinds[0] == ("take_off", "toe_left", 0)
    seg = res.segments
    assert [s.step for s in seg[:2]] == [0, 1]
    assert seg[1].phase == "single_support" and seg[1].contacts == ("toe_right",)
    assert seg[1].rows == ("toe_right.x", "toe_right.z")
    # physical continuity across the take-off: q and v continuous (no impulse)
    a, b, e = seg[0], seg[1], res.events[0]
    assert a.t[-1] == e.t == b.t[0]
    np.testing.assert_allclose(b.q[0], a.q[-1], atol=1e-12)
    np.testing.assert_allclose(b.v[0], a.v[-1], atol=1e-12)
    # physical names: the left toe is the one at x = 0 all along, the right toe rises in step 1
    data = bm.create_data()
    for s in seg[:2]:
        assert abs(bm.toe_position(data, s.q[0], "toe_left")[0]) < 1e-8
    assert max(bm.toe_position(data, q, "toe_left")[1] for q in seg[1].q) > 1e-3
    assert res.steps_completed == 1 and res.fell
    # step 1's torque is on canonical hip_left / knee_right = physical hip_right / knee_left
    s1 = seg[1]
    assert len(s1.t) > 100
    np.testing.assert_allclose(s1.tau[:, bm.idx("hip_right")], 0.3)
    np.testing.assert_allclose(s1.tau[:, bm.idx("knee_left")], 0.5)
    assert np.all(s1.tau[:, [bm.idx("hip_left"), bm.idx("knee_right")]] == 0.0)
    mot = bm.motor_indices
    W = sum(np.trapezoid(np.abs(s.v[:, mot] * s.tau[:, mot]), s.t, axis=0) for s in seg if len(s.t) > 1)
    np.testing.assert_allclose(res.work, W, rtol=1e-3)


def test_immediate_re_touch_down_is_an_empty_phase_flag():
    """A lifted toe that comes straight back down (the step-1 torque is dropped) ends single
    support the instant it starts: flagged as an empty phase, not counted as a step."""
    bm, cset, q0, v0, torque, f0 = take_off_setup()

    def dropped(t, q, v, phase, step):
        return np.zeros(bm.nv) if step == 1 else torque(t, q, v, phase, step)

    res = simulate(bm, q0, v0, budgeted(dropped), steps=2, start_phase=1, options=SimOptions(sample_dt=1e-4))
    assert [e.kind for e in res.events] == ["take_off"]
    assert res.fell and res.flags[0].name == "empty_phase:single_support" and res.flags[0].step == 1


# ---- hybrid simulator: falls, event records, work --------------------------------------------

# Every single-support phase as a start (its swing toe above the ground).
FALL_STARTS = [(m, k) for m, k in PHASES if len(model(m).mechanism.phases[k].contacts) == 1]


@pytest.mark.parametrize("item", FALL_STARTS, ids=phase_id)
def test_passive_single_support_run_is_flagged_not_raised(item):
    m, k = item
    bm = model(m)
    cset = bm.mechanism.phases[k].constraints
    joints = dict(JOINTS)
    if "knee_right" in cset.locked:  # a straight swing leg clears the ground only when swung further
        joints["hip_right"] = -0.4
    q0, v0 = single_support_state(bm, cset, joints)
    assert bm.toe_position(bm.create_data(), q0, "toe_right")[1] > 1e-3
    res = simulate(bm, q0, v0, zero_torque_budgeted(), steps=2, start_phase=k)
    assert isinstance(res, SimResult)
    assert res.fell and len(res.flags) == 1
    flag = res.flags[0]
    assert flag.name.split(":")[0] in ("fall", "scuff", "impact", "joint_limit", "toe_lift", "slip")
    assert flag.message
    assert flag.t == res.t_end == res.segments[-1].t[-1]
    assert res.steps_completed == 0
    ts = np.concatenate([s.t for s in res.segments])
    assert np.all(np.diff(ts) >= 0)
    st = res.stacked()
    assert st["q"].shape == (len(ts), bm.nv) and np.all(np.isfinite(st["q"]))
    # every recorded event map holds its constraint set (step 0: canonical = physical names)
    data = bm.create_data()
    for e in res.events:
        nxt = [p for p in bm.mechanism.phases if p.name == e.phase_after][0].constraints
        q_e = res.segments[res.events.index(e) + 1].q[0]
        assert np.max(np.abs(jacobian_at(bm, data, q_e, nxt) @ e.v_plus)) < 1e-9
        assert e.energy_loss >= 0


def test_stop_strike_event_record():
    """springy_shin: in double support the unloading rear spring extends to its stop (joint_stop),
    a plastic stop strike that is the rear leg's take-off: the rear toe is released and lifts, the
    front toe and the stop are pushed, and the next step's single support holds the (relabelled)
    shin at its stop on the new stance leg alone."""
    bm = model("springy_shin")
    k = [p.name for p in bm.mechanism.phases].index("double_support")
    cset = bm.mechanism.phases[k].constraints
    q0, v0 = double_support_state(bm, cset, x_right=0.3, joints=dict(DS_JOINTS, hip_left=-0.2, shin_left=2e-4),
                                  rates={"shin_left": -0.3, "hip_left": -0.3},
                                  guess={"hip_right": 0.2, "knee_right": 0.2, "shin_right": 0.002})
    j = bm.idx("shin_left")
    assert q0[j] > 0 and v0[j] < 0  # compressed and extending: it reaches its stop
    res = simulate(bm, q0, v0, zero_torque_budgeted(), steps=2, start_phase=k)
    ev = res.events[0]
    assert (ev.kind, ev.target, ev.phase_after) == ("joint_stop", "shin_left", "single_support")
    assert res.steps_completed >= 1
    seg0 = res.segments[0]
    assert abs(seg0.q[-1, j]) < 1e-10 and ev.v_minus[j] < 0  # at the stop, moving into it
    assert ev.rows == ("toe_right.x", "toe_right.z", "shin_left")  # the rear toe is not held
    assert ev.v_plus[j] == pytest.approx(0.0, abs=1e-12) and ev.impulse[ev.rows.index("shin_left")] > 0
    assert ev.impulse[ev.rows.index("toe_right.z")] >= 0
    assert toe_velocity(bm, seg0.q[-1], ev.v_plus, "toe_left")[1] > 0  # the released toe lifts
    assert ev.energy_loss > 0
    # step 1 starts in single support on the right (physical) leg, the left shin held at its stop
    seg1 = res.segments[1]
    assert (seg1.step, seg1.phase, seg1.contacts, seg1.locked) == (1, "single_support", ("toe_right",), ("shin_left",))
    np.testing.assert_allclose(seg1.v[0], ev.v_plus, atol=1e-12)
    for qq in seg1.q:  # the stop holds while the leg swings
        assert abs(qq[j]) < 1e-9


def test_work_matches_trapezoid_of_recorded_power():
    """Eq. 11, W_i = int |qdot_i tau_i| dt, integrated by the simulator vs the trapezoid rule on
    the recorded samples (sample_dt = 1e-4 s), for a PD torque holding the start posture."""
    bm = model("kneed")
    cset = bm.mechanism.phases[0].constraints
    q0, v0 = single_support_state(bm, cset)
    mot = bm.motor_indices

    def pd(t, q, v, phase, step):
        tau = np.zeros(bm.nv)
        tau[mot] = -8.0 * (q[mot] - q0[mot]) - 0.3 * v[mot]
        return tau

    res = simulate(bm, q0, v0, budgeted(pd), steps=1, options=SimOptions(sample_dt=1e-4, max_phase_time=0.3))
    assert res.t_end > 0.05
    W = np.zeros(len(mot))
    for s in res.segments:
        if len(s.t) > 1:
            W += np.trapezoid(np.abs(s.v[:, mot] * s.tau[:, mot]), s.t, axis=0)
    assert np.all(W > 1e-3)
    np.testing.assert_allclose(res.work, W, rtol=1e-3)
    assert res.total_work == pytest.approx(W.sum(), rel=1e-3)
    # the tau recorded is the one the PD law gives at the recorded states (motors of the phase)
    s = res.segments[0]
    np.testing.assert_allclose(s.tau[5], pd(s.t[5], s.q[5], s.v[5], bm.mechanism.phases[0], 0), atol=1e-12)


# ---- the springy shin's unilateral stop inside a phase ----------------------------------------

def test_stance_shin_reaching_its_stop_strikes_then_releases_under_load():
    """springy_shin single support with the stance spring nearly unloaded and extending fast: the
    shin hits its stop (plastic stop strike, its rate becomes 0 and the impulse pushes it back into
    range), then the weight compresses it again, so the held stop is released (its force would
    have to pull) without an impulse. No joint-limit flag: the stop is a mode, not a failure."""
    bm = model("springy_shin")
    k = [p.name for p in bm.mechanism.phases].index("single_support")
    cset = bm.mechanism.phases[k].constraints
    joints = dict(JOINTS, shin_left=0.0005)
    rates = dict(RATES, shin_left=-0.5)
    q0, v0 = single_support_state(bm, cset, joints, rates)
    # the strike jerks the grounded lower shin up, which the ground cannot do: a flagged failure
    # (the stance toe would hop) at the strike, its trajectory kept up to it ...
    strict = simulate(bm, q0, v0, zero_torque_budgeted(), steps=1, start_phase=k, options=SimOptions(sample_dt=1e-4))
    assert strict.fell and strict.flags[0].name == "impact:stop:shin_left" and strict.events == []
    assert "pulling ground impulse" in strict.flags[0].message and strict.segments[-1].t[-1] == strict.t_end > 0
    # ... the strike and release mechanics, with that check off:
    res = simulate(bm, q0, v0, zero_torque_budgeted(), steps=1, start_phase=k,
                   options=SimOptions(sample_dt=1e-4, tol=Tolerances(impulse_tol=np.inf)))
    kinds = [(e.kind, e.target) for e in res.events]
    assert kinds[:2] == [("stop_strike", "shin_left"), ("stop_release", "shin_left")]
    strike, release = res.events[0], res.events[1]
    i = bm.idx("shin_left")
    assert strike.v_minus[i] < -0.1 and abs(strike.v_plus[i]) < 1e-12
    assert strike.impulse[list(strike.rows).index("shin_left")] > 0.0
    assert strike.energy_loss > 0.0
    assert release.impulse.size == 0 and np.array_equal(release.v_minus, release.v_plus)
    assert not any(f.name.startswith("joint_limit:shin") for f in res.flags)
    # while held, the recorded stop force is >= 0 (it only pushes), and reaches ~0 at the release
    held = [s for s in res.segments if "shin_left" in s.locked]
    assert held, "a segment with the stop held"
    col = list(held[0].rows).index("shin_left")
    assert np.all(held[0].forces[:, col] >= -1e-9) or len(held[0].t) == 1
    # after the release the shin compresses again
    after = res.segments[res.segments.index(held[0]) + 1]
    assert after.q[-1, i] > 0.0


def test_a_stance_knee_reaching_straight_strikes_its_stop_and_is_held():
    """kneed single support, the stance knee nearly straight and extending: it reaches its stop
    (0 rad), a plastic stop strike that pushes the stance toe, and is held there (a lock row),
    not a hyperextension flag; while held, its stop force pushes."""
    bm = model("kneed")
    cset = bm.mechanism.phases[0].constraints
    q0, v0 = single_support_state(bm, cset, dict(JOINTS, knee_left=0.003), dict(RATES, knee_left=-0.5, hip_left=-0.8))
    res = simulate(bm, q0, v0, zero_torque_budgeted(), steps=1, start_phase=0,
                   options=SimOptions(sample_dt=1e-4, max_phase_time=0.2))
    strike = res.events[0]
    assert (strike.kind, strike.target) == ("stop_strike", "knee_left") and strike.t == pytest.approx(0.006, abs=1e-3)
    i = bm.idx("knee_left")
    assert strike.v_minus[i] < 0 and abs(strike.v_plus[i]) < 1e-12
    assert strike.impulse[list(strike.rows).index("knee_left")] > 0
    assert strike.impulse[list(strike.rows).index("toe_left.z")] > 0 and strike.energy_loss > 0
    assert not any(f.name.startswith("joint_limit:knee_left") for f in res.flags)
    held = res.segments[1]
    assert "knee_left" in held.locked and np.all(np.abs(held.q[:, i]) < 1e-9)
    col = list(held.rows).index("knee_left")
    assert np.all(held.forces[:, col] >= -1e-9)


def test_a_knee_starting_on_the_stop_that_ends_its_phase_rests_there_until_released():
    """semi_telescopic's kneed swing ends when the swing knee locks straight; a swing knee that
    starts the phase straight and still (as after the rear stop strike) is held on its stop, not
    "locked" at the phase's first instant: pushed into the stop (an extending torque) it stays,
    and when the torque flexes it the stop force would pull, a stop release, and it swings bent."""
    bm = model("semi_telescopic")
    ph = bm.mechanism.phases[0]
    assert (ph.end.kind, ph.end.target) == ("knee_lock", "knee_right")
    q0, v0 = single_support_state(bm, ph.constraints, dict(JOINTS, knee_right=0.0, hip_right=-0.45),
                                  dict(RATES, knee_right=0.0, hip_right=0.0))
    j = bm.idx("knee_right")

    def torque(t, q, v, phase, step):
        tau = np.zeros(bm.nv)
        tau[j] = 25.0 * (t - 0.02)  # N m: into the stop, then (continuously) flexing
        return tau

    res = simulate(bm, q0, v0, budgeted(torque), steps=1, start_phase=0, options=SimOptions(max_phase_time=0.3))
    first = res.segments[0]
    assert "knee_right" in first.locked and first.t[0] == 0.0 and np.all(np.abs(first.q[:, j]) < 1e-9)
    release = res.events[0]
    assert (release.kind, release.target) == ("stop_release", "knee_right")
    assert 0.0 < release.t < 0.04
    assert not any(e.kind == "knee_lock" and e.t <= release.t for e in res.events)
    assert res.segments[1].q[-1, j] > 0.0  # bent after the release


def test_take_off_wins_a_tie_with_the_slip_guard():
    """When the rear toe unloads inside the cone, mu f_z - |f_x| and f_z reach zero together; the
    event must be the take-off (the unloaded toe needs no friction), not a slip."""
    res, (bm, cset, *_rest) = take_off_run(1)
    assert res.events[0].kind == "take_off"
    assert not any(f.name.startswith("slip:toe_left") for f in res.flags)


def test_committed_springy_gaits_replay_their_step_through_the_rear_stop_strike_take_off():
    """The committed springy gaits, replayed open loop with the file's torques: the rear spring
    reaches its stop in double support, and that strike (the held front toe pushed, within the
    simulator's tolerance) releases the rear toe, which lifts: the step completes at the file's
    period, and the next step's single support starts on the front leg alone."""
    from pathlib import Path

    from biped.control.formats.gait import model_for_gait, read_gait
    from biped.control.open_loop.gait import GaitReplay

    for mech in ("springy_shin", "semi_telescopic"):
        gait = read_gait(Path(__file__).resolve().parents[1] / "gaits" / f"{mech}.json")
        bm = model_for_gait(model(mech), gait)
        ctl = GaitReplay(bm, gait)
        q0, v0 = ctl.initial_state()
        res = simulate(bm, q0, v0, ctl, steps=1)
        assert res.steps_completed == 1 and not res.flags, (mech, res.flags)
        ev = [e for e in res.events if not e.kind.startswith("stop_")]
        assert [e.kind for e in ev] == [p.end.kind for p in bm.mechanism.phases]
        strike = ev[-1]
        assert (strike.kind, strike.target) == ("joint_stop", "shin_left") and "toe_left.z" not in strike.rows
        assert strike.impulse[strike.rows.index("toe_right.z")] >= -Tolerances().impulse_tol
        assert abs(strike.t - gait.period) < 3e-3  # springy_shin drifts most (tests/test_cli.py)


def test_held_toe_impulse_tolerance_of_the_simulator():
    """A touch-down whose held toe would need a pulling impulse is a flagged failure, not a
    silent state; the simulator counts a pull down to ``Tolerances.impulse_tol`` N s as zero (the
    held toe behind a springy leg gets zero by design, its sign set by the integration), and only
    that much: this kneed touch-down pulls about 0.1-1 N s, beyond the default 1e-4 N s."""
    bm = model("kneed")
    k = next(i for i, p in enumerate(bm.mechanism.phases) if p.end.kind == "touch_down")
    q, v = touch_down_state(bm, k)
    # start 2 ms before that touch-down: the same leg joints moved back along their rates
    legs = [j for j in bm.joint_names if not j.startswith("base_")]
    dt = 2e-3
    q, v = single_support_state(bm, bm.mechanism.phases[k].constraints,
                                {j: q[bm.idx(j)] - dt * v[bm.idx(j)] for j in legs}, {j: v[bm.idx(j)] for j in legs})
    strict = simulate(bm, q, v, start_phase=k, steps=1)
    assert strict.fell and strict.flags[0].name == "impact:touch_down" and "pulling" in strict.flags[0].message
    assert strict.events == []
    loose = simulate(bm, q, v, start_phase=k, steps=1, options=SimOptions(tol=Tolerances(impulse_tol=1.0)))
    td = loose.events[0]
    assert td.kind == "touch_down" and td.t == pytest.approx(dt, abs=5e-4)
    lz = td.impulse[list(td.rows).index("toe_left.z")]
    assert -1.0 < lz < -Tolerances().impulse_tol
