"""The gait NLP's transcription options, and the checks of its optional stiffness variable.

:class:`TranscriptionOptions` holds every setting of the transcription (:mod:`.nlp`): the
discretization, the phase durations, the objective's weights and every margin and floor of the
rows. Units are SI throughout (m, s, rad, N, N s, N/m).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from biped.dynamics.model import BipedModel
from biped.robots import validate

STIFFNESS_SCALE = 1e3  # N/m per unit of the stiffness variable (k = 500-8000 N/m is 0.5-8)

def check_stiffness_bounds(bm: BipedModel, bounds) -> tuple[float, float] | None:
    """The stiffness bounds (N/m) as floats, or None; raises ValueError for a model without
    springs, springs of different stiffness, or bounds that are not 0 < lowest <= highest."""
    if bounds is None:
        return None
    if not bm.springs:
        raise ValueError(f"stiffness_bounds: {bm.name} has no springs (the springy mechanisms are "
                         "springy_shin and semi_telescopic)")
    if len({s.stiffness for s in bm.springs}) != 1:
        raise ValueError(f"stiffness_bounds: {bm.name}'s springs differ in stiffness; one shared k is optimized")
    lo, hi = (float(b) for b in bounds)
    if not (0.0 < lo <= hi < np.inf):
        raise ValueError(f"stiffness_bounds: need 0 < lowest <= highest (N/m), got {lo:g}:{hi:g}")
    return lo, hi


@dataclass(frozen=True)
class TranscriptionOptions:
    speed: float = 0.6  # m/s, average forward speed
    segments: int = 12  # shooting segments per phase
    substeps: int = 4  # RK4 steps per segment
    min_duration: float = 0.02  # s, per phase
    # Phases the schedule allows to be empty (a swing-shin return in a user's schedule; the shipped
    # ones stop the rear spring in double support instead): with ``instant_short`` they are
    # instants (duration 0, no torques: their event holds at the previous phase's end and its map
    # follows at once); otherwise phases of a free duration within [min_short_duration, max_short_duration].
    instant_short: bool = True
    min_short_duration: float = 1e-3  # s
    max_short_duration: float = 0.03  # s (a free 0.1 kg lower shin springs back in ~ 10 ms)
    max_duration: float = 0.8  # s, per phase
    cot_weight: float = 1.0  # objective = cot_weight * COT + torque_weight * sum(h u^2) (N^2 m^2 s)
    torque_weight: float = 0.0  # a small torque regularization; 0 for the pure COT objective
    # N s, a floor on the normal impulses of toes held through a touch-down: at least this
    # (robust to re-simulation; not a friction margin). None: 1e-2 for rigid shins, 0 for springy
    # ones, whose spring isolates the held toe from the touch-down (only the new leg's 0.1 kg lower
    # shin is stopped, so the old toe's impulse is ~0 by design). Formerly ``impulse_margin``.
    impulse_floor: float | None = None
    release_acceleration: float = 1.0  # rad/s^2, a knee leaving its lock flexes at least this fast
    friction_margin: float = 0.05  # the NLP's cone is mu (1 - margin): room for a replay's drift
    lock_margin: float = 0.05  # rad, a knee that locks at the phase end stays above (4 s (1 - s))^2 x this
    # m, a free spring of a grounded leg stays this far from its hard stop inside a phase (see
    # GaitNLP.spring_floor): its strike there would jerk the lower shin off the ground. Off (0)
    # by default: no springy solve with it on converged yet (the README at 5a8fcbd, "Gait optimization")
    spring_margin: float = 0.0
    # N s, a toe held through a knee or spring stop strike may be pulled down to -this. Behind a
    # free spring only its own 0.1 kg lower shin's transverse jerk loads it (~1e-4 N s per m/s of
    # strike rate, of either sign with the geometry), and a pull that small is a hop of that lower
    # shin the rigid-contact model neglects (Tolerances.impulse_tol, 1e-4 N s: the replay's limit).
    # Held strictly >= 0 (0 here) the row vanishes with the strike rate where the optimizer
    # prefers the other sign, a degenerate pair on which IPOPT stalls (the README at 5a8fcbd, "Gait optimization").
    strike_pull_tol: float = 5e-5
    # rad, a free knee of a grounded leg stays this far above its limit (straight, 0) inside a
    # phase: a stance knee that rests on its limit in the NLP grazes it, and a replay's drift then
    # hyperextends it (the simulator has no knee-stop mode). 0: the limit itself
    knee_margin: float = 0.0
    swing_clearance: float = 0.015  # m, the swing toe of a kneed swing stays above (4 s (1 - s))^2 x this
    # m, the same bump over a straight swing (the swing knee locked; semi_compass, semi_telescopic).
    # 0: off (their toe then skims the ground there, and a raised ground meets it at its edge)
    straight_clearance: float = 0.0
    # the swing toe touches down at least this steeply: its velocity's -v_z >= this x |v_x| (m/s
    # over m/s; 0: off). On a raised ground it touches down early, at a state the last few ms of
    # a steep approach barely change, so the impulse stays in the cone (the README at 5a8fcbd, "Tracking controller")
    touchdown_steepness: float = 0.0
    # phase fraction: the same steepness holds at every node in this last part of the touch-down
    # phase, not only at the touch-down (0: only there). A steep end after a shallow descent is not
    # enough on a raised ground: 1 cm up, the toe meets it where it was still moving forward
    touchdown_approach: float = 0.0
    # at every node of that approach (touchdown_approach > 0), the touch-down impulse the state
    # would get if the toe met the ground there (the plastic impact onto the touch-down's
    # constraint set) lies in the NLP's cone, |L_x| <= mu (1 - friction_margin) L_z. A steep
    # velocity is not enough behind a free spring: semi_telescopic's straight swing touches down
    # steeply, yet a touch-down 4 ms after its knee lock, on a 1 cm raised ground, needed 1.6 mu
    approach_impulse: bool = False
    # friction margin of the push rows (None: off): at every node of a single-support phase a
    # horizontal hip impulse of either sign has an admissible response whatever its size (it is
    # linear in the impulse): a forward one holds the stance toe with a ground impulse inside
    # mu (1 - this), a backward one lifts it (the toe rises when let go). See
    # :func:`biped.dynamics.impact.push_response`; rigid stance legs only (a free spring passes
    # no impulse along its shin, so the toe's is perpendicular to the shin, outside every cone
    # for a shin within 51 deg of the vertical; bench/push_admissibility.py, the README at 5a8fcbd, "Tracking
    # controller")
    push_ready: float | None = None
    # the locked joints' forces within their declared locks at every node (rows.locks.LockRows: a
    # stop only pushes, a latch holds up to its capacity; biped optimize --lock-limits). Off by
    # default: the rows change IPOPT's path even where they do not bind (the semi_compass line
    # with them ends at COT 0.05047, not its file's 0.05032), and every committed gait holds its
    # locks without them (scripts/check_locks.py); the check after each solve reports a violation
    lock_limits: bool = False
    analytic_jacobian: bool = True  # shooting segments by RK4 sensitivities of Pinocchio derivatives
    # N/m, (lowest, highest) spring stiffness k: k, shared by every spring of the model (both legs'
    # springy shins), becomes one more decision variable (k / STIFFNESS_SCALE). None: the model's k.
    stiffness_bounds: tuple[float, float] | None = None

    def __post_init__(self) -> None:
        """Every field checked when the options are made (:mod:`biped.robots.validate`)."""
        validate.positive("speed", self.speed, "m/s")
        validate.count("segments", self.segments)
        validate.count("substeps", self.substeps)
        validate.positive("min_duration", self.min_duration, "s")
        validate.positive("max_duration", self.max_duration, "s")
        if not self.min_duration <= self.max_duration:
            raise validate.SettingError(f"min_duration: must not exceed max_duration ({self.max_duration} s), "
                                 f"got {self.min_duration} s")
        validate.positive("min_short_duration", self.min_short_duration, "s")
        validate.positive("max_short_duration", self.max_short_duration, "s")
        for name in ("cot_weight", "torque_weight", "release_acceleration", "lock_margin", "spring_margin",
                     "strike_pull_tol", "knee_margin", "swing_clearance", "straight_clearance", "touchdown_steepness"):
            validate.nonnegative(name, getattr(self, name))
        validate.fraction("friction_margin", self.friction_margin)
        validate.fraction("touchdown_approach", self.touchdown_approach)
        if self.impulse_floor is not None:
            validate.nonnegative("impulse_floor", self.impulse_floor, "N s")
        if self.push_ready is not None:
            validate.fraction("push_ready", self.push_ready)



# options renamed since gait files, checkpoints and study configurations recorded them: old -> new
RENAMED_OPTIONS = {"impulse_margin": "impulse_floor"}


def upgrade_option_names(recorded: dict) -> dict:
    """A recorded mapping of transcription options (a gait file's or a study's ``options``) with
    the old names of renamed options (:data:`RENAMED_OPTIONS`) read as the new ones. A new name
    present in ``recorded`` wins over its old one."""
    out = {}
    for k, v in recorded.items():
        new = RENAMED_OPTIONS.get(k)
        if new is None:
            out[k] = v
        elif new not in recorded:
            out[new] = v
    return out
