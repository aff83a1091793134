"""The whole-body QP (control/wbc.py) by invariants, on every phase of every mechanism.

- On random consistent states the QP's solution satisfies the equations of motion to 1e-8, the
  friction cone and the torque limits, and it *is* the plant's dynamics: the forward dynamics
  under the QP's torque give back the QP's accelerations and ground forces.
- Faults (an impossible contact-force request, a non-finite measurement) end in the fallback torque,
  counted and reported, never an exception.
"""

from __future__ import annotations

from functools import cache

import numpy as np
import pinocchio as pin
import pytest
from states import (
    DS_JOINTS,
    JOINTS,
    all_phases,
    double_support_state,
    model,
    phase_id,
    single_support_state,
    touch_down_state,
)

from biped.control.formats.gait import Gait, GaitPhase
from biped.control.track.reference import GaitReference, PhaseTracker
from biped.control.track.wbc import WBCGains, WholeBodyController
from biped.dynamics.constraints import constraint_jacobian
from biped.dynamics.contact import FrictionCone
from biped.dynamics.impact import impact_map
from biped.dynamics.phase import forward_dynamics

PHASES = all_phases()
N_STATES = 4


def random_state(bm, k, rng):
    """A consistent state of phase k inside the joint range: leg joints and rates drawn around the generic
    mid-stride state (a double support's closed front leg may land on a bent-back knee: drawn again)."""
    for _ in range(50):
        q, v = _draw_state(bm, k, rng)
        if np.all(q >= bm.lower_limit) and np.all(q <= bm.upper_limit):
            return q, v
    raise AssertionError(f"no state of {bm.name} phase {k} inside the joint range in 50 draws")


def _draw_state(bm, k, rng):
    cset = bm.mechanism.phases[k].constraints
    rates = {j: float(rng.normal(0.0, 0.5)) for j in ("hip_left", "knee_left", "hip_right", "knee_right")}
    rates.update({j: float(rng.normal(0.0, 0.02)) for j in ("shin_left", "shin_right")})
    if len(cset.contacts) == 1:
        joints = {j: x + (rng.uniform(-0.05, 0.05) if not j.startswith("shin") else 0.0) for j, x in JOINTS.items()}
        return single_support_state(bm, cset, joints, rates)
    joints = {j: x + (rng.uniform(-0.03, 0.03) if not j.startswith("shin") else 0.0) for j, x in DS_JOINTS.items()}
    return double_support_state(bm, cset, joints=joints, rates=rates)


@cache
def constant_reference(name: str) -> GaitReference:
    """A reference that holds one consistent state per phase (the QP does not need a real gait)."""
    bm = model(name)
    rng = np.random.default_rng(7)
    phases = []
    for k, ph in enumerate(bm.mechanism.phases):
        q, v = random_state(bm, k, rng)
        tau = np.zeros(bm.nv)
        tau[[bm.idx(m) for m in ph.motors]] = rng.normal(0.0, 0.5, len(ph.motors))
        phases.append(GaitPhase(ph.name, ph.contacts, ph.locked, np.array([0.01 * k, 0.01 * k + 0.01]),
                                np.vstack([q, q]), np.vstack([v, v]), np.vstack([tau, tau])))
    gait = Gait(bm.name, "", bm.gravity, bm.friction, bm.torque_limit, 0.5, 0.1, 0.2, 1.0, 0.3, 0.0,
                tuple(bm.joint_names), tuple(bm.motors), [], phases)
    return GaitReference(bm, gait)


def controller_in_phase(name: str, k: int, gains: WBCGains | None = None) -> WholeBodyController:
    bm = model(name)
    ctrl = WholeBodyController(bm, constant_reference(name), gains)
    ctrl.tracker.k = k
    return ctrl


