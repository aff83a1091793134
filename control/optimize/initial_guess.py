"""A kinematic first guess for the gait NLP: legs sweeping symmetrically at the target speed.

Stance hip from +a to -a and swing hip from -a to +a over the step (rad), the stance knee
slightly bent where it is free, the stance springs compressed by the robot's weight (shared in
double support; a spring whose stop ends the phase extends linearly to it), a 5 ms swing-shin return
where the schedule has one, the swing knee folding (a half sine) in the first
single-support phase and straight where it is locked; the base is solved from the stance toe
at the origin, velocities are finite differences of the node positions, torques zero and
slacks zero. It only has to be a starting point: the NLP makes it dynamic, periodic and exact.
"""

from __future__ import annotations

import numpy as np

from biped.control.optimize.nlp import GaitNLP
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
    t_short = 0.0 if any(nlp.instant) else 0.005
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
                    s_fold = min(1.0, (t0 + T * i / S) / sum(durations[: first_ss + 1]))
                    joints[j] = swing_base + swing_fold * np.sin(np.pi * s_fold)
            for side, j in (("left", "shin_left"), ("right", "shin_right")):
                if j in bm.index and j not in ph.locked and (side == "left" or is_ds[p]):
                    joints[j] = min(sag / (2.0 if is_ds[p] else 1.0), stroke)
                    if ph.end.kind == "joint_stop" and ph.end.target == j:  # extends to its stop
                        joints[j] *= 1.0 - i / S
            q, _ = stance_state(bm, joints, {}, toe="toe_left")
            qs.append(q)
        qs = np.asarray(qs)
        vs = np.gradient(qs, T / S, axis=0) if T > 0 else np.zeros_like(qs)
        z[nlp.X_idx[p]] = np.hstack([qs, vs])
        t0 += T
    if nlp.k_idx is not None:  # an optimized stiffness starts at the model's
        z[nlp.k_idx] = nlp.stiffness_variable(k)
    return np.clip(z, nlp.lower, nlp.upper)


