"""The touch-down section of a gait and its closed-loop return map (plant + whole-body controller).

**The section.** Every schedule has exactly one touch-down: the swing toe lands and its plastic
impact starts phase ``k`` of the schedule (:func:`section_phase`; kneed and springy_shin's double
support, semi_telescopic's double support, semi_compass's next step). The section is the set of
post-impact states of that touch-down, in the canonical names of the step (stance = left, the
relabelling at the step's end is the simulators' own), with ``base_x`` removed (the map is
invariant to a horizontal shift). It is the *entry* set of mode ``k``, not a hypersurface
inside a flow: the impact map projects the pre-impact velocity onto the contact's null space and
the held toe is on the ground, so the section is a manifold of dimension

    d = (n - 1 - c_z) + (n - c),   c_z = toes held + locks, c = rows of the mode's constraints,

(n joints; positions: toe heights and locks fixed, base_x dropped; velocities: J v = 0). Every
state in it is a mode's start state, so there is no phase (flow) direction in it to remove: the
dimension drop of the impact (the guard surface, 2 n - 1 - ..., maps onto this smaller set) takes
the place of the usual "minus the section's constraint and the flow direction". The reduced
coordinates are a chart at the gait's section state (q*, v*): x = (Bq^T (q - q*), Bv^T v - Bv^T v*),
Bq an orthonormal basis of the tangent of {toe heights = 0, locks = stop, base_x = 0} at q*,
Bv one of the null space of the mode's constraint Jacobian at q* (:class:`Section`). A state is
lifted from x by a Newton projection of q onto the constraints and a projection of v onto J v = 0.

**The closed-loop map** :func:`closed_loop_step`: a :class:`~biped.dynamics.plant.Plant` and a
:class:`~biped.control.track.wbc.WholeBodyController` built as :func:`biped.control.track.loop.run_tracking`
builds them, started at a section state with the controller's phase tracker in phase ``k`` at the
plant's clock, then ticked (measure -> compute -> after_tick -> advance 1 ms) until the plant
enters phase ``k`` of the next step: its post-impact state there, captured at the event instant,
is the map's value. The controller's ticks are re-aligned with the touch-down at the start (the
1 kHz grid's phase is not a state of the map: a 1 ms jitter in a 0.4 s step).

:func:`fd_jacobian` is the central finite-difference Jacobian of any such map in its reduced
coordinates; :mod:`biped.experiments.stability` uses it with this map and the open-loop replay's.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from biped.control.formats.gait import Gait, model_for_gait, tracking_gains
from biped.control.track.reference import GaitReference
from biped.control.track.wbc import WBCGains, WholeBodyController, parse_gains
from biped.dynamics.constraints import constraint_jacobian
from biped.dynamics.model import BipedModel, load_model
from biped.dynamics.plant import Plant, PlantOptions, plant_model
from biped.robots.mechanisms import ConstraintSet, swap_name
from biped.robots.params import RobotParams, load_params


class StepFailed(RuntimeError):
    """A return-map step did not reach the next section (a fall, a failure flag, a missed section)."""


def section_phase(bm: BipedModel) -> int:
    """The index of the phase the schedule's touch-down starts (the section's mode)."""
    phases = bm.mechanism.phases
    ends = [i for i, ph in enumerate(phases) if ph.end.kind == "touch_down"]
    if len(ends) != 1:
        raise ValueError(f"{bm.name}: the schedule has {len(ends)} touch-downs, the section needs one")
    return (ends[0] + 1) % len(phases)


def _null_basis(A: np.ndarray, n: int, tol: float = 1e-10) -> np.ndarray:
    """Orthonormal basis (n x d) of the null space of A (rows x n)."""
    if A.shape[0] == 0:
        return np.eye(n)
    _, s, vt = np.linalg.svd(A)
    rank = int(np.sum(s > tol * max(1.0, s[0])))
    return vt[rank:].T.copy()


@dataclass
class Section:
    """The touch-down section's chart at the gait's section state (canonical names)."""

    bm: BipedModel
    k: int  # the phase the touch-down starts
    cset: ConstraintSet  # position constraints on the section: held toes on the ground, joints at their locks
    vset: ConstraintSet  # velocity constraints: the touch-down impact's set (J v = 0)
    q_star: np.ndarray
    v_star: np.ndarray
    t_star: float  # s, the file's time of the section sample
    Bq: np.ndarray  # (n, dq) positions' tangent basis (base_x rows zero)
    Bv: np.ndarray  # (n, dv) velocities' basis (null space of J)

    @property
    def dim(self) -> int:
        return self.Bq.shape[1] + self.Bv.shape[1]

    @property
    def labels(self) -> list[str]:
        return [f"q{i}" for i in range(self.Bq.shape[1])] + [f"v{i}" for i in range(self.Bv.shape[1])]

    def coords(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """Reduced coordinates of a canonical section state (base_x ignored)."""
        dq = q - self.q_star
        dq[self.bm.idx("base_x")] = 0.0
        return np.concatenate([self.Bq.T @ dq, self.Bv.T @ (v - self.v_star)])

    def _pos_rows(self, data, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Residual (toe heights, locks - q*) and its Jacobian at q."""
        bm = self.bm
        pin.computeJointJacobians(bm.model, data, q)
        pin.updateFramePlacements(bm.model, data)
        res, rows = [], []
        for toe in self.cset.contacts:
            res.append(float(data.oMf[bm.toe_frame[toe]].translation[2]))
            frame = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
            rows.append(pin.getFrameJacobian(bm.model, data, bm.toe_frame[toe], frame)[2])
        for j in self.cset.locked:
            i = bm.idx(j)
            res.append(float(q[i] - self.q_star[i]))
            e = np.zeros(bm.nv)
            e[i] = 1.0
            rows.append(e)
        return np.array(res), np.array(rows).reshape(len(res), bm.nv)

    def state(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The section state of reduced coordinates x (canonical, base_x of q*): q* + Bq x_q and
        v* + Bv x_v projected back onto the constraints, to the residual the gait's own sample has
        there (~1e-7: so ``state(0)`` is the file's sample itself)."""
        bm = self.bm
        data = bm.create_data()
        dq_n = self.Bq.shape[1]
        r_star, _ = self._pos_rows(data, self.q_star)
        pin.computeJointJacobians(bm.model, data, self.q_star)
        pin.updateFramePlacements(bm.model, data)
        jv_star = constraint_jacobian(bm, data, self.vset) @ self.v_star
        q = self.q_star + self.Bq @ x[:dq_n]
        ix = bm.idx("base_x")
        free = [i for i in range(bm.nv) if i != ix]
        for _ in range(20):  # Newton on the position constraints, base_x kept
            r, A = self._pos_rows(data, q)
            r = r - r_star
            if len(r) == 0 or np.max(np.abs(r)) < 1e-15:
                break
            q[free] -= np.linalg.lstsq(A[:, free], r, rcond=None)[0]
        v = self.v_star + self.Bv @ x[dq_n:]
        pin.computeJointJacobians(bm.model, data, q)
        pin.updateFramePlacements(bm.model, data)
        J = constraint_jacobian(bm, data, self.vset)
        if J.shape[0]:
            v = v - np.linalg.lstsq(J, J @ v - jv_star, rcond=None)[0]  # the nearest v with J v = J* v*
        return q, v


def make_section(bm: BipedModel, gait: Gait) -> Section:
    """The section of ``gait`` (its first sample of the touch-down's phase) and its chart.

    Velocities: the touch-down's impact constraints hold after it (J_impact v+ = 0: the new toe
    and the joints the impact locks, e.g. semi_compass's two knees). Positions: the held toes on
    the ground, the joints locked before the impact or by it at their values (a lock or stop
    that held in the swing is still at its stop an instant later; a springy shin released by
    the impact starts from it), base_x dropped. Names: the step's canonical ones after the
    relabelling when the touch-down ends the step (``k == 0``)."""
    k = section_phase(bm)
    mech = bm.mechanism
    p_td = (k - 1) % len(mech.phases)
    imp = mech.impact_constraints(p_td)
    locks = set(mech.phases[p_td].locked) | set(imp.locked)
    if k == 0:  # the step ended at the touch-down: the legs are relabelled
        imp = ConstraintSet(tuple(swap_name(c) for c in imp.contacts), tuple(swap_name(j) for j in imp.locked))
        locks = {swap_name(j) for j in locks}
    ph = gait.phases[k]
    q, v = ph.q[0].copy(), ph.v[0].copy()
    pos = ConstraintSet(imp.contacts, tuple(sorted(locks)))
    data = bm.create_data()
    sec = Section(bm, k, pos, imp, q, v, float(ph.t[0]), np.zeros((bm.nv, 0)), np.zeros((bm.nv, 0)))
    _, A = sec._pos_rows(data, q)
    e = np.zeros((1, bm.nv))
    e[0, bm.idx("base_x")] = 1.0
    sec.Bq = _null_basis(np.vstack([A, e]), bm.nv)
    pin.computeJointJacobians(bm.model, data, q)
    pin.updateFramePlacements(bm.model, data)
    sec.Bv = _null_basis(constraint_jacobian(bm, data, imp), bm.nv)
    return sec


class SectionPlant(Plant):
    """A plant that keeps its state at the first entry into phase ``section`` of step ``step``."""

    def __init__(self, *args, section: int, step: int = 1, **kwargs):
        self._target = (step, section)
        self.section_state: tuple[float, np.ndarray, np.ndarray, int, tuple] | None = None
        super().__init__(*args, **kwargs)

    def _set_mode(self) -> None:
        super()._set_mode()
        if self.section_state is None and (self.core.step, self.core.k) >= self._target:
            q, v = self.canonical_state()
            self.section_state = (self.t, q, v, self.core.k, tuple(self.core.airborne))


def params_for_gait(gait: Gait, params: RobotParams | None = None) -> RobotParams:
    """The robot the gait was optimized for (its springs' stiffness), as :func:`run_tracking` uses."""
    params = params if params is not None else load_params()
    if not gait.springs:
        return params
    return model_for_gait(load_model(gait.mechanism, params), gait).params


@dataclass
class ClosedLoop:
    """What a closed-loop step needs: the controller's model, reference and gains, the plant's model."""

    gait: Gait
    bm: BipedModel  # the controller's (nominal) model
    plant_bm: BipedModel
    ref: GaitReference
    gains: WBCGains
    section: Section
    control_dt: float = 1e-3
    plant_dt: float = 1e-4

    @classmethod
    def build(cls, gait: Gait, params: RobotParams | None = None, gains: WBCGains | None = None,
              mass_scale: float = 1.0) -> "ClosedLoop":
        params = params_for_gait(gait, params)
        bm = load_model(gait.mechanism, params)
        gains = gains if gains is not None else parse_gains([], tracking_gains(gait))
        if gains.mass_rate:
            raise ValueError("the return map is of the controller without the mass estimate (mass_rate = 0)")
        return cls(gait, bm, plant_model(gait.mechanism, params, mass_scale), GaitReference(bm, gait), gains,
                   make_section(bm, gait))


def touch_down_ratio(events) -> float | None:
    """|L_x| / L_z of the new toe's impulse at the last touch-down among ``events`` (None: none)."""
    for e in reversed(events):
        if e.kind == "touch_down":
            imp = dict(zip(e.rows, e.impulse))
            lz = imp.get(f"{e.target}.z", 0.0)
            return abs(imp.get(f"{e.target}.x", 0.0)) / lz if lz > 0 else math.inf
    return None


def closed_loop_step(cl: ClosedLoop, q0: np.ndarray, v0: np.ndarray, reference: GaitReference | None = None,
                     on_tick: Callable | None = None, max_time: float | None = None,
                     info: dict | None = None) -> tuple[float, np.ndarray, np.ndarray]:
    """One step of the closed loop from the section state (q0, v0) (canonical = physical at step 0):
    (duration s, q, v) at the next section, canonical. ``reference``: the controller's reference
    (default ``cl.ref``); ``on_tick(t, meas, ctrl)``: called after each tick's compute (the
    step-to-step controller's hook); ``info``: a dict that receives the step's touch-down impulse
    ratio (``td_ratio``). :class:`StepFailed` if the plant fails first."""
    sec = cl.section
    t0 = sec.t_star
    ref = reference if reference is not None else cl.ref
    plant = SectionPlant(cl.plant_bm, q0, v0, PlantOptions(dt=cl.plant_dt), start_phase=sec.k, t0=t0, section=sec.k)
    ctrl = WholeBodyController(cl.bm, ref, cl.gains, t0=t0, control_dt=cl.control_dt, start_phase=sec.k)
    dt = cl.control_dt
    max_time = max_time if max_time is not None else 2.0 * cl.gait.period
    for _ in range(math.ceil(max_time / dt)):
        meas = plant.measure()
        tau = ctrl.compute(meas.t, meas.q, meas.v, meas.contacts, meas.latched)
        ctrl.after_tick()
        if on_tick is not None:
            on_tick(meas.t, meas, ctrl)
        plant.advance(tau, dt)
        if plant.section_state is not None or plant.failed is not None:
            break
    if plant.section_state is None:
        why = f"{plant.failed.name}: {plant.failed.message}" if plant.failed is not None else "no touch-down in time"
        raise StepFailed(why)
    t1, q1, v1, k1, air = plant.section_state
    if info is not None:
        info["td_ratio"] = touch_down_ratio(plant.events)
    if k1 != sec.k or air:
        raise StepFailed(f"the step entered phase {k1} (airborne {air}), not the section's {sec.k}")
    return t1 - t0, q1, v1


def fd_jacobian(fn: Callable[[np.ndarray], np.ndarray], x0: np.ndarray, h: np.ndarray | float
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Finite differences of fn at x0, robust to a jump: (J, fn(x0), spread).

    Column j from fn at x0 + s h_j e_j, s = -2, -1, 0, 1, 2: the four interval slopes, and their
    median (componentwise). For a smooth map the median is the mean of the two middle slopes,
    the central difference (fn(x0 + h) - fn(x0 - h)) / 2 h, second order; a jump inside one of
    the four intervals (a sampled controller's event crossing a tick) spoils only that slope, which
    the median discards. ``spread[j]``: the norm of the largest minus the smallest slope, ~ 3 h |d2 fn|
    for a smooth map, large where a column straddles a jump."""
    x0 = np.asarray(x0, dtype=float)
    h = np.broadcast_to(np.asarray(h, dtype=float), x0.shape)
    f0 = np.asarray(fn(x0), dtype=float)
    J = np.zeros((len(f0), len(x0)))
    spread = np.zeros(len(x0))
    for j in range(len(x0)):
        e = np.zeros(len(x0))
        e[j] = h[j]
        f = [np.asarray(fn(x0 + s * e), dtype=float) if s else f0 for s in (-2, -1, 0, 1, 2)]
        slopes = np.array([(f[i + 1] - f[i]) / h[j] for i in range(4)])
        J[:, j] = np.median(slopes, axis=0)
        spread[j] = float(np.linalg.norm(slopes.max(axis=0) - slopes.min(axis=0)))
    return J, f0, spread
