"""Per-tick compute of the whole-body controller, and its QPs solved by other solvers.

1. A nominal closed-loop walk (``biped track`` without disturbances) records, per control tick,
   the time of ``WholeBodyController.compute`` (state in -> torque out, Python included) and of
   ``qp.solve`` alone, and keeps every tick's QP (H, g, A, b, C, l, u and the solution).
   Each solved tick's parts are timed too (``WholeBodyController.part_stamps``): the state update
   (sensors, phase tracker, mode), the kinematics (Pinocchio), the QP build and update, the QP
   solve and the output (checks, torque), printed as a p50 / p99 table.
2. The same controller is then replayed on the recorded measurements without the plant in
   between (the compute alone, warm caches): the lower bound of the in-loop figure. The plant
   (RK4 at 0.1 ms, Python) run between two ticks evicts the controller's data from the core's
   caches; a second closed loop runs the controller in its own process, on the other core, as on
   a robot (``biped track --controller-process``), and times it there (and its round trip).
3. The recorded QPs are solved again, each from scratch, by: ProxQP dense (cold: init + solve),
   ProxQP sparse, and OSQP when it is installed (``pip install osqp``; not a project dependency)
   or else scipy's SLSQP. Each is timed per QP and checked against the in-loop solution and the
   equality residual.

The machine is shared (2 cores): the p99 includes the scheduler's preemptions (a 4 ms time slice
shows up as a 4 ms tick); the replay's p99 and the max are printed to show them.

This VM's speed varies from day to day (and within a day) by up to 2x for the same code
(the README at 5a8fcbd, "Per-tick compute"): the first line printed is a fixed reference workload, the median
time of one ``crba + nonLinearEffects + computeJointJacobians + forwardKinematics`` on the kneed
model at a fixed state (us), so that tick figures of different days can be read against it.

Run:  python bench/bench_track.py [--mechanism kneed] [--steps 10] [--qps 1000]
"""

from __future__ import annotations

import argparse
import os
import platform
import time

import numpy as np
import proxsuite
import scipy.sparse as sp

from biped.control.formats.gait import read_gait
from biped.control.track.loop import TrackOptions, run_tracking
from biped.control.track.reference import GaitReference
from biped.control.track.wbc import PART_NAMES, WholeBodyController, part_times_us
from biped.dynamics.model import load_model
from biped.dynamics.plant import Plant
from biped.experiments.timing import reference_workload
from biped.robots.paths import committed_gait

INF = 1e20


def closed_loop(mechanism: str, steps: int):
    bm = load_model(mechanism)
    ref = GaitReference(bm, read_gait(committed_gait(mechanism)))
    ctrl = WholeBodyController(bm, ref)
    ctrl.recorded = []
    ctrl.part_stamps = []
    plant = Plant(bm, *ref.initial_state())
    tick, solve, meas = [], [], []
    while plant.step < steps and plant.failed is None and plant.t < 2.0 * steps * ref.gait.period:
        m = plant.measure()
        meas.append(m)
        t0 = time.perf_counter()
        tau = ctrl.compute(m.t, m.q, m.v, m.contacts, m.latched)
        tick.append((time.perf_counter() - t0) * 1e6)
        solve.append(ctrl.info.solve_us)
        plant.advance(tau, 1e-3)
    return bm, ref, ctrl, np.array(tick), np.array(solve), meas, plant


def replay(bm, ref, meas):
    ctrl = WholeBodyController(bm, ref)
    ctrl.part_stamps = []
    out = []
    for m in meas:
        t0 = time.perf_counter()
        ctrl.compute(m.t, m.q, m.v, m.contacts, m.latched)
        out.append((time.perf_counter() - t0) * 1e6)
    return np.array(out), ctrl.part_stamps


def parts_table(label: str, stamps: list) -> None:
    """p50 / p99 per part of the solved ticks (PART_NAMES), and their sum."""
    a = part_times_us(stamps)
    print(f"  per part, {label} ({len(a)} solved ticks):")
    for name, col in zip(PART_NAMES + ("sum",), list(a.T) + [a.sum(axis=1)]):
        print(f"    {name:<42} p50 {np.percentile(col, 50):8.1f}  p99 {np.percentile(col, 99):8.1f}  (us)")


def _split(C, l, u):
    """Rows of l <= C x <= u as one-sided G x <= h (for SLSQP)."""
    G, h = [], []
    for r in range(C.shape[0]):
        if u[r] < INF / 2:
            G.append(C[r])
            h.append(u[r])
        if l[r] > -INF / 2:
            G.append(-C[r])
            h.append(-l[r])
    return np.array(G), np.array(h)


def solve_proxqp_dense(H, g, A, b, C, l, u):
    qp = proxsuite.proxqp.dense.QP(H.shape[0], A.shape[0], C.shape[0])
    qp.settings.eps_abs, qp.settings.eps_rel, qp.settings.verbose = 1e-9, 0.0, False
    qp.init(H, g, A, b, C, l, u)
    qp.solve()
    return qp.results.x, qp.results.info.status == proxsuite.proxqp.QPSolverOutput.PROXQP_SOLVED


