"""A kinematic first guess for the gait NLP: legs sweeping symmetrically at the target speed.

Stance hip from +a to -a and swing hip from -a to +a over the step (rad), the stance knee
slightly bent where it is free, the stance springs compressed by the robot's weight (shared in
double support), a 5 ms swing-shin return where the schedule has one, the swing knee folding (a half sine) in the first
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
    short = [p.may_be_empty for p in phases]  # the springy swing-shin return: a few ms
    # a straight swing (the swing knee locked) comes late, when the swing leg is ahead enough to
    # clear the ground: as short as double support
    straight = [not d and "knee_right" in p.locked for d, p in zip(is_ds, phases)]
    n_ss = len(phases) - sum(is_ds) - sum(short) - sum(straight)
    t_short = 0.005
    t_brief = ds_fraction * T_step
    t_ss = (T_step - t_brief * (sum(is_ds) + sum(straight)) - t_short * sum(short)) / n_ss
    durations = [t_short if s else t_brief if (d or st) else t_ss for d, s, st in zip(is_ds, short, straight)]
    z = np.zeros(nlp.n)
    t0 = 0.0
    first_ss = next(i for i, (d, s, st) in enumerate(zip(is_ds, short, straight)) if not (d or s or st))
    # a swing knee that locks straight starts (released) and ends (locking) at 0
    swing_base = 0.0 if phases[first_ss].end.kind == "knee_lock" else stance_knee
    springs = {s.joint: s for s in bm.springs}
    k = next(iter(springs.values())).stiffness if springs else np.inf
    sag = bm.total_mass * bm.gravity / k  # m, a spring carrying the robot's weight
    stroke = bm.upper_limit[bm.idx("shin_left")] if "shin_left" in bm.index else 0.0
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
                    joints[j] = swing_base + swing_fold * np.sin(np.pi * min(1.0, (t0 + T * i / S) / sum(durations[: first_ss + 1])))
            for side, j in (("left", "shin_left"), ("right", "shin_right")):
                if j in bm.index and j not in ph.locked and (side == "left" or is_ds[p]):
                    joints[j] = min(sag / (2.0 if is_ds[p] else 1.0), stroke)
            q, _ = stance_state(bm, joints, {}, toe="toe_left")
            qs.append(q)
        qs = np.asarray(qs)
        vs = np.gradient(qs, T / S, axis=0)
        z[nlp.X_idx[p]] = np.hstack([qs, vs])
        t0 += T
    return np.clip(z, nlp.lower, nlp.upper)


def guess_from_gait(nlp: GaitNLP, gait, time_scale: float = 1.0) -> np.ndarray:
    """The NLP's durations, node states and node torques read off a gait file (``Gait``).

    Each phase's samples are interpolated linearly at the NLP's node times (the file's own
    nodes when it was written with the same number of segments). ``time_scale`` stretches the
    clock (durations x s, velocities / s): a gait of speed c0 becomes a guess for speed
    c0 / s with the same stride. Slacks are zero (see ``GaitNLP.with_slacks``).
    """
    bm, S = nlp.bm, nlp.opts.segments
    if gait.mechanism != bm.name or tuple(gait.joints) != tuple(bm.joint_names):
        gait = related_gait(nlp, gait)
    names = [p.name for p in nlp.phases]
    if [p.name for p in gait.phases] != names:
        raise ValueError(f"gait file phases {[p.name for p in gait.phases]} differ from the schedule's {names}")
    if not time_scale > 0:
        raise ValueError(f"time_scale must be positive, got {time_scale}")
    z = np.zeros(nlp.n)
    for p, gp in enumerate(gait.phases):
        t0, T = float(gp.t[0]), float(gp.t[-1] - gp.t[0])
        ts = t0 + T * np.arange(S + 1) / S
        q = np.column_stack([np.interp(ts, gp.t, gp.q[:, j]) for j in range(nlp.nv)])
        v = np.column_stack([np.interp(ts, gp.t, gp.v[:, j]) for j in range(nlp.nv)]) / time_scale
        u = np.column_stack([np.interp(ts, gp.t, gp.tau[:, j]) for j in nlp.motor_idx[p]])
        z[nlp.T_idx[p]] = T * time_scale
        z[nlp.X_idx[p]] = np.hstack([q, v])
        z[nlp.U_idx[p]] = u
    return z


def related_gait(nlp: GaitNLP, gait):
    """A gait of a related mechanism (rigid shins for springy ones) mapped onto this NLP's joints
    and phases, as a first guess: the springy ``kneed`` -> ``springy_shin`` and
    ``semi_compass`` -> ``semi_telescopic``.

    Joints the file lacks (the springs) are the stance spring's static sag (weight / stiffness,
    halved in double support) and 0 for the swing shin; a phase the file lacks is either the
    swing-shin return (the first 5 ms of the next phase) or a double support (the previous
    phase's last sample held for 0.02 s). Every phase of the file must be in the schedule.
    """
    from biped.control.gaitfile import GaitPhase

    bm = nlp.bm
    have = {p.name: p for p in gait.phases}
    names = [p.name for p in nlp.phases]
    extra = [j for j in gait.joints if j not in bm.index]
    if extra or not set(have) <= set(names) or not have:
        raise ValueError(f"gait file is for {gait.mechanism} with joints {list(gait.joints)} and phases "
                         f"{list(have)}, not {bm.name} (phases {names})")
    cols = [gait.joints.index(j) if j in gait.joints else -1 for j in bm.joint_names]
    k = bm.springs[0].stiffness if bm.springs else np.inf
    sag = bm.total_mass * bm.gravity / k

    def mapped(gp, ph, t_lo=None, t_hi=None):
        sel = np.ones(len(gp.t), dtype=bool)
        if t_lo is not None:
            sel = (gp.t >= t_lo - 1e-12) & (gp.t <= t_hi + 1e-12)
        n = int(sel.sum())
        q, v, tau = (np.zeros((n, bm.nv)) for _ in range(3))
        for j, c in enumerate(cols):
            if c >= 0:
                q[:, j], v[:, j], tau[:, j] = gp.q[sel, c], gp.v[sel, c], gp.tau[sel, c]
            elif bm.joint_names[j].startswith("shin_"):
                toe = "toe_" + bm.joint_names[j].split("_", 1)[1]
                if toe in ph.contacts and bm.joint_names[j] not in ph.locked:
                    q[:, j] = sag / len(ph.contacts)
        return GaitPhase(ph.name, ph.contacts, ph.locked, gp.t[sel], q, v, tau)

    out = []
    for i, ph in enumerate(nlp.phases):
        if ph.name in have:
            out.append(mapped(have[ph.name], ph))
        elif ph.may_be_empty:
            nxt = next(have[p.name] for p in nlp.phases[i + 1:] if p.name in have)
            out.append(mapped(nxt, ph, nxt.t[0], nxt.t[0] + 0.005))
        elif len(ph.contacts) == 2:
            prev = out[-1]
            t = prev.t[-1] + np.array([0.0, 0.02])
            out.append(GaitPhase(ph.name, ph.contacts, ph.locked, t, np.repeat(prev.q[-1:], 2, 0),
                                 np.repeat(prev.v[-1:], 2, 0), np.repeat(prev.tau[-1:], 2, 0)))
        else:
            raise ValueError(f"gait file of {gait.mechanism} has no phase to map onto {bm.name}'s {ph.name}")
    import dataclasses

    return dataclasses.replace(gait, mechanism=bm.name, joints=tuple(bm.joint_names), phases=out)
