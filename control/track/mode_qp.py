"""The fixed-size QP of one controller mode: its matrices, its named row blocks, and their writers.

A *mode* is a phase of the schedule x a subset of its free springy shins held at their stop x a
subset of its contacts off the ground (a hop). Its QP (see :mod:`biped.control.track.wbc` for the
whole problem) has the variables x = (qdd [nv], tau [motors of the phase], f [constraint rows]),
the equality A x = b (equations of motion, held toes and locked joints) and the inequality
l <= C x <= u, whose rows are the consecutive named blocks of :data:`ROW_BLOCKS`:

    cone     3 per held toe: f_z >= f_floor, f_x - mu_h f_z <= 0, f_x + mu_h f_z >= 0 (N)
    torque   1 per motor: |tau| <= tau_max (N m)
    knee     1 per free knee: the knee range barrier on qdd (rad/s^2)
    lift     2 per swing toe: a toe still on the ground is pulled off (N) and rises (m/s^2)
    event    3 per toe after the phase's ending event: that mode's cone under this tick's torque (N)
    impulse  a touch-down: 3 cone rows of the new toe's impulse, 1 no-pull row per other held toe (N s)
    landing  1 per airborne contact: x_dd = -landing_rate x_d (m/s^2)

Each block is built once (:class:`RowLayout`) and every writer addresses its rows through it.
Both cones are :class:`biped.dynamics.contact.FrictionCone` of the robot's mu with the relative
margins of the gains: mu_h = mu (1 - ``friction_margin``) for the forces,
mu (1 - ``impulse_friction_margin``) for the touch-down impulse. The optional blocks (lift,
event, impulse, landing) are *off* while not needed: unbounded, on a unit row (:meth:`ModeQP.rows_off`).
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
import pinocchio as pin
import proxsuite

from biped.control.track.gains import WBCGains
from biped.dynamics.constraints import constraint_drift, constraint_jacobian
from biped.dynamics.contact import FrictionCone
from biped.dynamics.impact import impact_map
from biped.dynamics.model import BipedModel
from biped.dynamics.phase import SingularConstraintError
from biped.robots.mechanisms import ConstraintSet, swap_name

_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
_INF = 1e20

#: the inequality row blocks of a mode's QP, in the order of their rows in C
ROW_BLOCKS = ("cone", "torque", "knee", "lift", "event", "impulse", "landing")
#: the blocks a tick switches on and off (the others are always on; the knee barrier's bounds open instead)
OPTIONAL_BLOCKS = ("lift", "event", "impulse", "landing")
#: rows of one toe's cone: the normal-force floor, then f_x - mu f_z <= 0, then f_x + mu f_z >= 0
CONE_ROWS = 3


@dataclass(frozen=True)
class RowBlock:
    """The rows [start, stop) of a QP's inequality matrix C that have one meaning (``name``)."""

    name: str
    start: int
    stop: int

    @property
    def size(self) -> int:
        return self.stop - self.start

    @property
    def rows(self) -> slice:
        """The block as a slice of C's rows (of l and u)."""
        return slice(self.start, self.stop)


class RowLayout:
    """The inequality rows of one QP as consecutive named blocks, in the order of :data:`ROW_BLOCKS`."""

    def __init__(self, sizes: dict[str, int]):
        """``sizes``: the number of rows of each block, named in the order of :data:`ROW_BLOCKS`."""
        if tuple(sizes) != ROW_BLOCKS:
            raise ValueError(f"row blocks: expected sizes of {ROW_BLOCKS}, in that order, got {tuple(sizes)}")
        self.blocks: dict[str, RowBlock] = {}
        r = 0
        for name, size in sizes.items():
            if size < 0:
                raise ValueError(f"row block {name!r}: negative size {size}")
            self.blocks[name] = RowBlock(name, r, r + size)
            r += size
        self.n = r  # rows in all

    def __getitem__(self, name: str) -> RowBlock:
        return self.blocks[name]

    def __iter__(self) -> Iterator[RowBlock]:
        return iter(self.blocks.values())


