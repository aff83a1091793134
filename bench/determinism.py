"""Is the closed loop bit for bit reproducible? Two closed-loop walks, and replays of one.

1. The same closed-loop walk (controller at 1 kHz + plant, ``WholeBodyController`` on the
   plant's measurements) is run twice in this process, from fresh controllers and plants.
2. The first walk's measurements are replayed twice through fresh controllers, without the plant.

For each pair it prints the first tick whose torque differs and the largest difference (N m).
A walk with thin margins turns such a difference into another outcome, which is why
``bench/robustness.py --repeats`` walks each cell several times.

Run:  python bench/determinism.py [--gait gaits/robust/kneed_steep.json] [--time 2.0]
"""

from __future__ import annotations

import argparse

import numpy as np

from biped.control.formats.gait import read_gait
from biped.control.track.reference import GaitReference
from biped.control.track.wbc import WholeBodyController
from biped.dynamics.model import load_model
from biped.dynamics.plant import Plant
from biped.robots.paths import committed


def closed_loop(bm, ref, duration: float):
    """(measurements, torques) of a closed-loop walk of ``duration`` s (or until it fails)."""
    ctrl = WholeBodyController(bm, ref)
    plant = Plant(bm, *ref.initial_state())
    meas, taus = [], []
    while plant.t < duration and plant.failed is None:
        m = plant.measure()
        meas.append(m)
        taus.append(ctrl.compute(m.t, m.q, m.v, m.contacts, m.latched).copy())
        plant.advance(taus[-1], 1e-3)
    return meas, np.array(taus)


def replayed(bm, ref, meas) -> np.ndarray:
    ctrl = WholeBodyController(bm, ref)
    return np.array([ctrl.compute(m.t, m.q, m.v, m.contacts, m.latched).copy() for m in meas])


def compare(name: str, a: np.ndarray, b: np.ndarray) -> None:
    n = min(len(a), len(b))
    d = np.max(np.abs(a[:n] - b[:n]), axis=1)
    first = np.flatnonzero(d > 0)
    where = f"first at tick {first[0]} ({first[0] * 1e-3:.3f} s)" if len(first) else "none"
    print(f"  {name:<36} ticks {n:5d}; torques differ: {where}; max {d.max():.3g} N m")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--gait", default=str(committed("robust/kneed_steep.json")))
    ap.add_argument("--time", type=float, default=2.0, help="s of walking (default 2)")
    args = ap.parse_args()
    gait = read_gait(args.gait)
    bm = load_model(gait.mechanism)
    ref = GaitReference(bm, gait)
    meas, loop1 = closed_loop(bm, ref, args.time)
    _, loop2 = closed_loop(bm, ref, args.time)
    rep1, rep2 = replayed(bm, ref, meas), replayed(bm, ref, meas)
    print(f"{args.gait}, {args.time} s:")
    compare("closed loop vs closed loop", loop1, loop2)
    compare("replay vs replay", rep1, rep2)
    compare("replay vs the closed loop it replays", rep1, loop1)


if __name__ == "__main__":
    main()
