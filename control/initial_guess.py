"""A kinematic first guess for the gait NLP: legs sweeping symmetrically at the target speed.

Stance hip from +a to -a and swing hip from -a to +a over the step (rad), the stance knee
slightly bent where it is free, the swing knee folding (a half sine) in the first
single-support phase and straight where it is locked; the base is solved from the stance toe
at the origin, velocities are finite differences of the node positions, torques zero and
slacks zero. It only has to be a starting point: the NLP makes it dynamic, periodic and exact.
"""

from __future__ import annotations

import numpy as np

from biped.control.transcription import GaitNLP
from biped.dynamics.initial import stance_state


def kinematic_guess(nlp: GaitNLP, half_angle: float = 0.22, stance_knee: float = 0.15,
                    swing_fold: float = 0.6, ds_fraction: float = 0.15) -> np.ndarray:
    bm, S = nlp.bm, nlp.opts.segments
    phases = nlp.phases
    L = bm.params.thigh.length + bm.params.shin.length
    stride = 2.0 * L * np.sin(half_angle)
    T_step = stride / nlp.opts.speed
    is_ds = [len(p.contacts) == 2 for p in phases]
    n_ss = len(phases) - sum(is_ds)
    durations = [T_step * (ds_fraction if d else (1.0 - ds_fraction * sum(is_ds)) / n_ss) for d in is_ds]
    z = np.zeros(nlp.n)
    t0 = 0.0
    first_ss = next(i for i, d in enumerate(is_ds) if not d)
    for p, ph in enumerate(phases):
        T = durations[p]
        z[nlp.T_idx[p]] = T
        qs = []
        for i in range(S + 1):
            s = (t0 + T * i / S) / T_step  # fraction of the step
            joints = {"hip_left": half_angle * (1 - 2 * s), "hip_right": -half_angle * (1 - 2 * s)}
            for side, j in (("left", "knee_left"), ("right", "knee_right")):
                if j in ph.locked or j not in bm.index:
                    joints[j] = 0.0
                elif side == "left" or is_ds[p]:
                    joints[j] = stance_knee
                else:
                    joints[j] = stance_knee + swing_fold * np.sin(np.pi * min(1.0, (t0 + T * i / S) / sum(durations[: first_ss + 1])))
            q, _ = stance_state(bm, joints, {}, toe="toe_left")
            qs.append(q)
        qs = np.asarray(qs)
        vs = np.gradient(qs, T / S, axis=0)
        z[nlp.X_idx[p]] = np.hstack([qs, vs])
        t0 += T
    return np.clip(z, nlp.lower, nlp.upper)
