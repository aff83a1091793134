"""Row families of the whole step: the start row, exact periodicity, the average speed.

- :class:`StartRows`: the start state's stance toe sits at x = 0 (m). Its height, its velocity
  and the locked joints follow from periodicity (they are the end state's new support, held by
  the dynamics since its event), so imposing them again would make the equalities redundant.
- :class:`PeriodicityRows`: the relabelled (legs swapped, base_x shifted by the stride) post-map
  end state equals the start state: relabel(map(x_end)) - x_start = 0, base_x excluded (it
  defines the stride). Exact equality, no penalty.
- :class:`SpeedRows`: average speed = stride / sum(T_p) = the target, as the linear row
  stride - speed * sum(T) = 0 (m).
"""

from __future__ import annotations

import numpy as np

from biped.control.optimize.rows.base import RowAssembler, RowFamily


class StartRows(RowFamily):
    family = "start"

    def build(self, asm: RowAssembler):
        nlp = self.nlp
        ph0 = nlp.phases[0]
        x0 = nlp.X_idx[0][0]
        toe0 = ph0.contacts[0]

        def start(zz, toe0=toe0):
            return np.array([nlp.toe_state(zz, toe0)[0][0]])

        return self.add(asm, [f"start.{toe0}.x"], x0, start, 0.0, 0.0)


class PeriodicityRows(RowFamily):
    family = "periodic"

    def kept(self) -> list[int]:
        """The state entries periodicity holds: all but base_x."""
        nlp = self.nlp
        return [k for k in range(nlp.nx) if k != nlp.bm.idx("base_x")]

    def build(self, asm: RowAssembler):
        nlp = self.nlp
        bm, nx, nv = nlp.bm, nlp.nx, nlp.nv
        P, S = len(nlp.phases), nlp.opts.segments
        xe = nlp.X_idx[P - 1][S]
        x0 = nlp.X_idx[0][0]
        keep = self.kept()
        names = [f"periodic.{k}" for k in keep]

        def periodic(zz):
            xend, xst = zz[:nx], zz[nx:]
            v_plus, _ = nlp.event_velocity(P - 1, xend)
            q1, v1 = bm.swap_state(xend[:nv], v_plus)
            return (np.concatenate([q1, v1]) - xst)[keep]

        return self.add(asm, names, np.concatenate([xe, x0]), periodic, 0.0, 0.0)


class SpeedRows(RowFamily):
    family = "speed"

    def coefficients(self) -> tuple[np.ndarray, np.ndarray]:
        """The row's variables (base_x at the end, base_x at the start, the durations) and its
        coefficients (1, -1, -speed per duration): stride - speed * sum(T) (m)."""
        nlp = self.nlp
        P = len(nlp.phases)
        ib = nlp.bm.idx("base_x")
        cols = np.concatenate([[nlp.X_idx[P - 1][nlp.opts.segments][ib], nlp.X_idx[0][0][ib]], nlp.T_idx])
        lin = np.concatenate([[1.0, -1.0], -nlp.opts.speed * np.ones(P)])[None, :]
        return cols, lin

    def build(self, asm: RowAssembler):
        cols, lin = self.coefficients()
        return self.add(asm, ["speed"], cols, lambda zz, lin=lin: lin @ zz, 0.0, 0.0, linear=lin)
