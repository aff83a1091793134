"""Constraint rows of a phase: toe contacts (world x and z of the toe) and locked joints.

For a :class:`~biped.robots.mechanisms.ConstraintSet` with contacts ``c1, c2, ...`` and locked
joints ``j1, ...`` the rows are ordered ``[c1.x, c1.z, c2.x, c2.z, ..., j1, ...]``.

- ``J`` (rows x nv): contact rows from Pinocchio's frame Jacobian in LOCAL_WORLD_ALIGNED
  (linear x and z); lock rows are unit rows.
- ``gamma`` = J-dot v (m/s^2 or rad/s^2): the toe's classical acceleration at zero joint
  acceleration; zero for lock rows.
- residual: toe (x, z) minus its anchor (m), locked joint minus its held value (rad or m).

The multiplier of a contact row is the ground force on the toe (N, world x and z); of a lock row
the generalized force (N m or N) the lock applies to the joint.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from biped.dynamics.model import BipedModel
from biped.robots.mechanisms import ConstraintSet

_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


def constraint_jacobian(bm: BipedModel, data: pin.Data, cset: ConstraintSet) -> np.ndarray:
    """J for the set. Needs ``pin.computeJointJacobians`` (or computeAllTerms) on ``data`` first."""
    J = np.zeros((cset.rows, bm.nv))
    r = 0
    for toe in cset.contacts:
        Jf = pin.getFrameJacobian(bm.model, data, bm.toe_frame[toe], _LWA)
        J[r] = Jf[0]
        J[r + 1] = Jf[2]
        r += 2
    for j in cset.locked:
        J[r, bm.idx(j)] = 1.0
        r += 1
    return J


def constraint_drift(bm: BipedModel, data: pin.Data, cset: ConstraintSet) -> np.ndarray:
    """gamma = J-dot v. Needs ``pin.forwardKinematics(model, data, q, v, 0)`` on ``data`` first."""
    g = np.zeros(cset.rows)
    r = 0
    for toe in cset.contacts:
        a = pin.getFrameClassicalAcceleration(bm.model, data, bm.toe_frame[toe], _LWA).linear
        g[r] = a[0]
        g[r + 1] = a[2]
        r += 2
    return g


def jacobian_at(bm: BipedModel, data: pin.Data, q: np.ndarray, cset: ConstraintSet) -> np.ndarray:
    """J at configuration q (runs the kinematics itself)."""
    pin.computeJointJacobians(bm.model, data, q)
    pin.updateFramePlacements(bm.model, data)
    return constraint_jacobian(bm, data, cset)


def constraint_residual(
    bm: BipedModel, data: pin.Data, q: np.ndarray, cset: ConstraintSet, anchors: dict[str, float]
) -> np.ndarray:
    """Position error of the set (m for toes, rad or m for locks).

    ``anchors`` maps each contact toe to its ground x (m) and each locked joint to its held value;
    a toe's z anchor is the ground, z = 0.
    """
    pin.forwardKinematics(bm.model, data, q)
    res = np.zeros(cset.rows)
    r = 0
    for toe in cset.contacts:
        fid = bm.toe_frame[toe]
        pin.updateFramePlacement(bm.model, data, fid)
        p = data.oMf[fid].translation
        res[r] = p[0] - anchors[toe]
        res[r + 1] = p[2]
        r += 2
    for j in cset.locked:
        res[r] = q[bm.idx(j)] - anchors[j]
        r += 1
    return res


def anchors_of(bm: BipedModel, data: pin.Data, q: np.ndarray, cset: ConstraintSet) -> dict[str, float]:
    """The anchors that the current configuration defines: toe x (m) and locked joint values."""
    out: dict[str, float] = {}
    for toe in cset.contacts:
        out[toe] = float(bm.toe_position(data, q, toe)[0])
    for j in cset.locked:
        out[j] = float(q[bm.idx(j)])
    return out


def velocity_residual(bm: BipedModel, data: pin.Data, q: np.ndarray, v: np.ndarray, cset: ConstraintSet) -> np.ndarray:
    """J v (m/s, rad/s): zero when v is consistent with the set."""
    return jacobian_at(bm, data, q, cset) @ v


def dof(bm: BipedModel, data: pin.Data, q: np.ndarray, cset: ConstraintSet) -> int:
    """Degrees of freedom left by the set at q: nv - rank(J)."""
    J = jacobian_at(bm, data, q, cset)
    return bm.nv - (int(np.linalg.matrix_rank(J, tol=1e-9)) if J.size else 0)
