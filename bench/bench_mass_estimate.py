"""What the online mass estimate (``--gain mass_rate``) costs per tick.

One closed-loop walk of a gait records the measurements; two fresh controllers, the file's gains
with the estimate off and on, are then replayed on them tick by tick, alternating which goes
first, so both see the same states under the same cache and clock conditions. Prints the tick
time (state in -> torque out) of each, p50 and p99, and the time of the work each leaves for
after the torque is out (``WholeBodyController.after_tick``: the estimate's update and
regressor). The estimate's value in a replay is not meaningful (the torques it sees applied are
the recorded controller's, not its own).

    python bench/bench_mass_estimate.py                      # the step-ready springy_shin gait, 6 steps
    python bench/bench_mass_estimate.py --gait gaits/kneed.json --mass-scale 1.1 --rate 2
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from biped.control.formats.gait import read_gait, tracking_gains
from biped.control.track.reference import GaitReference
from biped.control.track.wbc import WholeBodyController, parse_gains
from biped.dynamics.model import load_model
from biped.dynamics.plant import Plant, plant_model
from biped.robots.paths import committed


def record(gait, gains, steps: int, mass_scale: float):
    """The measurements of one closed-loop walk (the controller with ``gains``)."""
    bm = load_model(gait.mechanism)
    ref = GaitReference(bm, gait)
    ctrl = WholeBodyController(bm, ref, gains)
    plant = Plant(plant_model(gait.mechanism, mass_scale=mass_scale), *ref.initial_state())
    meas = []
    while plant.step < steps and plant.failed is None and plant.t < 2.0 * steps * gait.period:
        m = plant.measure()
        meas.append(m)
        tau = ctrl.compute(m.t, m.q, m.v, m.contacts, m.latched)
        ctrl.after_tick()
        plant.advance(tau, 1e-3)
    return bm, ref, meas


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--gait", default=str(committed("robust/springy_shin_step.json")))
    ap.add_argument("--steps", type=int, default=6)
    ap.add_argument("--rate", type=float, default=2.0, help="mass_rate of the estimating controller, 1/s")
    ap.add_argument("--mass-scale", type=float, default=1.0, help="the recorded walk's plant masses x this")
    ap.add_argument("--every", type=int, default=None, help="the gain mass_sample_every (default: the controller's)")
    args = ap.parse_args()
    gait = read_gait(args.gait)
    off = parse_gains(["mass_rate=0"], tracking_gains(gait))
    on = parse_gains([f"mass_rate={args.rate}"] + (["mass_sample_every=%d" % args.every] if args.every else []),
                     tracking_gains(gait))
    bm, ref, meas = record(gait, on, args.steps, args.mass_scale)
    a, b = WholeBodyController(bm, ref, off), WholeBodyController(bm, ref, on)
    times = {id(a): [], id(b): []}
    after = {id(a): [], id(b): []}
    for i, m in enumerate(meas):
        for c in ((a, b) if i % 2 else (b, a)):
            t0 = time.perf_counter()
            c.compute(m.t, m.q, m.v, m.contacts, m.latched)
            t1 = time.perf_counter()
            c.after_tick()
            times[id(c)].append((t1 - t0) * 1e6)
            after[id(c)].append((time.perf_counter() - t1) * 1e6)
    print(f"{args.gait}: {len(meas)} recorded ticks ({args.steps} steps, plant masses x{args.mass_scale}), "
          f"replayed alternately")
    for name, c in (("estimate off", a), (f"estimate on (mass_rate {args.rate:g}/s, 1 in {b._mass.every})", b)):
        t, w = np.asarray(times[id(c)]), np.asarray(after[id(c)])
        print(f"  {name:34s} tick p50 {np.percentile(t, 50):6.1f} us  p99 {np.percentile(t, 99):6.1f} us; "
              f"after the torque p50 {np.percentile(w, 50):5.1f} us  p99 {np.percentile(w, 99):5.1f} us")


if __name__ == "__main__":
    main()
