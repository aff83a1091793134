"""Replay an optimal gait open loop through the hybrid simulator and check its figures.

    python examples/replay_gait.py [gaits/semi_compass.json]

Loads the gait file, builds the Pinocchio model of its mechanism, starts the simulator from the
gait's first sample with the gait's torques (re-timed to the simulated events), and prints the
events, the COT of the simulated step (Eq. 11-12) and the COT the file claims.
"""

import sys

from biped.control.formats.gait import read_gait
from biped.control.open_loop.gait import GaitReplay
from biped.dynamics.energy import cost_of_transport
from biped.dynamics.model import load_model
from biped.dynamics.replay import simulate
from biped.robots.paths import committed

path = sys.argv[1] if len(sys.argv) > 1 else committed("semi_compass.json")  # the committed gait
gait = read_gait(path)
bm = load_model(gait.mechanism)
first = gait.phases[0]
result = simulate(bm, first.q[0], first.v[0], GaitReplay(bm, gait), steps=1)
for ev in result.events:
    print(f"{ev.t:7.4f} s  {ev.kind:>12s}  {ev.target}")
stride = result.segments[-1].q[-1][bm.idx("base_x")] - result.segments[0].q[0][bm.idx("base_x")]
cot = cost_of_transport(result.total_work, bm.total_mass, bm.gravity, stride)
print(f"{bm.name}: {result.steps_completed} step, flags {[f.name for f in result.flags]}, "
      f"COT {cot:.4f} (file {gait.cot:.4f}), stride {stride:.4f} m (file {gait.stride:.4f})")
