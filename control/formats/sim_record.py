"""Simulation records, schema ``biped-sim/1``: the writer of :func:`biped.dynamics.replay.simulate`'s
result (the reader and its validation are :func:`biped.viz.trajectory.motion_from_dict`, which plays it).

A record is one JSON object (physical joint names; SI units: s, m, rad, m/s, rad/s, N, N m, N s, J)::

    schema           "biped-sim/1"
    mechanism        kneed | springy_shin | semi_telescopic | semi_compass
    joints, motors   names in q/v order; the actuated joints
    friction         the Coulomb coefficient of the simulated robot (its parameters' environment.friction)
    steps_completed  steps whose closing event was applied
    fell             true when the run ended in a failure flag
    work             J per motor (Eq. 11), in the order of ``motors``
    flags            [{t, step, phase, name, message}]: the failure, if any
    events           [{step, t, kind, target, phase_before, phase_after, v_minus, v_plus, impulse, rows,
                     energy_loss}]: every event map and stop switch
    segments         [{step, phase, contacts, locked, rows, t, q, v, tau, forces}]: the samples of each
                     mode; ``forces`` per constraint row of ``rows`` (N, N m)
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from biped.control.formats.jsonio import write_json
from biped.dynamics.replay import SimResult

SCHEMA = "biped-sim/1"


def sim_record(result: SimResult) -> dict[str, Any]:
    """The ``biped-sim/1`` document of a simulation result."""

    def arr(a):
        return np.asarray(a).tolist()

    return {
        "schema": SCHEMA,
        "mechanism": result.mechanism,
        "joints": list(result.joint_names),
        "motors": list(result.motors),
        "friction": result.friction,
        "steps_completed": result.steps_completed,
        "fell": result.fell,
        "work": arr(result.work) if result.work is not None else None,
        "flags": [{"t": f.t, "step": f.step, "phase": f.phase, "name": f.name, "message": f.message}
                  for f in result.flags],
        "events": [
            {
                "step": e.step, "t": e.t, "kind": e.kind, "target": e.target,
                "phase_before": e.phase_before, "phase_after": e.phase_after,
                "v_minus": arr(e.v_minus), "v_plus": arr(e.v_plus),
                "impulse": arr(e.impulse), "rows": list(e.rows), "energy_loss": e.energy_loss,
            }
            for e in result.events
        ],
        "segments": [
            {
                "step": s.step, "phase": s.phase, "contacts": list(s.contacts), "locked": list(s.locked),
                "rows": list(s.rows), "t": arr(s.t), "q": arr(s.q), "v": arr(s.v), "tau": arr(s.tau),
                "forces": arr(s.forces),
            }
            for s in result.segments
        ],
    }


def write_sim_record(result: SimResult, path: str | Path) -> Path:
    """Write the result's ``biped-sim/1`` record to ``path`` (strict JSON, atomically)."""
    return write_json(path, sim_record(result))


__all__ = ["SCHEMA", "sim_record", "write_sim_record"]
