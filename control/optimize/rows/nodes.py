"""Row families at the nodes of a phase: path rows, approach impulses, push readiness, knee release.

- :class:`NodePathRows`: at every node, the ground forces pushing (N) and inside the NLP's
  friction cone, free toes above the ground (m, by a clearance bump over a kneed swing) and, in
  the last ``touchdown_approach`` of a touch-down phase, the approach steepness
  -v_z >= steep |v_x| of the touch-down toe (m/s).
- :class:`ApproachImpulseRows`: at those approach nodes, the touch-down impulse the state would
  get if the toe met the ground there lies in the NLP's cone.
- :class:`PushReadyRows`: at every node of a single-support phase, a horizontal hip impulse of
  either sign has an admissible response (the stance toe held inside mu (1 - push_ready), or
  lifted); see :func:`biped.dynamics.impact.push_response`.
- :class:`KneeReleaseRows`: a knee released at the phase start accelerates into flexion (rad/s^2).

None of them has rows at an instant's nodes (they are the previous phase's end state). Their
Jacobians are central differences.
"""

from __future__ import annotations

import numpy as np

from biped.control.optimize.rows.base import RowAssembler, RowFamily
from biped.dynamics.impact import impact_map, push_response
from biped.robots.mechanisms import swap_name as _swap


class NodePathRows(RowFamily):
    """Node i's path rows: forces, cone, free toes' heights, approach steepness (``node`` = i)."""

    family = "path"

    def free_toes(self, p: int, i: int) -> list[str]:
        """The toes off the ground at node i whose height is held >= the clearance floor.

        A toe that has just left the ground sits at z = 0 at node 0 by the constraints (it was in
        contact); its height bound there would be degenerate, so it starts at i = 1. The
        touch-down toe at the last node has its event rows instead."""
        nlp = self.nlp
        ph, last = nlp.phases[p], i == nlp.opts.segments
        prev_contacts = nlp.previous_contacts(p)
        return [t for t in nlp.bm.toe_frame if t not in ph.constraints.contacts
                and not (ph.end.kind == "touch_down" and ph.end.target == t and last)
                and not (i == 0 and t in prev_contacts)]

    def build(self, asm: RowAssembler, p: int, i: int):
        nlp = self.nlp
        S, nx = nlp.opts.segments, nlp.nx
        ph, X, U = nlp.phases[p], nlp.X_idx[p], nlp.U_idx[p]
        nm = len(nlp.motor_idx[p])
        cs = ph.constraints
        last = i == S
        cols = np.concatenate([X[i], U[i]])
        if cs.contacts:  # the ground forces depend on the springs
            cols = nlp._with_k(cols)
        names, lo = [], []
        for toe in cs.contacts:
            if not (last and ph.end.kind == "take_off" and ph.end.target == toe):
                names.append(f"fz[{ph.name},{i}].{toe}")
                lo.append(0.0)
            names += [f"cone+[{ph.name},{i}].{toe}", f"cone-[{ph.name},{i}].{toe}"]
            lo += [0.0, 0.0]
        free_toes = self.free_toes(p, i)
        floor = float(nlp.clearance_floor(ph, i / S))  # m
        names += [f"toe_z[{ph.name},{i}].{t}" for t in free_toes]
        lo += [floor] * len(free_toes)
        approach = nlp.approach_node(ph, i)
        if approach:
            names += [f"approach+[{ph.name},{i}].{ph.end.target}", f"approach-[{ph.name},{i}].{ph.end.target}"]
            lo += [0.0, 0.0]

        def path(zz, p=p, ph=ph, last=last, free_toes=free_toes, nm=nm, approach=approach):
            x, u = zz[:nx], zz[nx: nx + nm]
            out = []
            if ph.constraints.contacts:
                f = nlp.forces(p, x, u, nlp._k_of(zz))
                cone = nlp.cone
                for k, toe in enumerate(ph.constraints.contacts):
                    fx, fz = f[2 * k], f[2 * k + 1]
                    if not (last and ph.end.kind == "take_off" and ph.end.target == toe):
                        out.append(fz)
                    out += cone.rows(fx, fz)
            for t in free_toes:
                out.append(nlp.toe_state(x, t)[0][1])
            if approach:  # -v_z >= steep |v_x|
                vel, steep = nlp.toe_state(x, ph.end.target)[1], nlp.opts.touchdown_steepness
                out += [-vel[1] - steep * vel[0], -vel[1] + steep * vel[0]]
            return np.asarray(out)

        return self.add(asm, names, cols, path, np.array(lo, dtype=float), np.inf, phase=ph.name, node=i)