def held_force_map(M: np.ndarray, J: np.ndarray, gamma: np.ndarray, rhs: np.ndarray,
                   motor_idx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Constraint forces as an affine map of the motor torques, f = F tau_m + f0 (N, N m).

    From M qdd = S^T tau_m + J^T f + rhs and J qdd = -gamma (gamma = Jdot v, m/s^2; rhs = spring
    forces - h, N m), with S selecting the joints ``motor_idx``:
    f = -(J M^-1 J^T)^-1 (gamma + J M^-1 (S^T tau_m + rhs)).
    """
    JMi = np.linalg.solve(M, J.T).T  # M is symmetric
    W = JMi @ J.T
    F = -np.linalg.solve(W, JMi[:, motor_idx])
    f0 = -np.linalg.solve(W, gamma + JMi @ rhs)
    return F, f0


class ModeQP:
    """The fixed-size QP of one mode, with its preallocated matrices and its row blocks."""

    def __init__(self, bm: BipedModel, k: int, held: tuple[str, ...], gains: WBCGains, ref_rows: int | None = None,
                 airborne: tuple[str, ...] = ()):
        """``ref_rows``: the reference's constraint forces of phase k (default: the phase's constraint rows).
        ``airborne``: contacts of the phase that are off the ground (a hop): not held, each with a
        landing row (``WBCGains.landing_rate``); such a mode has no force reference and no event rows."""
        phase = bm.mechanism.phases[k]
        self.phase, self.held, self.airborne = phase, held, airborne
        self.gains = gains
        self.contact_set = frozenset(phase.contacts)
        contacts = tuple(c for c in phase.contacts if c not in airborne)
        self.cset = ConstraintSet(contacts, phase.locked + held)
        nv = bm.nv
        self.nv, self.nm, self.nf = nv, len(phase.motors), self.cset.rows
        self.nc = len(contacts)
        n = nv + self.nm + self.nf
        self.n, self.neq = n, nv + self.nf
        self.motor_idx = np.array([bm.idx(m) for m in phase.motors], dtype=int)
        self.toe_fids = [bm.toe_frame[t] for t in contacts]
        self.motor_idx_odd = np.argsort(bm.swap_permutation)[self.motor_idx]  # where the motors land in tau[P]
        end = phase.end
        self.free_knees = [bm.idx(j) for j in bm.joint_names if j.startswith("knee_") and j not in self.cset.locked
                           and not (end.kind == "knee_lock" and end.target == j)]
        # toes off the ground in this phase: two lift rows each, active only while the toe's switch is
        # still closed (the controller ended the phase before the plant's take-off)
        self.swing_toes = tuple(t for t in bm.toe_frame if t not in phase.contacts)
        self.swing_fids = [bm.toe_frame[t] for t in self.swing_toes]
        # the constraint set after the phase's ending event (not a take-off: the controller lifts the
        # toe itself), and its motors among this phase's: three cone rows per toe on the torques,
        # active in a tick that the event is predicted to fall in
        mech = bm.mechanism
        if end.kind != "take_off" and not airborne:
            last = k + 1 == len(mech.phases)
            nxt = mech.phases[(k + 1) % len(mech.phases)]
            nxt_motors = {swap_name(m) for m in nxt.motors} if last else set(nxt.motors)
            self.post_set: ConstraintSet | None = mech.next_constraints(k)
            self.impact_set = mech.impact_constraints(k)
            self.post_cols = np.array([j for j, m in enumerate(phase.motors) if m in nxt_motors], dtype=int)
            n_post = CONE_ROWS * len(self.post_set.contacts)
        else:
            self.post_set, n_post = None, 0
        # a touch-down's plastic impulse, predicted from the toe velocity at the contact: three cone
        # rows for the new toe, a no-pull row for each toe the impact holds
        if end.kind == "touch_down" and not airborne:
            self.new_toe = self.impact_set.contacts.index(end.target)
            n_imp = CONE_ROWS + len(self.impact_set.contacts) - 1
        else:
            self.new_toe, n_imp = None, 0
        self.air_fids = [bm.toe_frame[t] for t in airborne]
        # the friction cones the QP holds (relative margins of mu, dynamics/contact.py)
        self.cone = FrictionCone(bm.friction, gains.friction_margin)
        self.impulse_cone = FrictionCone(bm.friction, gains.impulse_friction_margin)
        self.blocks = RowLayout({"cone": CONE_ROWS * self.nc, "torque": self.nm, "knee": len(self.free_knees),
                                 "lift": 2 * len(self.swing_toes), "event": n_post, "impulse": n_imp,
                                 "landing": len(airborne)})
        n_in = self.n_in = self.blocks.n
        # equality A x = b; the -S^T block and the lock rows are constant
        self.A = np.zeros((self.neq, n))
        self.b = np.zeros(self.neq)
        for j, i in enumerate(self.motor_idx):
            self.A[i, nv + j] = -1.0
        f0 = nv + self.nm
        for r, jn in enumerate(self.cset.locked):
            i = bm.idx(jn)
            self.A[nv + 2 * self.nc + r, i] = 1.0
            self.A[i, f0 + 2 * self.nc + r] = -1.0
        # inequalities l <= C x <= u
        self.C = np.zeros((n_in, n))
        self.l = np.full(n_in, -_INF)
        self.u = np.full(n_in, _INF)
        mu = self.mu_held = self.cone.held  # kept as a float: the tick's cone bounds use it
        unloading = end.target if end.kind == "take_off" and end.target in contacts else None
        self.unloading = contacts.index(unloading) if unloading else None
        self.f_floor = np.array([0.0 if toe == unloading else gains.f_min for toe in contacts])
        self.qf_cols = np.r_[0:nv, f0:n]
        cone = self.blocks["cone"]
        self.cone_rows = list(range(cone.start, cone.stop, CONE_ROWS))  # each held toe's first cone row
        for c, r in enumerate(self.cone_rows):
            ix, iz = f0 + 2 * c, f0 + 2 * c + 1
            self.C[r, iz] = 1.0
            self.l[r] = self.f_floor[c]  # constant: the tick only moves the cone rows
            self.C[r + 1, ix], self.C[r + 1, iz] = 1.0, -mu  # f_x - mu f_z <= 0
            self.u[r + 1] = 0.0
            self.C[r + 2, ix], self.C[r + 2, iz] = 1.0, mu  # f_x + mu f_z >= 0
            self.l[r + 2] = 0.0
        r0 = self.blocks["torque"].start
        for j in range(self.nm):
            self.C[r0 + j, nv + j] = 1.0
            self.l[r0 + j], self.u[r0 + j] = -bm.torque_limit, bm.torque_limit
        knee_rows = self.blocks["knee"].start
        for r, i in enumerate(self.free_knees):
            self.C[knee_rows + r, i] = 1.0
        # (row, joint, lower, upper limit in rad) as Python ints and floats: the barrier is computed per knee
        self.knees = [(knee_rows + r, j, float(bm.lower_limit[j]), float(bm.upper_limit[j]))
                      for r, j in enumerate(self.free_knees)]
        self.lifting = False  # lift rows set at the last update
        self.event_on = False  # post-event rows set at the last update
        self.impulse_on = False  # touch-down impulse rows set at the last update
        self.landing_rate = float(gains.landing_rate)  # 1/s, the landing rows' rate (set every tick)
        for name in OPTIONAL_BLOCKS:
            self.rows_off(self.blocks[name].rows)

        # cost: constant diagonal Hessian
        w = np.empty(nv)
        for i, jn in enumerate(bm.joint_names):
            w[i] = (gains.w_base if jn.startswith("base_") else gains.w_spring if jn.startswith("shin_")
                    else gains.w_joint)
        self.wq = w
        self.H = np.diag(np.concatenate([w, np.full(self.nm, gains.w_tau), np.full(self.nf, gains.w_force)]))
        self.g = np.zeros(n)
        # the linear cost from the reference row in two ufuncs: g_q = -w a*, and the motor torques and
        # reference forces at once, g_tf = coef * row[ref_cols] (the same products as elementwise)
        ref_rows = phase.constraints.rows if ref_rows is None else ref_rows
        self.neg_wq = -w
        self.g_q = self.g[:nv]
        self.g_tf = self.g[nv: f0 + ref_rows]
        self.g_coef = np.concatenate([np.full(self.nm, -gains.w_tau), np.full(ref_rows, -gains.w_force)])
        self.ref_cols = np.concatenate([3 * nv + self.motor_idx, 4 * nv + np.arange(ref_rows)])
        # views of the equality rows written each tick (slicing them costs ~0.3 us each): M, the spring
        # and bias forces, the motor columns (-S^T) and per held toe (frame, J rows, -J^T columns as a
        # transposed view, -Jdot v rows)
        self.A_M = self.A[:nv, :nv]
        self.b_q = self.b[:nv]
        self.A_tau = self.A[:, nv: f0]
        self.toe_rows = [(fid, self.A[nv + 2 * c: nv + 2 * c + 2, :nv], self.A[:nv, f0 + 2 * c: f0 + 2 * c + 2].T,
                          self.b[nv + 2 * c: nv + 2 * c + 2]) for c, fid in enumerate(self.toe_fids)]
        # the ending event's frame (touch-down) or joint and its stop (rad, m)
        self.end_fid = bm.toe_frame[end.target] if end.kind == "touch_down" else None
        self.end_joint = None
        if end.kind not in ("touch_down", "take_off"):
            self.end_joint = (bm.idx(end.target), float(bm.lower_limit[bm.idx(end.target)]))
        self._zero = np.zeros(nv)  # qdd = 0 for the post-event kinematics
        self.qp = proxsuite.proxqp.dense.QP(n, self.neq, n_in)
        s = self.qp.settings
        s.eps_abs = gains.eps_abs
        s.eps_rel = 0.0
        s.max_iter = gains.max_iter
        s.max_iter_in = 1500  # ProxQP's default, set explicitly: every solve's iterations are bounded
        s.verbose = False
        s.initial_guess = proxsuite.proxqp.InitialGuess.WARM_START_WITH_PREVIOUS_RESULT
        self.warm = True  # the settings ask for a warm start (setting it costs ~3 us: only on a change)
        # ProxQP returns its results and their x by reference, sized once (init and solve write in
        # place): kept, they save ~4 us a tick over qp.results.x
        self.res = self.qp.results
        self.x = self.res.x
        self.initialized = False

    def rows_off(self, rows: slice) -> None:
        """Inactive optional rows: unbounded, on a unit row (an all-zero row upsets the solver's scaling)."""
        self.C[rows] = 0.0
        self.C[rows, 0] = 1.0
        self.l[rows] = -_INF
        self.u[rows] = _INF

    # ---- the rows a tick writes ---------------------------------------------------------------
    def set_knee_bounds(self, q: list[float], v: list[float], on: bool) -> None:
        """Knee range barrier on the free knees' accelerations (rad/s^2): qdd >= -2 a v - a^2 (q - q_min), and above.

        q (rad) and v (rad/s) as Python lists: per knee on floats, the same operations as elementwise
        on arrays, ~3 us cheaper for the one or two knees. Off: the rows stay, their bounds open.
        """
        if not self.free_knees:
            return
        lo, up = self.l, self.u
        if not on:
            rows = self.blocks["knee"].rows
            lo[rows], up[rows] = -_INF, _INF
            return
        al = self.gains.limit_rate
        c_damp, al2 = -2.0 * al, al * al
        for r, i, q_min, q_max in self.knees:
            damp = c_damp * v[i]
            lo[r] = damp - al2 * (q[i] - q_min)
            up[r] = damp + al2 * (q_max - q[i])

    def set_cone_bounds(self, drift: list[float], ahead: float) -> None:
        """Friction cone on each held toe at the tick's start and at its predicted end, the forces
        drifted ``ahead`` times ``drift`` (N); the normal-force floor rows are constant (set in __init__)."""
        rows_of = self.cone.bounded_rows
        lo, up = self.l, self.u
        for c, r in enumerate(self.cone_rows):
            # the drift's own rows (f_x -+ mu f_z): the tick's force plus the drift stays in the cone
            below, above = rows_of(drift[2 * c] * ahead, drift[2 * c + 1] * ahead)
            up[r + 1] = min(0.0, -below)
            lo[r + 2] = max(0.0, -above)

    def set_lift_rows(self, bm: BipedModel, data, lifting: list[int], M: np.ndarray, rhs: np.ndarray,
                      contacts: frozenset[str], latched: frozenset[str]) -> None:
        """Lift rows for the swing toes still on the ground (canonical sensor sets); the others off.

        The plant still holds such a toe (with every sensed contact and latch). Its ground force
        there is affine in the torque, f = F tau + f0, from the held KKT system
        (M qdd = S^T tau + J^T f + rhs, J qdd = -Jdot v, rhs = f_spring - h, N m). The force row
        asks f_z <= -lift_force (N): the held toe would pull, so it leaves at the tick's start;
        the acceleration row keeps the free toe's vertical acceleration >= lift_acceleration (m/s^2),
        so it rises. ``data``: Pinocchio's data at the tick's state.
        """
        block, nv = self.blocks["lift"], bm.nv
        self.rows_off(block.rows)
        self.lifting = bool(lifting)
        if not lifting:
            return
        held = ConstraintSet(tuple(t for t in bm.toe_frame if t in contacts), tuple(sorted(latched)))
        F, f0 = held_force_map(M, constraint_jacobian(bm, data, held), constraint_drift(bm, data, held), rhs,
                               self.motor_idx)
        for j in lifting:
            iz = 2 * held.contacts.index(self.swing_toes[j]) + 1
            r = block.start + 2 * j
            self.C[r: r + 2] = 0.0
            self.C[r, nv: nv + self.nm] = F[iz]
            self.u[r] = -self.gains.lift_force - f0[iz]
            fid = self.swing_fids[j]
            self.C[r + 1, :nv] = pin.getFrameJacobian(bm.model, data, fid, _LWA)[2]
            drift_z = pin.getFrameClassicalAcceleration(bm.model, data, fid, _LWA).linear[2]
            self.l[r + 1] = self.gains.lift_acceleration - drift_z

    def set_landing_rows(self, model, data, on: bool) -> None:
        """Each airborne contact's horizontal acceleration x_dd = -landing_rate x_d (m/s^2): it stops
        sliding before it lands, so its plastic landing stays in the friction cone (or the rows off)."""
        r0, nv, rate = self.blocks["landing"].start, self.nv, self.landing_rate
        for j, fid in enumerate(self.air_fids):
            r = r0 + j
            if not on:
                self.rows_off(slice(r, r + 1))
                continue
            vx = pin.getFrameVelocity(model, data, fid, _LWA).linear.item(0)
            drift = pin.getFrameClassicalAcceleration(model, data, fid, _LWA).linear.item(0)  # Jdot v (qdd = 0)
            self.C[r] = 0.0
            self.C[r, :nv] = pin.getFrameJacobian(model, data, fid, _LWA)[0]
            self.l[r] = self.u[r] = -rate * vx - drift

    def set_event_rows(self, bm: BipedModel, d2, q: np.ndarray, v: np.ndarray, M: np.ndarray, mass_scale: float,
                       on: bool) -> None:
        """Friction cone of the forces after the phase's ending event, under this tick's torque (or off).

        The event may fall inside the tick, and the torque is held through it: the forces of the
        next constraint set, at the post-impact velocity of the event's plastic map, are affine in
        the torque (:func:`held_force_map`); each toe of that set gets f_z >= 0 and
        |f_x| <= mu (1 - friction_margin) f_z (N). ``d2``: a Pinocchio data of its own (overwritten);
        ``mass_scale``: the model's mass scale (scales h as M already is).
        """
        block = self.blocks["event"]
        self.rows_off(block.rows)
        self.event_on = on
        if not on:
            return
        r0 = block.start
        self.C[block.rows] = 0.0
        nv = bm.nv
        try:
            v_plus = impact_map(bm, d2, q, v, self.impact_set).v_plus
        except SingularConstraintError:
            self.event_on = False
            return
        pin.forwardKinematics(bm.model, d2, q, v_plus, self._zero)
        pin.computeJointJacobians(bm.model, d2, q)
        pin.updateFramePlacements(bm.model, d2)
        rhs = bm.spring_force(q, v_plus) - mass_scale * pin.nonLinearEffects(bm.model, d2, q, v_plus)
        post = self.post_set
        F, f0 = held_force_map(M, constraint_jacobian(bm, d2, post), constraint_drift(bm, d2, post), rhs,
                               self.motor_idx[self.post_cols])
        cone = self.cone
        cols = nv + self.post_cols
        for c in range(len(post.contacts)):
            ix, iz, r = 2 * c, 2 * c + 1, r0 + CONE_ROWS * c
            self.C[r, cols] = F[iz]
            self.l[r] = -f0[iz]
            upper, lower = cone.bounded_rows(F[ix], F[iz])
            self.C[r + 1, cols] = upper
            self.C[r + 2, cols] = lower
            upper, lower = cone.bounded_rows(f0[ix], f0[iz])
            self.u[r + 1] = -upper
            self.l[r + 2] = -lower

    def set_impulse_rows(self, bm: BipedModel, data, v: np.ndarray, M: np.ndarray, t_contact: float,
                         on: bool) -> None:
        """The touch-down's impulse at the predicted contact velocity inside the cone (or the rows off).

        The plastic impact onto the impact set (J, at the current configuration) gives
        Lambda = -(J M^-1 J^T)^-1 J v- (N s). With v- = v + T qdd, T = ``t_contact`` the predicted
        time to the contact (s, at least one tick), Lambda is affine in this tick's accelerations:
        the new toe's impulse is kept in the cone mu (1 - impulse_friction_margin), and no toe the
        impact holds is pulled.
        """
        block = self.blocks["impulse"]
        self.rows_off(block.rows)
        self.impulse_on = on
        if not on:
            return
        r0 = block.start
        self.C[block.rows] = 0.0
        nv = bm.nv
        J = constraint_jacobian(bm, data, self.impact_set)
        KJ = np.linalg.solve(J @ np.linalg.solve(M, J.T), J)
        lam0, dlam = -KJ @ v, -t_contact * KJ  # Lambda = lam0 + dlam @ qdd
        cone = self.impulse_cone
        n = self.new_toe
        ix, iz = 2 * n, 2 * n + 1
        self.C[r0, :nv] = dlam[iz]
        self.l[r0] = -lam0[iz]
        upper, lower = cone.bounded_rows(dlam[ix], dlam[iz])
        self.C[r0 + 1, :nv] = upper
        self.C[r0 + 2, :nv] = lower
        upper, lower = cone.bounded_rows(lam0[ix], lam0[iz])
        self.u[r0 + 1] = -upper
        self.l[r0 + 2] = -lower
        r = r0 + CONE_ROWS
        for c in range(len(self.impact_set.contacts)):
            if c != n:
                self.C[r, :nv] = dlam[2 * c + 1]
                self.l[r] = -lam0[2 * c + 1]
                r += 1


__all__ = ["CONE_ROWS", "OPTIONAL_BLOCKS", "ROW_BLOCKS", "ModeQP", "RowBlock", "RowLayout", "held_force_map"]
