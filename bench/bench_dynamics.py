"""Per-call time of the phase dynamics against the raw Pinocchio calls they wrap.

For every mechanism and phase, at a generic state, prints the median time (us) of:

- ``raw pinocchio``: crba + nonLinearEffects + computeJointJacobians + forwardKinematics(q, v, 0)
  + updateFramePlacements (what one constrained forward-dynamics call needs from Pinocchio);
- ``aba``: Pinocchio's unconstrained forward dynamics, for scale;
- ``forward_dynamics``: our constrained KKT dynamics with ground forces (biped.dynamics.phase);
- ``impact_map``: our plastic impact map onto the phase's constraint set;
- ``before``: the two as they were before the compiled solver (``dynamics.phase.PhaseSolver``;
  experiments/timing.py keeps that implementation to time it in the same run);

and the wall time of the hybrid simulation of one step: the demonstration step and the
open-loop replay of the committed gait (run from the repository root).

Run:  python bench/bench_dynamics.py [--repeat N]
"""

from __future__ import annotations

import argparse
import platform
import time

import numpy as np
import pinocchio as pin

from biped.dynamics.model import load_model
from biped.experiments.timing import dynamics_call_times
from biped.robots.generate import MECHANISMS
from biped.robots.paths import gaits_dir


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeat", type=int, default=7)
    args = ap.parse_args()
    print(f"python {platform.python_version()}, pinocchio {pin.__version__}, numpy {np.__version__}, "
          f"machine {platform.machine()}; median of {args.repeat} x 200 calls")
    from biped.experiments.timing import reference_workload

    print(f"reference workload (crba + nle + jacobians + kinematics, kneed): {reference_workload():.2f} us")
    header = (f"{'mechanism':<16} {'phase':<24} {'rows':>4} {'raw pin':>9} {'aba':>7} {'fwd dyn':>9} {'impact':>8} "
              f"{'fwd before':>11} {'imp before':>11}  (us/call)")
    print(header)
    print("-" * len(header))
    for mech in MECHANISMS:
        for r in dynamics_call_times(mech, args.repeat):
            print(f"{mech:<16} {r['phase']:<24} {r['rows']:>4} {r['raw']:>9.1f} {r['aba']:>7.1f} "
                  f"{r['forward_dynamics']:>9.1f} {r['impact_map']:>8.1f} {r['forward_dynamics_before']:>11.1f} "
                  f"{r['impact_map_before']:>11.1f}")
    print()
    from biped.control.formats.gait import read_gait
    from biped.control.open_loop.gait import GaitReplay
    from biped.control.open_loop.keyframe_pd import KeyframePD, load_demo_step
    from biped.dynamics.replay import simulate

    print(f"{'mechanism':<16} {'step':<27} {'wall (s)':>9} {'sim time (s)':>12} {'events':>7} {'completed':>9}")
    for mech in MECHANISMS:
        bm = load_model(mech)
        runs = [("demo step (PD)", KeyframePD(bm, load_demo_step(bm)))]
        if (gaits_dir() / f"{mech}.json").is_file():
            runs.append((f"gaits/{mech}.json", GaitReplay(bm, read_gait(gaits_dir() / f"{mech}.json"))))
        for label, ctl in runs:
            q0, v0 = ctl.initial_state()
            t0 = time.perf_counter()
            res = simulate(bm, q0, v0, ctl, steps=1)
            wall = time.perf_counter() - t0
            print(f"{mech:<16} {label:<27} {wall:>9.3f} {res.t_end:>12.3f} {len(res.events):>7} {res.steps_completed:>9}")


if __name__ == "__main__":
    main()
