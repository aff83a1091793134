"""The rigid plant's lock semantics: a lock lets go when it would have to give a force it cannot.

The schedule declares what holds each locked joint (:class:`biped.robots.mechanisms.Lock`): a
*stop* only pushes (its force on the joint >= 0, see :meth:`~biped.robots.mechanisms.Lock.force_bounds`
for the sign convention), a *latch* also holds a pull up to its capacity (force >= -capacity). The
rigid plant (:class:`biped.dynamics.plant.Plant`) holds a phase's locked joints with bilateral
constraint rows; :func:`lock_guards` gives each of them a guard, its lock force minus its lowest
bound, and when one crosses zero :func:`release_lock` lets the joint go (complementarity: the
force reaches its bound, then the joint is free and accelerates off its stop). The release is an
event of the run record (``lock_release`` for a stop, ``latch_slip`` for a latch, target the
joint), and the joint stays free (:attr:`biped.dynamics.hybrid.HybridCore.released`) until it
strikes its stop again (a ``stop_strike`` event, a plastic lock map) or a phase that does not
lock it begins. A joint held at a stop inside a phase (``HybridCore.held``) has its own release
guard already (:func:`biped.dynamics.events.phase_guards`).
"""

from __future__ import annotations

import math

import numpy as np

from biped.dynamics.events import Guard
from biped.dynamics.hybrid import HybridCore


def lock_guards(core: HybridCore) -> list[Guard]:
    """One ``lock`` guard per joint the current mode locks by the schedule (not held at a stop
    inside the phase) whose lock has a finite lowest force: its force minus that bound (N m, N)."""
    mech = core.bm.mechanism
    out = []
    for j in core.mode.locked:
        if j in core.held:
            continue
        lock = mech.lock(j)
        lo = lock.force_bounds()[0]
        if not math.isfinite(lo):
            continue
        what = "pull" if lock.kind == "stop" else f"pull more than its capacity {lock.capacity:g}"
        out.append(Guard(f"lock:{j}", "lock", lambda e, j=j, lo=lo: e.locks[j] - lo,
                         message=f"the {lock.kind} of {j} would have to {what}"))
    return out


def release_lock(core: HybridCore, t: float, joint: str, q: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Let the lock of ``joint`` (canonical) go at t: recorded as an event, the joint free in the
    mode from now on (no impulse: its force has reached its bound continuously)."""
    kind = "lock_release" if core.bm.mechanism.lock(joint).kind == "stop" else "latch_slip"
    core.released = core.released + (joint,)
    core.record(t, kind, joint, core.phase.name, None, v, v)
    core.set_mode()
    return q, v


__all__ = ["lock_guards", "release_lock"]
