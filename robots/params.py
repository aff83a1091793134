"""Robot parameter files: load, validate, and hold every physical constant of one robot.

A parameter file is TOML (see ``robots/params/tarmer.toml``). Every field is required and
checked on load; a missing, mistyped, non-finite, out-of-range or unphysical value (outside
``_RANGES``: e.g. a mass above 1e3 kg, a length above 10 m, a stiffness above 1e7 N/m) raises
:class:`ParamsError` naming the field (``thigh.mass``), never a silent default.
SI units throughout: kg, m, kg m^2, N/m, N s/m, N m, rad, rad/s, m/s^2.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any, Mapping

DEFAULT_PARAMS = Path(__file__).with_name("params") / "tarmer.toml"


class ParamsError(ValueError):
    """A parameter file is malformed; the message names the bad field."""


@dataclass(frozen=True)
class Environment:
    gravity: float  # m/s^2, magnitude, along -z
    friction: float  # Coulomb coefficient


@dataclass(frozen=True)
class Torso:
    mass: float  # kg, concentrated at the hip
    inertia: float  # kg m^2


@dataclass(frozen=True)
class Link:
    mass: float  # kg
    length: float  # m, joint axis to the next joint axis (or the toe)
    com: float  # m, CoM distance from the proximal joint along the link
    inertia: float  # kg m^2, pitch axis through the CoM
    inertia_axial: float  # kg m^2


@dataclass(frozen=True)
class SpringyShin:
    upper_mass: float  # kg
    upper_com: float  # m below the knee
    upper_inertia: float  # kg m^2
    lower_mass: float  # kg
    lower_com: float  # m above the toe
    lower_inertia: float  # kg m^2
    inertia_axial: float  # kg m^2
    stiffness: float  # N/m
    damping: float  # N s/m
    stroke: float  # m


@dataclass(frozen=True)
class Motors:
    torque_limit: float  # N m
    velocity_limit: float  # rad/s


@dataclass(frozen=True)
class Limits:
    hip_min: float  # rad
    hip_max: float  # rad
    knee_min: float  # rad
    knee_max: float  # rad


@dataclass(frozen=True)
class Visual:
    hip_half_width: float  # m
    link_radius: float  # m
    torso_radius: float  # m
    toe_radius: float  # m


# (section name, dataclass, fields that may be zero rather than strictly positive, fields of any sign)
_SECTIONS: tuple[tuple[str, type, frozenset[str], frozenset[str]], ...] = (
    ("environment", Environment, frozenset(), frozenset()),
    ("torso", Torso, frozenset(), frozenset()),
    ("thigh", Link, frozenset(), frozenset()),
    ("shin", Link, frozenset(), frozenset()),
    ("springy_shin", SpringyShin, frozenset({"damping"}), frozenset()),
    ("motors", Motors, frozenset(), frozenset()),
    ("limits", Limits, frozenset({"knee_min"}), frozenset({"hip_min", "hip_max", "knee_min", "knee_max"})),
    ("visual", Visual, frozenset(), frozenset()),
)


@dataclass(frozen=True)
class RobotParams:
    """All physical constants of one robot, validated. Build with :func:`load_params`."""

    name: str
    source: str  # where it was read from (path or "<dict>")
    environment: Environment
    torso: Torso
    thigh: Link
    shin: Link
    springy_shin: SpringyShin
    motors: Motors
    limits: Limits
    visual: Visual

    @property
    def total_mass(self) -> float:
        """kg: torso + two thighs + two shins (the springy split has the same total)."""
        return self.torso.mass + 2.0 * (self.thigh.mass + self.shin.mass)

    @property
    def springy_total_mass(self) -> float:
        """kg: the same total with the springy shin's two parts."""
        s = self.springy_shin
        return self.torso.mass + 2.0 * (self.thigh.mass + s.upper_mass + s.lower_mass)

    def as_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {"name": self.name}
        for section, _cls, _z, _s in _SECTIONS:
            obj = getattr(self, section)
            out[section] = {f.name: getattr(obj, f.name) for f in fields(obj)}
        return out


