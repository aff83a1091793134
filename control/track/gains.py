"""The whole-body controller's gains and weights (:class:`WBCGains`, SI units) and how they are
given: a gait file's ``tracking_gains`` under ``--gain NAME=VALUE`` items (:func:`parse_gains`).

Both friction margins are **fractions** of the robot's Coulomb coefficient mu
(:class:`biped.dynamics.contact.FrictionCone`): the QP holds its ground forces inside
mu (1 - ``friction_margin``) and a predicted touch-down impulse inside
mu (1 - ``impulse_friction_margin``). A gait file written before this convention asked for
absolute margins (the cone mu less the margin);
:func:`biped.control.formats.gait.tracking_gains` converts those when it reads them.

This module imports neither Pinocchio nor ProxQP: the command line checks its gains with it.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass


@dataclass(frozen=True)
class WBCGains:
    """Gains and weights of the QP (SI units)."""

    kp: float = 400.0  # 1/s^2, joint position gain of the acceleration target
    kd: float = 40.0  # 1/s, joint rate gain
    kp_base: float = 400.0  # 1/s^2, hip position (base_x, base_z relative to the stance toe)
    kd_base: float = 40.0  # 1/s
    w_joint: float = 1.0  # weight of a hip/knee acceleration error, (rad/s^2)^-2
    w_base: float = 1.0  # weight of a hip acceleration error, (m/s^2)^-2
    w_spring: float = 0.01  # weight on a springy shin's acceleration (it is passive)
    w_tau: float = 1e-3  # (N m)^-2, torque close to the feed-forward
    w_force: float = 0.1  # N^-2, constraint forces close to the gait's (fixes the internal force of a double support)
    f_min: float = 1.0  # N, least normal force on a held toe (the unloading toe may reach 0)
    # fraction of mu, in [0, 1): the QP keeps |f_x| <= mu (1 - margin) f_z, forces drift within a
    # tick (0.125: 0.7 at mu 0.8, the absolute 0.1 of the files written before the relative convention)
    friction_margin: float = 0.125
    limit_rate: float = 200.0  # 1/s, knee range barrier (40/s would stop the gaits' fast swing-knee extensions)
    eps_abs: float = 1e-9  # ProxQP absolute tolerance (the dynamics equality holds to this)
    max_iter: int = 300
    # fraction of mu, in [0, 1): the touch-down impulse keeps |L_x| <= mu (1 - this) L_z (the gaits
    # touch down near mu; 0.025: 0.78 at mu 0.8, the former absolute impulse_margin 0.02)
    impulse_friction_margin: float = 0.025
    impulse_horizon: float = 0.0  # s: this close to a predicted touch-down its impulse is kept in the cone (0: off)
    event_horizon: float = 1e-3  # s: a tick whose phase end is predicted this close also keeps the next mode's cone
    cone_lookahead: float = 1.0  # ticks: the cone also holds for the forces drifted this many ticks ahead
    lift_force: float = 0.5  # N, the pull a toe the controller lifts must get in the held dynamics (it leaves at once)
    # N: an unloading toe this light (in the QP's model) is lifted. At 2 N a 10 % lighter plant's
    # real toe force was already near 0 and its toe slid in the double support; 6 N walks it, and
    # the four nominal walks are unchanged (the README at 5a8fcbd, "Tracking controller")
    lift_below: float = 6.0
    lift_acceleration: float = 2.0  # m/s^2, least upward acceleration of a toe the controller lifts
    fallback_kp: float = 30.0  # N m/rad, PD of the fallback torque
    fallback_kd: float = 1.0  # N m s/rad
    phase_variable: str = "hip"  # "hip": hip position over the stance toe; "time": time since the phase began
    # s: with the hip phase variable, the phase time lags the time since the phase began by at most
    # this. Unbounded, a hip that stops freezes the reference where it is and the robot can stand
    # still: the step-robust kneed gait on a 10 % lighter plant balanced on its stance toe for 20 s
    # (the README at 5a8fcbd, "Tracking controller")
    phase_lag_max: float = 0.05
    # 1/s: a stance toe the plant reports off the ground (its switch open: a hop) gets x_dd = -rate x_d,
    # its sliding velocity driven to zero before it lands (a landing that slides needs an impulse
    # outside the cone); the QP then holds only the toes on the ground. 0: off (the QP assumes the
    # phase's contacts whatever the switches say; the robust kneed gait's -0.5 N s hop then lands
    # sliding, the README at 5a8fcbd, "Tracking controller")
    landing_rate: float = 100.0
    # 1/s: the controller estimates the plant's mass scale online from each single-support tick's
    # measured velocity change (control/mass_estimate.py, forgetting time constant 1 / rate) and
    # scales its model's M and h by it. 0: off (the model's masses as they are)
    mass_rate: float = 0.0
    mass_sample_every: int = 2  # the estimate samples one tick in this many (the README at 5a8fcbd: 10 walked fewer)

    def __post_init__(self) -> None:
        """Every number finite and in its range (:data:`RANGES`), the phase variable one of its
        names: a bad gain fails when the gains are made, before any work, naming the field."""
        from biped.robots import validate

        for name, (lo, hi, unit) in RANGES.items():
            x = getattr(self, name)
            if name in _COUNTS:
                validate.count(name, x, int(lo))
                if x > hi:
                    raise validate.SettingError(f"{name}: must be an integer in [{lo:g}, {hi:g}], got {x!r}")
            elif name in _FRACTIONS:
                validate.fraction(name, x)
            elif name == "phase_lag_max" and x == float("inf"):  # unbounded: the phase time may lag freely
                continue
            else:
                validate.in_range(name, x, lo, hi, unit)
        if self.phase_variable not in ("hip", "time"):
            raise validate.SettingError(f"phase_variable: must be 'hip' or 'time', got {self.phase_variable!r}")


#: (least, largest, unit) of every numeric gain: wide physical ranges (a gain beyond them is a
#: typo, not a tuning), checked by ``WBCGains.__post_init__``
RANGES: dict[str, tuple[float, float, str]] = {
    "kp": (0.0, 1e6, "1/s^2"), "kd": (0.0, 1e4, "1/s"), "kp_base": (0.0, 1e6, "1/s^2"), "kd_base": (0.0, 1e4, "1/s"),
    "w_joint": (0.0, 1e6, "(rad/s^2)^-2"), "w_base": (0.0, 1e6, "(m/s^2)^-2"), "w_spring": (0.0, 1e6, ""),
    "w_tau": (0.0, 1e6, "(N m)^-2"), "w_force": (0.0, 1e6, "N^-2"), "f_min": (0.0, 1e6, "N"),
    "friction_margin": (0.0, 1.0, ""), "limit_rate": (0.0, 1e6, "1/s"), "eps_abs": (1e-15, 1.0, ""),
    "max_iter": (1, 100_000, ""), "impulse_friction_margin": (0.0, 1.0, ""), "impulse_horizon": (0.0, 10.0, "s"),
    "event_horizon": (0.0, 10.0, "s"), "cone_lookahead": (0.0, 1000.0, "ticks"), "lift_force": (0.0, 1e6, "N"),
    "lift_below": (0.0, 1e6, "N"), "lift_acceleration": (0.0, 1e4, "m/s^2"), "fallback_kp": (0.0, 1e6, "N m/rad"),
    "fallback_kd": (0.0, 1e4, "N m s/rad"), "phase_lag_max": (0.0, 1e3, "s"), "landing_rate": (0.0, 1e6, "1/s"),
    "mass_rate": (0.0, 1e6, "1/s"), "mass_sample_every": (1, 1_000_000, ""),
}
_COUNTS = frozenset({"max_iter", "mass_sample_every"})
_FRACTIONS = frozenset({"friction_margin", "impulse_friction_margin"})


#: former gain names, and what they are now
_RENAMED = {"impulse_margin": "impulse_friction_margin, a fraction of mu (the cone held is mu (1 - margin))"}


def _a(kind: type) -> str:
    """'a float', 'an int', 'a str' (for error messages)."""
    return f"{'an' if kind.__name__[0] in 'aeiou' else 'a'} {kind.__name__}"


def parse_gains(items: list[str], base: dict | None = None, base_name: str = "tracking_gains"):
    """``WBCGains`` from ``NAME=VALUE`` strings (each value converted to the field's type) over
    ``base`` (a gait file's ``tracking_gains``, :func:`~biped.control.formats.gait.tracking_gains`;
    a bad name or value there is an error naming ``base_name``.NAME)."""
    fields = {f.name: f for f in dataclasses.fields(WBCGains)}
    default = WBCGains()

    def convert(name, raw, what):
        if name in _RENAMED:
            raise ValueError(f"{what}: {name} is now {_RENAMED[name]}")
        if name not in fields:
            raise ValueError(f"{what}: expected NAME=VALUE with NAME one of {', '.join(fields)}")
        kind = type(getattr(default, name))
        try:
            value = kind(raw)
            if kind is int and float(raw) != value:  # int(100.5) would silently truncate
                raise ValueError
        except (TypeError, ValueError) as exc:
            raise ValueError(f"{what}: {name} takes {_a(kind)}, got {raw!r}") from exc
        return value

    values = {}
    for name, raw in (base or {}).items():  # a file's values: numbers for numbers, names for names
        what = f"{base_name}.{name}"
        if name in fields and isinstance(raw, str) != isinstance(getattr(default, name), str):
            raise ValueError(f"{what}: {name} takes {_a(type(getattr(default, name)))}, got {raw!r}")
        values[name] = convert(name, raw, what)
    for item in items:
        name, eq, raw = item.partition("=")
        values[name] = convert(name if eq else "", raw, f"--gain {item!r}")
    return WBCGains(**values)


__all__ = ["RANGES", "WBCGains", "parse_gains"]
