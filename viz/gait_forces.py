"""Ground forces of a gait file's samples, from the phase dynamics, for the figures and force arrows.

A ``biped-gait/1`` file may leave out each phase's ``rows`` / ``forces`` (the committed gaits
do); its motion then has zero toe forces. :func:`with_ground_forces` returns a copy of the parsed
file in which every phase without them gets, per sample, the constraint forces of its schedule
phase: :func:`biped.dynamics.phase.forward_dynamics` at the sample's (q, v, tau), rows named by
:func:`biped.dynamics.phase.row_names` (``toe_left.x``, ``toe_left.z`` in N, world frame,
force of the ground on the toe; lock rows in N m or N).
"""

from __future__ import annotations

import copy

import numpy as np

from biped.dynamics.model import BipedModel
from biped.dynamics.phase import forward_dynamics, row_names


def needs_forces(data: dict) -> bool:
    """True when some phase of a parsed gait file has no ``forces``."""
    return any(isinstance(p, dict) and "forces" not in p for p in data.get("phases", []))


def with_ground_forces(bm: BipedModel, data: dict, source: str = "<gait>") -> dict:
    """Copy of the parsed gait file with ``rows`` / ``forces`` added to the phases that lack them."""
    joints = data.get("joints")
    if list(joints or []) != list(bm.joint_names):
        raise ValueError(f"{source}: joints: {joints} are not the {bm.name} model's {list(bm.joint_names)}")
    phases = data.get("phases")
    schedule = bm.mechanism.phases
    if not isinstance(phases, list) or [p.get("name") for p in phases] != [p.name for p in schedule]:
        raise ValueError(f"{source}: phases: names {[p.get('name') for p in phases or []]} are not the "
                         f"{bm.name} schedule's {[p.name for p in schedule]}")
    out = copy.deepcopy(data)
    d = bm.create_data()
    for p, (ph, sched) in enumerate(zip(out["phases"], schedule)):
        if "forces" in ph:
            continue
        cset = sched.constraints
        q, v, tau = (np.asarray(ph[k], dtype=float) for k in ("q", "v", "tau"))
        f = [forward_dynamics(bm, d, q[k], v[k], tau[k], cset).forces for k in range(len(q))]
        ph["rows"] = row_names(cset)
        ph["forces"] = [[float(x) for x in row] for row in f]
    return out


def with_gait_forces(motion, bm: BipedModel, path) -> "object":
    """``motion`` (a :class:`~biped.viz.trajectory.Motion`) with the ground forces of its samples
    when it was read from a gait file that stores none; any other motion is returned as is."""
    import json
    from pathlib import Path

    from biped.viz.trajectory import GAIT_SCHEMA, motion_from_dict

    if motion.schema != GAIT_SCHEMA:
        return motion
    raw = json.loads(Path(path).read_text())
    if not needs_forces(raw):
        return motion
    return motion_from_dict(with_ground_forces(bm, raw, str(path)), source=str(path))
