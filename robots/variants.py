"""Robot variants: the same robot with other numbers, made one way.

A variant of a robot is new parameters, not a new file and not a new URDF: :func:`variant` takes a
validated :class:`~biped.robots.params.RobotParams` and returns another one, validated again
(:func:`~biped.robots.params.params_from_dict`), with

- ``stiffness`` (N/m): the springy shin's spring stiffness (a design study's grid point, a
  co-optimized k recorded in a gait file's ``springs[*].stiffness``);
- ``mass_scale``: every body's mass and rotational inertia times this factor (a uniform change of
  density: lengths, CoM positions, springs, motors and the environment unchanged), the plants of
  the tracking experiments (``biped track --mass-scale``) and the members of a gait optimized for
  several masses (``biped optimize --mass-scales``);
- ``friction``: the toe-ground Coulomb coefficient.

The robot model of a variant is built in memory by :func:`biped.dynamics.model.load_model` (cached
per parameter set: a walk that needs the same variant twice builds it once).
"""

from __future__ import annotations

import math

from biped.robots.params import RobotParams, params_from_dict

_MASS_FIELDS = {
    "torso": ("mass", "inertia"),
    "thigh": ("mass", "inertia", "inertia_axial"),
    "shin": ("mass", "inertia", "inertia_axial"),
    "springy_shin": ("upper_mass", "upper_inertia", "lower_mass", "lower_inertia", "inertia_axial"),
}


def variant(params: RobotParams, *, stiffness: float | None = None, mass_scale: float = 1.0,
            friction: float | None = None) -> RobotParams:
    """``params`` with the springy shin's ``stiffness`` (N/m), masses and inertias x ``mass_scale``
    and the toe ``friction`` coefficient; a value left at its default is unchanged, and ``params``
    itself is returned when nothing changes. Raises ValueError (a :class:`ParamsError`) for a
    value out of range, naming it."""
    if not (isinstance(mass_scale, (int, float)) and math.isfinite(mass_scale) and mass_scale > 0.0):
        raise ValueError(f"mass scale must be a positive number, got {mass_scale}")
    if stiffness is None or float(stiffness) == params.springy_shin.stiffness:
        stiffness = None
    if friction is None or float(friction) == params.environment.friction:
        friction = None
    if stiffness is None and mass_scale == 1.0 and friction is None:
        return params
    raw = params.as_dict()
    what = []
    if mass_scale != 1.0:
        for section, keys in _MASS_FIELDS.items():
            for key in keys:
                raw[section][key] *= mass_scale
        what.append(f"masses x {mass_scale:g}")
    if stiffness is not None:
        raw["springy_shin"]["stiffness"] = float(stiffness)
        what.append(f"k = {float(stiffness):g} N/m")
    if friction is not None:
        raw["environment"]["friction"] = float(friction)
        what.append(f"mu = {float(friction):g}")
    return params_from_dict(raw, source=f"{params.source} ({', '.join(what)})")


__all__ = ["variant"]
