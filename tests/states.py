"""Consistent states of the four mechanisms for the physics tests (a plain helper module).

Everything here is built from the public API only: ``stance_state`` places the stance toe, a
root solve closes the second leg (double support, touch-down), and velocities are projected onto
the null space of the constraint Jacobian.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
import pinocchio as pin
from scipy.optimize import root

from biped.dynamics.constraints import jacobian_at
from biped.dynamics.initial import stance_state
from biped.dynamics.model import BipedModel, load_model
from biped.robots.mechanisms import ConstraintSet

MECHANISMS = ("kneed", "springy_shin", "semi_telescopic", "semi_compass")
WEIGHT = 4.076 * 9.81  # N, the robot's weight (total mass 4.076 kg)

# Leg joint values (rad, m) and rates (rad/s, m/s) of a generic mid-stride state, left leg in
# stance; joints a mechanism does not have are dropped, locked joints are overridden with 0.
JOINTS = {"hip_left": 0.15, "knee_left": 0.25, "shin_left": 0.012,
          "hip_right": -0.25, "knee_right": 0.6, "shin_right": 0.004}
RATES = {"hip_left": -0.8, "knee_left": 0.3, "shin_left": 0.05,
         "hip_right": 1.2, "knee_right": -0.5, "shin_right": -0.1}


@lru_cache(maxsize=None)
def model(name: str) -> BipedModel:
    return load_model(name)


def all_phases():
    """(mechanism, phase index) of every phase of every schedule."""
    return [(m, k) for m in MECHANISMS for k in range(len(model(m).mechanism.phases))]


def phase_id(item) -> str:
    m, k = item
    return f"{m}-{model(m).mechanism.phases[k].name}"


def _own(bm: BipedModel, values: dict) -> dict:
    return {k: float(v) for k, v in values.items() if k in bm.index}


def single_support_state(bm: BipedModel, cset: ConstraintSet, joints: dict | None = None,
                         rates: dict | None = None, toe: str = "toe_left", x_toe: float = 0.0):
    """(q, v) with ``toe`` on the ground and still and the set's locked joints at 0 with rate 0."""
    j = _own(bm, JOINTS if joints is None else joints)
    r = _own(bm, RATES if rates is None else rates)
    for name in cset.locked:
        j[name] = 0.0
        r[name] = 0.0
    return stance_state(bm, j, r, toe=toe, x_toe=x_toe)


def project_velocity(bm: BipedModel, q: np.ndarray, v: np.ndarray, cset: ConstraintSet) -> np.ndarray:
    """Euclidean projection of v onto the null space of the set's Jacobian at q."""
    J = jacobian_at(bm, bm.create_data(), q, cset)
    return v - np.linalg.pinv(J) @ (J @ v)


def close_leg(bm: BipedModel, q: np.ndarray, unknowns: tuple[str, ...], target: tuple[float | None, float],
              toe: str = "toe_right") -> np.ndarray:
    """Solve the joints ``unknowns`` of q so that ``toe`` is at target (x, z); x None = free (1 unknown)."""
    data = bm.create_data()
    idx = [bm.idx(u) for u in unknowns]
    x_t, z_t = target

    def f(u):
        qq = q.copy()
        qq[idx] = u
        p = bm.toe_position(data, qq, toe)
        return [p[1] - z_t] if x_t is None else [p[0] - x_t, p[1] - z_t]

    sol = root(f, q[idx], method="hybr", tol=1e-14)
    out = q.copy()
    out[idx] = sol.x
    assert np.max(np.abs(f(sol.x))) < 1e-12, (unknowns, sol.message)
    return out


def right_unknowns(bm: BipedModel, cset: ConstraintSet) -> tuple[str, ...]:
    """The two right-leg joints that close a double-support chain (hip + knee, or hip + shin)."""
    return ("hip_right", "knee_right") if "knee_right" not in cset.locked else ("hip_right", "shin_right")


