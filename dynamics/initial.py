"""Consistent initial states: put a toe on the ground and solve the base for it.

The base joints are prismatic x and z, so a toe's world position is ``base + f(leg joints)`` and
its velocity ``base_dot + J_legs v_legs``: placing one toe at (x_toe, 0) with zero velocity fixes
``base_x``, ``base_z`` and their rates in closed form.
"""

from __future__ import annotations

from typing import Mapping

import numpy as np
import pinocchio as pin

from biped.dynamics.model import BipedModel


def stance_state(
    bm: BipedModel,
    joints: Mapping[str, float],
    rates: Mapping[str, float] | None = None,
    toe: str = "toe_left",
    x_toe: float = 0.0,
) -> tuple[np.ndarray, np.ndarray]:
    """(q, v) with ``toe`` at (x_toe, 0) and still, for given leg joint values (rad, m) and rates.

    Joints missing from ``joints`` / ``rates`` are 0. Base joints are computed, not given.
    """
    rates = rates or {}
    for name in list(joints) + list(rates):
        if name.startswith("base_"):
            raise ValueError(f"{name}: the base is solved from the stance toe, do not give it")
        bm.idx(name)
    q = np.zeros(bm.nv)
    v = np.zeros(bm.nv)
    for name, val in joints.items():
        q[bm.idx(name)] = float(val)
    for name, val in rates.items():
        v[bm.idx(name)] = float(val)
    ix, iz = bm.idx("base_x"), bm.idx("base_z")
    data = bm.create_data()
    p = bm.toe_position(data, q, toe)
    q[ix] = x_toe - p[0]
    q[iz] = -p[1]
    pin.computeJointJacobians(bm.model, data, q)
    pin.updateFramePlacements(bm.model, data)
    Jt = pin.getFrameJacobian(bm.model, data, bm.toe_frame[toe], pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
    v[ix] = -(Jt[0] @ v)
    v[iz] = -(Jt[2] @ v)
    return q, v
