"""Row family at the nodes of a phase: the locked joints' forces within what their locks can give.

:class:`LockRows`: at every node of a phase that locks joints, the generalized force of each lock
(the multiplier of its constraint row, N m on a knee, N on a shin) lies within the bounds of its
declared lock (:meth:`biped.robots.mechanisms.Lock.force_bounds`): a *stop* only pushes (force >= 0,
into flexion or compression), a *latch* also holds a pull up to its capacity. A lock row with no
finite bound is not added. None at an instant's nodes (they are the previous phase's end state).
Only with ``TranscriptionOptions.lock_limits`` (``biped optimize --lock-limits``; off by default:
see the option, and the lock check after every solve). The Jacobian is central differences.
"""

from __future__ import annotations

import math

import numpy as np

from biped.control.optimize.rows.base import RowAssembler, RowFamily


class LockRows(RowFamily):
    """Node i's lock-force rows (``node`` = i): one per locked joint whose lock has a finite bound."""

    family = "lock"

    def bounded(self, p: int) -> list[tuple[int, str, float, float]]:
        """(row of the lock in the phase's constraint forces, joint, lowest, highest force) of the
        locks of phase p that have a finite bound."""
        nlp = self.nlp
        cs = nlp.phases[p].constraints
        nc = 2 * len(cs.contacts)
        out = []
        for r, j in enumerate(cs.locked):
            lo, hi = nlp.bm.mechanism.lock(j).force_bounds()
            if math.isfinite(lo) or math.isfinite(hi):
                out.append((nc + r, j, lo, hi))
        return out

    def build(self, asm: RowAssembler, p: int, i: int):
        nlp = self.nlp
        if not getattr(nlp.opts, "lock_limits", False):
            return None
        locks = self.bounded(p)
        if not locks:
            return None
        nx, ph = nlp.nx, nlp.phases[p]
        nm = len(nlp.motor_idx[p])
        cols = nlp._with_k(np.concatenate([nlp.X_idx[p][i], nlp.U_idx[p][i]]))
        rows = np.array([r for r, *_ in locks], dtype=int)

        def lock_forces(zz, p=p, rows=rows, nm=nm):
            x, u = zz[:nx], zz[nx: nx + nm]
            return nlp.forces(p, x, u, nlp._k_of(zz))[rows]

        return self.add(asm, [f"lock[{ph.name},{i}].{j}" for _, j, _, _ in locks], cols, lock_forces,
                        np.array([lo for *_, lo, _ in locks]), np.array([hi for *_, hi in locks]),
                        phase=ph.name, node=i)