#: the physical range of every field (least, largest, unit): a robot of a 1e10 kg thigh, a 20 m
#: shin or a 1e9 N/m spring is a typo, refused naming the field, not a model to simulate. The
#: ranges are wide (a hobby biped to a large humanoid's leg); the sign rules above still apply.
_MASS, _LENGTH, _INERTIA = (1e-6, 1e3, "kg"), (1e-6, 10.0, "m"), (1e-12, 1e3, "kg m^2")
_RANGES: dict[str, dict[str, tuple[float, float, str]]] = {
    "environment": {"gravity": (1e-3, 100.0, "m/s^2"), "friction": (1e-3, 10.0, "")},
    "torso": {"mass": _MASS, "inertia": _INERTIA},
    "thigh": {"mass": _MASS, "length": _LENGTH, "com": _LENGTH, "inertia": _INERTIA, "inertia_axial": _INERTIA},
    "shin": {"mass": _MASS, "length": _LENGTH, "com": _LENGTH, "inertia": _INERTIA, "inertia_axial": _INERTIA},
    "springy_shin": {"upper_mass": _MASS, "upper_com": _LENGTH, "upper_inertia": _INERTIA, "lower_mass": _MASS,
                     "lower_com": _LENGTH, "lower_inertia": _INERTIA, "inertia_axial": _INERTIA,
                     "stiffness": (1e-3, 1e7, "N/m"), "damping": (0.0, 1e5, "N s/m"), "stroke": _LENGTH},
    "motors": {"torque_limit": (1e-6, 1e5, "N m"), "velocity_limit": (1e-6, 1e4, "rad/s")},
    "limits": {"hip_min": (-math.pi, math.pi, "rad"), "hip_max": (-math.pi, math.pi, "rad"),
               "knee_min": (0.0, math.pi, "rad"), "knee_max": (0.0, math.pi, "rad")},
    "visual": {"hip_half_width": _LENGTH, "link_radius": _LENGTH, "torso_radius": _LENGTH, "toe_radius": _LENGTH},
}


def _number(value: Any, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ParamsError(f"{where}: expected a number, got {type(value).__name__} {value!r}")
    x = float(value)
    if not math.isfinite(x):
        raise ParamsError(f"{where}: must be finite, got {value!r}")
    return x


def params_from_dict(raw: Mapping[str, Any], source: str = "<dict>") -> RobotParams:
    """Validate a parsed parameter mapping; raise :class:`ParamsError` naming the bad field."""
    if not isinstance(raw, Mapping):
        raise ParamsError(f"{source}: the top level must be a table")
    name = raw.get("name")
    if not isinstance(name, str) or not name.strip():
        raise ParamsError(f"{source}: name: required, a non-empty string")
    known = {"name"} | {s for s, *_ in _SECTIONS}
    unknown = sorted(set(raw) - known)
    if unknown:
        raise ParamsError(f"{source}: unknown field(s) {', '.join(unknown)}")
    built: dict[str, Any] = {}
    for section, cls, may_be_zero, any_sign in _SECTIONS:
        table = raw.get(section)
        if not isinstance(table, Mapping):
            raise ParamsError(f"{source}: [{section}]: required table is missing")
        wanted = [f.name for f in fields(cls)]
        extra = sorted(set(table) - set(wanted))
        if extra:
            raise ParamsError(f"{source}: {section}.{extra[0]}: unknown field")
        values = {}
        for key in wanted:
            where = f"{source}: {section}.{key}"
            if key not in table:
                raise ParamsError(f"{where}: required field is missing")
            x = _number(table[key], where)
            if key not in any_sign:
                if key in may_be_zero and x < 0.0:
                    raise ParamsError(f"{where}: must be >= 0, got {x}")
                if key not in may_be_zero and x <= 0.0:
                    raise ParamsError(f"{where}: must be > 0, got {x}")
            lo, hi, unit = _RANGES[section][key]
            if not lo <= x <= hi:
                raise ParamsError(f"{where}: {x:g}{' ' + unit if unit else ''} is outside the physical range "
                                  f"[{lo:g}, {hi:g}]{' ' + unit if unit else ''}")
            values[key] = x
        built[section] = cls(**values)
    p = RobotParams(name=name, source=source, **built)
    _check_consistency(p)
    return p


def _check_consistency(p: RobotParams) -> None:
    src = p.source
    for link in ("thigh", "shin"):
        obj = getattr(p, link)
        if obj.com > obj.length:
            raise ParamsError(f"{src}: {link}.com: {obj.com} m lies beyond the link length {obj.length} m")
    s = p.springy_shin
    if s.upper_com > p.shin.length:
        raise ParamsError(f"{src}: springy_shin.upper_com: beyond the shin length {p.shin.length} m")
    if s.lower_com > p.shin.length:
        raise ParamsError(f"{src}: springy_shin.lower_com: beyond the shin length {p.shin.length} m")
    if s.stroke >= p.shin.length:
        raise ParamsError(f"{src}: springy_shin.stroke: must be shorter than the shin ({p.shin.length} m)")
    lim = p.limits
    if not lim.hip_min < lim.hip_max:
        raise ParamsError(f"{src}: limits.hip_min: must be below limits.hip_max")
    if not lim.knee_min < lim.knee_max:
        raise ParamsError(f"{src}: limits.knee_min: must be below limits.knee_max")
    if lim.knee_min < 0.0:
        raise ParamsError(f"{src}: limits.knee_min: negative means knee hyperextension; must be >= 0")


def load_params(path: str | Path | None = None) -> RobotParams:
    """Read and validate a TOML parameter file (default: the TARMER reference set)."""
    path = Path(path) if path is not None else DEFAULT_PARAMS
    if not path.is_file():
        raise ParamsError(f"{path}: no such parameter file")
    try:
        raw = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise ParamsError(f"{path}: not valid TOML: {exc}") from exc
    return params_from_dict(raw, source=str(path))


__all__ = ["DEFAULT_PARAMS", "ParamsError", "RobotParams", "load_params", "params_from_dict"]