@pytest.mark.parametrize("item", PHASES, ids=phase_id)
def test_qp_solution_is_the_constrained_dynamics_inside_the_cone(item):
    name, k = item
    bm = model(name)
    phase = bm.mechanism.phases[k]
    cset = phase.constraints
    ctrl = controller_in_phase(name, k)
    rng = np.random.default_rng(100 + k)
    data = bm.create_data()
    mu = bm.friction
    for _ in range(N_STATES):
        q, v = random_state(bm, k, rng)
        tau = ctrl.compute(0.0, q, v, frozenset(cset.contacts), frozenset(cset.locked))
        info = ctrl.info
        assert info.ok, info.status
        mode = ctrl.modes[(k, ())]
        x = mode.qp.results.x
        nv, nm = bm.nv, mode.nm
        qdd, tau_m, f = x[:nv], x[nv: nv + nm], x[nv + nm:]
        M = pin.crba(bm.model, data, q)
        h = pin.nonLinearEffects(bm.model, data, q, v)
        pin.computeJointJacobians(bm.model, data, q)
        pin.updateFramePlacements(bm.model, data)
        J = constraint_jacobian(bm, data, cset)
        S = np.zeros((nm, nv))
        S[np.arange(nm), [bm.idx(m) for m in phase.motors]] = 1.0
        residual = M @ qdd + h - bm.spring_force(q, v) - S.T @ tau_m - J.T @ f
        assert np.max(np.abs(residual)) < 1e-8
        # the applied torque is the QP's, on the phase's motors only, within the limit
        assert np.allclose(tau[[bm.idx(m) for m in phase.motors]], tau_m, atol=1e-12)
        assert np.max(np.abs(tau)) <= bm.torque_limit * (1 + 1e-9)
        for c in range(len(cset.contacts)):
            fx, fz = f[2 * c], f[2 * c + 1]
            assert fz >= -1e-8 and abs(fx) <= mu * (1.0 - ctrl.gains.friction_margin) * fz + 1e-8
        # the plant under this torque has the QP's accelerations and forces
        acc = forward_dynamics(bm, data, q, v, tau, cset)
        assert acc.qdd == pytest.approx(qdd, abs=1e-6)
        assert acc.forces == pytest.approx(f, abs=1e-6)


def test_qp_dimensions_are_fixed_per_mode_and_allocated_once():
    bm = model("springy_shin")
    k = [p.name for p in bm.mechanism.phases].index("single_support")
    ctrl = controller_in_phase("springy_shin", k)
    cset = bm.mechanism.phases[k].constraints
    qps = {key: id(m.qp) for key, m in ctrl.modes.items()}
    rng = np.random.default_rng(3)
    for _ in range(3):
        q, v = random_state(bm, k, rng)
        ctrl.compute(0.0, q, v, frozenset(cset.contacts), frozenset(cset.locked))
    assert {key: id(m.qp) for key, m in ctrl.modes.items()} == qps
    # single support of springy_shin: its free stance shin may be held at its stop -> two modes
    assert (k, ()) in ctrl.modes and (k, ("shin_left",)) in ctrl.modes


def test_the_controllers_kept_views_are_the_libraries_live_memory():
    """The tick reads ProxQP's results and Pinocchio's toe positions through views kept at build
    time (they save ~5 us a tick): they must stay the libraries' own memory through init, solve
    and a retry's re-init, or the controller would read stale numbers."""
    name = "springy_shin"
    bm = model(name)
    k = [p.name for p in bm.mechanism.phases].index("single_support")
    ctrl = controller_in_phase(name, k)
    cset = bm.mechanism.phases[k].constraints
    rng = np.random.default_rng(5)
    for _ in range(2):
        q, v = random_state(bm, k, rng)
        ctrl.compute(0.0, q, v, frozenset(cset.contacts), frozenset(cset.locked))
        for mode in ctrl.modes.values():
            assert np.shares_memory(mode.x, mode.qp.results.x)
        mode = ctrl.modes[(k, ())]
        mode.qp.init(mode.H, mode.g, mode.A, mode.b, mode.C, mode.l, mode.u)  # a retry's re-init
        mode.qp.solve()
        assert np.shares_memory(mode.x, mode.qp.results.x) and np.array_equal(mode.x, mode.qp.results.x)
        for fid, pos in ctrl._toe_pos.items():
            assert np.shares_memory(pos, ctrl.data.oMf[fid].translation)
            assert np.array_equal(pos, ctrl.data.oMf[fid].translation)


def test_impossible_force_request_ends_in_the_counted_fallback():
    """A normal force of 10 kN on the stance toe cannot be produced within 10 N m: the QP fails, the
    controller returns the clipped PD fallback, counts it and keeps the solver's status."""
    name, k = "kneed", 0
    bm = model(name)
    cset = bm.mechanism.phases[k].constraints
    ctrl = controller_in_phase(name, k, WBCGains(f_min=1e4))
    q, v = random_state(bm, k, np.random.default_rng(0))
    tau = ctrl.compute(0.0, q, v, frozenset(cset.contacts), frozenset(cset.locked))
    assert not ctrl.info.ok and ctrl.failures == 1
    assert ctrl.info.status != "PROXQP_SOLVED" and sum(ctrl.statuses.values()) == 1
    assert np.all(np.isfinite(tau)) and np.max(np.abs(tau)) <= bm.torque_limit