DS_JOINTS = {"hip_left": -0.2, "knee_left": 0.3, "shin_left": 0.012}
DS_RATES = {"hip_left": -0.6, "knee_left": 0.2, "shin_left": 0.02, "hip_right": 0.3, "knee_right": 0.1}


def double_support_state(bm: BipedModel, cset: ConstraintSet, x_right: float | None = None,
                         joints: dict | None = None, rates: dict | None = None, guess: dict | None = None):
    """(q, v) with toe_left at x=0 and toe_right at x_right on the ground, both still.

    The left (rear) leg's joints are given, the right (front) leg is closed by a root solve, and
    v (from the given rates) is projected onto the null space of the set's Jacobian. ``x_right``
    defaults to a near-symmetric stance, just short of twice the hip's x.
    """
    j = _own(bm, DS_JOINTS if joints is None else joints)
    j.update(_own(bm, guess or {"hip_right": 0.2, "knee_right": 0.05, "shin_right": 0.012}))
    if "shin_left" in cset.locked and guess is None:
        # the rear spring at its stop makes the rear leg longer: the front spring nearly extended too
        j["shin_left"], j["shin_right"] = 0.0, 0.002
    q, v = single_support_state(bm, cset, j, DS_RATES if rates is None else rates)
    if x_right is None:
        x_right = 2.0 * q[bm.idx("base_x")] - 0.005
    q = close_leg(bm, q, right_unknowns(bm, cset), (x_right, 0.0))
    v = project_velocity(bm, q, v, cset)
    return q, v


