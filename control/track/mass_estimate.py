"""Online estimate of the plant's mass scale from the measured motion (the controller's payload
adaptation; ``WBCGains.mass_rate``).

The plant's links may be heavier or lighter than the controller's model by one factor s (every
mass and rotational inertia: ``biped track --mass-scale``). Its dynamics in a single support are

    s (M qdd + h) = S^T tau + f_spring + J^T f + E^T lam,

M, h the model's mass matrix and bias forces (N m, N), J the stance toe's x-z Jacobian, E the
locked joints' rows. The contact force f and the lock torques lam are not measured; projecting on
directions n with J n = 0 and E n = 0 removes them. With the sagittal base (prismatic base_x,
base_z, so J = [I_2, J_q]), one such direction per free joint j is n_j = e_j - J_x,j e_x - J_z,j e_z:

    s a = b,    a = N^T (M qdd + h),    b = N^T (S^T tau + f_spring),

qdd taken as the measured velocity change over the tick (the torque is held through it). In
matrix form N^T = E_free (I - J^T S_b), E_free selecting the free joints and S_b the base rows.
The estimate is the exponentially forgotten least-squares ratio s = sum a.b / sum a.a (time
constant 1 / rate); it is 1 until a tenth of the time constant has been seen, and clipped to
[lo, hi]. One tick in ``every`` = 2 is sampled (500 Hz at 1 kHz: half the cost of every tick):
the step-ready springy_shin gait on the 10 % lighter plant walked 7 of 7 noisy walks sampling
every tick or one in 2, 5 of 7 sampling one in 10 (the README at 5a8fcbd, "Tracking controller").
Ticks in a double support, a hop, a fallback or across a phase switch are not used (their forces
are not the model's, or more than one toe's), nor a tick whose measured hip acceleration is more
than ``gate`` (m/s^2) off the one the controller planned: a force the model does not have (an
impulsive push: 0.5 N s in one tick is 125 m/s^2 on the 4 kg robot; a 10 % mass error moves it
by ~1 m/s^2), which would otherwise dominate the sums.
"""

from __future__ import annotations

import math

import numpy as np


class MassScaleEstimator:
    """The least-squares mass scale s of the plant against the model (dimensionless)."""

    def __init__(self, ix: int, iz: int, rate: float, dt: float, lo: float = 0.5, hi: float = 2.0,
                 gate: float = 10.0, every: int = 2):
        """``ix, iz``: the base_x, base_z velocity indices; ``rate`` (1/s): the forgetting rate;
        ``dt`` (s): the tick; ``lo``, ``hi``: the range s is clipped to; ``gate`` (m/s^2): the
        largest hip acceleration error of a tick that is used; ``every``: one tick in that many
        is sampled (:meth:`wants`)."""
        if not (math.isfinite(rate) and rate > 0.0):
            raise ValueError(f"mass_rate must be a finite rate > 0 (1/s), got {rate}")
        if not 0.0 < lo <= 1.0 <= hi:
            raise ValueError(f"need 0 < lo <= 1 <= hi for the mass scale's range, got {lo}, {hi}")
        self.ix, self.iz = ix, iz
        self.dt = float(dt)
        if not (isinstance(every, int) and every >= 1):
            raise ValueError(f"mass_sample_every: the mass estimate samples one tick in every N >= 1, got {every!r}")
        self.every = every
        self._count = 0
        self.forget = math.exp(-rate * dt * every)  # per sample
        self.min_weight = 0.1 / (rate * dt * every)  # samples: a tenth of the time constant before s moves
        self.inv_dt = 1.0 / self.dt
        self.lo, self.hi = float(lo), float(hi)
        if not gate > 0.0:
            raise ValueError(f"the mass estimate's gate must be > 0 m/s^2, got {gate}")
        self.gate = float(gate)
        self.s = 1.0
        self.saa = self.sab = 0.0
        self.weight = 0.0  # ticks seen, forgotten at the same rate
        self._pending = None  # the last tick's regressor: (key, N^T [M | h | y], v, planned hip acceleration)
        self._Z: np.ndarray | None = None  # scratch [M | h | tau + spring]
        # the base rows: a slice when they are adjacent (a list index costs ~1.5 us more)
        self._base = slice(ix, ix + 2) if iz == ix + 1 else [ix, iz]

    def wants(self) -> bool:
        """Whether this tick is one to sample (one in ``every``; counts the tick)."""
        self._count += 1
        if self._count < self.every:
            return False
        self._count = 0
        return True

    def hold(self, key, M: np.ndarray, h: np.ndarray, J: np.ndarray, free: np.ndarray, tau: np.ndarray,
             spring: np.ndarray, v: np.ndarray, qdd_plan: np.ndarray | None = None) -> None:
        """The tick's state and the torque it applies: M (nv x nv), h (nv, N m / N), J the stance
        toe's x-z rows (2 x nv), ``free`` the free joint indices (not the base, not locked), tau
        (nv, the applied torques, N m, zero on the unactuated joints), the spring forces (nv) and v
        (nv); ``qdd_plan`` (nv) the accelerations the controller planned (None: no gate).
        ``key``: what must be the same at the next tick for the pair to be used (mode, step).
        The arrays are read now, not kept."""
        nv = len(v)
        Z = self._Z
        if Z is None or Z.shape[0] != nv:
            Z = self._Z = np.empty((nv, nv + 2))
        Z[:, :nv] = M
        Z[:, nv] = h
        y = Z[:, nv + 1]
        np.add(tau, spring, out=y)
        # N^T [M | h | y] = [M | h | y][free] - J[:, free]^T [M | h | y][base rows]
        W = Z[free] - J[:, free].T @ Z[self._base]
        plan = None if qdd_plan is None else (qdd_plan.item(self.ix), qdd_plan.item(self.iz))
        self._pending = (key, W, v.copy(), plan)

    def drop(self) -> None:
        """The last tick is not usable (a fallback, a double support, a hop)."""
        self._pending = None

    def update(self, key, v: np.ndarray) -> float:
        """Take the velocity measured now (nv, m/s and rad/s) against the held tick's; returns s."""
        p, self._pending = self._pending, None
        if p is None or p[0] != key:
            return self.s
        _, W, v0, plan = p
        qdd = np.subtract(v, v0, out=v0)
        qdd *= self.inv_dt
        if plan is not None and max(abs(qdd.item(self.ix) - plan[0]), abs(qdd.item(self.iz) - plan[1])) > self.gate:
            return self.s
        nv = len(qdd)
        a = W[:, :nv] @ qdd
        a += W[:, nv]
        b = W[:, nv + 1]
        lam = self.forget
        self.saa = lam * self.saa + float(a @ a)
        self.sab = lam * self.sab + float(a @ b)
        self.weight = lam * self.weight + 1.0
        if self.weight >= self.min_weight and self.saa > 0.0:
            self.s = min(max(self.sab / self.saa, self.lo), self.hi)
        return self.s
