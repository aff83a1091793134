"""Uneven ground for the tracking plant: a seeded random sequence of ground steps, and a slope.

**Ground steps.** :class:`Terrain` extends the plant's :class:`biped.dynamics.plant.Ground` (flat
ground with one step at ``step_x``) by a piecewise-constant profile: from each ``x_i`` on the
ground is at height ``z_i`` (m; the single step's height adds on top). The plant measures every
toe height and the hip's height from the ground under them (:meth:`height`), and a touch-down
whose toe meets a step's edge instead of its top is a ``stub`` failure, as for the single step.
:func:`random_terrain` draws the profile from a seed: a change every ``spacing`` x U(0.5, 1.5) m
(default the gait's stride: about one per step, at random places in the step), each a step of
U(-h, h) (default h = 1 cm) with the level clipped to +-h, so that every step and every level is
within +-h; the first ``flat`` m ahead of the start are flat (the first step is walked on the
ground the gait starts on).

**Slope.** A slope of ``a`` degrees (+ uphill) is the plant's gravity turned by ``a`` in the
sagittal plane (:func:`sloped_model`): in the slope's frame the ground is z = 0, the friction
cone is the slope's, and gravity is g (-sin a, -cos a). The controller keeps its nominal model
(level ground, gravity along -z): the slope is a disturbance it does not know about.
"""

from __future__ import annotations

import math
from bisect import bisect_right
from dataclasses import dataclass, field, replace

import numpy as np
import pinocchio as pin

from biped.dynamics.model import BipedModel
from biped.dynamics.plant import Ground
from biped.robots import validate

#: degrees: the steepest slope a walk accepts (a few degrees is the intended use)
MAX_SLOPE_DEG = 15.0


@dataclass(frozen=True)
class Terrain(Ground):
    """:class:`Ground` with a profile: height ``z_i`` (m) from ``x_i`` (m) on, ``profile = ((x_i, z_i), ...)``,
    x_i increasing; 0 before the first. The single step (``step_x``, ``step_height``) adds."""

    profile: tuple[tuple[float, float], ...] = ()
    _xs: list = field(default_factory=list, init=False, repr=False, compare=False)
    _zs: list = field(default_factory=list, init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        xs = [float(x) for x, _ in self.profile]
        zs = [float(z) for _, z in self.profile]
        for i, (x, z) in enumerate(zip(xs, zs)):
            if not (math.isfinite(x) and math.isfinite(z)):
                raise validate.SettingError(f"terrain profile[{i}]: x and z must be finite (m), got ({x!r}, {z!r})")
            validate.in_range(f"terrain profile[{i}] height", z, -0.1, 0.1, "m")
        for i in range(1, len(xs)):
            if not xs[i] > xs[i - 1]:
                raise validate.SettingError(f"terrain profile[{i}]: x must increase, got {xs[i]} m after {xs[i - 1]} m")
        object.__setattr__(self, "_xs", xs)
        object.__setattr__(self, "_zs", zs)

    def height(self, x: float) -> float:
        """m, ground height under world x (m)."""
        i = bisect_right(self._xs, x)
        return (self._zs[i - 1] if i else 0.0) + Ground.height(self, x)

    def to_dict(self) -> dict:
        return {"profile": [[x, z] for x, z in zip(self._xs, self._zs)],
                "step_x": None if math.isinf(self.step_x) else self.step_x, "step_height": self.step_height}


def random_terrain(seed: int, start: float, spacing: float, length: float = 20.0, height: float = 0.01,
                   flat: float | None = None) -> Terrain:
    """Seeded random ground steps from ``start + flat`` (m; ``flat`` default one ``spacing``) over
    ``length`` m: a change every ``spacing`` x U(0.5, 1.5) m, each by U(-height, height), the level
    clipped to +-height (m)."""
    if isinstance(seed, bool) or not isinstance(seed, int):
        raise validate.SettingError(f"terrain seed: must be an integer, got {seed!r}")
    validate.positive("terrain spacing", spacing, "m")
    validate.positive("terrain length", length, "m")
    validate.in_range("terrain height", height, 0.0, 0.1, "m")
    rng = np.random.default_rng(seed)
    x = float(start) + (spacing if flat is None else float(flat))
    end = x + length
    z = 0.0
    profile = []
    while x < end:
        z = float(np.clip(z + rng.uniform(-height, height), -height, height))
        profile.append((round(x, 6), round(z, 6)))
        x += spacing * rng.uniform(0.5, 1.5)
    return Terrain(profile=tuple(profile))


def sloped_model(bm: BipedModel, slope_deg: float) -> BipedModel:
    """``bm`` walking up a slope of ``slope_deg`` degrees (+ uphill): its gravity turned in the
    sagittal plane, g (-sin a, 0, -cos a) in the slope's frame (a copy; ``bm`` is unchanged)."""
    validate.in_range("slope", slope_deg, -MAX_SLOPE_DEG, MAX_SLOPE_DEG, "degrees")
    if slope_deg == 0.0:
        return bm
    a = math.radians(slope_deg)
    model = pin.Model(bm.model)
    g = bm.gravity
    model.gravity.linear = np.array([-g * math.sin(a), 0.0, -g * math.cos(a)])
    return replace(bm, model=model)
