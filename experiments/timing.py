"""Timing helpers of the benches: the machine's reference workload, medians of repeated calls.

This VM's speed varies from day to day (and within a day) by up to 2x for the same code: every
bench prints :func:`reference_workload` first, the median time of one ``crba + nonLinearEffects +
computeJointJacobians + forwardKinematics`` on the kneed model at a fixed state (us), so that
timings of different days are read against it (compare ratios measured in one run).
"""

from __future__ import annotations

import time
import timeit
from typing import Callable

import numpy as np


def reference_workload(repeats: int = 20000) -> float:
    """us, the median over 20 batches of one crba + nonLinearEffects + computeJointJacobians +
    forwardKinematics on the kneed model at a fixed state (the machine's speed, for comparison)."""
    import pinocchio as pin

    from biped.dynamics.model import load_model

    bm = load_model("kneed")
    model, data = bm.model, bm.create_data()
    rng = np.random.default_rng(0)
    q, v = rng.uniform(-0.3, 0.3, bm.nv), rng.uniform(-1.0, 1.0, bm.nv)
    z = np.zeros(bm.nv)
    batches = []
    for _ in range(20):
        t0 = time.perf_counter()
        for _ in range(repeats // 20):
            pin.crba(model, data, q)
            pin.nonLinearEffects(model, data, q, v)
            pin.computeJointJacobians(model, data, q)
            pin.forwardKinematics(model, data, q, v, z)
        batches.append((time.perf_counter() - t0) / (repeats // 20) * 1e6)
    return float(np.median(batches))


def median_us(fn: Callable[[], object], repeat: int = 7, number: int = 200) -> float:
    """us per call, the median of ``repeat`` batches of ``number`` calls."""
    times = timeit.repeat(fn, repeat=repeat, number=number)
    return 1e6 * float(np.median(times)) / number


__all__ = ["median_us", "reference_workload"]
