"""Push a biped on the hip at one instant of its gait: the ground impulse its stance toe needs,
and what the plant does.

    python examples/push_gait.py [gaits/robust/kneed_push_ready.json] [FRACTION 0.5] [P 0.5]

Takes the sample at FRACTION of the gait's first single support, computes the stance toe's held
ground impulse per N s of horizontal hip push (a function of the configuration alone,
``push_response``), and pushes a plant started there, holding the gait's torque, by +P and by
-P N s (``Plant.push``): the toe keeps its ground where the impulse it gets is inside the
friction cone, lets go (a hop) where the ground would have to pull, and a held impulse outside
the cone is a slip (``push_slip``). Behind a free springy shin the impulse is perpendicular to
the shin: try ``gaits/springy_shin.json``.
"""

import sys

from biped.control.formats.gait import read_gait
from biped.dynamics.impact import impact_map, push_response
from biped.dynamics.model import load_model
from biped.dynamics.plant import Plant
from biped.robots.paths import committed

path = sys.argv[1] if len(sys.argv) > 1 else committed("robust/kneed_push_ready.json")  # the committed gait
fraction = float(sys.argv[2]) if len(sys.argv) > 2 else 0.5
impulse = float(sys.argv[3]) if len(sys.argv) > 3 else 0.5
gait = read_gait(path)
bm = load_model(gait.mechanism)
data = bm.create_data()
phase = bm.mechanism.phases[0]  # every schedule starts with the left toe's single support
samples = gait.phases[0]
i = round(fraction * (len(samples.t) - 1))
q, tau = samples.q[i], samples.tau[i]
v = impact_map(bm, data, q, samples.v[i], phase.constraints).v_plus  # the sample's velocity on the contact
r = push_response(bm, data, q, phase.constraints, "toe_left")
print(f"{bm.name}, {phase.name} at {samples.t[i] - samples.t[0]:.3f} s: per N s of push the held toe gets "
      f"L = ({r.held[0]:+.4f}, {r.held[1]:+.4f}) N s per N s, |Lx|/|Lz| {abs(r.held[0] / r.held[1]):.3f} "
      f"(friction {bm.friction}); let go, its vertical velocity would change by {r.free_vz:+.4f} m/s per N s")
for p in (impulse, -impulse):
    plant = Plant(bm, q, v, start_phase=0)
    plant.advance(tau, 0.0)  # hold the gait's torque (no time passes)
    plant.push(p)
    kinds = [e.kind for e in plant.events]
    held = "the toe lets go: " + ", ".join(kinds) if "hop" in kinds else "held"
    outcome = plant.failed.name if plant.failed else held
    print(f"push {p:+g} N s: {outcome}")