def toe_velocity(bm: BipedModel, q: np.ndarray, v: np.ndarray, toe: str) -> np.ndarray:
    """World (x, z) velocity of a toe, m/s."""
    data = bm.create_data()
    pin.computeJointJacobians(bm.model, data, q)
    pin.updateFramePlacements(bm.model, data)
    Jt = pin.getFrameJacobian(bm.model, data, bm.toe_frame[toe], pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
    return (Jt @ v)[[0, 2]]


def energy(bm: BipedModel, data: pin.Data, q: np.ndarray, v: np.ndarray) -> float:
    """J, total mechanical energy: kinetic + gravity + springs."""
    M = pin.crba(bm.model, data, q)
    return 0.5 * float(v @ M @ v) + float(pin.computePotentialEnergy(bm.model, data, q)) + bm.spring_energy(q)


# Late-stance configuration for the pre-impact states: the stance leg (left) behind the hip, the
# swing leg (right) ahead of it; the swing leg is closed onto the ground by a root solve.
TD_JOINTS = {"hip_left": -0.2, "knee_left": 0.3, "shin_left": 0.012,
             "hip_right": 0.3, "knee_right": 0.3, "shin_right": 0.0}
TD_RATES = {"hip_left": -1.0, "knee_left": 0.2, "shin_left": 0.05}


def set_toe_velocity(bm: BipedModel, q: np.ndarray, v: np.ndarray, toe: str, joints: tuple[str, ...],
                     target: tuple[float, float]) -> np.ndarray:
    """Rates of ``joints`` (least squares) that give ``toe`` the world velocity target (vx, vz)."""
    data = bm.create_data()
    pin.computeJointJacobians(bm.model, data, q)
    pin.updateFramePlacements(bm.model, data)
    Jt = pin.getFrameJacobian(bm.model, data, bm.toe_frame[toe], pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)[[0, 2]]
    idx = [bm.idx(j) for j in joints]
    v = v.copy()
    v[idx] = 0.0
    rest = Jt @ v
    A = Jt[:, idx]
    t = np.asarray(target, dtype=float)
    if len(idx) == 1:  # one free joint: match the vertical velocity only
        v[idx] = (t[1] - rest[1]) / A[1]
    else:
        v[idx] = np.linalg.lstsq(A, t - rest, rcond=None)[0]
    return v


def touch_down_state(bm: BipedModel, k: int, toe_velocity_target=(0.3, -0.3), joints: dict | None = None,
                     rates: dict | None = None):
    """Pre-impact (q, v-) of phase k (a touch-down of toe_right): stance toe still on the ground,
    swing toe on the ground moving (down, forward); locked joints at 0 and still."""
    phase = bm.mechanism.phases[k]
    assert phase.end.kind == "touch_down" and phase.end.target == "toe_right"
    cs = phase.constraints
    q, v = single_support_state(bm, cs, TD_JOINTS if joints is None else joints, TD_RATES if rates is None else rates)
    free = [j for j in ("hip_right", "knee_right") if j in bm.index and j not in cs.locked]
    q = close_leg(bm, q, ("hip_right",), (None, 0.0))
    v = set_toe_velocity(bm, q, v, "toe_right", tuple(free), toe_velocity_target)
    return q, v


def lock_state(bm: BipedModel, k: int, rate: float):
    """Pre-impact (q, v-) of phase k (knee_lock / joint_stop of a right-leg joint): that joint at 0
    with the given rate (negative = moving into its stop), the stance toe on the ground and still."""
    phase = bm.mechanism.phases[k]
    assert phase.end.kind in ("knee_lock", "joint_stop")
    j = dict(JOINTS)
    r = dict(RATES)
    j[phase.end.target] = 0.0
    r[phase.end.target] = rate
    return single_support_state(bm, phase.constraints, j, r)


def stop_strike_state(bm: BipedModel, k: int, rate: float):
    """Pre-impact (q, v-) of phase k, a double support that ends when its rear spring (shin_left)
    reaches its stop: both toes on the ground and still, shin_left at 0 extending at ``rate``
    (m/s, negative), the other rates the generic double-support ones made consistent."""
    phase = bm.mechanism.phases[k]
    assert phase.end.kind == "joint_stop" and len(phase.contacts) == 2
    at_stop = ConstraintSet(phase.contacts, phase.locked + (phase.end.target,))
    q, _ = double_support_state(bm, at_stop)
    v = np.zeros(bm.nv)
    for name, val in _own(bm, {**DS_RATES, phase.end.target: rate}).items():
        v[bm.idx(name)] = val
    # the nearest velocity (Euclidean) that keeps both toes and the locks still and moves the rear
    # spring at exactly ``rate``
    e = np.eye(bm.nv)[bm.idx(phase.end.target)]
    A = np.vstack([jacobian_at(bm, bm.create_data(), q, phase.constraints), e])
    b = np.zeros(len(A))
    b[-1] = rate
    return q, v - np.linalg.pinv(A) @ (A @ v - b)


def impact_events():
    """(mechanism, phase index) of every phase that ends in an impact (touch-down, knee lock, stop)."""
    return [(m, k) for m, k in all_phases() if model(m).mechanism.phases[k].end.kind != "take_off"]


class BudgetExceeded(RuntimeError):
    """A test integration took far more right-hand-side evaluations than it should."""


def budgeted(fn, limit: int = 200_000):
    """Wrap a right-hand side or torque callable so that a broken dynamics (stiff, stalling)
    fails the test instead of hanging it: raises after ``limit`` calls."""
    count = [0]

    def wrapped(*args):
        count[0] += 1
        if count[0] > limit:
            raise BudgetExceeded(f"more than {limit} evaluations")
        return fn(*args)

    wrapped.calls = count
    return wrapped


def zero_torque_budgeted(limit: int = 200_000):
    return budgeted(lambda t, q, v, phase, step: np.zeros_like(q), limit)


def phase_state(name: str, k: int):
    """(bm, cset, q, v): a consistent state of phase k of mechanism ``name`` (one or two toes down)."""
    bm = model(name)
    cset = bm.mechanism.phases[k].constraints
    if len(cset.contacts) == 1:
        q, v = single_support_state(bm, cset)
    else:
        q, v = double_support_state(bm, cset)
    return bm, cset, q, v


def generic_torque(bm: BipedModel, phase) -> np.ndarray:
    """A nonzero torque on the phase's motors (N m)."""
    tau = np.zeros(bm.nv)
    for i, m in enumerate(phase.motors):
        tau[bm.idx(m)] = (0.7, -0.4, 0.3, 0.5)[i % 4]
    return tau
