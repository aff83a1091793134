"""Row families at the end of a phase: its event, the impact's admissibility, the event map.

- :class:`EventRows`: the phase ends on its event: touch-down toe height 0 (m) moving down
  (optionally at least ``touchdown_steepness`` steeply), take-off normal force 0 (N), knee lock
  at 0 (rad) extending.
- :class:`ImpactAdmissibilityRows`: the impact's impulses are admissible (N s): every toe held
  through it is pushed, not pulled (at least ``impulse_floor`` at a touch-down, at least
  -``strike_pull_tol`` at a knee or spring stop strike), the new toe's inside the NLP's friction
  cone, a released toe not driven into the ground (m/s).
- :class:`EventMapRows`: the next phase starts from the event map of this end state (plastic
  impact or identity).

Their Jacobians are central differences (the event map's + x_next part is a linear block).
"""

from __future__ import annotations

import numpy as np

from biped.control.optimize.rows.base import RowAssembler, RowFamily


class EventRows(RowFamily):
    """The event that ends phase p, at its last node."""

    family = "event"

    def build(self, asm: RowAssembler, p: int):
        nlp = self.nlp
        bm, S, nx, nv = nlp.bm, nlp.opts.segments, nlp.nx, nlp.nv
        ph = nlp.phases[p]
        X, U = nlp.X_idx[p], nlp.U_idx[p]
        nm = len(nlp.motor_idx[p])
        xe = X[S]
        ev = ph.end
        if ev.kind == "touch_down":
            steep = float(nlp.opts.touchdown_steepness)

            def g_td(zz, t=ev.target, steep=steep):
                pos, vel = nlp.toe_state(zz, t)
                rows = [pos[1], -vel[1]]
                if steep > 0.0:  # -v_z >= steep |v_x|
                    rows += [-vel[1] - steep * vel[0], -vel[1] + steep * vel[0]]
                return np.array(rows)

            names = [f"event[{ph.name}].toe_z", f"event[{ph.name}].toe_vz_down"]
            if steep > 0.0:
                names += [f"event[{ph.name}].toe_approach+", f"event[{ph.name}].toe_approach-"]
            return self.add(asm, names, xe, g_td, [0.0] * len(names), [0.0] + [np.inf] * (len(names) - 1),
                            phase=ph.name)
        if ev.kind == "take_off":
            k = ph.constraints.contacts.index(ev.target)

            def g_to(zz, p=p, k=k, nm=nm):
                return np.array([nlp.forces(p, zz[:nx], zz[nx: nx + nm], nlp._k_of(zz))[2 * k + 1]])

            return self.add(asm, [f"event[{ph.name}].fz"], nlp._with_k(np.concatenate([xe, U[S]])), g_to, 0.0, 0.0,
                            phase=ph.name)
        j = bm.idx(ev.target)

        def g_lock(zz, j=j):
            return np.array([zz[j], -zz[nv + j]])

        return self.add(asm, [f"event[{ph.name}].{ev.target}", f"event[{ph.name}].{ev.target}_rate"], xe, g_lock,
                        [0.0, 0.0], [0.0, np.inf], phase=ph.name)


class ImpactAdmissibilityRows(RowFamily):
    """The impulses of the impact that ends phase p (none at a take-off: no impact)."""

    family = "impact"

    def build(self, asm: RowAssembler, p: int):
        nlp = self.nlp
        bm, S, nv = nlp.bm, nlp.opts.segments, nlp.nv
        ph = nlp.phases[p]
        ev = ph.end
        if ev.kind == "take_off":
            return None
        cset = bm.mechanism.impact_constraints(p)
        released = [c for c in ph.contacts if c not in cset.contacts]
        # every toe held through the impact is pushed, not pulled (at a touch-down and at a
        # knee or spring stop strike alike: a springy shin that reaches its stop extending,
        # its toe on the ground, would need the ground to pull its lower shin down): the floor
        # of a touch-down's held toes; a strike's held toes: >= -strike_pull_tol (N s)
        held_floor = nlp.impulse_floor if ev.kind == "touch_down" else -nlp.opts.strike_pull_tol
        held = cset.contacts
        names, lo = [], []
        for toe in held:
            names.append(f"impulse_z[{ph.name}].{toe}")
            lo.append(held_floor)
            if ev.kind == "touch_down" and toe == ev.target:
                names += [f"impulse_cone+[{ph.name}].{toe}", f"impulse_cone-[{ph.name}].{toe}"]
                lo += [0.0, 0.0]
        names += [f"released_vz[{ph.name}].{t}" for t in released]
        lo += [0.0] * len(released)
        # (a strike's lock impulse needs no row: with the held rows still, J v- is the
        # strike rate alone, so the impulse is -[(J M^-1 J^T)^-1]_jj x rate >= 0 by the
        # event's rate row; a second row would vanish with it, a degenerate pair)

        def adm(zz, p=p, ev=ev, held=held, released=released):
            v_plus, res = nlp.event_velocity(p, zz)
            out = []
            for toe in held:
                lx, lz = res.toe_impulse(toe)
                out.append(lz)
                if ev.kind == "touch_down" and toe == ev.target:
                    out += nlp.cone.rows(lx, lz)
            for t in released:
                out.append(nlp.toe_state(np.concatenate([zz[:nv], v_plus]), t)[1][1])
            return np.asarray(out)

        return self.add(asm, names, nlp.X_idx[p][S], adm, np.array(lo, dtype=float), np.inf, phase=ph.name)


class EventMapRows(RowFamily):
    """x_{p+1,0} = map(x_{p,S}): the next phase starts from the event map of this end state (no
    rows after the last phase: periodicity joins it to the first, see :class:`PeriodicityRows`)."""

    family = "map"

    def build(self, asm: RowAssembler, p: int):
        nlp = self.nlp
        nx, nv, S = nlp.nx, nlp.nv, nlp.opts.segments
        if p + 1 >= len(nlp.phases):
            return None
        ph = nlp.phases[p]
        x_next = nlp.X_idx[p + 1][0]

        def emap(zz, p=p):
            v_plus, _ = nlp.event_velocity(p, zz)
            return -np.concatenate([zz[:nv], v_plus])

        names = [f"map[{ph.name}].{k}" for k in range(nx)]
        rb = self.add(asm, names, nlp.X_idx[p][S], emap, 0.0, 0.0, phase=ph.name)
        asm.attach(rb, rb.rows, x_next, np.eye(nx))
        return rb
