"""Open-loop replay of a gait file through the hybrid simulator.

The simulator starts from the file's first sample and applies the file's torques, phase by
phase, on the file's own clock re-timed to the simulated events: in phase p the torque at
simulated time t is the file's phase-p torque at (t - simulated start of p + file start of p),
linearly interpolated between samples and held past the file's phase end. Events are detected
by the simulator, not taken from the file. Past the end of a file phase (the replay drifts a
little) the last segment's torque trend continues for at most 1 ms, then holds. An optimal gait is
open-loop unstable, so a replay
drifts; over one step it shows that the file's trajectory is the dynamics' own. The simulator
runs its own model, so a file whose springs differ from it (``springs[*]``, e.g. a co-optimized
stiffness) is refused with the field named.
"""

from __future__ import annotations

import numpy as np

from biped.control.formats.gait import Gait, GaitFileError, spring_mismatch
from biped.dynamics.model import BipedModel
from biped.robots.mechanisms import Phase

EXTRAPOLATE = 1e-3  # s


class GaitReplay:
    """Torque callable for :func:`biped.dynamics.replay.simulate` (first step only, canonical names)."""

    def __init__(self, bm: BipedModel, gait: Gait):
        if gait.mechanism != bm.name or tuple(gait.joints) != tuple(bm.joint_names):
            raise ValueError(f"gait file is for {gait.mechanism} with joints {gait.joints}, not {bm.name}")
        names = [p.name for p in bm.mechanism.phases]
        if [p.name for p in gait.phases] != names:
            raise ValueError(f"gait phases {[p.name for p in gait.phases]} are not {bm.name}'s schedule {names}")
        bad = spring_mismatch(bm, gait)
        if bad is not None:  # the simulator runs bm's springs: the file's torques are for others
            raise GaitFileError(f"{bad}; replay it on a model with the file's springs (a --params file "
                                "whose [springy_shin] stiffness is the file's)")
        self.bm, self.gait = bm, gait
        self.index = {n: i for i, n in enumerate(names)}
        self._start: dict[tuple[int, str], float] = {}

    def initial_state(self) -> tuple[np.ndarray, np.ndarray]:
        first = self.gait.phases[0]
        return first.q[0].copy(), first.v[0].copy()

    def __call__(self, t: float, q: np.ndarray, v: np.ndarray, phase: Phase, step: int) -> np.ndarray:
        ph = self.gait.phases[self.index[phase.name]]
        t0 = self._start.setdefault((step, phase.name), t)
        tf = ph.t[0] + (t - t0)
        if tf > ph.t[-1] and len(ph.t) > 1:
            # a replay that runs a little past the file's phase end (drift) continues the last
            # segment's trend for up to EXTRAPOLATE s, then holds
            over = min(tf - ph.t[-1], EXTRAPOLATE)
            slope = (ph.tau[-1] - ph.tau[-2]) / (ph.t[-1] - ph.t[-2])
            return ph.tau[-1] + over * slope
        return np.array([np.interp(tf, ph.t, ph.tau[:, j]) for j in range(self.bm.nv)])
