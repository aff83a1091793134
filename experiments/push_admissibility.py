"""Which instants of a gait's single support can take an impulsive hip push, and of which sign.

A push of P N s on the hip at an instant is a plastic impact (`dynamics/plant.py:Plant.push`):
the stance toe, where it is pressed, needs its ground impulse inside the friction cone (else
`push_slip`), and, where it would be pulled, lets go and must rise (else `push`); a release whose
hop would be negligible (`Tolerances.hop_tol`) is held instead, and then slips. :func:`scan`: at
every 1 ms sample of each single-support phase of a gait file, a plant started there (the sample's
velocity projected onto the phase's constraints, the gait's torque held) takes a push of +P and,
afresh, of -P. Per phase: how many samples survive the forward push, the backward one, and both
(the plant's verdict at the push; what the walk does after it is for :func:`push_walk`), and the
failures; the ratio |L_x| / |L_z| of the held ground impulse of the sign that presses the toe (the
cone needs <= mu; `dynamics/impact.py:push_response`, a function of the configuration alone) and
its largest size |L| (N s); where the pressing push fails, how far and how long the toe would slide
were its contact Coulomb friction (an estimate, :func:`coulomb_slide`: the plant has no sliding
contact, a toe out of the cone is a failure), the largest over the phase; and, behind a free
springy shin, the shin's largest angle from the vertical (deg): a free spring passes no impulse
along the shin (the lower shin's axial momentum stays zero while its toe is held), so the toe's
impulse is perpendicular to the shin, |L_x| / |L_z| = cot(angle), inside the cone only beyond
atan(1 / mu) (51.3 deg for mu = 0.8): the sign that presses the toe slips at every instant.

:func:`push_walks` walks each gait closed loop (:func:`biped.experiments.robustness.run_walk`, the
gait file's tracking gains, no noise) with a push of +P and of -P at t = 1 s + i DT over one step
(the push time of the robustness bench, and the instants after it), on an executor; with a results
file each walk is written to it as it returns and a rerun skips it. :func:`run_scans` runs the
scans on an executor. Used by ``bench/push_admissibility.py``, which prints the lines of
:func:`scan_line` and :func:`walk_lines`.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import Executor
from pathlib import Path

import numpy as np
import pinocchio as pin

from biped.experiments.bench_runs import ResultsFile, parse_walk
from biped.experiments.robustness import WALK_FIELDS, gait_file, run_walk


def sliding_push(bm, data, q, v, cset, toe: str, impulse: float):
    """The hip push of ``impulse`` N s as a sliding impact of the held ``toe`` (Coulomb friction):
    the toe held vertically, its tangential impulse on the cone's edge against the slide,
    L_x = -s mu L_z, the rest of ``cset`` held. Returns (v_plus, L_z in N s, s = +-1, the
    system's matrix [M, -(J_z - s mu J_x)^T, -J_o^T; J_z; J_o]) for the slide direction s whose
    solution is consistent (L_z >= 0, the toe sliding towards s), or None (the toe does not slide
    pressed: it lifts, or sticks). Runs the kinematics at q."""
    from biped.dynamics.constraints import constraint_jacobian
    from biped.robots.mechanisms import ConstraintSet

    nv, mu, model = bm.nv, bm.friction, bm.model
    others = ConstraintSet(tuple(c for c in cset.contacts if c != toe), cset.locked)
    M = pin.crba(model, data, q)
    pin.computeJointJacobians(model, data, q)
    pin.updateFramePlacements(model, data)
    jx, _, jz = pin.getFrameJacobian(model, data, bm.toe_frame[toe], pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)[:3]
    jo = constraint_jacobian(bm, data, others)
    m = jo.shape[0]
    push = np.zeros(nv)
    push[bm.idx("base_x")] = impulse
    for s in (1.0, -1.0):
        K = np.zeros((nv + 1 + m, nv + 1 + m))
        K[:nv, :nv] = M
        K[:nv, nv] = -(jz - s * mu * jx)
        K[:nv, nv + 1:] = -jo.T
        K[nv, :nv] = jz
        K[nv + 1:, :nv] = jo
        sol = np.linalg.solve(K, np.concatenate([M @ v + push, np.zeros(1 + m)]))
        v_plus, lz = sol[:nv], float(sol[nv])
        if lz >= 0.0 and s * float(jx @ v_plus) > 0.0:
            return v_plus, lz, s, K
    return None


def coulomb_slide(bm, data, q, v, tau, cset, toe: str, impulse: float) -> tuple[float, float] | None:
    """(m, s): how far and how long the held ``toe`` would slide after a hip push of ``impulse``
    N s were its contact Coulomb friction, not a stick-or-fail cone; None if it would not slide
    pressed (:func:`sliding_push`).

    An estimate, not the plant: the sliding impact, then the slide at the post-impact state's
    deceleration (the toe held vertically, friction -s mu f_z, the rest of ``cset`` held, the
    gait's torque ``tau``), taken constant until the toe stops: (inf, inf) if friction does not
    decelerate it. Meaningful for a short slide (the state barely moves meanwhile).
    """
    from biped.dynamics.constraints import constraint_drift
    from biped.robots.mechanisms import ConstraintSet

    hit = sliding_push(bm, data, q, v, cset, toe, impulse)
    if hit is None:
        return None
    v_plus, _, s, K = hit
    nv, model = bm.nv, bm.model
    frame = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
    fid = bm.toe_frame[toe]
    others = ConstraintSet(tuple(c for c in cset.contacts if c != toe), cset.locked)
    jx = pin.getFrameJacobian(model, data, fid, frame)[0]
    u = float(jx @ v_plus)  # m/s, the toe's slide velocity after the push
    pin.forwardKinematics(model, data, q, v_plus, np.zeros(nv))
    pin.updateFramePlacements(model, data)
    drift = pin.getFrameClassicalAcceleration(model, data, fid, frame).linear
    rhs = np.concatenate([tau + bm.spring_force(q, v_plus) - pin.nonLinearEffects(model, data, q, v_plus),
                          [-drift[2]], -constraint_drift(bm, data, others)])
    qdd = np.linalg.solve(K, rhs)[:nv]
    a = float(jx @ qdd + drift[0])  # m/s^2, the toe's tangential acceleration while it slides
    if s * a >= 0.0:
        return math.inf, math.inf
    return u * u / (2.0 * abs(a)), abs(u / a)


def scan(path: str, impulse: float = 0.5) -> list[dict]:
    """One row per single-support phase of the gait file at ``path``; pushes of +-``impulse`` N s."""
    from biped.control.formats.gait import model_for_gait, read_gait
    from biped.dynamics.impact import impact_map, push_response
    from biped.dynamics.model import load_model
    from biped.dynamics.plant import Plant

    gait = read_gait(gait_file(path))
    bm = model_for_gait(load_model(gait.mechanism), gait)
    data = bm.model.createData()
    rows = []
    for k, phase in enumerate(bm.mechanism.phases):
        if len(phase.contacts) != 1:
            continue
        cset, toe = phase.constraints, phase.contacts[0]
        spring = "shin_" + toe.removeprefix("toe_")
        free_spring = spring in bm.joint_names and spring not in cset.locked
        fwd = bwd = both = 0
        ratios, angles, failures, sizes, slides = [], [], {}, [], []
        ph = gait.phases[k]
        for q, v, tau in zip(ph.q, ph.v, ph.tau):
            v = impact_map(bm, data, q, v, cset).v_plus  # the samples hold the contact to ~1e-6 m/s
            ok = []
            for sign in (1.0, -1.0):
                plant = Plant(bm, q, v, start_phase=k)
                plant.advance(tau, 0.0)  # holds the torque (canonical = physical at step 0)
                plant.push(sign * impulse)
                ok.append(plant.failed is None)
                if plant.failed is not None:
                    key = ("+" if sign > 0 else "-") + plant.failed.name
                    failures[key] = failures.get(key, 0) + 1
            fwd, bwd, both = fwd + ok[0], bwd + ok[1], both + (ok[0] and ok[1])
            r = push_response(bm, data, q, cset, toe)  # runs the kinematics at q
            lx, lz = r.held
            if not ok[0 if lz > 0 else 1]:  # the pressing push failed: how far would a Coulomb toe slide
                slide = coulomb_slide(bm, data, q, v, tau, cset, toe, impulse if lz > 0 else -impulse)
                if slide is not None:
                    slides.append(slide)
            sizes.append(impulse * math.hypot(lx, lz))
            ratios.append(abs(lx) / abs(lz) if lz else math.inf)
            if free_spring:  # the shin's axis: the toe's velocity per unit compression rate
                a = pin.getFrameJacobian(bm.model, data, bm.toe_frame[toe], pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
                ax, az = a[0, bm.idx(spring)], a[2, bm.idx(spring)]
                angles.append(math.degrees(math.atan2(abs(ax), abs(az))))
        rows.append({"gait": path, "phase": phase.name, "samples": len(gait.phases[k].q), "forward": fwd,
                     "backward": bwd, "both": both, "failures": failures, "ratio_min": float(np.min(ratios)),
                     "ratio_median": float(np.median(ratios)),
                     "held_max": max(sizes),
                     "slide_max": max(d for d, _ in slides) if slides else None,
                     "slide_time_max": max(t for _, t in slides) if slides else None,
                     "shin_angle_max": max(angles) if angles else None, "friction": bm.friction})
    return rows


def push_walk(path: str, t: float, impulse: float, steps: int) -> dict:
    """One closed-loop walk of the gait file at ``path`` with an impulsive hip push of ``impulse``
    N s at ``t`` s (:func:`biped.experiments.robustness.run_walk`)."""
    row = run_walk(path, f"push {impulse:+g} N s at {t:.3f} s", {"push_time": t, "push_impulse": impulse}, None,
                   steps)
    return {**row, "t": t, "impulse": impulse}


def step_duration(path: str) -> float:
    """s, one step of the gait file at ``path`` (the sum of its phases' durations)."""
    from biped.control.formats.gait import read_gait

    return float(sum(ph.t[-1] - ph.t[0] for ph in read_gait(gait_file(path)).phases))


def push_times(path: str, every: float, steps: int) -> np.ndarray:
    """s, the push instants of :func:`push_walks` for the gait file at ``path``: 1 s + i ``every``
    over one step; a ValueError if a walk of ``steps`` steps ends less than two steps past the last."""
    T = step_duration(path)
    times = 1.0 + np.arange(0.0, T, every)
    if times[-1] + 2 * T > steps * T:  # a walk that ends before the push (or just after it) says nothing
        raise ValueError(f"--walk-steps {steps}: too few to walk two steps past a push at {times[-1]:.3f} s "
                         f"(steps of {T:.3f} s)")
    return times


def run_scans(executor: Executor, paths: Sequence[str], impulse: float = 0.5) -> Iterator[list[dict]]:
    """:func:`scan` of every gait file on ``executor``, all submitted at once; yields each file's
    rows in the order of ``paths``."""
    futures = [executor.submit(scan, path, impulse) for path in paths]
    for fut in futures:
        yield fut.result()


# the columns of a push walks' results file: a walk's row and its push
PUSH_WALK_FIELDS = [*WALK_FIELDS, "t", "impulse"]


def _walk_key(row: dict) -> tuple[str, float, float]:
    return row["gait"], round(float(row["t"]), 9), float(row["impulse"])


def _parse_push_walk(row: dict) -> dict:
    r = parse_walk(row)
    r["t"], r["impulse"] = float(r["t"]), float(r["impulse"])
    return r


def push_walks(executor: Executor, paths: Sequence[str], impulse: float, every: float, steps: int,
               out_csv: str | Path | None = None, fresh: bool = False,
               walk: Callable[..., dict] = push_walk) -> Iterator[tuple[str, np.ndarray, list[dict]]]:
    """The walks of every gait file with pushes of +-``impulse`` N s at :func:`push_times`
    (``walk(path, t, impulse, steps)``, :func:`push_walk`), all submitted at once; yields (path,
    push times, rows: each time's push of + then of -) per file in the order of ``paths``. With
    ``out_csv`` each walk is written to it as it returns (a
    :class:`~biped.experiments.bench_runs.ResultsFile`) and a rerun with the same steps skips it."""
    times = {path: push_times(path, every, steps) for path in paths}  # every file checked before a walk
    jobs = {path: [(path, float(t), sign * impulse) for t in times[path] for sign in (1.0, -1.0)] for path in paths}
    keys = [(p, round(t, 9), i) for js in jobs.values() for p, t, i in js]
    store = None if out_csv is None else ResultsFile(out_csv, PUSH_WALK_FIELDS, _walk_key, _parse_push_walk,
                                                      config={"steps": steps}, fresh=fresh, order=lambda _: keys)
    futures = {job: executor.submit(walk, *job, steps) for js in jobs.values() for job in js
               if store is None or (job[0], round(job[1], 9), job[2]) not in store}
    for path in paths:
        rows = []
        for job in jobs[path]:
            if job in futures:
                row = futures[job].result()
                if store is not None:
                    store.add(row)
            else:
                row = store.get((job[0], round(job[1], 9), job[2]))
            rows.append(row)
        yield path, times[path], rows


SCAN_HEADER = (f"{'gait':40s} {'phase':24s} {'samples':>7s} {'+ ok':>5s} {'- ok':>5s} {'both':>5s}  "
               "pressing |Lx|/|Lz| min / median  held |L| max  Coulomb slide max  free shin from vertical, max"
               "   failures")


def scan_line(r: dict) -> str:
    """One row of :func:`scan` as a line under :data:`SCAN_HEADER`."""
    shin = (f"{r['shin_angle_max']:.1f} deg (cone needs >= "
            f"{math.degrees(math.atan(1.0 / r['friction'])):.1f})" if r["shin_angle_max"] is not None else "-")
    slide = (f"{r['slide_max'] * 1e6:6.1f} um {r['slide_time_max'] * 1e3:4.2f} ms"
             if r["slide_max"] is not None else "-")
    fails = ", ".join(f"{n} x{c}" for n, c in sorted(r["failures"].items()))
    return (f"{r['gait']:40s} {r['phase']:24s} {r['samples']:7d} {r['forward']:5d} {r['backward']:5d} "
            f"{r['both']:5d}  {r['ratio_min']:8.3f} / {r['ratio_median']:7.3f}  {r['held_max']:8.4f} N s  "
            f"{slide:17s}  {shin:34s} {fails}")


def walk_lines(path: str, times: np.ndarray, rows: list[dict], impulse: float, every: float, steps: int) -> list[str]:
    """A gait file's push walks (:func:`push_walks`) as printed lines: the walks, each outcome, the
    count per outcome."""
    def end(r: dict) -> str:
        return "walked" if r["steps"] >= steps and not r["fell"] else f"{r['steps']} {r['failure']}"

    lines = [f"{path}: {len(rows)} walks, pushes of +-{impulse:g} N s at {times[0]:.3f}..{times[-1]:.3f} s "
             f"every {every:g} s, {steps} steps each"]
    lines += [f"  t {r['t']:.3f} s  {r['impulse']:+g} N s: {end(r)}" for r in rows]
    count = Counter("walked" if r["steps"] >= steps and not r["fell"] else r["failure"] for r in rows)
    lines.append("  " + ", ".join(f"{name} x{n}" for name, n in count.most_common()))
    return lines


__all__ = ["PUSH_WALK_FIELDS", "SCAN_HEADER", "coulomb_slide", "push_times", "push_walk", "push_walks", "run_scans",
           "scan", "scan_line", "sliding_push", "step_duration", "walk_lines"]
