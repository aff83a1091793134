"""Independent planar Lagrangian model of the biped, for the tests (numpy only, no Pinocchio).

Everything here is derived from the parameter values and the conventions written in
``robots/generate.py``; nothing is read back from the URDF or the Pinocchio model, so comparing
this module with Pinocchio checks the URDF generation and the model building end to end.

Conventions (x forward, z up, ground at z = 0, SI units):

- ``base_x``, ``base_z`` = hip position (m); the torso is a point mass at the hip, no rotation.
- hip angle h (rad, + = thigh swings forward): thigh direction d1 = (sin h, -cos h).
- knee angle k (rad, + = flexion): shin absolute angle h - k, direction d2 = (sin(h-k), -cos(h-k)).
- thigh CoM = hip + com_thigh d1; knee = hip + L_thigh d1.
- rigid shin: CoM = knee + com_shin d2, toe = knee + L_shin d2.
- springy shin, compression s (m): upper CoM = knee + upper_com d2,
  lower CoM = knee + (L_shin - s - lower_com) d2, toe = knee + (L_shin - s) d2.
- pitch rate: thigh = hdot, shin parts = hdot - kdot.

T = 1/2 sum(m |v_c|^2 + I w^2) (Eq. 1), V = sum m g z_c + 1/2 k s^2 (Eq. 2/13).
Derivatives are central finite differences of these functions.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

SIDES = ("left", "right")
SPRINGY = ("springy_shin", "semi_telescopic")


def joint_names(mechanism: str) -> tuple[str, ...]:
    """The expected joint order (written from the spec, not read from the model)."""
    names = ["base_x", "base_z"]
    for side in SIDES:
        names += [f"hip_{side}", f"knee_{side}"]
        if mechanism in SPRINGY:
            names.append(f"shin_{side}")
    return tuple(names)


@dataclass(frozen=True)
class Body:
    name: str
    mass: float  # kg
    inertia: float  # kg m^2, pitch, about the CoM


class PlanarBiped:
    """FK, energies, mass matrix and bias forces of one mechanism from a RobotParams."""

    # step of the central differences used for the velocity Jacobians (FK is O(1) m)
    eps_jac = 1e-5
    # step of the central differences used for dM/dq, dT/dq, dV/dq
    eps_q = 1e-4

    def __init__(self, params, mechanism: str):
        self.p = params
        self.mechanism = mechanism
        self.springy = mechanism in SPRINGY
        self.names = joint_names(mechanism)
        self.nv = len(self.names)
        self.ix = {n: i for i, n in enumerate(self.names)}
        self.g = params.environment.gravity
        th, sh, sp = params.thigh, params.shin, params.springy_shin
        bodies = [Body("torso", params.torso.mass, 0.0)]
        for side in SIDES:
            bodies.append(Body(f"thigh_{side}", th.mass, th.inertia))
            if self.springy:
                bodies.append(Body(f"upper_{side}", sp.upper_mass, sp.upper_inertia))
                bodies.append(Body(f"lower_{side}", sp.lower_mass, sp.lower_inertia))
            else:
                bodies.append(Body(f"shin_{side}", sh.mass, sh.inertia))
        self.bodies = tuple(bodies)
        self.masses = np.array([b.mass for b in bodies])
        self.inertias = np.array([b.inertia for b in bodies])

    # ---- kinematics --------------------------------------------------------------------
    def _leg(self, q, side):
        p = self.p
        hip = np.array([q[self.ix["base_x"]], q[self.ix["base_z"]]])
        h = q[self.ix[f"hip_{side}"]]
        k = q[self.ix[f"knee_{side}"]]
        d1 = np.array([np.sin(h), -np.cos(h)])
        d2 = np.array([np.sin(h - k), -np.cos(h - k)])
        knee = hip + p.thigh.length * d1
        coms = [hip + p.thigh.com * d1]
        angles = [h]
        if self.springy:
            s = q[self.ix[f"shin_{side}"]]
            sp = p.springy_shin
            coms.append(knee + sp.upper_com * d2)
            coms.append(knee + (p.shin.length - s - sp.lower_com) * d2)
            angles += [h - k, h - k]
            toe = knee + (p.shin.length - s) * d2
        else:
            coms.append(knee + p.shin.com * d2)
            angles.append(h - k)
            toe = knee + p.shin.length * d2
        return coms, angles, toe, knee

    def fk(self, q):
        """(coms (nb, 2), pitch angles (nb,), toes {side: (x, z)})."""
        q = np.asarray(q, dtype=float)
        coms = [np.array([q[self.ix["base_x"]], q[self.ix["base_z"]]])]
        angles = [0.0]
        toes = {}
        for side in SIDES:
            c, a, toe, _knee = self._leg(q, side)
            coms += c
            angles += a
            toes[side] = toe
        return np.array(coms), np.array(angles), toes

    def toe(self, q, side):
        return self.fk(q)[2][side]

    def knee(self, q, side):
        return self._leg(np.asarray(q, dtype=float), side)[3]

    def jacobians(self, q):
        """Central-difference velocity Jacobians: Jc (nb, 2, nv) of the CoMs, Jw (nb, nv) of the angles."""
        q = np.asarray(q, dtype=float)
        nb = len(self.bodies)
        Jc = np.zeros((nb, 2, self.nv))
        Jw = np.zeros((nb, self.nv))
        e = self.eps_jac
        for j in range(self.nv):
            dq = np.zeros(self.nv)
            dq[j] = e
            cp, ap, _ = self.fk(q + dq)
            cm, am, _ = self.fk(q - dq)
            Jc[:, :, j] = (cp - cm) / (2 * e)
            Jw[:, j] = (ap - am) / (2 * e)
        return Jc, Jw

    # ---- energies ----------------------------------------------------------------------
    def kinetic(self, q, v):
        """T = 1/2 sum(m |v_c|^2 + I w^2), J."""
        Jc, Jw = self.jacobians(q)
        vc = Jc @ np.asarray(v, dtype=float)  # (nb, 2)
        w = Jw @ np.asarray(v, dtype=float)
        return 0.5 * float(np.sum(self.masses * np.sum(vc**2, axis=1)) + np.sum(self.inertias * w**2))

    def spring_energy(self, q):
        if not self.springy:
            return 0.0
        k = self.p.springy_shin.stiffness
        return float(sum(0.5 * k * q[self.ix[f"shin_{side}"]] ** 2 for side in SIDES))

    def potential(self, q):
        """V = sum m g z_c + 1/2 k s^2, J."""
        coms, _, _ = self.fk(q)
        return float(np.sum(self.masses * self.g * coms[:, 1])) + self.spring_energy(q)

    # ---- dynamics ----------------------------------------------------------------------
    def mass_matrix(self, q):
        """M = sum m Jc^T Jc + I Jw^T Jw, i.e. the Hessian of T in v."""
        Jc, Jw = self.jacobians(q)
        M = np.zeros((self.nv, self.nv))
        for b in range(len(self.bodies)):
            M += self.masses[b] * Jc[b].T @ Jc[b] + self.inertias[b] * np.outer(Jw[b], Jw[b])
        return M

    def mass_matrix_polarized(self, q):
        """M_ij from T alone by polarization: T(e_i + e_j) - T(e_i) - T(e_j) = M_ij."""
        n = self.nv
        I = np.eye(n)
        Td = np.array([self.kinetic(q, I[i]) for i in range(n)])  # = M_ii / 2
        M = np.zeros((n, n))
        for i in range(n):
            for j in range(n):
                M[i, j] = 2 * Td[i] if i == j else self.kinetic(q, I[i] + I[j]) - Td[i] - Td[j]
        return M

    def _grad(self, f, q):
        q = np.asarray(q, dtype=float)
        e = self.eps_q
        g = np.zeros(self.nv)
        for k in range(self.nv):
            dq = np.zeros(self.nv)
            dq[k] = e
            g[k] = (f(q + dq) - f(q - dq)) / (2 * e)
        return g

    def bias(self, q, v):
        """h(q, v) = Mdot v - dT/dq + dV/dq (V with the spring): M a + h = tau."""
        q = np.asarray(q, dtype=float)
        v = np.asarray(v, dtype=float)
        e = self.eps_q
        Mdot = np.zeros((self.nv, self.nv))
        for k in range(self.nv):
            dq = np.zeros(self.nv)
            dq[k] = e
            dM = (self.mass_matrix(q + dq) - self.mass_matrix(q - dq)) / (2 * e)
            Mdot += dM * v[k]
        dTdq = self._grad(lambda x: self.kinetic(x, v), q)
        dVdq = self._grad(self.potential, q)
        return Mdot @ v - dTdq + dVdq
