"""Walk an optimal gait in closed loop with the 1 kHz ProxQP whole-body controller.

    python examples/track_gait.py [gaits/semi_compass.json] [steps]

The plant is the hybrid simulator stepped at 0.1 ms with a zero-order hold on the controller's
torque; here the plant's link masses are 5 % heavier than the controller's model believes.
Prints the run summary (steps, falls, tick times, QP failures, tracked COT).
"""

import sys

from biped.control.formats.gait import read_gait
from biped.control.track.loop import Disturbances, TrackOptions, run_tracking
from biped.robots.paths import committed

path = sys.argv[1] if len(sys.argv) > 1 else committed("semi_compass.json")  # the committed gait
steps = int(sys.argv[2]) if len(sys.argv) > 2 else 5
record = run_tracking(read_gait(path), TrackOptions(steps=steps), Disturbances(mass_scale=1.05))
s = record["summary"]
print(f"{record['mechanism']}: {s['steps_completed']}/{steps} steps, fell {s['fell']}, "
      f"tick p50 {s['tick_us_p50']:.0f} us, p99 {s['tick_us_p99']:.0f} us, QP failures {s['qp_failures']}, "
      f"COT {s['cot']:.4f} (gait {read_gait(path).cot:.4f})")