def solve_proxqp_sparse(H, g, A, b, C, l, u):
    qp = proxsuite.proxqp.sparse.QP(H.shape[0], A.shape[0], C.shape[0])
    qp.settings.eps_abs, qp.settings.eps_rel, qp.settings.verbose = 1e-9, 0.0, False
    qp.init(sp.csc_matrix(H), g, sp.csc_matrix(A), b, sp.csc_matrix(C), l, u)
    qp.solve()
    return qp.results.x, qp.results.info.status == proxsuite.proxqp.QPSolverOutput.PROXQP_SOLVED


def make_osqp():
    import osqp

    def solve(H, g, A, b, C, l, u):
        K = sp.csc_matrix(np.vstack([A, C]))
        lo = np.concatenate([b, np.maximum(l, -np.inf)])
        hi = np.concatenate([b, u])
        lo[lo <= -INF / 2] = -np.inf
        hi[hi >= INF / 2] = np.inf
        s = osqp.OSQP()
        s.setup(sp.csc_matrix(np.triu(H)), g, K, lo, hi, verbose=False, eps_abs=1e-9, eps_rel=0.0,
                polishing=True, max_iter=20000)
        r = s.solve()
        return r.x, r.info.status == "solved"

    return solve


def solve_slsqp(H, g, A, b, C, l, u):
    from scipy.optimize import minimize

    G, h = _split(C, l, u)
    cons = [{"type": "eq", "fun": lambda x: A @ x - b, "jac": lambda x: A},
            {"type": "ineq", "fun": lambda x: h - G @ x, "jac": lambda x: -G}]
    r = minimize(lambda x: 0.5 * x @ H @ x + g @ x, np.zeros(H.shape[0]), jac=lambda x: H @ x + g,
                 constraints=cons, method="SLSQP", options={"ftol": 1e-12, "maxiter": 500})
    return r.x, bool(r.success)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--mechanism", "-m", default="kneed")
    ap.add_argument("--steps", type=int, default=10)
    ap.add_argument("--qps", type=int, default=1000, help="recorded QPs re-solved by each solver (evenly spread)")
    args = ap.parse_args()
    print(f"python {platform.python_version()}, proxsuite {proxsuite.__version__}, numpy {np.__version__}, "
          f"machine {platform.machine()}, load average {os.getloadavg()[0]:.2f} (1 min; above ~0.1 the other core is busy)")
    print(f"reference workload (crba + nonLinearEffects + computeJointJacobians + forwardKinematics, kneed): "
          f"{reference_workload():.2f} us")
    bm, ref, ctrl, tick, solve, meas, plant = closed_loop(args.mechanism, args.steps)
    print(f"{args.mechanism}: closed loop {plant.step} steps, {len(tick)} ticks, fell: {plant.failed is not None}, "
          f"QP failures {ctrl.failures}")

    def row(name, a):
        print(f"  {name:<44} p50 {np.percentile(a, 50):8.1f}  p99 {np.percentile(a, 99):8.1f}  max {a.max():8.1f}  (us)")

    row("tick in the loop (state in -> torque out)", tick)
    row("  of which qp.solve", solve)
    parts_table("in the loop", ctrl.part_stamps)
    rep, rep_stamps = replay(bm, ref, meas)
    row("tick replayed without the plant", rep)
    parts_table("replayed without the plant", rep_stamps)
    rec = run_tracking(ref.gait, TrackOptions(steps=args.steps, controller_process=True))
    row("tick in its own process (biped track --controller-process)", np.asarray(rec["ticks"]["tick_us"]))
    row("  its round trip through shared memory", np.asarray(rec["ticks"]["tick_roundtrip_us"]))
    print(f"    ({rec['summary']['steps_completed']} steps, QP failures {rec['summary']['qp_failures']})")
    recs = ctrl.recorded
    pick = np.linspace(0, len(recs) - 1, min(args.qps, len(recs))).astype(int)
    sizes = sorted({(r[3].shape[1], r[3].shape[0], r[5].shape[0]) for r in recs})
    print(f"  QP sizes (n, n_eq, n_in): {sizes}; {len(pick)} recorded QPs re-solved from scratch by each solver:")
    solvers = [("proxqp dense (init + solve)", solve_proxqp_dense), ("proxqp sparse (init + solve)", solve_proxqp_sparse)]
    try:
        solvers.append(("osqp (setup + solve, polished)", make_osqp()))
    except ImportError:
        solvers.append(("scipy SLSQP", solve_slsqp))
    for name, fn in solvers:
        times, errs, res, fails = [], [], [], 0
        for i in pick:
            _key, H, g, A, b, C, l, u, x_ref, ok = recs[i]
            t0 = time.perf_counter()
            x, solved = fn(H, g, A, b, C, l, u)
            times.append((time.perf_counter() - t0) * 1e6)
            if not solved or x is None:
                fails += 1
                continue
            if ok:  # a loop solve that failed (a first attempt before its retry) left no solution to compare
                errs.append(float(np.max(np.abs(x - x_ref))))
            res.append(float(np.max(np.abs(A @ x - b))))
        t = np.array(times)
        print(f"  {name:<44} p50 {np.percentile(t, 50):8.1f}  p99 {np.percentile(t, 99):8.1f}  (us); failures {fails}; "
              f"max |x - x_loop| {max(errs, default=float('nan')):.1e} (loop solved); max |A x - b| {max(res, default=float('nan')):.1e}")


if __name__ == "__main__":
    main()