def test_non_finite_measurement_ends_in_the_fallback():
    name, k = "kneed", 0
    bm = model(name)
    cset = bm.mechanism.phases[k].constraints
    ctrl = controller_in_phase(name, k)
    q, v = random_state(bm, k, np.random.default_rng(0))
    q[2] = np.nan
    tau = ctrl.compute(0.0, q, v, frozenset(cset.contacts), frozenset(cset.locked))
    assert not ctrl.info.ok and ctrl.statuses == {"non-finite measurement": 1}
    assert np.all(tau == 0.0)


# ---- the controller-driven take-off, the look-ahead cone and the next mode's cone ----------------
LIFT_CASES = [("kneed", 0)]  # the only take-off by unloading: the springy legs leave at their stop strike


@pytest.mark.parametrize("name,k", LIFT_CASES)
def test_a_toe_the_controller_lifts_pulls_in_the_held_dynamics_and_rises_when_free(name, k):
    """The tracker is in single support while both switches still show the toes down (the controller
    ended the double support): under the QP's torque the plant's held dynamics (every sensed contact
    and latch) pull the swing toe, so it leaves at once, and free it accelerates upwards."""
    bm = model(name)
    ds = next(p for p in bm.mechanism.phases if p.end.kind == "take_off")  # toe_left unloads
    ctrl = controller_in_phase(name, k)
    g = ctrl.gains
    rng = np.random.default_rng(11)
    data = bm.create_data()
    # the next step's names: the unloading toe is its swing toe_right
    held_set = ds.constraints.swapped()
    for _ in range(3):
        q, v = double_support_state(bm, ds.constraints, joints={j: x + rng.uniform(-0.02, 0.02) for j, x in DS_JOINTS.items()})
        q, v = bm.swap_state(q, v)
        if not (np.all(q >= bm.lower_limit) and np.all(q <= bm.upper_limit)):
            continue
        tau = ctrl.compute(0.0, q, v, frozenset(held_set.contacts), frozenset(held_set.locked))
        assert ctrl.info.ok, ctrl.info.status
        held = forward_dynamics(bm, data, q, v, tau, held_set)
        i = 2 * held_set.contacts.index("toe_right") + 1
        assert held.forces[i] <= -g.lift_force + 1e-6
        mode = ctrl._prev[0]
        qdd = mode.qp.results.x[: bm.nv]
        pin.forwardKinematics(bm.model, data, q, v, np.zeros(bm.nv))
        pin.computeJointJacobians(bm.model, data, q)
        pin.updateFramePlacements(bm.model, data)
        fid = bm.toe_frame["toe_right"]
        az = pin.getFrameJacobian(bm.model, data, fid, pin.LOCAL_WORLD_ALIGNED)[2] @ qdd \
            + pin.getFrameClassicalAcceleration(bm.model, data, fid, pin.LOCAL_WORLD_ALIGNED).linear[2]
        assert az >= g.lift_acceleration - 1e-6


@pytest.mark.parametrize("name", ["kneed", "springy_shin"])
def test_the_cone_holds_at_the_tick_end_for_the_drift_of_the_last_tick(name):
    """Second tick in the same mode: its forces plus the drift the last tick's torque showed (forces
    at the new state under the old torque, minus the old forces) stay in the cone."""
    bm = model(name)
    k = 0
    cset = bm.mechanism.phases[k].constraints
    ctrl = controller_in_phase(name, k)
    mu = FrictionCone(bm.friction, ctrl.gains.friction_margin).held
    data = bm.create_data()
    q, v = random_state(bm, k, np.random.default_rng(5))
    sensed = frozenset(cset.contacts), frozenset(cset.locked)
    tau1 = ctrl.compute(0.0, q, v, *sensed)
    f1 = ctrl.info.forces
    acc = forward_dynamics(bm, data, q, v, tau1, cset)
    dt = ctrl.control_dt
    q2, v2 = q + v * dt + 0.5 * acc.qdd * dt * dt, v + acc.qdd * dt
    ctrl.compute(dt, q2, v2, *sensed)
    assert ctrl.info.ok and ctrl.info.margins >= 1
    drift = forward_dynamics(bm, data, q2, v2, tau1, cset).forces - f1
    f = ctrl.info.forces + ctrl.gains.cone_lookahead * drift
    for c in range(len(cset.contacts)):
        assert abs(f[2 * c]) <= mu * f[2 * c + 1] + 1e-6