class ApproachImpulseRows(RowFamily):
    """At an approach node (``touchdown_approach`` > 0, ``approach_impulse``): the touch-down
    impulse (N s) of a plastic impact onto the touch-down's constraint set at that state lies in
    the NLP's cone, |L_x| <= mu (1 - friction_margin) L_z. A steep velocity is not enough behind a
    free spring (see ``TranscriptionOptions.approach_impulse``)."""

    family = "approach_impulse"

    def build(self, asm: RowAssembler, p: int, i: int):
        nlp = self.nlp
        bm, nv, ph = nlp.bm, nlp.nv, nlp.phases[p]
        if not (nlp.approach_node(ph, i) and nlp.opts.approach_impulse):
            return None
        td_set, toe = bm.mechanism.impact_constraints(p), ph.end.target

        def approach_impulse(xx, td_set=td_set, toe=toe):
            lx, lz = impact_map(bm, nlp.data, xx[:nv], xx[nv:], td_set).toe_impulse(toe)
            return np.array(nlp.cone.rows(lx, lz))

        return self.add(asm, [f"approach_impulse+[{ph.name},{i}].{toe}", f"approach_impulse-[{ph.name},{i}].{toe}"],
                        nlp.X_idx[p][i], approach_impulse, 0.0, np.inf, phase=ph.name, node=i)


class PushReadyRows(RowFamily):
    """At every node of a single-support phase (``push_ready`` set): a forward hip impulse holds
    the stance toe with a ground impulse inside mu (1 - push_ready) (``nlp.push_cone``), a
    backward one lifts it (the toe's rate up when let go, m/s per N s). Both responses are linear in
    the impulse, so they hold whatever its size; rigid stance legs only."""

    family = "push_ready"

    def build(self, asm: RowAssembler, p: int, i: int):
        nlp = self.nlp
        bm, nv, ph = nlp.bm, nlp.nv, nlp.phases[p]
        cs = ph.constraints
        if nlp.opts.push_ready is None or len(cs.contacts) != 1:
            return None
        toe = cs.contacts[0]
        push_cone = nlp.push_cone

        def push_rows(qq, cs=cs, toe=toe, push_cone=push_cone):
            r = push_response(bm, nlp.data, qq, cs, toe)
            ax, az = r.held
            return np.array([*push_cone.rows(ax, az), -r.free_vz])

        return self.add(asm, [f"push_cone+[{ph.name},{i}].{toe}", f"push_cone-[{ph.name},{i}].{toe}",
                              f"push_lift[{ph.name},{i}].{toe}"], nlp.X_idx[p][i][:nv], push_rows, 0.0, np.inf,
                        phase=ph.name, node=i)


class KneeReleaseRows(RowFamily):
    """A knee released at the phase start (locked before, free now, at its limit with zero rate)
    must accelerate into flexion at least ``release_acceleration`` (rad/s^2), or it would lock
    again at once."""

    family = "release"

    def released(self, p: int) -> list[str]:
        """The knees locked just before phase p (by the previous phase or its event) and free in it."""
        nlp = self.nlp
        bm, ph = nlp.bm, nlp.phases[p]
        q_prev = nlp.previous(p)
        before = (nlp.phases[q_prev].locked + (bm.mechanism.impact_constraints(q_prev).locked)) if q_prev >= 0 else \
            tuple(_swap(j) for j in nlp.phases[-1].locked + bm.mechanism.impact_constraints(len(nlp.phases) - 1).locked)
        if nlp.instant[p]:
            return []
        return [j for j in dict.fromkeys(before) if j not in ph.locked and j.startswith("knee_")]

    def build(self, asm: RowAssembler, p: int):
        nlp = self.nlp
        bm, nx, nv, ph = nlp.bm, nlp.nx, nlp.nv, nlp.phases[p]
        released = self.released(p)
        if not released:
            return None
        idxs = [bm.idx(j) for j in released]
        nm = len(nlp.motor_idx[p])

        def release(zz, p=p, idxs=idxs, nm=nm):
            x, u = zz[:nx], zz[nx: nx + nm]
            qdd = nlp.xdot(p, x, u, nlp._k_of(zz))[nv:]
            return qdd[idxs]

        return self.add(asm, [f"release[{ph.name}].{j}" for j in released],
                        nlp._with_k(np.concatenate([nlp.X_idx[p][0], nlp.U_idx[p][0]])), release,
                        nlp.opts.release_acceleration, np.inf, phase=ph.name)
