"""The shooting-segment family of the gait NLP: per segment of a phase, one row block of

- the defect x_{p,i+1} - RK4(x_{p,i}; u linear from u_i to u_{i+1}; T_p / S) = 0 (the integrator's
  part -x_end here, the + x_{i+1} as a linear block), ``substeps`` RK4 steps per segment;
- with a COT objective, the power rows qdot_m u_m - (s+ - s-) = 0 (W) at every substep point (the
  motor powers here, the slacks' part as linear blocks);
- the interior path rows at the interior RK4 substep ends (constraints would leak between the
  nodes): free knees above their limit (rad), free springs inside their stroke (m), toes off the
  ground above it (m, by a clearance bump over a kneed swing), free motor rates within their limit
  (rad/s), ground forces pushing (N) and inside the NLP's friction cone.

Its Jacobian is analytic: forward sensitivities of the RK4 steps through Pinocchio's dynamics
derivatives (:meth:`ShootingMixin._xdot_jac`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from biped.control.optimize.options import STIFFNESS_SCALE
from biped.control.optimize.rows.base import RowAssembler, RowFamily

_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
_SLACK_ROW = np.array([[-1.0, 1.0]])  # d(power - s+ + s-)/d(s+, s-)


@dataclass(frozen=True)
class SegmentSpec:
    """What the rows of one shooting segment contain besides its defect."""

    knees: list[int]  # free knees: above their limit at the interior points
    shins: list[int]  # free springs: inside their stroke at the interior points
    toes_in: list[str]  # toes off the ground: above it at the interior points
    contacts: tuple[str, ...]  # toes on the ground: force pushing and in the cone at the interior points
    power: bool  # the motor powers at every substep point (for the slacks)
    segment: int = 0  # index of the segment in its phase
    locking: int = -1  # index of the knee the phase's end locks (-1: none)
    rates: tuple[int, ...] = ()  # free motor joints: |rate| within the motor limit at the interior points
    knee_margin: tuple[float, ...] = ()  # rad above the limit, per entry of ``knees`` (empty: 0)


_SegmentSpec = SegmentSpec  # the former private name


def segment_rows(nlp, p: int, zz: np.ndarray, spec: SegmentSpec, jacobian: bool = False):
    """The rows of one shooting segment from zz = [x_i, u_i, u_{i+1}, T] (plus the stiffness
    variable when it is optimized): -x_end (the defect's integrator part), the motor powers at
    the substep points, and the interior path rows.

    With ``jacobian`` returns (values, d values / d zz), the RK4 steps differentiated exactly
    (forward sensitivities) through Pinocchio's dynamics derivatives; the stiffness enters
    each RK4 stage like one more input (see :meth:`ShootingMixin._xdot_jac`)."""
    bm, nx, nv, S, m = nlp.bm, nlp.nx, nlp.nv, nlp.opts.segments, nlp.opts.substeps
    nm = len(nlp.motor_idx[p])
    iT = nx + 2 * nm
    x, u0, u1, T = zz[:nx], zz[nx: nx + nm], zz[nx + nm: iT], zz[iT]
    ks = nlp._k_of(zz)
    dt = T / (S * m)
    nz = len(zz)
    ddt = np.zeros(nz)
    ddt[iT] = 1.0 / (S * m)  # d dt / dz
    points, dpoints, inner_f, inner_df = [x], [], [], []
    DX = np.zeros((nx, nz))
    DX[:, :nx] = np.eye(nx)
    dpoints.append(DX)

    def udz(alpha):
        D = np.zeros((nm, nz))
        D[:, nx: nx + nm] = (1 - alpha) * np.eye(nm)
        D[:, nx + nm: nx + 2 * nm] = alpha * np.eye(nm)
        return D

    def inputs_dz(alpha):
        """d (u, k) / dz: the torques at segment fraction alpha, then k (N/m) if optimized."""
        D = udz(alpha)
        if ks is None:
            return D
        dk = np.zeros((1, nz))
        dk[0, -1] = STIFFNESS_SCALE
        return np.vstack([D, dk])

    for k in range(m):
        a, b, c = k / m, (k + 0.5) / m, (k + 1) / m
        ua, ub, uc = u0 + a * (u1 - u0), u0 + b * (u1 - u0), u0 + c * (u1 - u0)
        if not jacobian:
            k1 = nlp.xdot(p, x, ua, ks)
            k2 = nlp.xdot(p, x + 0.5 * dt * k1, ub, ks)
            k3 = nlp.xdot(p, x + 0.5 * dt * k2, ub, ks)
            k4 = nlp.xdot(p, x + dt * k3, uc, ks)
            x = x + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
            points.append(x)
            continue
        Ua, Ub, Uc = inputs_dz(a), inputs_dz(b), inputs_dz(c)
        k1, A1, B1, f1, F1x, F1u = nlp._xdot_jac(p, x, ua, ks)
        if k > 0:  # forces at the interior point (the state after substep k - 1)
            inner_f.append(f1)
            inner_df.append(F1x @ DX + F1u @ Ua)
        dk1 = A1 @ DX + B1 @ Ua
        x2 = x + 0.5 * dt * k1
        D2 = DX + 0.5 * dt * dk1 + 0.5 * np.outer(k1, ddt)
        k2, A2, B2, *_ = nlp._xdot_jac(p, x2, ub, ks)
        dk2 = A2 @ D2 + B2 @ Ub
        x3 = x + 0.5 * dt * k2
        D3 = DX + 0.5 * dt * dk2 + 0.5 * np.outer(k2, ddt)
        k3, A3, B3, *_ = nlp._xdot_jac(p, x3, ub, ks)
        dk3 = A3 @ D3 + B3 @ Ub
        x4 = x + dt * k3
        D4 = DX + dt * dk3 + np.outer(k3, ddt)
        k4, A4, B4, *_ = nlp._xdot_jac(p, x4, uc, ks)
        dk4 = A4 @ D4 + B4 @ Uc
        ksum = k1 + 2 * k2 + 2 * k3 + k4
        x = x + dt / 6.0 * ksum
        DX = DX + dt / 6.0 * (dk1 + 2 * dk2 + 2 * dk3 + dk4) + np.outer(ksum, ddt) / 6.0
        points.append(x)
        dpoints.append(DX)
    inner = points[1:-1]
    vals = [-points[-1]]
    jacs = [-dpoints[-1]] if jacobian else []
    if spec.power:
        mi = nlp.motor_idx[p]
        for k, xk in enumerate(points):
            alpha = k / m
            uk = u0 + alpha * (u1 - u0)
            vals.append(xk[nv:][mi] * uk)
            if jacobian:
                jacs.append(uk[:, None] * dpoints[k][nv + mi] + xk[nv:][mi][:, None] * udz(alpha))
    for k, xi in enumerate(inner):
        for r, j in enumerate(spec.knees):
            floor = bm.lower_limit[j] + (spec.knee_margin[r] if spec.knee_margin else 0.0)
            if j == spec.locking:
                floor = max(floor, float(nlp.lock_floor((spec.segment + (k + 1) / m) / S)))
            vals.append([xi[j] - floor])
            if jacobian:
                jacs.append(dpoints[k + 1][j][None])
    for k, xi in enumerate(inner):
        for j in spec.shins:
            vals.append([xi[j] - bm.lower_limit[j], bm.upper_limit[j] - xi[j]])
            if jacobian:
                jacs.append(np.vstack([dpoints[k + 1][j], -dpoints[k + 1][j]]))
    for k, xi in enumerate(inner):
        for t in spec.toes_in:
            vals.append([nlp.toe_state(xi, t)[0][1]])
            if jacobian:
                pin.computeJointJacobians(bm.model, nlp.data, xi[:nv])
                Jz = pin.getFrameJacobian(bm.model, nlp.data, bm.toe_frame[t], _LWA)[2]
                jacs.append((Jz @ dpoints[k + 1][:nv])[None])
    vmax = bm.velocity_limit
    for k, xi in enumerate(inner):  # motor rates within their limit (they would leak between nodes)
        for j in spec.rates:
            vals.append([vmax - xi[nv + j], vmax + xi[nv + j]])
            if jacobian:
                jacs.append(np.vstack([-dpoints[k + 1][nv + j], dpoints[k + 1][nv + j]]))
    if spec.contacts:  # ground forces at the interior points: pushing, inside the cone
        cone = nlp.cone
        for k, xi in enumerate(inner):
            if jacobian:
                f, df = inner_f[k], inner_df[k]
            else:
                f = nlp.forces(p, xi, u0 + ((k + 1) / m) * (u1 - u0), ks)
            for c in range(len(spec.contacts)):
                fx, fz = f[2 * c], f[2 * c + 1]
                vals.append([fz, *cone.rows(fx, fz)])
                if jacobian:
                    dfx, dfz = df[2 * c], df[2 * c + 1]
                    jacs.append(np.vstack([dfz, *cone.rows(dfx, dfz)]))
    out = np.concatenate([np.ravel(v) for v in vals])
    if not jacobian:
        return out
    return out, np.vstack(jacs)


class DefectRows(RowFamily):
    """Per shooting segment of a phase: its defect, power and interior path rows (one row block
    each, ``node`` = the segment index), with the defect's + x_{i+1} and the power rows' slack
    parts as linear blocks on the same rows."""

    family = "defect"

    def spec(self, p: int, i: int) -> SegmentSpec:
        """What segment i of phase p holds at its interior points (see :class:`SegmentSpec`).

        Free knees above their limit, free springs inside their stroke, toes off the ground above
        it, ground forces pushing and inside the friction cone (they would leak between nodes).
        An instant has none: its interior points are its nodes, the previous phase's end state."""
        nlp = self.nlp
        bm, ph, instant = nlp.bm, nlp.phases[p], nlp.instant[p]
        knees = [bm.idx(j) for j in bm.joint_names if j.startswith("knee_") and j not in ph.locked]
        shins = [bm.idx(j) for j in bm.joint_names if j.startswith("shin_") and j not in ph.locked]
        # (a toe that has just left the ground is checked from the first interior point:
        # it must lift, z ~ t^3 after a take-off, not dip before the next node)
        toes_in = [t for t in bm.toe_frame if t not in ph.contacts]
        if instant:
            knees, shins, toes_in = [], [], []
        rates = () if instant else tuple(int(j) for j in bm.motor_indices if bm.joint_names[j] not in ph.locked)
        contacts = () if instant else ph.constraints.contacts
        locking = bm.idx(ph.end.target) if ph.end.kind == "knee_lock" else -1
        margins = tuple(nlp.knee_margin(p, bm.joint_names[j]) for j in knees)
        return SegmentSpec(knees, shins, toes_in, contacts, nlp.has_power, i, locking, rates, margins)

    def point_fraction(self, i: int, k: int) -> float:
        """Phase fraction of interior point k (the end of substep k + 1) of segment i."""
        return (i + (k + 1) / self.nlp.opts.substeps) / self.nlp.opts.segments

    def interior_rows(self, p: int, i: int, spec: SegmentSpec) -> tuple[list[str], np.ndarray]:
        """Names and lower bounds of segment i's interior path rows, in :func:`segment_rows`' order.

        The bounds: a swing toe's clearance floor (m) and a grounded spring's floor off its stop (m)
        at the point's phase fraction; 0 for the others (a knee's floor is inside its row)."""
        nlp = self.nlp
        bm, ph = nlp.bm, nlp.phases[p]
        pts = range(nlp.opts.substeps - 1)
        rows: list[tuple[str, float]] = []
        pre = f"inner[{ph.name},{i},"
        rows += [(f"{pre}{k}].{bm.joint_names[j]}", 0.0) for k in pts for j in spec.knees]
        for k in pts:
            for j in spec.shins:
                name = bm.joint_names[j]
                rows.append((f"{pre}{k}].{name}_stop", float(nlp.spring_floor(p, name, self.point_fraction(i, k)))))
                rows.append((f"{pre}{k}].{name}_stroke", 0.0))
        rows += [(f"{pre}{k}].{t}_z", float(nlp.clearance_floor(ph, self.point_fraction(i, k))))
                 for k in pts for t in spec.toes_in]
        rows += [(f"{pre}{k}].{bm.joint_names[j]}_rate{sg}", 0.0) for k in pts for j in spec.rates
                 for sg in ("+", "-")]
        rows += [(f"{pre}{k}].{c}", 0.0) for k in pts for toe in spec.contacts
                 for c in (f"fz.{toe}", f"cone+.{toe}", f"cone-.{toe}")]
        return [n for n, _ in rows], np.array([lo for _, lo in rows])

    def build(self, asm: RowAssembler, p: int) -> None:
        for i in range(self.nlp.opts.segments):
            self.build_segment(asm, p, i)

    def build_segment(self, asm: RowAssembler, p: int, i: int):
        """Segment i's row block: x_{i+1} - RK4(x_i, u_i, u_{i+1}, T/S) = 0, the power rows
        power - (s+ - s-) = 0 at the substep points (RK part + linear part), the interior rows."""
        nlp = self.nlp
        bm, nx, ph = nlp.bm, nlp.nx, nlp.phases[p]
        X, U, it = nlp.X_idx[p], nlp.U_idx[p], nlp.T_idx[p]
        cols = nlp._with_k(np.concatenate([X[i], U[i], U[i + 1], [it]]))
        spec = self.spec(p, i)

        def rk(zz, p=p, spec=spec):
            return nlp.segment_rows(p, zz, spec)

        def rk_jac(zz, p=p, spec=spec):
            return nlp.segment_rows(p, zz, spec, jacobian=True)[1]

        names = [f"defect[{ph.name},{i}].{k}" for k in range(nx)]
        if spec.power:
            names += [f"power[{ph.name},{i},{k}].{bm.joint_names[mo]}" for k in range(nlp.opts.substeps + 1)
                      for mo in nlp.motor_idx[p]]
        npow = len(names) - nx
        inner_names, lo_inner = self.interior_rows(p, i, spec)
        lo_rk = np.concatenate([np.zeros(nx + npow), lo_inner])
        hi_rk = np.concatenate([np.zeros(nx + npow), np.full(len(inner_names), np.inf)])
        rb = self.add(asm, names + inner_names, cols, rk, lo_rk, hi_rk, phase=ph.name, node=i,
                      jac=rk_jac if nlp.opts.analytic_jacobian else None)
        asm.attach(rb, rb.rows[:nx], X[i + 1], np.eye(nx))
        if spec.power:
            # power - (s+ - s-) = 0; slacks ordered [point, motor, (+, -)]
            pairs = nlp.P_idx[p][i].reshape(npow, 2)
            for r, pair in zip(rb.rows[nx: nx + npow], pairs):
                asm.attach(rb, np.array([r]), pair, _SLACK_ROW)
        return rb