def test_a_touch_down_within_the_tick_keeps_the_next_modes_cone():
    """kneed at touch-down (swing toe at z = 0 moving down): the torque also keeps both toes' forces of
    the double support, after the plastic impact, inside the cone."""
    bm = model("kneed")
    k = 0
    ctrl = controller_in_phase("kneed", k)
    q, v = touch_down_state(bm, k)
    cset = bm.mechanism.phases[k].constraints
    tau = ctrl.compute(0.0, q, v, frozenset(cset.contacts), frozenset(cset.locked))
    assert ctrl.info.ok and ctrl.info.margins >= 2, ctrl.info
    data = bm.create_data()
    post = bm.mechanism.next_constraints(k)
    v_plus = impact_map(bm, data, q, v, bm.mechanism.impact_constraints(k)).v_plus
    f = forward_dynamics(bm, data, q, v_plus, tau, post).forces
    mu = FrictionCone(bm.friction, ctrl.gains.friction_margin).held
    for c in range(len(post.contacts)):
        assert f[2 * c + 1] >= -1e-6 and abs(f[2 * c]) <= mu * f[2 * c + 1] + 1e-6


def test_phase_ends_need_their_target_seen_not_there_first():
    """kneed: the controller ends the take-off double support on the clock once the reference's
    duration has run out. semi_telescopic: the double support ends when the rear spring's stop
    latches (the strike is the rear leg's take-off); in the next step's first phase the swing knee
    (the old rear knee) is still latched and the swing toe still down, which end nothing; the
    knee's lock counts once the latch was seen open."""
    both = frozenset({"toe_left", "toe_right"})
    tr = PhaseTracker(model("kneed"), constant_reference("kneed"), k=1)
    tr.update(0.005, both, frozenset())  # the reference's 0.01 s double support is still running
    assert (tr.step, tr.k) == (0, 1)
    tr.update(1.0, both, frozenset())
    assert (tr.step, tr.k) == (1, 0) and tr.transitions[-1][3] == "reference"
    tr = PhaseTracker(model("semi_telescopic"), constant_reference("semi_telescopic"), k=2)
    knees = frozenset({"knee_left", "knee_right"})
    tr.update(1.0, both, knees)  # no clock end: the rear spring is still off its stop
    assert (tr.step, tr.k) == (0, 2)
    tr.update(1.1, both, knees | {"shin_left"})
    assert (tr.step, tr.k) == (1, 0) and tr.transitions[-1][3] == "latch"
    tr.update(1.101, both, knees | {"shin_left"})
    assert (tr.step, tr.k) == (1, 0)
    # step 1 is relabelled: the swing knee is the physical knee_left
    tr.update(1.102, frozenset({"toe_right"}), frozenset({"knee_right", "shin_left"}))
    assert (tr.step, tr.k) == (1, 0)
    tr.update(1.2, frozenset({"toe_right"}), frozenset({"knee_right", "shin_left", "knee_left"}))
    assert (tr.step, tr.k) == (1, 1) and tr.transitions[-1][3] == "latch"


def test_gains_come_from_the_file_under_the_command_line_and_bad_ones_are_named():
    """parse_gains: a gait file's tracking_gains over the defaults, --gain items over those; a
    file value of the wrong kind (a string for a number, a number for a name) or an unknown
    name is an error naming tracking_gains.NAME; a bad item names the item."""
    from biped.control.track.wbc import parse_gains

    g = parse_gains(["kp=500"], {"friction_margin": 0.25, "phase_variable": "time", "kp": 300})
    assert (g.friction_margin, g.phase_variable, g.kp, g.kd) == (0.25, "time", 500.0, WBCGains().kd)
    assert parse_gains([], {"max_iter": 100}).max_iter == 100
    # the former absolute impulse_margin is named with what it is now
    with pytest.raises(ValueError, match="--gain 'impulse_margin=0.02': impulse_margin is now impulse_friction_margin"):
        parse_gains(["impulse_margin=0.02"])
    assert parse_gains(["impulse_friction_margin=0.05"]).impulse_friction_margin == 0.05
    for base, match in (({"friction_margin": "0.2"}, "tracking_gains.friction_margin"),
                        ({"phase_variable": 1.0}, "tracking_gains.phase_variable"),
                        ({"frictoin_margin": 0.2}, "tracking_gains.frictoin_margin")):
        with pytest.raises(ValueError, match=match):
            parse_gains([], base)
    with pytest.raises(ValueError, match="--gain 'kp'"):
        parse_gains(["kp"])
    with pytest.raises(ValueError, match="kp takes a float"):
        parse_gains(["kp=stiff"])
    # an integer gain is not truncated from a fraction, in a file or on the command line
    assert parse_gains([], {"max_iter": 100.0}).max_iter == 100
    with pytest.raises(ValueError, match="tracking_gains.max_iter: max_iter takes an int, got 100.5"):
        parse_gains([], {"max_iter": 100.5})
    with pytest.raises(ValueError, match="max_iter takes an int"):
        parse_gains(["max_iter=100.5"])


