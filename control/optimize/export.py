"""From an NLP solution to a gait file: re-integrate every segment accurately and sample it.

Each shooting segment is integrated again from its node with scipy's DOP853 (rtol = atol =
1e-11) under the same torque (linear between the segment's two node knots), and sampled on the
global 1 kHz grid plus the node times. So the file's samples are the dynamics' own, its linear
torque interpolation is exactly the applied torque, and the figures it claims are recomputed
from its samples. The mismatch between each accurate segment end and the next node (the
shooting integrator's error) is reported as ``integration_defect``: a coarse transcription shows
up here, and is refined before export. An instant (a phase of duration 0, see
``TranscriptionOptions.instant_short``) is one sample: the state its event maps.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.integrate import solve_ivp

from biped.control.formats.gait import Gait, GaitPhase, gait_from_samples
from biped.control.optimize.nlp import GaitNLP


def segment_samples(nlp: GaitNLP, p: int, x0: np.ndarray, u0: np.ndarray, u1: np.ndarray, t0: float, h: float,
                    dt: float = 1e-3, rtol: float = 1e-11, atol: float = 1e-11, k: float | None = None):
    """Accurate integration of one segment (springs of stiffness k, N/m; None: the model's);
    returns (t samples, x samples, u samples, x_end)."""

    def rhs(t, x):
        s = (t - t0) / h
        return nlp.xdot(p, x, u0 + s * (u1 - u0), k)

    k0 = math.floor(t0 / dt + 1e-9) + 1
    grid = [k * dt for k in range(k0, math.ceil((t0 + h) / dt)) if t0 + 1e-9 < k * dt < t0 + h - 1e-9]
    ts = np.array([t0] + grid)
    sol = solve_ivp(rhs, (t0, t0 + h), x0, method="DOP853", rtol=rtol, atol=atol, dense_output=True)
    if sol.status != 0:
        raise RuntimeError(f"re-integration failed: {sol.message}")
    xs = np.array([x0] + [sol.sol(t) for t in grid])
    us = u0[None, :] + ((ts - t0) / h)[:, None] * (u1 - u0)[None, :]
    return ts, xs, us, sol.y[:, -1]


def export_gait(nlp: GaitNLP, z: np.ndarray, urdf: str, extra: dict | None = None) -> tuple[Gait, float]:
    """The gait file of solution ``z`` and the largest node mismatch of the accurate re-integration.

    An optimized stiffness (``TranscriptionOptions.stiffness_bounds``) is the file's: its samples
    are the dynamics of that k and its ``springs[*].stiffness`` record it."""
    S, nv = nlp.opts.segments, nlp.nv
    bm = nlp.model_at(z)  # the model with z's springs
    k = nlp.stiffness(z) if nlp.k_idx is not None else None
    phases: list[GaitPhase] = []
    defect = 0.0
    t = 0.0
    sol = nlp.unpack(z)
    for p, ph in enumerate(nlp.phases):
        T, X, U = sol[p]
        if nlp.instant[p]:  # a phase of duration 0: its one sample, the state its event maps
            for i in range(S):
                defect = max(defect, float(np.max(np.abs(X[i + 1] - X[i]))))
            phases.append(GaitPhase(ph.name, ph.contacts, ph.locked, np.array([t]), X[:1, :nv].copy(),
                                    X[:1, nv:].copy(), np.zeros((1, nv))))
            continue
        h = T / S
        tt, xx, uu = [], [], []
        for i in range(S):
            ts, xs, us, x_end = segment_samples(nlp, p, X[i], U[i], U[i + 1], t + i * h, h, k=k)
            tt.append(ts)
            xx.append(xs)
            uu.append(us)
            defect = max(defect, float(np.max(np.abs(x_end - X[i + 1]))))
        # the phase's last sample: the accurate end of its last segment (the pre-event state)
        tt.append(np.array([t + T]))
        xx.append(x_end[None, :])
        uu.append(U[S][None, :])
        ts, xs, us = np.concatenate(tt), np.vstack(xx), np.vstack(uu)
        tau = np.zeros((len(ts), nv))
        tau[:, nlp.motor_idx[p]] = us
        phases.append(GaitPhase(ph.name, ph.contacts, ph.locked, ts, xs[:, :nv], xs[:, nv:], tau))
        t += T
    g = gait_from_samples(bm, phases, urdf, extra)
    g.extra["integration_defect"] = defect
    return g, defect


def export_members(nlp, z: np.ndarray, urdf: str) -> tuple[list[dict], float]:
    """A MultiPlantNLP's members other than the nominal as gait-file ``members`` records
    (:func:`biped.control.formats.gait.member_record`), each exported like the nominal
    (:func:`export_gait` on its own robot), and their largest integration defect."""
    from biped.control.formats.gait import member_record

    records, defect = [], 0.0
    for i, (member, s) in enumerate(zip(nlp.members, nlp.scales)):
        if i == nlp.nominal_index:
            continue
        g, d = export_gait(member, nlp.member_z(z, i), urdf)
        records.append(member_record(g, s))
        defect = max(defect, d)
    return records, defect
