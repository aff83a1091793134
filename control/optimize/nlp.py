"""Our gait NLP: multiple shooting over the mechanism's phase sequence, with exact periodicity.

Per phase p of the schedule (one step, left leg in stance; the sequence is fixed, so a phase the
schedule allows to be empty, e.g. a swing-shin return in a user's schedule, is kept: by default
as an instant of duration 0 with its ending stop strike, see ``TranscriptionOptions``):

- a duration T_p (s);
- states x_{p,0..S} = [q, v] at S + 1 equally spaced nodes;
- motor torques u_{p,0..S} at the same nodes (N m), linear in time between nodes: the torque
  knots sit on the nodes, so the exported samples (a 1 kHz grid plus every node time) carry the
  applied torque exactly under linear interpolation;
- when the objective has a COT term: the motor powers' positive and negative parts as slack
  variables s+, s- >= 0 (W) at every RK4 substep point of every segment, with
  s+ - s- = qdot_m u_m there, so |qdot_m u_m| <= s+ + s- exactly and the optimum makes it an
  equality; the motor work (Eq. 11) is the trapezoid of sum_m (s+ + s-) over those points and
  the objective is that work / (m g stride), Eq. 12. No smoothing of |.| is involved; the
  exported gait reports the exact COT of its 1 kHz samples.

- optionally (``TranscriptionOptions.stiffness_bounds``, the springy mechanisms) the spring
  stiffness k (N/m) shared by both legs' springy shins, as one variable k / STIFFNESS_SCALE within
  its bounds: every phase's dynamics and constraint forces use it (the model's springs plus the
  generalized force (k - k_model) * -(q - rest) on the spring joints); impact maps (velocity
  level) and the motor work do not depend on it directly.

Constraints (all as equalities or inequalities of a sparse NLP):

- shooting defects x_{p,i+1} = RK4(x_{p,i}; u linear; T_p / S) with the phase's constrained
  dynamics (``substeps`` RK4 steps per segment);
- the start state's stance toe is at x = 0 (the rest of phase 0's constraints follows from
  periodicity: the start is the end state's new support, held by the dynamics);
- each phase ends on its event: touch-down toe height 0 (moving down), take-off normal force 0,
  knee lock at 0 (extending); the next phase starts from the event map of the end state
  (plastic impact or identity); the impacts' impulses are admissible (normal >= 0, the new toe's
  inside the friction cone, a released toe not driven into the ground);
- periodicity: the relabelled (legs swapped, base_x shifted by the stride) post-map end state
  equals the start state: exact equality, no penalty;
- average speed = stride / sum(T_p) = the target (m/s);
- path constraints at the nodes and at the interior RK4 substep points: normal forces >= 0,
  friction cone, swing toes above the ground (by a clearance bump over a kneed swing), free knees
  not hyperextended, free springs inside their stroke; and as bounds at the nodes: torque and rate limits, knee >= 0 (no
  hyperextension), spring in its stroke.

Jacobians are exact in sparsity, block by block: the shooting segments (the bulk of the work)
by forward sensitivities of the RK4 steps through Pinocchio's analytic dynamics derivatives
(:mod:`biped.dynamics.derivatives`), the stiffness column included (d qdd / dk is the
constrained dynamics' response to the generalized force -(q - rest) on the spring joints); the small blocks of events, impact maps, periodicity and
node path rows by central differences. The Hessian is IPOPT's limited-memory approximation.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np
import pinocchio as pin

from biped.dynamics.derivatives import forward_dynamics_derivatives
from biped.dynamics.impact import impact_map, push_response
from biped.dynamics.model import BipedModel
from biped.dynamics.phase import forward_dynamics
from biped.robots.mechanisms import Phase, swap_name as _swap

_FD_EPS = 1e-6  # central differences of the small blocks without an analytic Jacobian
_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
_SLACK_ROW = np.array([[-1.0, 1.0]])  # d(power - s+ + s-)/d(s+, s-)
STIFFNESS_SCALE = 1e3  # N/m per unit of the stiffness variable (k = 500-8000 N/m is 0.5-8)


def check_stiffness_bounds(bm: BipedModel, bounds) -> tuple[float, float] | None:
    """The stiffness bounds (N/m) as floats, or None; raises ValueError for a model without
    springs, springs of different stiffness, or bounds that are not 0 < lowest <= highest."""
    if bounds is None:
        return None
    if not bm.springs:
        raise ValueError(f"stiffness_bounds: {bm.name} has no springs (the springy mechanisms are "
                         "springy_shin and semi_telescopic)")
    if len({s.stiffness for s in bm.springs}) != 1:
        raise ValueError(f"stiffness_bounds: {bm.name}'s springs differ in stiffness; one shared k is optimized")
    lo, hi = (float(b) for b in bounds)
    if not (0.0 < lo <= hi < np.inf):
        raise ValueError(f"stiffness_bounds: need 0 < lowest <= highest (N/m), got {lo:g}:{hi:g}")
    return lo, hi


def _bump(s):
    """(4 s (1 - s))^2: 0 at both ends of a phase (s = 0, 1), 1 at mid-phase. Squared, so it starts
    flat: a toe or knee that leaves its contact or lock at rest rises quadratically in time, and a
    floor that rose linearly would be infeasible at fine substeps near the start."""
    s = np.asarray(s, dtype=float)
    return (4.0 * s * (1.0 - s)) ** 2


@dataclass(frozen=True)
class TranscriptionOptions:
    speed: float = 0.6  # m/s, average forward speed
    segments: int = 12  # shooting segments per phase
    substeps: int = 4  # RK4 steps per segment
    min_duration: float = 0.02  # s, per phase
    # Phases the schedule allows to be empty (a swing-shin return in a user's schedule; the shipped
    # ones stop the rear spring in double support instead): with ``instant_short`` they are
    # instants (duration 0, no torques: their event holds at the previous phase's end and its map
    # follows at once); otherwise phases of a free duration within [min_short_duration, max_short_duration].
    instant_short: bool = True
    min_short_duration: float = 1e-3  # s
    max_short_duration: float = 0.03  # s (a free 0.1 kg lower shin springs back in ~ 10 ms)
    max_duration: float = 0.8  # s, per phase
    cot_weight: float = 1.0  # objective = cot_weight * COT + torque_weight * sum(h u^2) (N^2 m^2 s)
    torque_weight: float = 0.0  # a small torque regularization; 0 for the pure COT objective
    # N s, normal impulses of held toes at least this (robust to re-simulation). None: 1e-2 for
    # rigid shins, 0 for springy ones, whose spring isolates the held toe from the touch-down
    # (only the new leg's 0.1 kg lower shin is stopped, so the old toe's impulse is ~0 by design).
    impulse_margin: float | None = None
    release_acceleration: float = 1.0  # rad/s^2, a knee leaving its lock flexes at least this fast
    friction_margin: float = 0.05  # the NLP's cone is mu (1 - margin): room for a replay's drift
    lock_margin: float = 0.05  # rad, a knee that locks at the phase end stays above (4 s (1 - s))^2 x this
    # m, a free spring of a grounded leg stays this far from its hard stop inside a phase (see
    # GaitNLP.spring_floor): its strike there would jerk the lower shin off the ground. Off (0)
    # by default: no springy solve with it on converged yet (README, "Gait optimization")
    spring_margin: float = 0.0
    # N s, a toe held through a knee or spring stop strike may be pulled down to -this. Behind a
    # free spring only its own 0.1 kg lower shin's transverse jerk loads it (~1e-4 N s per m/s of
    # strike rate, of either sign with the geometry), and a pull that small is a hop of that lower
    # shin the rigid-contact model neglects (Tolerances.impulse_tol, 1e-4 N s: the replay's limit).
    # Held strictly >= 0 (0 here) the row vanishes with the strike rate where the optimizer
    # prefers the other sign, a degenerate pair on which IPOPT stalls (README, "Gait optimization").
    strike_pull_tol: float = 5e-5
    # rad, a free knee of a grounded leg stays this far above its limit (straight, 0) inside a
    # phase: a stance knee that rests on its limit in the NLP grazes it, and a replay's drift then
    # hyperextends it (the simulator has no knee-stop mode). 0: the limit itself
    knee_margin: float = 0.0
    swing_clearance: float = 0.015  # m, the swing toe of a kneed swing stays above (4 s (1 - s))^2 x this
    # m, the same bump over a straight swing (the swing knee locked; semi_compass, semi_telescopic).
    # 0: off (their toe then skims the ground there, and a raised ground meets it at its edge)
    straight_clearance: float = 0.0
    # the swing toe touches down at least this steeply: its velocity's -v_z >= this x |v_x| (m/s
    # over m/s; 0: off). On a raised ground it touches down early, at a state the last few ms of
    # a steep approach barely change, so the impulse stays in the cone (README, "Tracking controller")
    touchdown_steepness: float = 0.0
    # phase fraction: the same steepness holds at every node in this last part of the touch-down
    # phase, not only at the touch-down (0: only there). A steep end after a shallow descent is not
    # enough on a raised ground: 1 cm up, the toe meets it where it was still moving forward
    touchdown_approach: float = 0.0
    # at every node of that approach (touchdown_approach > 0), the touch-down impulse the state
    # would get if the toe met the ground there (the plastic impact onto the touch-down's
    # constraint set) lies in the NLP's cone, |L_x| <= mu (1 - friction_margin) L_z. A steep
    # velocity is not enough behind a free spring: semi_telescopic's straight swing touches down
    # steeply, yet a touch-down 4 ms after its knee lock, on a 1 cm raised ground, needed 1.6 mu
    approach_impulse: bool = False
    # friction margin of the push rows (None: off): at every node of a single-support phase a
    # horizontal hip impulse of either sign has an admissible response whatever its size (it is
    # linear in the impulse): a forward one holds the stance toe with a ground impulse inside
    # mu (1 - this), a backward one lifts it (the toe rises when let go). See
    # :func:`biped.dynamics.impact.push_response`; rigid stance legs only (a free spring passes
    # no impulse along its shin, so the toe's is perpendicular to the shin, outside every cone
    # for a shin within 51 deg of the vertical; bench/push_admissibility.py, README "Tracking
    # controller")
    push_ready: float | None = None
    analytic_jacobian: bool = True  # shooting segments by RK4 sensitivities of Pinocchio derivatives
    # N/m, (lowest, highest) spring stiffness k: k, shared by every spring of the model (both legs'
    # springy shins), becomes one more decision variable (k / STIFFNESS_SCALE). None: the model's k.
    stiffness_bounds: tuple[float, float] | None = None


@dataclass(frozen=True)
class _SegmentSpec:
    """What the rows of one shooting segment contain besides its defect."""

    knees: list[int]  # free knees: above their limit at the interior points
    shins: list[int]  # free springs: inside their stroke at the interior points
    toes_in: list[str]  # toes off the ground: above it at the interior points
    contacts: tuple[str, ...]  # toes on the ground: force pushing and in the cone at the interior points
    power: bool  # the motor powers at every substep point (for the slacks)
    segment: int = 0  # index of the segment in its phase
    locking: int = -1  # index of the knee the phase's end locks (-1: none)
    rates: tuple[int, ...] = ()  # free motor joints: |rate| within the motor limit at the interior points
    knee_margin: tuple[float, ...] = ()  # rad above the limit, per entry of ``knees`` (empty: 0)


@dataclass
class _Block:
    """Rows of the constraint vector that depend on a few variables only."""

    rows: np.ndarray  # row indices in the constraint vector
    cols: np.ndarray  # variable indices
    fn: Callable[[np.ndarray], np.ndarray]  # values of the rows from z[cols]
    linear: np.ndarray | None = None  # constant Jacobian (rows x cols) if the block is linear
    jac: Callable[[np.ndarray], np.ndarray] | None = None  # analytic Jacobian (rows x cols), if any


class GaitNLP:
    """The NLP of one mechanism's periodic step; IPOPT-style callbacks on a flat vector z."""

    def __init__(self, bm: BipedModel, opts: TranscriptionOptions | None = None):
        self.bm = bm
        self.opts = opts or TranscriptionOptions()
        frac = self.opts.touchdown_approach
        if not 0.0 <= frac < 1.0:
            raise ValueError(f"touchdown_approach: a phase fraction in [0, 1), got {frac}")
        if frac > 0.0 and not self.opts.touchdown_steepness > 0.0:
            raise ValueError("touchdown_approach: needs touchdown_steepness > 0 (the steepness it extends)")
        if self.opts.approach_impulse and not frac > 0.0:
            raise ValueError("approach_impulse: needs touchdown_approach > 0 (the nodes it holds at)")
        if self.opts.push_ready is not None:
            if not 0.0 <= self.opts.push_ready < 1.0:
                raise ValueError(f"push_ready: a friction margin in [0, 1), got {self.opts.push_ready}")
            if bm.springs:
                raise ValueError(f"push_ready: {bm.name}'s stance spring is free, and a free spring passes no "
                                 "impulse along its shin (the toe's impulse leaves every cone); rigid stance legs only")
        self.data = bm.create_data()
        mech = bm.mechanism
        self.phases: tuple[Phase, ...] = mech.phases
        self.nv = bm.nv
        self.nx = 2 * bm.nv
        S = self.opts.segments
        # ---- variable layout ---------------------------------------------------------
        n = 0
        self.T_idx, self.X_idx, self.U_idx, self.P_idx, self.motor_idx = [], [], [], [], []
        self.has_power = self.opts.cot_weight > 0.0
        npt = self.opts.substeps + 1  # power points per segment: the substep ends, both segment ends
        # instants: phases of duration 0 (see TranscriptionOptions.instant_short); they keep
        # their nodes (all equal, joined by the identity) but have no torques and no path rows
        self.instant = [bool(ph.may_be_empty and self.opts.instant_short) for ph in self.phases]
        for p, ph in enumerate(self.phases):
            motors = () if self.instant[p] else ph.motors
            nm = len(motors)
            self.T_idx.append(n)
            n += 1
            self.X_idx.append(np.arange(n, n + (S + 1) * self.nx).reshape(S + 1, self.nx))
            n += (S + 1) * self.nx
            self.U_idx.append(np.arange(n, n + (S + 1) * nm).reshape(S + 1, nm))
            n += (S + 1) * nm
            npw = S * npt * nm * 2 if self.has_power else 0
            # slacks [segment, point, motor, (+, -)] (W)
            self.P_idx.append(np.arange(n, n + npw).reshape(S, npt, nm, 2) if self.has_power
                              else np.zeros((S, npt, nm, 2), dtype=int)[:0])
            n += npw
            self.motor_idx.append(np.array([bm.idx(m) for m in motors], dtype=int))
        # the spring stiffness, when it is optimized: one variable k / STIFFNESS_SCALE, last
        self.stiffness_bounds = check_stiffness_bounds(bm, self.opts.stiffness_bounds)
        self.k_idx: int | None = None
        if self.stiffness_bounds is not None:
            self.k_idx = n
            n += 1
        self.model_stiffness = float(bm.springs[0].stiffness) if bm.springs else 0.0  # N/m, k of bm
        self._spring_index = np.array([s.index for s in bm.springs], dtype=int)
        self._spring_rest = np.array([s.rest for s in bm.springs], dtype=float)
        self.n = n
        self.anchor: tuple[np.ndarray, np.ndarray, float] | None = None  # see set_anchor
        self.mu = bm.friction * (1.0 - self.opts.friction_margin)  # the cone the NLP holds
        m = self.opts.impulse_margin
        self.impulse_margin = (0.0 if bm.springs else 1e-2) if m is None else float(m)  # N s
        self._build_bounds()
        self._build_constraints()

    # ---- variables ----------------------------------------------------------------------
    def _build_bounds(self) -> None:
        bm, o = self.bm, self.opts
        lo = np.full(self.n, -np.inf)
        hi = np.full(self.n, np.inf)
        qlo, qhi = bm.lower_limit.copy(), bm.upper_limit.copy()
        for j in ("base_x", "base_z"):
            qlo[bm.idx(j)], qhi[bm.idx(j)] = -np.inf, np.inf
        vlim = np.full(bm.nv, np.inf)
        vlim[bm.motor_indices] = bm.velocity_limit
        for p in range(len(self.phases)):
            short = self.phases[p].may_be_empty
            lo[self.T_idx[p]] = o.min_short_duration if short else o.min_duration
            hi[self.T_idx[p]] = o.max_short_duration if short else o.max_duration
            X = self.X_idx[p]
            if self.instant[p]:
                # duration 0; its nodes equal the previous phase's end (whose bounds hold) and its
                # stop event pins the spring at its limit: bounds here would be degenerate
                lo[self.T_idx[p]] = hi[self.T_idx[p]] = 0.0
                continue
            lo[X[:, : bm.nv]] = qlo
            hi[X[:, : bm.nv]] = qhi
            lo[X[:, bm.nv:]] = -vlim
            hi[X[:, bm.nv:]] = vlim
            # Joints pinned at a limit by the constraints themselves (locked, or the joint of the
            # phase's lock event at its end node, or just unlocked at the first node) get no
            # position bound there: an equality-pinned variable sitting on its bound is degenerate
            # for an interior-point method. Between the nodes the bounds hold as usual.
            ph = self.phases[p]
            if self.instant[(p + 1) % len(self.phases)]:
                # the next phase is an instant whose stop event pins a spring (here: its take-off
                # leg's, relabelled at the step end) at its limit at this phase's end
                nxt = self.phases[(p + 1) % len(self.phases)].end.target
                j = nxt if p + 1 < len(self.phases) else _swap(nxt)
                lo[X[-1, bm.idx(j)]], hi[X[-1, bm.idx(j)]] = -np.inf, np.inf
            for j in ph.locked:
                lo[X[:, bm.idx(j)]], hi[X[:, bm.idx(j)]] = -np.inf, np.inf
            if ph.end.kind in ("knee_lock", "joint_stop"):
                lo[X[-1, bm.idx(ph.end.target)]] = -np.inf
            if ph.end.kind == "knee_lock":  # no early touch of the limit: it would lock there
                j = bm.idx(ph.end.target)
                s = np.arange(1, self.opts.segments) / self.opts.segments
                lo[X[1:-1, j]] = np.maximum(lo[X[1:-1, j]], self.lock_floor(s))
            s_nodes = np.arange(self.opts.segments + 1) / self.opts.segments
            for name in bm.joint_names:  # grounded knees and springs off their limit (pinned ends excepted)
                if name.startswith("knee_") and self.knee_margin(p, name) > 0:
                    floor = bm.lower_limit[bm.idx(name)] + self.knee_margin(p, name)
                elif name.startswith("shin_") and name not in ph.locked:
                    floor = self.spring_floor(p, name, s_nodes)
                else:
                    continue
                col = X[:, bm.idx(name)]
                lo[col] = np.where(np.isfinite(lo[col]), np.maximum(lo[col], floor), lo[col])
            for j in self.held_before(p):
                if j in bm.index:
                    lo[X[0, bm.idx(j)]] = -np.inf
            lo[self.U_idx[p]] = -bm.torque_limit
            hi[self.U_idx[p]] = bm.torque_limit
            if self.has_power:
                lo[self.P_idx[p]] = 0.0
        if self.k_idx is not None:
            lo[self.k_idx], hi[self.k_idx] = np.asarray(self.stiffness_bounds) / STIFFNESS_SCALE
        self.lower, self.upper = lo, hi

    def previous(self, p: int) -> int:
        """Index of the phase whose end state phase p effectively starts from: the one before it,
        skipping instants; -1 (the last phase, legs relabelled) for the step's first."""
        q = p - 1
        while q >= 0 and self.instant[q]:
            q -= 1
        return q if q >= 0 else -1

    def held_before(self, p: int) -> tuple[str, ...]:
        """Joints locked just before phase p starts: the previous phase's locks and those of its
        ending event (relabelled across the step boundary)."""
        q = self.previous(p)
        k = q if q >= 0 else len(self.phases) - 1
        held = tuple(self.phases[k].locked) + tuple(self.bm.mechanism.impact_constraints(k).locked)
        return held if q >= 0 else tuple(_swap(j) for j in held)

    def previous_contacts(self, p: int) -> tuple[str, ...]:
        """Toes on the ground just before phase p starts (relabelled across the step boundary)."""
        q = self.previous(p)
        return self.phases[q].contacts if q >= 0 else tuple(_swap(c) for c in self.phases[-1].contacts)

    def unpack(self, z: np.ndarray):
        """Per phase: (T, X (S+1, nx), U (S+1, nm))."""
        return [(float(z[self.T_idx[p]]), z[self.X_idx[p]], z[self.U_idx[p]]) for p in range(len(self.phases))]

    def knee_margin(self, p: int, joint: str) -> float:
        """rad, how far above its limit the free knee ``joint`` stays in phase p: ``knee_margin``
        for the knee of a leg on the ground (not one the phase's end locks), else 0."""
        ph = self.phases[p]
        grounded = "toe_" + joint.split("_", 1)[1] in ph.contacts
        locking = ph.end.kind == "knee_lock" and ph.end.target == joint
        return self.opts.knee_margin if grounded and not locking and joint not in ph.locked else 0.0

    def clearance_floor(self, ph: Phase, s):
        """m, the lowest the swing toe may be at phase fraction s: a bump of height swing_clearance
        over a kneed swing (one toe on the ground, swing knee free, not the short shin return).

        With straight_clearance > 0, a kneed swing that ends at the knee lock of a straight swing
        (semi_compass, semi_telescopic) does not come down at its end: past mid-phase its floor
        falls to straight_clearance only, where the straight swing's floor takes over and falls
        to 0 at the touch-down, (1 - s^2)^2 x straight_clearance. Otherwise both bumps would meet
        at 0 at the lock, where the toe, well ahead of the stance toe, then skims the ground."""
        if len(ph.contacts) != 1 or ph.may_be_empty:
            return 0.0 * _bump(s)
        s = np.asarray(s, dtype=float)
        h_s = self.opts.straight_clearance
        straight = "knee_right" in ph.locked
        if h_s <= 0.0:
            return 0.0 * s if straight else self.opts.swing_clearance * _bump(s)
        k = self.phases.index(ph)
        if straight:
            after_kneed = k > 0 and len(self.phases[k - 1].contacts) == 1 and "knee_right" not in self.phases[k - 1].locked
            return h_s * (1.0 - s ** 2) ** 2 if after_kneed else h_s * _bump(s)
        nxt = self.phases[k + 1] if k + 1 < len(self.phases) else None
        h_k = self.opts.swing_clearance
        if nxt is not None and len(nxt.contacts) == 1 and "knee_right" in nxt.locked:
            return np.where(s < 0.5, h_k * _bump(s), h_s + (h_k - h_s) * _bump(s))
        return h_k * _bump(s)

    def approach_node(self, ph: Phase, i: int) -> bool:
        """Whether node i (0 < i < segments) of phase ``ph`` carries the approach-steepness rows:
        ``ph`` ends at a touch-down, and i / segments is in its last ``touchdown_approach``
        (the touch-down node itself has its own event rows)."""
        S, frac = self.opts.segments, self.opts.touchdown_approach
        return (frac > 0.0 and self.opts.touchdown_steepness > 0.0 and ph.end.kind == "touch_down"
                and 0 < i < S and i >= (1.0 - frac) * S - 1e-9)

    def spring_floor(self, p: int, joint: str, s):
        """m, the least compression of the free spring ``joint`` in phase p at phase fraction s.

        A springy shin whose toe is on the ground must not reach its hard stop inside a phase:
        the stop strike would jerk the lower shin up, which the ground cannot do (an inadmissible
        impact: the toe would need a pulling impulse). So its compression stays spring_margin
        away from the stop, except that the floor rises from 0 where the spring starts at its stop
        (held there before the phase, e.g. the new leg's at a touch-down) and falls to 0 where the
        phase ends at that stop (``joint_stop``), quadratically over half the phase either way.
        0 for a spring whose toe is off the ground (a swing shin may strike its stop freely)."""
        ph = self.phases[p]
        s = np.asarray(s, dtype=float)
        if "toe_" + joint.split("_", 1)[1] not in ph.contacts or joint in ph.locked:
            return np.zeros_like(s)
        w = np.ones_like(s)
        if joint in self.held_before(p):
            w = np.minimum(w, (2.0 * s) ** 2)
        P = len(self.phases)
        nxt = self.phases[(p + 1) % P]  # an instant next whose stop event pins this spring
        pinned_next = self.instant[(p + 1) % P] and nxt.end.kind == "joint_stop" and joint == (
            nxt.end.target if p + 1 < P else _swap(nxt.end.target))
        if (ph.end.kind == "joint_stop" and ph.end.target == joint) or pinned_next:
            w = np.minimum(w, (2.0 * (1.0 - s)) ** 2)
        return self.opts.spring_margin * np.minimum(w, 1.0)

    def lock_floor(self, s):
        """rad, the lowest a knee that locks at its phase's end may be at phase fraction s."""
        return self.opts.lock_margin * _bump(s)

    def full_tau(self, p: int, u: np.ndarray) -> np.ndarray:
        tau = np.zeros(self.nv)
        tau[self.motor_idx[p]] = u
        return tau

    # ---- the spring stiffness ---------------------------------------------------------------
    def stiffness(self, z: np.ndarray) -> float | None:
        """N/m, the springs' stiffness k at z: the variable's when it is optimized, else the
        model's (None for a model without springs)."""
        if self.k_idx is not None:
            return float(z[self.k_idx]) * STIFFNESS_SCALE
        return self.model_stiffness if self.bm.springs else None

    def stiffness_variable(self, k: float) -> float:
        """The value of the stiffness variable for k (N/m), clipped to its bounds."""
        lo, hi = self.stiffness_bounds
        return float(np.clip(k, lo, hi)) / STIFFNESS_SCALE

    def model_at(self, z: np.ndarray) -> BipedModel:
        """The robot model whose springs have the stiffness of z (the NLP's own model if k is fixed)."""
        if self.k_idx is None:
            return self.bm
        from biped.control.formats.gait import model_with_stiffness

        return model_with_stiffness(self.bm, self.stiffness(z))

    def _with_k(self, cols) -> np.ndarray:
        """A block's variable indices with the stiffness variable appended when it is optimized."""
        cols = np.asarray(cols, dtype=int)
        return cols if self.k_idx is None else np.append(cols, self.k_idx)

    def _k_of(self, zz: np.ndarray) -> float | None:
        """N/m, k from a block's variables built by _with_k (None: the model's own)."""
        return None if self.k_idx is None else float(zz[-1]) * STIFFNESS_SCALE

    def spring_direction(self, q: np.ndarray) -> np.ndarray:
        """m, d(generalized spring force)/dk = -(q - rest) on the spring joints, 0 elsewhere (nv)."""
        d = np.zeros(self.nv)
        d[self._spring_index] = -(q[self._spring_index] - self._spring_rest)
        return d

    def spring_tau(self, q: np.ndarray, k: float | None) -> np.ndarray:
        """N, the generalized force that turns the model's springs into springs of stiffness k:
        (k - k_model) * -(q - rest) on the spring joints (zero for k None)."""
        if k is None:
            return np.zeros(self.nv)
        return (k - self.model_stiffness) * self.spring_direction(q)

    # ---- dynamics pieces ------------------------------------------------------------------
    def xdot(self, p: int, x: np.ndarray, u: np.ndarray, k: float | None = None) -> np.ndarray:
        """[v, qdd] of phase p at x under motor torques u, the springs of stiffness k (N/m; None:
        the model's)."""
        nv = self.nv
        tau = self.full_tau(p, u) + self.spring_tau(x[:nv], k)
        acc = forward_dynamics(self.bm, self.data, x[:nv], x[nv:], tau, self.phases[p].constraints)
        return np.concatenate([x[nv:], acc.qdd])

    def rk4_segment(self, p: int, x: np.ndarray, u0: np.ndarray, u1: np.ndarray, h: float,
                    inner: list | None = None, k: float | None = None) -> np.ndarray:
        """Integrate one segment of duration h (s) with u linear from u0 to u1 (RK4, substeps),
        the springs of stiffness k (N/m; None: the model's).

        ``inner``, if given, receives the states at the interior substep ends."""
        m = self.opts.substeps
        dt = h / m
        for j in range(m):
            a, b = j / m, (j + 0.5) / m
            c = (j + 1) / m
            ua, ub, uc = u0 + a * (u1 - u0), u0 + b * (u1 - u0), u0 + c * (u1 - u0)
            k1 = self.xdot(p, x, ua, k)
            x2 = x + 0.5 * dt * k1
            k2 = self.xdot(p, x2, ub, k)
            x3 = x + 0.5 * dt * k2
            k3 = self.xdot(p, x3, ub, k)
            x4 = x + dt * k3
            k4 = self.xdot(p, x4, uc, k)
            x = x + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
            if inner is not None and j < m - 1:
                inner.append(x)
        return x

    def point_powers(self, p: int, points: list[np.ndarray], u0: np.ndarray, u1: np.ndarray) -> np.ndarray:
        """Motor powers qdot_m u_m (W) at a segment's substep points (start, interior ends, end)."""
        mi, nv = self.motor_idx[p], self.nv
        m = len(points) - 1
        return np.array([xk[nv:][mi] * (u0 + (k / m) * (u1 - u0)) for k, xk in enumerate(points)])

    def _xdot_jac(self, p: int, x: np.ndarray, u: np.ndarray, k: float | None = None):
        """xdot, d xdot / dx (nx, nx), d xdot / du (nx, nm) and the constraint forces with their
        derivatives (rows, nx) and (rows, nm), from Pinocchio's analytic dynamics derivatives.

        With a stiffness k (N/m, see :meth:`spring_tau`) the input derivatives get one more
        column, d / dk (per N/m): the constrained dynamics' response to the generalized force
        -(q - rest) on the spring joints, i.e. d qdd / d tau times :meth:`spring_direction`; and
        d / dq gains that force's own dependence on q, -(k - k_model) on the spring joints."""
        nv = self.nv
        q = x[:nv]
        d = forward_dynamics_derivatives(self.bm, self.data, q, x[nv:], self.full_tau(p, u) + self.spring_tau(q, k),
                                         self.phases[p].constraints)
        mi = self.motor_idx[p]
        dqdd_dq, dforces_dq = d.dqdd_dq, d.dforces_dq
        if k is not None:
            si, dk = self._spring_index, k - self.model_stiffness
            dqdd_dq, dforces_dq = dqdd_dq.copy(), dforces_dq.copy()
            dqdd_dq[:, si] -= dk * d.dqdd_dtau[:, si]
            dforces_dq[:, si] -= dk * d.dforces_dtau[:, si]
            sd = self.spring_direction(q)
            mi_cols = (d.dqdd_dtau[:, mi], d.dqdd_dtau @ sd)
            f_cols = (d.dforces_dtau[:, mi], d.dforces_dtau @ sd)
            qdd_u, forces_u = np.column_stack(mi_cols), np.column_stack(f_cols)
        else:
            qdd_u, forces_u = d.dqdd_dtau[:, mi], d.dforces_dtau[:, mi]
        A = np.zeros((self.nx, self.nx))
        A[:nv, nv:] = np.eye(nv)
        A[nv:, :nv] = dqdd_dq
        A[nv:, nv:] = d.dqdd_dv
        B = np.zeros((self.nx, qdd_u.shape[1]))
        B[nv:] = qdd_u
        Fx = np.hstack([dforces_dq, d.dforces_dv])
        return np.concatenate([x[nv:], d.qdd]), A, B, d.forces, Fx, forces_u

    def segment_rows(self, p: int, zz: np.ndarray, spec: _SegmentSpec, jacobian: bool = False):
        """The rows of one shooting segment from zz = [x_i, u_i, u_{i+1}, T] (plus the stiffness
        variable when it is optimized): -x_end (the defect's integrator part), the motor powers at
        the substep points, and the interior path rows.

        With ``jacobian`` returns (values, d values / d zz), the RK4 steps differentiated exactly
        (forward sensitivities) through Pinocchio's dynamics derivatives; the stiffness enters
        each RK4 stage like one more input (see :meth:`_xdot_jac`)."""
        bm, nx, nv, S, m = self.bm, self.nx, self.nv, self.opts.segments, self.opts.substeps
        nm = len(self.motor_idx[p])
        iT = nx + 2 * nm
        x, u0, u1, T = zz[:nx], zz[nx: nx + nm], zz[nx + nm: iT], zz[iT]
        ks = self._k_of(zz)
        dt = T / (S * m)
        nz = len(zz)
        ddt = np.zeros(nz)
        ddt[iT] = 1.0 / (S * m)  # d dt / dz
        points, dpoints, inner_f, inner_df = [x], [], [], []
        DX = np.zeros((nx, nz))
        DX[:, :nx] = np.eye(nx)
        dpoints.append(DX)

        def udz(alpha):
            D = np.zeros((nm, nz))
            D[:, nx: nx + nm] = (1 - alpha) * np.eye(nm)
            D[:, nx + nm: nx + 2 * nm] = alpha * np.eye(nm)
            return D

        def inputs_dz(alpha):
            """d (u, k) / dz: the torques at segment fraction alpha, then k (N/m) if optimized."""
            D = udz(alpha)
            if ks is None:
                return D
            dk = np.zeros((1, nz))
            dk[0, -1] = STIFFNESS_SCALE
            return np.vstack([D, dk])

        for k in range(m):
            a, b, c = k / m, (k + 0.5) / m, (k + 1) / m
            ua, ub, uc = u0 + a * (u1 - u0), u0 + b * (u1 - u0), u0 + c * (u1 - u0)
            if not jacobian:
                k1 = self.xdot(p, x, ua, ks)
                k2 = self.xdot(p, x + 0.5 * dt * k1, ub, ks)
                k3 = self.xdot(p, x + 0.5 * dt * k2, ub, ks)
                k4 = self.xdot(p, x + dt * k3, uc, ks)
                x = x + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
                points.append(x)
                continue
            Ua, Ub, Uc = inputs_dz(a), inputs_dz(b), inputs_dz(c)
            k1, A1, B1, f1, F1x, F1u = self._xdot_jac(p, x, ua, ks)
            if k > 0:  # forces at the interior point (the state after substep k - 1)
                inner_f.append(f1)
                inner_df.append(F1x @ DX + F1u @ Ua)
            dk1 = A1 @ DX + B1 @ Ua
            x2 = x + 0.5 * dt * k1
            D2 = DX + 0.5 * dt * dk1 + 0.5 * np.outer(k1, ddt)
            k2, A2, B2, *_ = self._xdot_jac(p, x2, ub, ks)
            dk2 = A2 @ D2 + B2 @ Ub
            x3 = x + 0.5 * dt * k2
            D3 = DX + 0.5 * dt * dk2 + 0.5 * np.outer(k2, ddt)
            k3, A3, B3, *_ = self._xdot_jac(p, x3, ub, ks)
            dk3 = A3 @ D3 + B3 @ Ub
            x4 = x + dt * k3
            D4 = DX + dt * dk3 + np.outer(k3, ddt)
            k4, A4, B4, *_ = self._xdot_jac(p, x4, uc, ks)
            dk4 = A4 @ D4 + B4 @ Uc
            ksum = k1 + 2 * k2 + 2 * k3 + k4
            x = x + dt / 6.0 * ksum
            DX = DX + dt / 6.0 * (dk1 + 2 * dk2 + 2 * dk3 + dk4) + np.outer(ksum, ddt) / 6.0
            points.append(x)
            dpoints.append(DX)
        inner = points[1:-1]
        vals = [-points[-1]]
        jacs = [-dpoints[-1]] if jacobian else []
        if spec.power:
            mi = self.motor_idx[p]
            for k, xk in enumerate(points):
                alpha = k / m
                uk = u0 + alpha * (u1 - u0)
                vals.append(xk[nv:][mi] * uk)
                if jacobian:
                    jacs.append(uk[:, None] * dpoints[k][nv + mi] + xk[nv:][mi][:, None] * udz(alpha))
        for k, xi in enumerate(inner):
            for r, j in enumerate(spec.knees):
                floor = bm.lower_limit[j] + (spec.knee_margin[r] if spec.knee_margin else 0.0)
                if j == spec.locking:
                    floor = max(floor, float(self.lock_floor((spec.segment + (k + 1) / m) / S)))
                vals.append([xi[j] - floor])
                if jacobian:
                    jacs.append(dpoints[k + 1][j][None])
        for k, xi in enumerate(inner):
            for j in spec.shins:
                vals.append([xi[j] - bm.lower_limit[j], bm.upper_limit[j] - xi[j]])
                if jacobian:
                    jacs.append(np.vstack([dpoints[k + 1][j], -dpoints[k + 1][j]]))
        for k, xi in enumerate(inner):
            for t in spec.toes_in:
                vals.append([self.toe_state(xi, t)[0][1]])
                if jacobian:
                    pin.computeJointJacobians(bm.model, self.data, xi[:nv])
                    Jz = pin.getFrameJacobian(bm.model, self.data, bm.toe_frame[t], _LWA)[2]
                    jacs.append((Jz @ dpoints[k + 1][:nv])[None])
        vmax = bm.velocity_limit
        for k, xi in enumerate(inner):  # motor rates within their limit (they would leak between nodes)
            for j in spec.rates:
                vals.append([vmax - xi[nv + j], vmax + xi[nv + j]])
                if jacobian:
                    jacs.append(np.vstack([-dpoints[k + 1][nv + j], dpoints[k + 1][nv + j]]))
        if spec.contacts:  # ground forces at the interior points: pushing, inside the cone
            mu = self.mu
            for k, xi in enumerate(inner):
                if jacobian:
                    f, df = inner_f[k], inner_df[k]
                else:
                    f = self.forces(p, xi, u0 + ((k + 1) / m) * (u1 - u0), ks)
                for c in range(len(spec.contacts)):
                    fx, fz = f[2 * c], f[2 * c + 1]
                    vals.append([fz, mu * fz - fx, mu * fz + fx])
                    if jacobian:
                        dfx, dfz = df[2 * c], df[2 * c + 1]
                        jacs.append(np.vstack([dfz, mu * dfz - dfx, mu * dfz + dfx]))
        out = np.concatenate([np.ravel(v) for v in vals])
        if not jacobian:
            return out
        return out, np.vstack(jacs)

    def forces(self, p: int, x: np.ndarray, u: np.ndarray, k: float | None = None) -> np.ndarray:
        """Constraint forces of phase p (N, N m) at x under u, the springs of stiffness k (N/m)."""
        nv = self.nv
        return forward_dynamics(self.bm, self.data, x[:nv], x[nv:], self.full_tau(p, u) + self.spring_tau(x[:nv], k),
                                self.phases[p].constraints).forces

    def toe_state(self, x: np.ndarray, toe: str) -> tuple[np.ndarray, np.ndarray]:
        """Toe (x, z) position (m) and velocity (m/s)."""
        bm, nv = self.bm, self.nv
        fid = bm.toe_frame[toe]
        pin.forwardKinematics(bm.model, self.data, x[:nv], x[nv:])
        pin.updateFramePlacement(bm.model, self.data, fid)
        pos = self.data.oMf[fid].translation[[0, 2]].copy()
        vel = pin.getFrameVelocity(bm.model, self.data, fid, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED).linear[[0, 2]]
        return pos, vel.copy()

    def event_velocity(self, p: int, x: np.ndarray) -> tuple[np.ndarray, object]:
        """v+ of the event that ends phase p (impact map or identity), without admissibility checks."""
        nv = self.nv
        ev = self.phases[p].end
        if ev.kind == "take_off":
            return x[nv:].copy(), None
        cset = self.bm.mechanism.impact_constraints(p)
        res = impact_map(self.bm, self.data, x[:nv], x[nv:], cset)
        return res.v_plus, res

    # ---- constraints -------------------------------------------------------------------------
    def _build_constraints(self) -> None:
        bm, S, nx, nv = self.bm, self.opts.segments, self.nx, self.nv
        blocks: list[_Block] = []
        cl: list[float] = []
        cu: list[float] = []
        self.row_names: list[str] = []

        def add(names, cols, fn, lo, hi, linear=None):
            r0 = len(cl)
            rows = np.arange(r0, r0 + len(names))
            blocks.append(_Block(rows, np.asarray(cols, dtype=int), fn, linear))
            cl.extend(np.broadcast_to(lo, len(names)).tolist())
            cu.extend(np.broadcast_to(hi, len(names)).tolist())
            self.row_names.extend(names)

        P = len(self.phases)
        for p, ph in enumerate(self.phases):
            X, U, it = self.X_idx[p], self.U_idx[p], self.T_idx[p]
            nm = len(self.motor_idx[p])
            instant = self.instant[p]
            # shooting defects x_{i+1} - RK4(x_i, u_i, u_{i+1}, T/S) = 0, the power rows
            # power - (s+ - s-) = 0 at the substep points (RK part + linear part)
            for i in range(S):
                cols = self._with_k(np.concatenate([X[i], U[i], U[i + 1], [it]]))

                # path constraints inside the segment, at the interior RK4 substep ends: free knees
                # above their limit, free springs inside their stroke, toes off the ground above it,
                # ground forces pushing and inside the friction cone (they would leak between nodes)
                knees = [bm.idx(j) for j in bm.joint_names if j.startswith("knee_") and j not in ph.locked]
                shins = [bm.idx(j) for j in bm.joint_names if j.startswith("shin_") and j not in ph.locked]
                # (a toe that has just left the ground is checked from the first interior point:
                # it must lift, z ~ t^3 after a take-off, not dip before the next node)
                toes_in = [t for t in bm.toe_frame if t not in ph.contacts]
                if instant:  # its interior points are its nodes, the previous phase's end state
                    knees, shins, toes_in = [], [], []
                n_inner = self.opts.substeps - 1
                inner_names = [f"inner[{ph.name},{i},{k}].{bm.joint_names[j]}" for k in range(n_inner) for j in knees]
                inner_names += [f"inner[{ph.name},{i},{k}].{bm.joint_names[j]}{s}" for k in range(n_inner)
                                for j in shins for s in ("_stop", "_stroke")]
                inner_names += [f"inner[{ph.name},{i},{k}].{t}_z" for k in range(n_inner) for t in toes_in]
                rates = () if instant else tuple(int(j) for j in bm.motor_indices if bm.joint_names[j] not in ph.locked)
                inner_names += [f"inner[{ph.name},{i},{k}].{bm.joint_names[j]}_rate{sg}" for k in range(n_inner)
                                for j in rates for sg in ("+", "-")]
                contacts = () if instant else ph.constraints.contacts
                inner_names += [f"inner[{ph.name},{i},{k}].{c}" for k in range(n_inner) for toe in contacts
                                for c in (f"fz.{toe}", f"cone+.{toe}", f"cone-.{toe}")]

                power = self.has_power
                locking = bm.idx(ph.end.target) if ph.end.kind == "knee_lock" else -1
                margins = tuple(self.knee_margin(p, bm.joint_names[j]) for j in knees)
                spec = _SegmentSpec(knees, shins, toes_in, contacts, power, i, locking, rates, margins)

                def rk(zz, p=p, spec=spec):
                    return self.segment_rows(p, zz, spec)

                def rk_jac(zz, p=p, spec=spec):
                    return self.segment_rows(p, zz, spec, jacobian=True)[1]

                names = [f"defect[{ph.name},{i}].{k}" for k in range(nx)]
                if power:
                    names += [f"power[{ph.name},{i},{k}].{bm.joint_names[mo]}" for k in range(self.opts.substeps + 1)
                              for mo in self.motor_idx[p]]
                npow = len(names) - nx
                def inner_s(nme, i=i):  # phase fraction of an interior point's row name
                    return (i + (int(nme.split(",")[2].split("]")[0]) + 1) / self.opts.substeps) / S

                lo_inner = np.array([float(self.clearance_floor(ph, inner_s(nme))) if nme.endswith("_z")
                                     else float(self.spring_floor(p, nme.split("].")[1][:-len("_stop")], inner_s(nme)))
                                     if nme.endswith("_stop") else 0.0 for nme in inner_names])
                lo_rk = np.concatenate([np.zeros(nx + npow), lo_inner])
                hi_rk = np.concatenate([np.zeros(nx + npow), np.full(len(inner_names), np.inf)])
                add(names + inner_names, cols, rk, lo_rk, hi_rk)
                if self.opts.analytic_jacobian:
                    blocks[-1].jac = rk_jac
                rows = blocks[-1].rows
                blocks.append(_Block(rows[:nx], X[i + 1], lambda zz: zz, np.eye(nx)))
                if power:
                    # power - (s+ - s-) = 0; slacks ordered [point, motor, (+, -)]
                    pairs = self.P_idx[p][i].reshape(npow, 2)
                    for r, pair in zip(rows[nx: nx + npow], pairs):
                        blocks.append(_Block(np.array([r]), pair, None, _SLACK_ROW))
            # path constraints at nodes (none for an instant: its nodes are the previous end state)
            cs = ph.constraints
            for i in range(0 if instant else S + 1):
                last = i == S
                cols = np.concatenate([X[i], U[i]])
                if cs.contacts:  # the ground forces depend on the springs
                    cols = self._with_k(cols)
                names = []
                for toe in cs.contacts:
                    if not (last and ph.end.kind == "take_off" and ph.end.target == toe):
                        names.append(f"fz[{ph.name},{i}].{toe}")
                    names += [f"cone+[{ph.name},{i}].{toe}", f"cone-[{ph.name},{i}].{toe}"]
                # A toe that has just left the ground sits at z = 0 at node 0 by the constraints
                # (it was in contact); its height bound there would be degenerate, so it starts at i = 1.
                prev_contacts = self.previous_contacts(p)
                free_toes = [t for t in bm.toe_frame if t not in cs.contacts
                             and not (ph.end.kind == "touch_down" and ph.end.target == t and last)
                             and not (i == 0 and t in prev_contacts)]
                names += [f"toe_z[{ph.name},{i}].{t}" for t in free_toes]
                approach = self.approach_node(ph, i)
                if approach:
                    names += [f"approach+[{ph.name},{i}].{ph.end.target}", f"approach-[{ph.name},{i}].{ph.end.target}"]

                def path(zz, p=p, ph=ph, last=last, free_toes=free_toes, nm=nm, approach=approach):
                    x, u = zz[:nx], zz[nx: nx + nm]
                    out = []
                    if ph.constraints.contacts:
                        f = self.forces(p, x, u, self._k_of(zz))
                        mu = self.mu
                        for k, toe in enumerate(ph.constraints.contacts):
                            fx, fz = f[2 * k], f[2 * k + 1]
                            if not (last and ph.end.kind == "take_off" and ph.end.target == toe):
                                out.append(fz)
                            out += [mu * fz - fx, mu * fz + fx]
                    for t in free_toes:
                        out.append(self.toe_state(x, t)[0][1])
                    if approach:  # -v_z >= steep |v_x|
                        vel, steep = self.toe_state(x, ph.end.target)[1], self.opts.touchdown_steepness
                        out += [-vel[1] - steep * vel[0], -vel[1] + steep * vel[0]]
                    return np.asarray(out)

                lo_path = np.array([float(self.clearance_floor(ph, i / S)) if nme.startswith("toe_z[") else 0.0
                                    for nme in names])
                add(names, cols, path, lo_path, np.inf)
                if approach and self.opts.approach_impulse:
                    td_set, toe = bm.mechanism.impact_constraints(p), ph.end.target

                    def approach_impulse(xx, td_set=td_set, toe=toe):
                        lx, lz = impact_map(bm, self.data, xx[:nv], xx[nv:], td_set).toe_impulse(toe)
                        return np.array([self.mu * lz - lx, self.mu * lz + lx])

                    add([f"approach_impulse+[{ph.name},{i}].{toe}", f"approach_impulse-[{ph.name},{i}].{toe}"],
                        X[i], approach_impulse, 0.0, np.inf)
                if self.opts.push_ready is not None and len(cs.contacts) == 1:
                    toe = cs.contacts[0]
                    mu_p = bm.friction * (1.0 - self.opts.push_ready)

                    def push_rows(qq, cs=cs, toe=toe, mu_p=mu_p):
                        r = push_response(bm, self.data, qq, cs, toe)
                        ax, az = r.held
                        return np.array([mu_p * az - ax, mu_p * az + ax, -r.free_vz])

                    add([f"push_cone+[{ph.name},{i}].{toe}", f"push_cone-[{ph.name},{i}].{toe}",
                         f"push_lift[{ph.name},{i}].{toe}"], X[i][:nv], push_rows, 0.0, np.inf)
            # a knee released at the phase start (locked before, free now, at its limit with zero
            # rate) must accelerate into flexion, or it would lock again at once
            q_prev = self.previous(p)
            before = (self.phases[q_prev].locked + (bm.mechanism.impact_constraints(q_prev).locked)) if q_prev >= 0 else \
                tuple(_swap(j) for j in self.phases[-1].locked + bm.mechanism.impact_constraints(len(self.phases) - 1).locked)
            released = [] if instant else [j for j in dict.fromkeys(before) if j not in ph.locked and j.startswith("knee_")]
            if released:
                idxs = [bm.idx(j) for j in released]

                def release(zz, p=p, idxs=idxs, nm=nm):
                    x, u = zz[:nx], zz[nx: nx + nm]
                    qdd = self.xdot(p, x, u, self._k_of(zz))[nv:]
                    return qdd[idxs]

                add([f"release[{ph.name}].{j}" for j in released], self._with_k(np.concatenate([X[0], U[0]])), release,
                    self.opts.release_acceleration, np.inf)
            # event at the end of the phase
            xe = X[S]
            ev = ph.end
            if ev.kind == "touch_down":
                steep = float(self.opts.touchdown_steepness)

                def g_td(zz, t=ev.target, steep=steep):
                    pos, vel = self.toe_state(zz, t)
                    rows = [pos[1], -vel[1]]
                    if steep > 0.0:  # -v_z >= steep |v_x|
                        rows += [-vel[1] - steep * vel[0], -vel[1] + steep * vel[0]]
                    return np.array(rows)

                names = [f"event[{ph.name}].toe_z", f"event[{ph.name}].toe_vz_down"]
                if steep > 0.0:
                    names += [f"event[{ph.name}].toe_approach+", f"event[{ph.name}].toe_approach-"]
                add(names, xe, g_td, [0.0] * len(names), [0.0] + [np.inf] * (len(names) - 1))
            elif ev.kind == "take_off":
                k = ph.constraints.contacts.index(ev.target)

                def g_to(zz, p=p, k=k, nm=nm):
                    return np.array([self.forces(p, zz[:nx], zz[nx: nx + nm], self._k_of(zz))[2 * k + 1]])

                add([f"event[{ph.name}].fz"], self._with_k(np.concatenate([xe, U[S]])), g_to, 0.0, 0.0)
            else:
                j = bm.idx(ev.target)

                def g_lock(zz, j=j):
                    return np.array([zz[j], -zz[nv + j]])

                add([f"event[{ph.name}].{ev.target}", f"event[{ph.name}].{ev.target}_rate"], xe, g_lock,
                    [0.0, 0.0], [0.0, np.inf])
            # impact admissibility
            if ev.kind != "take_off":
                cset = bm.mechanism.impact_constraints(p)
                released = [c for c in ph.contacts if c not in cset.contacts]
                names = []
                # every toe held through the impact is pushed, not pulled (at a touch-down and at a
                # knee or spring stop strike alike: a springy shin that reaches its stop extending,
                # its toe on the ground, would need the ground to pull its lower shin down)
                held = cset.contacts
                for toe in held:
                    names.append(f"impulse_z[{ph.name}].{toe}")
                    if ev.kind == "touch_down" and toe == ev.target:
                        names += [f"impulse_cone+[{ph.name}].{toe}", f"impulse_cone-[{ph.name}].{toe}"]
                names += [f"released_vz[{ph.name}].{t}" for t in released]
                # (a strike's lock impulse needs no row: with the held rows still, J v- is the
                # strike rate alone, so the impulse is -[(J M^-1 J^T)^-1]_jj x rate >= 0 by the
                # event's rate row; a second row would vanish with it, a degenerate pair)

                def adm(zz, p=p, ev=ev, held=held, released=released):
                    v_plus, res = self.event_velocity(p, zz)
                    out = []
                    for toe in held:
                        lx, lz = res.toe_impulse(toe)
                        out.append(lz)
                        if ev.kind == "touch_down" and toe == ev.target:
                            out += [self.mu * lz - lx, self.mu * lz + lx]
                    for t in released:
                        out.append(self.toe_state(np.concatenate([zz[:nv], v_plus]), t)[1][1])
                    return np.asarray(out)

                lo_adm = np.zeros(len(names))
                # the margin of a touch-down's held toes; a strike's held toes: >= -strike_pull_tol
                held_rows = [k for k, nme in enumerate(names) if nme.startswith("impulse_z")]
                lo_adm[held_rows] = self.impulse_margin if ev.kind == "touch_down" else -self.opts.strike_pull_tol
                add(names, xe, adm, lo_adm, np.inf)
            # the next phase starts from the event map of this end state
            if p + 1 < P:
                x_next = self.X_idx[p + 1][0]

                def emap(zz, p=p):
                    v_plus, _ = self.event_velocity(p, zz)
                    return -np.concatenate([zz[:nv], v_plus])

                names = [f"map[{ph.name}].{k}" for k in range(nx)]
                add(names, xe, emap, 0.0, 0.0)
                blocks.append(_Block(blocks[-1].rows, x_next, lambda zz: zz, np.eye(nx)))
        # The start state's stance toe sits at x = 0. Its height, its velocity and the locked
        # joints follow from periodicity (they are the end state's new support, held by the
        # dynamics since its event), so imposing them again would make the equalities redundant.
        ph0 = self.phases[0]
        x0 = self.X_idx[0][0]
        toe0 = ph0.contacts[0]

        def start(zz, toe0=toe0):
            return np.array([self.toe_state(zz, toe0)[0][0]])

        add([f"start.{toe0}.x"], x0, start, 0.0, 0.0)
        # periodicity: relabel(map(x_end)) - x_start = 0 (base_x excluded: it defines the stride)
        xe = self.X_idx[P - 1][S]
        keep = [k for k in range(nx) if k != bm.idx("base_x")]
        names = [f"periodic.{k}" for k in keep]

        def periodic(zz):
            xend, xst = zz[:nx], zz[nx:]
            v_plus, _ = self.event_velocity(P - 1, xend)
            q1, v1 = bm.swap_state(xend[:nv], v_plus)
            return (np.concatenate([q1, v1]) - xst)[keep]

        add(names, np.concatenate([xe, x0]), periodic, 0.0, 0.0)
        # average speed: stride - speed * sum(T) = 0
        ib = bm.idx("base_x")
        cols = np.concatenate([[self.X_idx[P - 1][S][ib], self.X_idx[0][0][ib]], self.T_idx])
        lin = np.concatenate([[1.0, -1.0], -self.opts.speed * np.ones(P)])[None, :]
        add(["speed"], cols, lambda zz, lin=lin: lin @ zz, 0.0, 0.0, linear=lin)
        self.blocks = blocks
        self.cl, self.cu = np.asarray(cl), np.asarray(cu)
        self.m = len(cl)
        rows, cols = [], []
        for b in blocks:
            rr, cc = np.meshgrid(b.rows, b.cols, indexing="ij")
            rows.append(rr.ravel())
            cols.append(cc.ravel())
        self._jrows = np.concatenate(rows)
        self._jcols = np.concatenate(cols)

    # ---- IPOPT callbacks -----------------------------------------------------------------------
    def _stride(self, z: np.ndarray) -> float:
        ib = self.bm.idx("base_x")
        return float(z[self.X_idx[-1][-1][ib]] - z[self.X_idx[0][0][ib]])

    def _trapezoid(self) -> np.ndarray:
        """Weights of the power points of one segment, in units of the segment duration h."""
        m = self.opts.substeps
        w = np.full(m + 1, 1.0 / m)
        w[0] = w[-1] = 0.5 / m
        return w

    def work(self, z: np.ndarray) -> float:
        """Motor work (J), Eq. 11: the trapezoid of sum_m (s+ + s-) over the power points (of |power|
        computed from the segments when the NLP has no slacks)."""
        w, S = self._trapezoid(), self.opts.segments
        if not self.has_power:  # no slacks: the same trapezoid of |power| from the segments' points
            total = 0.0
            k = self.stiffness(z) if self.k_idx is not None else None
            for p in range(len(self.phases)):
                T, X, U = self.unpack(z)[p]
                for i in range(S):
                    inner: list = []
                    xe = self.rk4_segment(p, X[i], U[i], U[i + 1], T / S, inner=inner, k=k)
                    total += T / S * float(w @ np.abs(self.point_powers(p, [X[i], *inner, xe], U[i], U[i + 1])).sum(1))
            return total
        return float(sum(z[self.T_idx[p]] / S * np.einsum("k,ikmj->", w, z[self.P_idx[p]])
                         for p in range(len(self.phases))))

    def with_slacks(self, z: np.ndarray, source: "GaitNLP | None" = None, floor: float = 1e-4) -> np.ndarray:
        """A full variable vector of this NLP whose power slacks are the powers' parts at z.

        Each slack is its part plus ``floor`` (W), so the point is strictly inside the slack
        bounds (an interior-point start) and the power rows hold exactly.

        ``source`` is the NLP z belongs to if it is another one (other substeps or objective):
        its durations, states and torques are copied (same phases and segments required), and its
        stiffness (the model's when it has no stiffness variable) goes to this NLP's stiffness
        variable, clipped to its bounds."""
        src = source or self
        if src.opts.segments != self.opts.segments or [p.name for p in src.phases] != [p.name for p in self.phases]:
            raise ValueError("with_slacks: the source NLP has other phases or segments")
        out = np.zeros(self.n)
        for p in range(len(self.phases)):
            out[self.T_idx[p]] = z[src.T_idx[p]]
            out[self.X_idx[p]] = z[src.X_idx[p]]
            out[self.U_idx[p]] = z[src.U_idx[p]]
        k = None
        if self.k_idx is not None:
            out[self.k_idx] = self.stiffness_variable(src.stiffness(z))
            k = self.stiffness(out)
        if not self.has_power:
            return out
        S = self.opts.segments
        for p in range(len(self.phases)):
            T, X, U = out[self.T_idx[p]], out[self.X_idx[p]], out[self.U_idx[p]]
            for i in range(S):
                inner: list = []
                xe = self.rk4_segment(p, X[i], U[i], U[i + 1], T / S, inner=inner, k=k)
                pw = self.point_powers(p, [X[i], *inner, xe], U[i], U[i + 1])
                out[self.P_idx[p][i][..., 0]] = np.maximum(pw, 0.0) + floor
                out[self.P_idx[p][i][..., 1]] = np.maximum(-pw, 0.0) + floor
        return out

    def torque_effort(self, z: np.ndarray) -> float:
        """Trapezoid of sum(u^2) over the nodes (N^2 m^2 s)."""
        S = self.opts.segments
        w = np.ones(S + 1)
        w[0] = w[-1] = 0.5
        return float(sum(z[self.T_idx[p]] / S * (w @ (z[self.U_idx[p]] ** 2).sum(axis=1))
                         for p in range(len(self.phases))))

    def cot_on_nodes(self, z: np.ndarray) -> float:
        """The objective's COT: work / (m g stride), work from the power slacks (Eq. 12)."""
        bm = self.bm
        return self.work(z) / (bm.total_mass * bm.gravity * max(self._stride(z), 1e-3))

    def set_anchor(self, z: np.ndarray, weight: float = 1.0) -> None:
        """Add weight / 2 * |(T, X, U) - their values in z|^2 to the objective (a projection).

        The refine stage uses it: the gait of the coarse integrator, projected onto the
        constraints of the fine one, instead of a second search for the optimum. An optimized
        stiffness is part of the gait: it is anchored too."""
        idx = np.concatenate([np.concatenate([[self.T_idx[p]], self.X_idx[p].ravel(), self.U_idx[p].ravel()])
                              for p in range(len(self.phases))])
        if self.k_idx is not None:
            idx = np.append(idx, self.k_idx)
        self.anchor = (idx, np.asarray(z, dtype=float)[idx].copy(), float(weight))

    def objective(self, z: np.ndarray) -> float:
        o = self.opts
        val = o.cot_weight * self.cot_on_nodes(z) if self.has_power else 0.0
        if self.anchor is not None:
            idx, ref, w = self.anchor
            val += 0.5 * w * float(np.sum((z[idx] - ref) ** 2))
        return val + (o.torque_weight * self.torque_effort(z) if o.torque_weight else 0.0)

    def gradient(self, z: np.ndarray) -> np.ndarray:
        o = self.opts
        g = o.cot_weight * self._cot_gradient(z) if self.has_power else np.zeros(self.n)
        if self.anchor is not None:
            idx, ref, w = self.anchor
            g[idx] += w * (z[idx] - ref)
        if o.torque_weight:
            S = o.segments
            w = np.ones(S + 1)
            w[0] = w[-1] = 0.5
            for p in range(len(self.phases)):
                U = z[self.U_idx[p]]
                g[self.U_idx[p]] += o.torque_weight * 2.0 * z[self.T_idx[p]] / S * w[:, None] * U
                g[self.T_idx[p]] += o.torque_weight * float(w @ (U**2).sum(axis=1)) / S
        return g

    def _cot_gradient(self, z: np.ndarray) -> np.ndarray:
        bm = self.bm
        mg = bm.total_mass * bm.gravity
        stride = max(self._stride(z), 1e-3)
        w, S = self._trapezoid(), self.opts.segments
        g = np.zeros(self.n)
        for p in range(len(self.phases)):
            P = self.P_idx[p]
            g[P] = (z[self.T_idx[p]] / S / (mg * stride)) * w[None, :, None, None]
            g[self.T_idx[p]] = float(np.einsum("k,ikmj->", w, z[P])) / S / (mg * stride)
        if self._stride(z) > 1e-3:
            ib = bm.idx("base_x")
            d = -self.work(z) / (mg * stride**2)
            g[self.X_idx[-1][-1][ib]] += d
            g[self.X_idx[0][0][ib]] -= d
        return g

    def constraints(self, z: np.ndarray) -> np.ndarray:
        c = np.zeros(self.m)
        for b in self.blocks:
            c[b.rows] += b.fn(z[b.cols]) if b.linear is None else b.linear @ z[b.cols]
        return c

    def jacobianstructure(self):
        return self._jrows, self._jcols

    def jacobian(self, z: np.ndarray) -> np.ndarray:
        vals = []
        for b in self.blocks:
            if b.linear is not None:
                vals.append(np.asarray(b.linear).ravel())
                continue
            if b.jac is not None:
                vals.append(b.jac(z[b.cols].astype(float)).ravel())
                continue
            zz = z[b.cols].astype(float)
            J = np.empty((len(b.rows), len(b.cols)))
            for k in range(len(b.cols)):
                step = _FD_EPS * max(1.0, abs(zz[k]))
                zp, zm = zz.copy(), zz.copy()
                zp[k] += step
                zm[k] -= step
                J[:, k] = (b.fn(zp) - b.fn(zm)) / (2.0 * step)
            vals.append(J.ravel())
        return np.concatenate(vals)

    def violation(self, z: np.ndarray) -> float:
        """Largest constraint violation (mixed units) and bound violation."""
        return largest_violation(self, z)

    def worst_rows(self, z: np.ndarray, k: int = 5) -> list[tuple[str, float]]:
        return worst_rows(self, z, k)


def _row_violations(nlp, z: np.ndarray) -> np.ndarray:
    c = nlp.constraints(z)
    return np.maximum(nlp.cl - c, 0.0) + np.maximum(c - nlp.cu, 0.0)


def largest_violation(nlp, z: np.ndarray) -> float:
    """Largest constraint violation (mixed units) and bound violation of any NLP with the
    callbacks' interface (``constraints``, ``cl``, ``cu``, ``lower``, ``upper``)."""
    vb = np.maximum(nlp.lower - z, 0.0) + np.maximum(z - nlp.upper, 0.0)
    return float(max(_row_violations(nlp, z).max(initial=0.0), vb.max(initial=0.0)))


def worst_rows(nlp, z: np.ndarray, k: int = 5) -> list[tuple[str, float]]:
    """The k most violated rows of such an NLP, as (row name, violation)."""
    v = _row_violations(nlp, z)
    return [(nlp.row_names[i], float(v[i])) for i in np.argsort(-v)[:k] if v[i] > 0]