@pytest.mark.parametrize("item", PHASES, ids=phase_id)
def test_a_stance_toe_off_the_ground_is_not_held_and_stops_sliding(item):
    """A hop: the switch of one of the phase's contacts is open. With ``landing_rate`` the QP drops
    that contact (the equations of motion hold without its force, and the plant's dynamics with
    the toe free are the QP's) and gives the toe x_dd = -rate x_d, so it lands without sliding;
    without it the QP keeps the phase's mode."""
    name, k = item
    bm = model(name)
    phase = bm.mechanism.phases[k]
    rate = 100.0
    ctrl = controller_in_phase(name, k, WBCGains(landing_rate=rate))
    rng = np.random.default_rng(200 + k)
    data = bm.create_data()
    # (a take-off's toe leaving is the take-off: the tracker moves on to the next phase)
    hops = [t for t in phase.contacts if not (phase.end.kind == "take_off" and phase.end.target == t)]
    for toe in hops:
        q, v = random_state(bm, k, rng)
        sensed = frozenset(c for c in phase.contacts if c != toe)
        free = type(phase.constraints)(tuple(sorted(sensed, key=phase.contacts.index)), phase.constraints.locked)
        tau = ctrl.compute(0.0, q, v, sensed, frozenset(phase.locked))
        assert ctrl.info.ok, ctrl.info.status
        mode = ctrl._prev[0]
        assert mode.airborne == (toe,) and mode.cset == free
        qdd = mode.qp.results.x[: bm.nv]
        acc = forward_dynamics(bm, data, q, v, tau, free)
        assert acc.qdd == pytest.approx(qdd, abs=1e-6)
        pin.forwardKinematics(bm.model, data, q, v, np.zeros(bm.nv))
        pin.computeJointJacobians(bm.model, data, q)
        pin.updateFramePlacements(bm.model, data)
        fid = bm.toe_frame[toe]
        vx = pin.getFrameVelocity(bm.model, data, fid, pin.LOCAL_WORLD_ALIGNED).linear[0]
        ax = pin.getFrameJacobian(bm.model, data, fid, pin.LOCAL_WORLD_ALIGNED)[0] @ qdd \
            + pin.getFrameClassicalAcceleration(bm.model, data, fid, pin.LOCAL_WORLD_ALIGNED).linear[0]
        assert ax == pytest.approx(-rate * vx, abs=1e-6)
    off = controller_in_phase(name, k, WBCGains(landing_rate=0.0))
    q, v = random_state(bm, k, rng)
    off.compute(0.0, q, v, frozenset(c for c in phase.contacts if c != hops[0]), frozenset(phase.locked))
    assert not off.air_modes and off.info.ok and off._prev[0] is off.modes[(k, ())]


def test_a_bad_landing_rate_is_named():
    with pytest.raises(ValueError, match="landing_rate"):
        controller_in_phase("kneed", 0, WBCGains(landing_rate=-1.0))


# ---- the QP's row blocks and its friction cone --------------------------------------------------
def _all_modes(name: str) -> list:
    ctrl = WholeBodyController(model(name), constant_reference(name), WBCGains(landing_rate=100.0))
    return list(ctrl.modes.values()) + list(ctrl.air_modes.values())


