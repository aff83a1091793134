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
constrained dynamics' response to the generalized force -(q - rest) on the spring joints); the small
blocks of events, impact maps, periodicity and
node path rows by central differences. The Hessian is IPOPT's limited-memory approximation.

Where the pieces live: the options in :mod:`.options`, the phase bookkeeping and the path rows'
floors in :mod:`.schedule`, the dynamics and RK4 segments in :mod:`.shooting`, and each family of
constraint rows in :mod:`.rows` (a small class per family that appends named row blocks, see
:mod:`.rows.base`). This module lays out the variables and their bounds, assembles the rows and
holds the objective and the IPOPT callbacks. Every friction cone expression goes through
:class:`biped.dynamics.contact.FrictionCone`: ``nlp.cone`` (the robot's mu held with
``friction_margin``) and ``nlp.push_cone`` (held with ``push_ready``).
"""

from __future__ import annotations

import numpy as np

from biped.control.optimize.options import STIFFNESS_SCALE, TranscriptionOptions, check_stiffness_bounds
from biped.control.optimize.rows import (
    END_FAMILIES,
    NODE_FAMILIES,
    PHASE_FAMILIES,
    STEP_FAMILIES,
    Block,
    RowAssembler,
    RowBlock,
    SegmentSpec,
    segment_rows,
)
from biped.control.optimize.schedule import ScheduleMixin
from biped.control.optimize.shooting import ShootingMixin
from biped.dynamics.contact import FrictionCone
from biped.dynamics.model import BipedModel
from biped.robots.mechanisms import Phase
from biped.robots.mechanisms import swap_name as _swap

_FD_EPS = 1e-6  # central differences of the small blocks without an analytic Jacobian
_Block, _SegmentSpec = Block, SegmentSpec  # the former private names

# the public import path of the NLP and its options (they live in .options, re-exported here)
__all__ = ["GaitNLP", "TranscriptionOptions", "largest_violation", "worst_rows", "check_stiffness_bounds",
           "STIFFNESS_SCALE", "RowBlock"]


class GaitNLP(ScheduleMixin, ShootingMixin):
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
        # the cone the NLP holds forces and impulses in: mu (1 - friction_margin); the push rows'
        self.cone = FrictionCone(bm.friction, self.opts.friction_margin)
        self.push_cone = None if self.opts.push_ready is None else FrictionCone(bm.friction, self.opts.push_ready)
        m = self.opts.impulse_floor
        self.impulse_floor = (0.0 if bm.springs else 1e-2) if m is None else float(m)  # N s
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

    def unpack(self, z: np.ndarray):
        """Per phase: (T, X (S+1, nx), U (S+1, nm))."""
        return [(float(z[self.T_idx[p]]), z[self.X_idx[p]], z[self.U_idx[p]]) for p in range(len(self.phases))]

    @property
    def mu(self) -> float:
        """The friction coefficient the NLP holds: mu (1 - friction_margin) (``self.cone.held``)."""
        return self.cone.held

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


    def segment_rows(self, p: int, zz: np.ndarray, spec: SegmentSpec, jacobian: bool = False):
        """One shooting segment's rows (see :func:`biped.control.optimize.rows.segments.segment_rows`)."""
        return segment_rows(self, p, zz, spec, jacobian)

    # ---- constraints -------------------------------------------------------------------------
    def _build_constraints(self) -> None:
        """Assemble the row families (:mod:`.rows`) in their order: per phase its segments' rows,
        its node rows node by node, its release, event, impact and event-map rows; then the
        step's start, periodicity and speed rows."""
        asm = RowAssembler()
        self.families = {}
        phase_f = [f(self) for f in PHASE_FAMILIES]
        node_f = [f(self) for f in NODE_FAMILIES]
        end_f = [f(self) for f in END_FAMILIES]
        step_f = [f(self) for f in STEP_FAMILIES]
        for fam in (*phase_f, *node_f, *end_f, *step_f):
            self.families[fam.family] = fam
        S = self.opts.segments
        for p in range(len(self.phases)):
            for fam in phase_f:
                fam.build(asm, p)
            # path constraints at nodes (none for an instant: its nodes are the previous end state)
            for i in range(0 if self.instant[p] else S + 1):
                for fam in node_f:
                    fam.build(asm, p, i)
            for fam in end_f:
                fam.build(asm, p)
        for fam in step_f:
            fam.build(asm)
        self.row_names: list[str] = asm.row_names
        self.row_blocks: list[RowBlock] = asm.row_blocks
        self.blocks = asm.blocks
        self.cl, self.cu = np.asarray(asm.cl), np.asarray(asm.cu)
        self.m = len(asm.cl)
        rows, cols = [], []
        for b in self.blocks:
            rr, cc = np.meshgrid(b.rows, b.cols, indexing="ij")
            rows.append(rr.ravel())
            cols.append(cc.ravel())
        self._jrows = np.concatenate(rows)
        self._jcols = np.concatenate(cols)

    def blocks_named(self, family: str, phase: str | None = None, node: int | None = None) -> list[RowBlock]:
        """The row blocks of ``family`` (e.g. "defect", "path", "event", "impact", "map",
        "periodic", "speed"; see :mod:`.rows`), optionally of one phase (by name) and node."""
        return [rb for rb in self.row_blocks if rb.family == family and (phase is None or rb.phase == phase)
                and (node is None or rb.node == node)]

    def rows_of(self, family: str, phase: str | None = None, node: int | None = None) -> np.ndarray:
        """Constraint-vector indices of the rows of ``family`` (see :meth:`blocks_named`)."""
        found = [rb.rows for rb in self.blocks_named(family, phase, node)]
        return np.concatenate(found) if found else np.zeros(0, dtype=int)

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