def guess_from_gait(nlp: GaitNLP, gait, time_scale: float = 1.0) -> np.ndarray:
    """The NLP's durations, node states and node torques read off a gait file (``Gait``).

    Each phase's samples are interpolated linearly at the NLP's node times (the file's own
    nodes when it was written with the same number of segments). ``time_scale`` stretches the
    clock (durations x s, velocities / s): a gait of speed c0 becomes a guess for speed
    c0 / s with the same stride. Slacks are zero (see ``GaitNLP.with_slacks``).

    The file's spring stiffness (``springs[*].stiffness``) is the start of an optimized
    stiffness, clipped to its bounds (a rigid relative's file has none: the model's k). An NLP
    of a fixed k takes a file of another k as a guess only (the study's continuation in k):
    its dynamics are the NLP's k, re-solved from the file's states.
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
        if nlp.instant[p]:  # a phase of duration 0: every node is its first sample
            T = 0.0
        ts = t0 + T * np.arange(S + 1) / S
        q = np.column_stack([np.interp(ts, gp.t, gp.q[:, j]) for j in range(nlp.nv)])
        v = np.column_stack([np.interp(ts, gp.t, gp.v[:, j]) for j in range(nlp.nv)]) / time_scale
        u = np.column_stack([np.interp(ts, gp.t, gp.tau[:, j]) for j in nlp.motor_idx[p]] or [np.zeros((S + 1, 0))])
        z[nlp.T_idx[p]] = T * time_scale
        z[nlp.X_idx[p]] = np.hstack([q, v])
        z[nlp.U_idx[p]] = u
    if nlp.k_idx is not None:
        from biped.control.formats.gait import file_stiffness

        k = file_stiffness(gait)
        z[nlp.k_idx] = nlp.stiffness_variable(nlp.model_stiffness if k is None else k)
    return z


def related_gait(nlp: GaitNLP, gait):
    """A gait of a related mechanism (rigid shins for springy ones) mapped onto this NLP's joints
    and phases, as a first guess: the springy ``kneed`` -> ``springy_shin`` and
    ``semi_compass`` -> ``semi_telescopic``.

    Joints the file lacks (the springs) get their quasi-static deflection: a toe on the ground
    compresses its spring by the axial part of the rigid gait's ground force (N, from the
    related model's phase dynamics at each sample) over the stiffness, within the stroke; a free
    shin sits at its stop (0). The base is shifted so that the first stance toe stays where the
    rigid gait had it, and the spring and base rates are the finite differences of those
    positions. A phase the file lacks is either a phase the schedule allows to be empty (the
    first 5 ms of the next phase) or a double support (the previous phase's last sample held
    for 0.02 s). Every phase of the
    file must be in the schedule.
    """
    import dataclasses

    from biped.control.formats.gait import GaitPhase
    from biped.dynamics.model import load_model
    from biped.dynamics.phase import forward_dynamics

    bm = nlp.bm
    have = {p.name: p for p in gait.phases}
    names = [p.name for p in nlp.phases]
    extra = [j for j in gait.joints if j not in bm.index]
    if extra or not set(have) <= set(names) or not have:
        raise ValueError(f"gait file is for {gait.mechanism} with joints {list(gait.joints)} and phases "
                         f"{list(have)}, not {bm.name} (phases {names})")
    src = load_model(gait.mechanism, bm.params)
    if tuple(src.joint_names) != tuple(gait.joints):
        raise ValueError(f"gait file joints {list(gait.joints)} are not the {src.name} model's {list(src.joint_names)}")
    src_phase = {p.name: p for p in src.mechanism.phases}
    sd, td = src.create_data(), bm.create_data()
    cols = [gait.joints.index(j) if j in gait.joints else -1 for j in bm.joint_names]
    shins = [j for j in bm.joint_names if j.startswith("shin_")]
    k = {s.joint: s.stiffness for s in bm.springs}
    ix, iz = bm.idx("base_x"), bm.idx("base_z")

    def axial_force(q, f, toe):
        """N, the ground force on ``toe`` along its shin, towards the knee (it compresses the spring)."""
        side = toe.split("_", 1)[1]
        knee = src.model.getJointId(f"knee_{side}")
        p_toe = src.toe_position(sd, q, toe)  # runs the forward kinematics
        p_knee = sd.oMi[knee].translation[[0, 2]]
        a = (p_knee - p_toe) / np.linalg.norm(p_knee - p_toe)
        return float(f @ a)

    def mapped(gp, ph, t_lo=None, t_hi=None):
        sel = np.ones(len(gp.t), dtype=bool)
        if t_lo is not None:
            sel = (gp.t >= t_lo - 1e-12) & (gp.t <= t_hi + 1e-12)
        t = gp.t[sel]
        n = len(t)
        q, v, tau = (np.zeros((n, bm.nv)) for _ in range(3))
        for j, c in enumerate(cols):
            if c >= 0:
                q[:, j], v[:, j], tau[:, j] = gp.q[sel, c], gp.v[sel, c], gp.tau[sel, c]
        free = [j for j in shins if j not in ph.locked and "toe_" + j.split("_", 1)[1] in ph.contacts]
        if free:
            cset = src_phase[gp.name].constraints if gp.name in src_phase else None
            for r, kk in enumerate(np.flatnonzero(sel)):
                qs, vs, ts = gp.q[kk], gp.v[kk], gp.tau[kk]
                forces = forward_dynamics(src, sd, qs, vs, ts, cset).forces if cset is not None else None
                toe0 = src.toe_position(sd, qs, ph.contacts[0])
                for j in free:
                    toe = "toe_" + j.split("_", 1)[1]
                    if forces is None or toe not in cset.contacts:
                        continue
                    i = cset.contacts.index(toe)
                    fa = axial_force(qs, forces[2 * i: 2 * i + 2], toe)
                    q[r, bm.idx(j)] = float(np.clip(fa / k[j], 0.0, bm.upper_limit[bm.idx(j)]))
                shift = toe0 - bm.toe_position(td, q[r], ph.contacts[0])
                q[r, ix] += shift[0]
                q[r, iz] += shift[1]
            if n > 1:
                for j in [ix, iz] + [bm.idx(s) for s in free]:
                    v[:, j] = np.gradient(q[:, j], t)
        return GaitPhase(ph.name, ph.contacts, ph.locked, t, q, v, tau)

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
    return dataclasses.replace(gait, mechanism=bm.name, joints=tuple(bm.joint_names), phases=out)
