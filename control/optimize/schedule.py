"""The phase schedule as the gait NLP sees it: which phase a phase starts from, what is held
before it, and the floors (m, rad) that the path rows and bounds keep free toes, knees and springs
above at a phase fraction s in [0, 1].

:class:`ScheduleMixin` is a part of :class:`biped.control.optimize.nlp.GaitNLP`; it needs the
NLP's ``bm``, ``opts``, ``phases`` and ``instant``.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from biped.robots.mechanisms import Phase
from biped.robots.mechanisms import swap_name as _swap

if TYPE_CHECKING:
    from biped.control.optimize.options import TranscriptionOptions
    from biped.dynamics.model import BipedModel


def _bump(s):
    """(4 s (1 - s))^2: 0 at both ends of a phase (s = 0, 1), 1 at mid-phase. Squared, so it starts
    flat: a toe or knee that leaves its contact or lock at rest rises quadratically in time, and a
    floor that rose linearly would be infeasible at fine substeps near the start."""
    s = np.asarray(s, dtype=float)
    return (4.0 * s * (1.0 - s)) ** 2


class ScheduleMixin:
    """Phase bookkeeping and the floors of the path rows (see the module docstring)."""

    # the NLP's attributes this part reads (set by GaitNLP.__init__)
    bm: BipedModel
    opts: TranscriptionOptions
    phases: tuple[Phase, ...]
    instant: list[bool]

    def previous(self, p: int) -> int:
        """Index of the phase whose end state phase p effectively starts from: the one before it,
        skipping instants; -1 (the last phase, legs relabelled) for the step's first."""
        q = p - 1
        while q >= 0 and self.instant[q]:
            q -= 1
        return q if q >= 0 else -1

    def held_before(self, p: int) -> tuple[str, ...]:
        """Joints locked just before phase p starts: the previous phase's locks and those of its
        ending event (relabelled across the step boundary)."""
        q = self.previous(p)
        k = q if q >= 0 else len(self.phases) - 1
        held = tuple(self.phases[k].locked) + tuple(self.bm.mechanism.impact_constraints(k).locked)
        return held if q >= 0 else tuple(_swap(j) for j in held)

    def previous_contacts(self, p: int) -> tuple[str, ...]:
        """Toes on the ground just before phase p starts (relabelled across the step boundary)."""
        q = self.previous(p)
        return self.phases[q].contacts if q >= 0 else tuple(_swap(c) for c in self.phases[-1].contacts)


    def knee_margin(self, p: int, joint: str) -> float:
        """rad, how far above its limit the free knee ``joint`` stays in phase p: ``knee_margin``
        for the knee of a leg on the ground (not one the phase's end locks), else 0."""
        ph = self.phases[p]
        grounded = "toe_" + joint.split("_", 1)[1] in ph.contacts
        locking = ph.end.kind == "knee_lock" and ph.end.target == joint
        return self.opts.knee_margin if grounded and not locking and joint not in ph.locked else 0.0

    def clearance_floor(self, ph: Phase, s):
        """m, the lowest the swing toe may be at phase fraction s: a bump of height swing_clearance
        over a kneed swing (one toe on the ground, swing knee free, not the short shin return).

        With straight_clearance > 0, a kneed swing that ends at the knee lock of a straight swing
        (semi_compass, semi_telescopic) does not come down at its end: past mid-phase its floor
        falls to straight_clearance only, where the straight swing's floor takes over and falls
        to 0 at the touch-down, (1 - s^2)^2 x straight_clearance. Otherwise both bumps would meet
        at 0 at the lock, where the toe, well ahead of the stance toe, then skims the ground."""
        if len(ph.contacts) != 1 or ph.may_be_empty:
            return 0.0 * _bump(s)
        s = np.asarray(s, dtype=float)
        h_s = self.opts.straight_clearance
        straight = "knee_right" in ph.locked
        if h_s <= 0.0:
            return 0.0 * s if straight else self.opts.swing_clearance * _bump(s)
        k = self.phases.index(ph)
        if straight:
            before = self.phases[k - 1] if k > 0 else None
            after_kneed = before is not None and len(before.contacts) == 1 and "knee_right" not in before.locked
            return h_s * (1.0 - s ** 2) ** 2 if after_kneed else h_s * _bump(s)
        nxt = self.phases[k + 1] if k + 1 < len(self.phases) else None
        h_k = self.opts.swing_clearance
        if nxt is not None and len(nxt.contacts) == 1 and "knee_right" in nxt.locked:
            return np.where(s < 0.5, h_k * _bump(s), h_s + (h_k - h_s) * _bump(s))
        return h_k * _bump(s)

    def approach_node(self, ph: Phase, i: int) -> bool:
        """Whether node i (0 < i < segments) of phase ``ph`` carries the approach-steepness rows:
        ``ph`` ends at a touch-down, and i / segments is in its last ``touchdown_approach``
        (the touch-down node itself has its own event rows)."""
        S, frac = self.opts.segments, self.opts.touchdown_approach
        return (frac > 0.0 and self.opts.touchdown_steepness > 0.0 and ph.end.kind == "touch_down"
                and 0 < i < S and i >= (1.0 - frac) * S - 1e-9)

    def spring_floor(self, p: int, joint: str, s):
        """m, the least compression of the free spring ``joint`` in phase p at phase fraction s.

        A springy shin whose toe is on the ground must not reach its hard stop inside a phase:
        the stop strike would jerk the lower shin up, which the ground cannot do (an inadmissible
        impact: the toe would need a pulling impulse). So its compression stays spring_margin
        away from the stop, except that the floor rises from 0 where the spring starts at its stop
        (held there before the phase, e.g. the new leg's at a touch-down) and falls to 0 where the
        phase ends at that stop (``joint_stop``), quadratically over half the phase either way.
        0 for a spring whose toe is off the ground (a swing shin may strike its stop freely)."""
        ph = self.phases[p]
        s = np.asarray(s, dtype=float)
        if "toe_" + joint.split("_", 1)[1] not in ph.contacts or joint in ph.locked:
            return np.zeros_like(s)
        w = np.ones_like(s)
        if joint in self.held_before(p):
            w = np.minimum(w, (2.0 * s) ** 2)
        P = len(self.phases)
        nxt = self.phases[(p + 1) % P]  # an instant next whose stop event pins this spring
        pinned_next = self.instant[(p + 1) % P] and nxt.end.kind == "joint_stop" and joint == (
            nxt.end.target if p + 1 < P else _swap(nxt.end.target))
        if (ph.end.kind == "joint_stop" and ph.end.target == joint) or pinned_next:
            w = np.minimum(w, (2.0 * (1.0 - s)) ** 2)
        return self.opts.spring_margin * np.minimum(w, 1.0)

    def lock_floor(self, s):
        """rad, the lowest a knee that locks at its phase's end may be at phase fraction s."""
        return self.opts.lock_margin * _bump(s)
