"""Open-loop replay on MuJoCo: :func:`biped.dynamics.replay.simulate`'s interface and result on the
MuJoCo plant (``biped simulate --plant mujoco``).

The torque callable is the replay simulator's (canonical names: ``torque(t, q, v, phase, step)``),
asked once per MuJoCo step (0.5 ms, a zero-order hold) with the plant's own phase and step (its
phase tracker, :mod:`biped.dynamics.mujoco_plant`). The result is a
:class:`biped.dynamics.replay.SimResult` (``biped-sim/1`` through the same writer): one segment per
phase of the plant's tracker, sampled every ``sample_dt`` s, with the toes' ground forces as its
force rows (world x and z, N); the plant's events and its flag.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from biped.dynamics.model import BipedModel
from biped.dynamics.mujoco_plant import MujocoOptions, MujocoPlant
from biped.dynamics.replay import Segment, SimResult, TorqueFn, zero_torque
from biped.robots.mechanisms import swap_name


def simulate_mujoco(bm: BipedModel, q0: np.ndarray, v0: np.ndarray, torque: TorqueFn = zero_torque, steps: int = 1,
                    options: MujocoOptions | None = None, sample_dt: float = 1e-3, t0: float = 0.0,
                    start_phase: int = 0, max_time: float | None = None,
                    progress: Callable[[str], None] | None = None,
                    observer: Callable[[Segment], None] | None = None) -> SimResult:
    """Replay ``steps`` steps from the canonical state (q0, v0) of phase ``start_phase`` on MuJoCo.

    Ends at the asked steps, a flag of the plant, or ``max_time`` s (default 5 s a step).
    ``observer``: called with each phase's :class:`Segment` as it ends (as the rigid replay's)."""
    plant = MujocoPlant(bm, q0, v0, options, start_phase=start_phase, t0=t0)
    h = float(plant.model.opt.timestep)
    every = max(int(round(sample_dt / h)), 1)
    t_end = t0 + (max_time if max_time is not None else 5.0 * steps)
    P = bm.swap_permutation
    result = SimResult(bm.name, bm.joint_names, bm.motors, bm.friction)
    samples: list[tuple] = []
    key: tuple[int, int] | None = None

    def flush() -> None:
        if not samples or key is None:
            return
        step, k = key
        ph = bm.mechanism.phases[k]
        swap = swap_name if step % 2 else (lambda n: n)  # the segment's step: its physical names
        contacts = tuple(swap(c) for c in ph.contacts)
        rows = tuple(f"{c}.{a}" for c in contacts for a in ("x", "z"))
        t, q, v, tau, f = (np.array([s[i] for s in samples]) for i in range(5))
        forces = np.array([[fr.get(c, np.zeros(2))[j] for c in contacts for j in (0, 1)] for fr in f]) \
            if contacts else np.zeros((len(samples), 0))
        result.segments.append(Segment(step, ph.name, contacts, tuple(swap(j) for j in ph.locked), rows,
                                       t, q, v, tau, forces.reshape(len(samples), len(rows))))
        samples.clear()
        if observer is not None:
            observer(result.segments[-1])

    i = 0
    while plant.failed is None and plant.step < steps and plant.t < t_end - 1e-12:
        if (plant.step, plant.k) != key:
            flush()
            key = (plant.step, plant.k)
        odd = plant.step % 2 == 1
        q, v = plant.q, plant.v
        qc, vc = (q[P], v[P]) if odd else (q, v)
        tau_c = np.asarray(torque(plant.t, qc, vc, plant.phase, plant.step), dtype=float)
        tau = tau_c[P] if odd else tau_c
        mask = np.zeros(bm.nv)
        mask[[bm.idx(plant.name(m)) for m in plant.phase.motors]] = 1.0
        if i % every == 0:
            samples.append((plant.t, q, v, tau * mask, plant.toe_forces()))
        steps_before = plant.step
        plant.advance(tau, h)
        i += 1
        if progress and plant.step > steps_before:
            progress(f"step {plant.step} done at t = {plant.t:.4f} s")
    if key is not None:
        samples.append((plant.t, plant.q, plant.v, np.zeros(bm.nv), plant.toe_forces()))
        flush()
    result.events = list(plant.events)
    result.flags = [plant.failed] if plant.failed is not None else []
    result.work = plant.work.copy()
    result.steps_completed = plant.step
    result.t_end = plant.t
    q, v = plant.q, plant.v
    result.q_end, result.v_end = (q[P], v[P]) if plant.step % 2 else (q, v)
    return result


__all__ = ["simulate_mujoco"]
