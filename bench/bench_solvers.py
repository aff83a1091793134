"""The gait NLP solved by IPOPT (sparse interior point) and by scipy's SLSQP (dense SQP).

Both solvers get the same problem: the `feasible` stage of the kneed gait NLP (torque
regularization, exact periodicity, events, impact maps, path constraints), the same kinematic
first guess, the same objective gradient and the same constraint Jacobian (IPOPT takes it
sparse, SLSQP as a dense matrix). Printed per solver: wall time, iterations, objective and the
largest constraint violation at the end. SLSQP gets the same iteration cap as IPOPT's stage and
a wall-time limit (``--time-limit``), at which its last iterate is reported.

Run:  python bench/bench_solvers.py [--segments S] [--max-iter N] [--mechanism M]
"""

from __future__ import annotations

import argparse
import platform
import time

import numpy as np
from scipy.optimize import minimize
from scipy.sparse import coo_matrix

from biped.control.optimize.initial_guess import kinematic_guess
from biped.control.optimize.nlp import GaitNLP, TranscriptionOptions
from biped.control.optimize.solve import DEFAULT_STAGES, OptimizationFailed, optimize
from biped.dynamics.model import load_model


def solve_slsqp(nlp: GaitNLP, z0: np.ndarray, max_iter: int, time_limit: float = 600.0) -> dict:
    rows, cols = nlp.jacobianstructure()
    eq = np.flatnonzero(nlp.cl == nlp.cu)
    ineq_lo = np.flatnonzero((nlp.cl != nlp.cu) & np.isfinite(nlp.cl))
    ineq_hi = np.flatnonzero((nlp.cl != nlp.cu) & np.isfinite(nlp.cu))
    cache: dict = {}

    def jac(z):
        key = z.tobytes()
        if cache.get("key") != key:
            cache["key"] = key
            cache["J"] = coo_matrix((nlp.jacobian(z), (rows, cols)), shape=(nlp.m, nlp.n)).toarray()
        return cache["J"]

    cons = [
        {"type": "eq", "fun": lambda z: (nlp.constraints(z) - nlp.cl)[eq], "jac": lambda z: jac(z)[eq]},
        {"type": "ineq", "fun": lambda z: np.concatenate([(nlp.constraints(z) - nlp.cl)[ineq_lo],
                                                          (nlp.cu - nlp.constraints(z))[ineq_hi]]),
         "jac": lambda z: np.vstack([jac(z)[ineq_lo], -jac(z)[ineq_hi]])},
    ]
    bounds = list(zip(np.where(np.isfinite(nlp.lower), nlp.lower, None), np.where(np.isfinite(nlp.upper), nlp.upper, None)))
    t0 = time.perf_counter()
    last = {"x": z0, "nit": 0}

    class _OutOfTime(Exception):
        pass

    def callback(xk):
        last["x"], last["nit"] = np.array(xk), last["nit"] + 1
        if time.perf_counter() - t0 > time_limit:
            raise _OutOfTime

    try:
        res = minimize(nlp.objective, z0, jac=nlp.gradient, method="SLSQP", bounds=bounds, constraints=cons,
                       options={"maxiter": max_iter, "ftol": 1e-10}, callback=callback)
        x, nit, msg = res.x, int(res.nit), str(res.message)
    except _OutOfTime:
        x, nit, msg = last["x"], last["nit"], f"stopped at the {time_limit:.0f} s time limit"
    return {"solver": "scipy SLSQP (dense)", "wall": time.perf_counter() - t0, "iterations": nit,
            "objective": float(nlp.objective(x)), "violation": nlp.violation(x), "message": msg}


def solve_ipopt(nlp: GaitNLP, z0: np.ndarray, max_iter: int, time_limit: float = 600.0) -> dict:
    t0 = time.perf_counter()
    try:
        res = optimize(nlp, z0, max_iter=max_iter, progress=None)
    except OptimizationFailed as exc:
        res = exc.result
    return {"solver": "IPOPT (cyipopt, sparse)", "wall": time.perf_counter() - t0, "iterations": res.iterations,
            "objective": res.cot, "violation": res.violation, "message": res.message}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--mechanism", default="kneed")
    ap.add_argument("--segments", type=int, default=10)
    ap.add_argument("--max-iter", type=int, default=DEFAULT_STAGES[0].max_iter)
    ap.add_argument("--time-limit", type=float, default=600.0, help="s, SLSQP is stopped after this (default 600)")
    args = ap.parse_args()
    st = DEFAULT_STAGES[0]
    bm = load_model(args.mechanism)
    nlp = GaitNLP(bm, TranscriptionOptions(segments=args.segments, substeps=st.substeps,
                                           cot_weight=st.cot_weight, torque_weight=st.torque_weight))
    z0 = nlp.with_slacks(kinematic_guess(nlp))
    print(f"{platform.processor() or platform.machine()}, {args.mechanism} '{st.name}' stage: "
          f"{nlp.n} variables, {nlp.m} constraints, {len(nlp.jacobianstructure()[0])} Jacobian non-zeros")
    print(f"{'solver':26s} {'wall s':>8s} {'iter':>6s} {'objective':>11s} {'violation':>10s}  message")
    for fn in (solve_ipopt, solve_slsqp):
        r = fn(nlp, z0, args.max_iter, args.time_limit)
        print(f"{r['solver']:26s} {r['wall']:8.1f} {r['iterations']:6d} {r['objective']:11.5f} "
              f"{r['violation']:10.1e}  {r['message'][:60]}", flush=True)


if __name__ == "__main__":
    main()
