"""A tracking reference scheduled by the plant's estimated mass scale.

A gait optimized for several link-mass scales together (``biped optimize --mass-scales``) holds,
besides its own gait (scale 1), the gait of each other scale's robot (the file's ``members``):
the same phase times and motor trajectories, each robot's own passive motion (base, springs),
torques and contact forces. A controller that estimates the plant's mass scale s online
(``WBCGains.mass_rate``) tracks the blend of the two members around s, linear in s, instead of
the nominal gait with its torques times s: the springs do not scale with the masses, so the
heavier robot's feasible gait is not the nominal's with scaled torques (its spring compresses
further, its base rides lower). Outside the members' range the nearest member is tracked, its
torques and forces scaled by s / its scale as a single reference's are.

The blends are built off the tick (the controller's ``after_tick``) and cached per 1/``resolution``
of s; each member is first resampled on the nominal's sample times, so a blend is one linear
combination of tables.
"""

from __future__ import annotations

import math

import numpy as np

from biped.control.formats.gait import Gait, member_gaits
from biped.control.track.reference import GaitReference
from biped.dynamics.model import BipedModel


class MassScheduledReference:
    """The members of a multi-mass gait file as one reference per mass scale (:meth:`at`)."""

    def __init__(self, bm: BipedModel, gait: Gait, extrapolate: float = 0.02, resolution: float = 400.0):
        """``bm`` the nominal robot (the file's own gait is its gait), ``gait`` a file with
        ``members``; ``resolution`` (1 / unit of s): blends are cached per 1/resolution of s
        (default 0.0025: at most 80 between x0.9 and x1.1)."""
        from biped.dynamics.model import mass_scaled_models

        members = member_gaits(gait)
        if len(members) < 2:
            raise ValueError(f"{gait.mechanism}: the gait file has no members (a gait of one mass scale)")
        if not (math.isfinite(resolution) and resolution > 0.0):
            raise ValueError(f"resolution must be a finite number > 0 (1 / unit of mass scale), got {resolution}")
        self.scales = [s for s, _ in members]
        models = mass_scaled_models(bm, self.scales)
        refs = [GaitReference(m, g, extrapolate) for m, (_, g) in zip(models, members)]
        i0 = self.scales.index(1.0)
        self.nominal = refs[i0]
        nom = self.nominal
        # every member's table on the nominal's phase times (equal up to the coupling's tolerance)
        self._tables = [[_resampled(r.t[k], r.table[k], tk) for k, tk in enumerate(nom.t)] for r in refs]
        self.resolution = float(resolution)
        self._cache: dict[int, GaitReference] = {round(self.resolution): nom}

    def at(self, s: float) -> GaitReference:
        """The reference for the plant's mass scale s (dimensionless): the members' blend at s
        rounded to 1/resolution, clamped to the members' range (``mass_scale`` says for which)."""
        key = round(min(max(s, self.scales[0]), self.scales[-1]) * self.resolution)
        ref = self._cache.get(key)
        if ref is None:
            ref = self._cache[key] = self._blend(key / self.resolution)
        return ref

    def _blend(self, s: float) -> GaitReference:
        sc = self.scales
        i = max(1, min(int(np.searchsorted(sc, s)), len(sc) - 1))  # sc[i-1] <= s <= sc[i]
        w = (s - sc[i - 1]) / (sc[i] - sc[i - 1])
        lo, hi = self._tables[i - 1], self._tables[i]
        tables = [a + w * (b - a) for a, b in zip(lo, hi)]
        nom = self.nominal
        return GaitReference.from_tables(nom.bm, nom.gait, nom.t, tables, nom.rows, nom.extrapolate, mass_scale=s)


def _resampled(t: np.ndarray, table: np.ndarray, at: np.ndarray, tol: float = 1e-9) -> np.ndarray:
    """``table`` (rows at times t, s) at the times ``at``: itself when they are t (to ``tol`` s),
    else each column linearly interpolated, held at the ends."""
    if len(t) == len(at) and np.max(np.abs(t - at)) <= tol:
        return table
    return np.column_stack([np.interp(at, t, col) for col in table.T])


def mass_schedule(bm: BipedModel, gait: Gait, mass_rate: float) -> MassScheduledReference | None:
    """The members of a gait file scheduled by the mass estimate, when the file has members and
    the estimate is on (``mass_rate`` > 0, 1/s); None otherwise (the file's gait is tracked)."""
    if mass_rate > 0.0 and gait.extra.get("members"):
        return MassScheduledReference(bm, gait)
    return None


def tracking_references(bm: BipedModel, gait: Gait,
                        mass_rate: float) -> tuple[GaitReference, MassScheduledReference | None]:
    """(the reference a controller starts on, the mass schedule or None) of a gait file: its
    schedule's nominal when :func:`mass_schedule` gives one, else the file's gait."""
    schedule = mass_schedule(bm, gait, mass_rate)
    return (schedule.nominal if schedule is not None else GaitReference(bm, gait)), schedule