@pytest.mark.parametrize("name", ["kneed", "springy_shin", "semi_compass", "semi_telescopic"])
def test_the_row_blocks_cover_the_inequality_rows_once_each_without_gaps(name):
    """Every mode's inequality rows are the named blocks in ROW_BLOCKS order, consecutive from row 0
    to the last row of C (a block may be empty), each the size its rows need."""
    from biped.control.track.mode_qp import CONE_ROWS, ROW_BLOCKS

    for mode in _all_modes(name):
        blocks = list(mode.blocks)
        assert [b.name for b in blocks] == list(ROW_BLOCKS)
        assert blocks[0].start == 0 and blocks[-1].stop == mode.n_in == mode.C.shape[0] == len(mode.l) == len(mode.u)
        for a, b in zip(blocks, blocks[1:]):
            assert a.stop == b.start and a.size >= 0
        covered = np.concatenate([np.arange(mode.n_in)[b.rows] for b in blocks])
        assert covered.tolist() == list(range(mode.n_in))  # each row once, in order
        post = 0 if mode.post_set is None else CONE_ROWS * len(mode.post_set.contacts)
        impulse = 0 if mode.new_toe is None else CONE_ROWS + len(mode.impact_set.contacts) - 1
        sizes = {b.name: b.size for b in blocks}
        assert sizes == {"cone": CONE_ROWS * mode.nc, "torque": mode.nm, "knee": len(mode.free_knees),
                         "lift": 2 * len(mode.swing_toes), "event": post, "impulse": impulse,
                         "landing": len(mode.airborne)}
    from biped.control.track.mode_qp import RowLayout

    with pytest.raises(ValueError, match="row blocks"):
        RowLayout({"torque": 1, "cone": 3})


@pytest.mark.parametrize("name", ["kneed", "semi_telescopic"])
def test_the_qp_cone_rows_hold_exactly_the_held_cone_and_the_margin_moves_it(name):
    """The cone rows of C carry mu (1 - friction_margin) (a FrictionCone of the robot's mu), and a
    reference asking for a horizontal toe force far outside the cone puts the solved force on
    that cone's edge, |f_x| = mu (1 - margin) f_z to the solver's tolerance: a larger margin
    moves the edge in by mu times the margin's change."""
    from biped.control.track.mode_qp import CONE_ROWS

    bm, k = model(name), 0
    ref0 = constant_reference(name)
    nv = bm.nv
    tables = [tab.copy() for tab in ref0.table]
    for kk, tab in enumerate(tables):
        f = tab[:, 4 * nv:]
        for c in range(len(bm.mechanism.phases[kk].contacts)):
            f[:, 2 * c] = 3.0 * bm.friction * np.abs(f[:, 2 * c + 1]) + 5.0  # N
    ref = GaitReference.from_tables(bm, ref0.gait, ref0.t, tables, ref0.rows)
    cset = bm.mechanism.phases[k].constraints
    q, v = random_state(bm, k, np.random.default_rng(3))
    ratios = {}
    for margin in (0.125, 0.3):
        ctrl = WholeBodyController(bm, ref, WBCGains(friction_margin=margin, w_force=10.0))
        ctrl.tracker.k = k
        ctrl.compute(0.0, q, v, frozenset(cset.contacts), frozenset(cset.locked))
        assert ctrl.info.ok, ctrl.info.status
        held = FrictionCone(bm.friction, margin).held
        for mode in ctrl.modes.values():
            assert mode.cone == FrictionCone(bm.friction, margin)
            f0 = mode.nv + mode.nm
            cone = mode.blocks["cone"]
            for c, r in enumerate(range(cone.start, cone.stop, CONE_ROWS)):
                ix, iz = f0 + 2 * c, f0 + 2 * c + 1
                assert (mode.C[r + 1, ix], mode.C[r + 1, iz], mode.u[r + 1]) == (1.0, -held, 0.0)
                assert (mode.C[r + 2, ix], mode.C[r + 2, iz], mode.l[r + 2]) == (1.0, held, 0.0)
        fx, fz = ctrl.info.forces[0], ctrl.info.forces[1]
        assert fz > 1.0 and abs(fx) <= held * fz + 1e-8
        ratios[margin] = abs(fx) / fz
        assert ratios[margin] == pytest.approx(held, abs=1e-8)  # on the edge: the cone row is active
    assert ratios[0.125] - ratios[0.3] == pytest.approx(bm.friction * (0.3 - 0.125), abs=1e-8)


def test_a_margin_outside_0_1_is_named():
    """Refused when the gains are made (WBCGains checks every field), and by the controller too
    (gains made around the check)."""
    for field, value in (("friction_margin", 1.0), ("impulse_friction_margin", -0.1)):
        with pytest.raises(ValueError, match=f"{field}: must be a fraction"):
            WBCGains(**{field: value})
        gains = WBCGains()
        object.__setattr__(gains, field, value)  # past the dataclass's own check
        with pytest.raises(ValueError, match=f"{field} is a fraction of mu"):
            controller_in_phase("kneed", 0, gains)
