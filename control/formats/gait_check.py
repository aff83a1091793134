"""Checks a reader runs on a gait file: open-loop re-simulation and path constraints on samples.

- :func:`resimulation_error`: from a recorded sample, integrate the dynamics open loop for a
  horizon (20 ms by default) with the file's torques (linear between samples), through the
  phase boundaries with the schedule's event maps, and compare with the recorded samples.
  A file whose trajectory is the dynamics' own stays within 1e-4 (m, rad) and 1e-3 (m/s, rad/s).
- :func:`path_violations`: normal forces >= 0, friction cone, toes not in contact above the
  ground, torque and rate limits and joint ranges, evaluated on every sample (not only on the
  optimizer's nodes, between which constraints can leak).
- :func:`lock_violations`: the locked joints' forces against their declared locks
  (:meth:`biped.robots.mechanisms.Lock.force_bounds`: a stop only pushes, force >= 0; a latch
  holds within its capacity), on every sample: the worst sample of each (phase, joint) outside
  its bounds by more than ``tol``, naming the joint, the phase and the force.

Both run the dynamics of the file's springs: a file whose stiffness differs from the model's (a
co-optimized k, ``springs[*].stiffness``) is checked on the model with the file's stiffness
(:func:`biped.control.formats.gait.model_for_gait`); springs that differ otherwise are refused.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.integrate import solve_ivp

from biped.control.formats.gait import Gait, model_for_gait
from biped.dynamics.impact import impact_map
from biped.dynamics.model import BipedModel
from biped.dynamics.phase import forward_dynamics
from biped.robots.mechanisms import swap_name


@dataclass(frozen=True)
class ResimulationError:
    position: float  # m / rad, largest |q_sim - q_file|
    velocity: float  # m/s / rad/s, largest |v_sim - v_file|
    worst_start: tuple[int, int]  # (phase index, sample index) of the worst start


def _phase_rhs(bm: BipedModel, data, gait: Gait, p: int):
    ph = gait.phases[p]
    cset = bm.mechanism.phases[p].constraints
    nv = bm.nv

    def rhs(t, x):
        tau = np.array([np.interp(t, ph.t, ph.tau[:, j]) for j in range(nv)])
        acc = forward_dynamics(bm, data, x[:nv], x[nv:], tau, cset)
        return np.concatenate([x[nv:], acc.qdd])

    return rhs


def resimulate_from(bm: BipedModel, gait: Gait, p: int, k: int, horizon: float = 0.02) -> tuple[float, float]:
    """Largest position and velocity error over ``horizon`` s from sample k of phase p."""
    bm = model_for_gait(bm, gait)
    data = bm.create_data()
    nv = bm.nv
    ph = gait.phases[p]
    x = np.concatenate([ph.q[k], ph.v[k]])
    t = float(ph.t[k])
    t_stop = t + horizon
    dq = dv = 0.0
    while True:
        ph = gait.phases[p]
        t_end = min(t_stop, float(ph.t[-1]))
        sel = (ph.t > t + 1e-12) & (ph.t <= t_end + 1e-12)
        if t_end > t:
            sol = solve_ivp(_phase_rhs(bm, data, gait, p), (t, t_end), x, method="DOP853", rtol=1e-11, atol=1e-11,
                            dense_output=True)
            if sol.status != 0:
                raise RuntimeError(f"re-simulation failed in {ph.name}: {sol.message}")
            for tt, q_rec, v_rec in zip(ph.t[sel], ph.q[sel], ph.v[sel]):
                xs = sol.sol(tt)
                dq = max(dq, float(np.max(np.abs(xs[:nv] - q_rec))))
                dv = max(dv, float(np.max(np.abs(xs[nv:] - v_rec))))
            x = sol.y[:, -1]
        t = t_end
        if t_stop <= float(ph.t[-1]) + 1e-12 or p + 1 >= len(gait.phases):
            return dq, dv
        if bm.mechanism.phases[p].end.kind != "take_off":
            # the schedule's impact map as it is (admissibility is checked on the file, not here)
            res = impact_map(bm, data, x[:nv], x[nv:], bm.mechanism.impact_constraints(p))
            x = np.concatenate([x[:nv], res.v_plus])
        p += 1
        nxt = gait.phases[p]
        dq = max(dq, float(np.max(np.abs(x[:nv] - nxt.q[0]))))
        dv = max(dv, float(np.max(np.abs(x[nv:] - nxt.v[0]))))
        t = float(nxt.t[0])


def resimulation_error(bm: BipedModel, gait: Gait, every: int = 25, horizon: float = 0.02) -> ResimulationError:
    """Re-simulate from every ``every``-th sample of each phase (and each phase's first sample)."""
    bm = model_for_gait(bm, gait)
    worst = (0.0, 0.0, (0, 0))
    for p, ph in enumerate(gait.phases):
        for k in sorted(set(range(0, len(ph.t), every)) | {0}):
            dq, dv = resimulate_from(bm, gait, p, k, horizon)
            if dq + dv > worst[0] + worst[1]:
                worst = (dq, dv, (p, k))
    return ResimulationError(*worst)


def path_violations(bm: BipedModel, gait: Gait) -> dict[str, float]:
    """Largest violation of each path constraint over all samples (0 where it holds)."""
    bm = model_for_gait(bm, gait)
    data = bm.create_data()
    cone = bm.cone  # the physical cone of the file's robot
    out = {"normal_force": 0.0, "friction_cone": 0.0, "toe_height": 0.0, "torque": 0.0, "rate": 0.0,
           "joint_range": 0.0}
    mot = bm.motor_indices
    lo, hi = bm.lower_limit, bm.upper_limit
    legs = np.array([not n.startswith("base_") for n in bm.joint_names])
    for p, ph in enumerate(gait.phases):
        sched = bm.mechanism.phases[p]
        cset = sched.constraints
        for k in range(len(ph.t)):
            q, v, tau = ph.q[k], ph.v[k], ph.tau[k]
            acc = forward_dynamics(bm, data, q, v, tau, cset)
            last = k == len(ph.t) - 1
            for i, toe in enumerate(cset.contacts):
                fx, fz = acc.forces[2 * i], acc.forces[2 * i + 1]
                out["normal_force"] = max(out["normal_force"], -fz)
                if not (last and sched.end.kind == "take_off" and sched.end.target == toe):
                    out["friction_cone"] = max(out["friction_cone"], -cone.margin_of(fx, fz))
            for toe in bm.toe_frame:
                if toe not in cset.contacts:
                    out["toe_height"] = max(out["toe_height"], -float(bm.toe_position(data, q, toe)[1]))
            out["torque"] = max(out["torque"], float(np.max(np.abs(tau[mot]))) - bm.torque_limit)
            out["rate"] = max(out["rate"], float(np.max(np.abs(v[mot]))) - bm.velocity_limit)
            out["joint_range"] = max(out["joint_range"], float(np.max((lo - q)[legs])), float(np.max((q - hi)[legs])))
    return {k: max(0.0, v) for k, v in out.items()}


@dataclass(frozen=True)
class LockViolation:
    """The worst sample of one locked joint in one phase whose lock force leaves its lock's bounds."""

    phase: str
    joint: str  # canonical name (stance leg = left)
    kind: str  # "stop" or "latch"
    force: float  # N m / N, the lock's force on the joint there (+ = the joint's + direction)
    bound: float  # N m / N, the bound it crosses (0 for a stop; -capacity or capacity for a latch)
    t: float  # s, the sample's time
    sample: int

    @property
    def excess(self) -> float:
        return abs(self.force - self.bound)

    def message(self) -> str:
        what = ("a stop pulls" if self.kind == "stop" else
                f"a latch of capacity {abs(self.bound):g} holds {'a pull' if self.force < 0 else 'a push'} of")
        return (f"{self.phase}: {self.joint} ({swap_name(self.joint)} on the odd steps): {what} "
                f"{self.force:+.4g} (bound {self.bound:+g}) at t = {self.t:.4f} s, sample {self.sample}")


def lock_forces(bm: BipedModel, gait: Gait) -> dict[tuple[str, str], np.ndarray]:
    """(phase, locked joint) -> the lock's force (N m, N) at every sample of that phase."""
    bm = model_for_gait(bm, gait)
    data = bm.create_data()
    out = {}
    for p, ph in enumerate(gait.phases):
        cset = bm.mechanism.phases[p].constraints
        if not cset.locked:
            continue
        nc = 2 * len(cset.contacts)
        f = np.array([forward_dynamics(bm, data, ph.q[k], ph.v[k], ph.tau[k], cset).forces[nc:]
                      for k in range(len(ph.t))])
        for i, j in enumerate(cset.locked):
            out[(ph.name, j)] = f[:, i]
    return out


def lock_violations(bm: BipedModel, gait: Gait, tol: float = 1e-6) -> list[LockViolation]:
    """The (phase, joint) pairs whose lock force leaves its declared lock's bounds by more than
    ``tol`` (N m, N) on some sample, each at its worst sample; [] when every lock holds."""
    out = []
    t_of = {ph.name: ph.t for ph in gait.phases}
    for (phase, joint), f in lock_forces(bm, gait).items():
        lock = bm.mechanism.lock(joint)
        lo, hi = lock.force_bounds()
        below, above = lo - f, f - hi
        k = int(np.argmax(np.maximum(below, above)))
        if max(below[k], above[k]) > tol:
            bound = lo if below[k] >= above[k] else hi
            out.append(LockViolation(phase, joint, lock.kind, float(f[k]), float(bound), float(t_of[phase][k]), k))
    return out
