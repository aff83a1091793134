"""Motor energy and cost of transport, exactly as the paper's Eq. 11-12.

    W_total = sum over motors i of  integral_0^t_step |thetadot_i u_i| dt        (J)   Eq. 11
    COT     = W_total / (m_total g a)                                             (-)   Eq. 12

with ``a`` the stride (m): the hip's forward advance over the step. Negative motor power is
counted as a cost too (no regeneration), as the absolute value in Eq. 11 says.
"""

from __future__ import annotations

import numpy as np


def motor_work(t: np.ndarray, rates: np.ndarray, torques: np.ndarray) -> np.ndarray:
    """Per-motor work (J) by the trapezoid rule over samples.

    ``t`` (N,) s; ``rates`` (N, m) rad/s; ``torques`` (N, m) N m. Samples may repeat a time (a
    phase boundary): the zero-width interval adds nothing.
    """
    t = np.asarray(t, dtype=float)
    p = np.abs(np.asarray(rates, dtype=float) * np.asarray(torques, dtype=float))
    if t.ndim != 1 or p.shape[0] != t.shape[0]:
        raise ValueError(f"motor_work: {t.shape[0]} times but {p.shape[0]} samples")
    if np.any(np.diff(t) < 0):
        raise ValueError("motor_work: times must not decrease")
    return 0.5 * np.sum((p[1:] + p[:-1]) * np.diff(t)[:, None], axis=0)


def cost_of_transport(work: float, mass: float, gravity: float, stride: float) -> float:
    """Eq. 12: COT = W / (m g a); dimensionless (J / (N m))."""
    if not stride > 0.0:
        raise ValueError(f"cost_of_transport: the stride must be positive, got {stride} m")
    return float(work) / (mass * gravity * stride)
