"""Energy and constraint drift of every phase's dynamics over 1 s of passive motion.

For every mechanism and phase, starting from the first sample of that phase in the committed gait
(``gaits/<mechanism>.json``: a state that satisfies the phase's constraints), the phase's
constrained dynamics (``biped.dynamics.phase.forward_dynamics``, no events, zero torque, spring
damping set to zero) are integrated for 1 s by DOP853 (rtol = atol = 1e-11). Printed per phase:

- ``energy drift``: max |E(t) - E(0)| / |E(0)|, E = kinetic + gravity + spring energy (J), the
  invariant of a passive, undamped phase (issue bar: < 1e-6);
- ``toe drift`` / ``lock drift``: the largest change of the position error of the phase's
  contact toes (m) and locked joints (rad or m) over the run (issue bar: < 1e-6 m);
- ``KE swing``: max - min kinetic energy (J), so a run that barely moves is visible.

Run:  python bench/bench_invariants.py [--time 1.0]
"""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

import numpy as np
import pinocchio as pin
from scipy.integrate import solve_ivp

from biped.control.formats.gait import read_gait
from biped.dynamics.constraints import anchors_of, constraint_residual
from biped.dynamics.model import load_model
from biped.dynamics.phase import SingularConstraintError, forward_dynamics
from biped.robots.generate import MECHANISMS
from biped.robots.paths import gaits_dir


def _energy(bm, data, q, v) -> float:
    """J: kinetic + gravity + springs."""
    M = pin.crba(bm.model, data, q)
    return 0.5 * float(v @ M @ v) + float(pin.computePotentialEnergy(bm.model, data, q)) + bm.spring_energy(q)


def passive_drift(bm, cset, q0: np.ndarray, v0: np.ndarray, duration: float) -> dict:
    """Integrate the phase's constrained dynamics passively from (q0, v0) for ``duration`` s."""
    bm = dataclasses.replace(bm, springs=tuple(dataclasses.replace(s, damping=0.0) for s in bm.springs))
    data = bm.create_data()
    n, zero = bm.nv, np.zeros(bm.nv)

    def rhs(t, x):
        return np.concatenate([x[n:], forward_dynamics(bm, data, x[:n], x[n:], zero, cset).qdd])

    sol = solve_ivp(rhs, (0.0, duration), np.concatenate([q0, v0]), method="DOP853", rtol=1e-11, atol=1e-11)
    anchors = anchors_of(bm, data, q0, cset)
    E = np.array([_energy(bm, data, x[:n], x[n:]) for x in sol.y.T])
    res = np.array([constraint_residual(bm, data, x[:n], cset, anchors) for x in sol.y.T])
    res = res - res[0]  # the drift: growth of the (tiny) error the starting sample already has
    nt = 2 * len(cset.contacts)
    ke = [0.5 * x[n:] @ pin.crba(bm.model, data, x[:n]) @ x[n:] for x in sol.y.T]
    return {"t": float(sol.t[-1]), "status": sol.message if sol.status else "ok",
            "energy": float(np.max(np.abs(E - E[0])) / abs(E[0])),
            "toe": float(np.max(np.abs(res[:, :nt]))) if nt else 0.0,
            "lock": float(np.max(np.abs(res[:, nt:]))) if res.shape[1] > nt else None,
            "ke_swing": float(max(ke) - min(ke))}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--time", type=float, default=1.0, help="s of passive motion per phase (default 1)")
    ap.add_argument("--gaits", default=None, help="folder of the gait files (default: the committed gaits/)")
    args = ap.parse_args()
    print(f"{'mechanism':<16} {'phase':<26} {'t (s)':>6} {'energy drift':>13} {'toe drift m':>12} "
          f"{'lock drift':>11} {'KE swing J':>11}")
    for mech in MECHANISMS:
        bm = load_model(mech)
        gait = read_gait(Path(args.gaits or gaits_dir()) / f"{mech}.json")
        for ph in bm.mechanism.phases:
            sample = next((p for p in gait.phases if p.name == ph.name), None)
            if sample is None:
                print(f"{mech:<16} {ph.name:<26} not in the gait file")
                continue
            try:
                r = passive_drift(bm, ph.constraints, np.asarray(sample.q[0]), np.asarray(sample.v[0]), args.time)
            except SingularConstraintError as exc:
                print(f"{mech:<16} {ph.name:<26} singular constraint Jacobian: {exc}")
                continue
            flag = "" if r["status"] == "ok" else f"  ({r['status']})"
            print(f"{mech:<16} {ph.name:<26} {r['t']:>6.3f} {r['energy']:>13.2e} {r['toe']:>12.2e} "
                  f"{'-' if r['lock'] is None else format(r['lock'], '.2e'):>11} {r['ke_swing']:>11.3f}{flag}")


if __name__ == "__main__":
    main()
