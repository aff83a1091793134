"""The toe-ground contact model: one Coulomb friction cone, one margin convention.

A toe on the ground carries a force (f_x, f_z) (N, world x forward and z up; or an impulse
(L_x, L_z) in N s, the same cone). It is inside the Coulomb cone of coefficient mu when

    f_z >= 0  and  |f_x| <= mu f_z.

Every user of the cone (the event guards and impact checks of the dynamics, the gait NLP's rows,
the whole-body controller's QP rows, the checks a reader runs on a gait file, the figures) holds
a :class:`FrictionCone`. Its ``margin`` is always a **fraction** of mu: the cone it holds is

    mu_held = mu (1 - margin),      0 <= margin < 1,

so margin 0 is the physical cone (the plants, the checks), the gait NLP keeps its forces inside
mu (1 - 0.05) by default (``TranscriptionOptions.friction_margin``) and the controller's QP inside
mu (1 - 0.125) (``WBCGains.friction_margin``). mu comes from the robot of the motion at hand
(its parameter file's ``environment.friction``), never a default robot's.

Expressions are written once here: :meth:`FrictionCone.margin` (mu f_z - |f_x|, >= 0 inside),
:meth:`FrictionCone.rows` (the two linear rows mu f_z -+ f_x >= 0 that an optimizer or QP holds; they
are linear, so the same call maps force derivatives to row derivatives), :meth:`FrictionCone.ratio`
(|f_x| / f_z, the friction a force demands) and :meth:`FrictionCone.contains`;
:meth:`FrictionCone.bounded_rows` gives the rows as f_x -+ mu f_z, the form of the controller's QP rows.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any


@dataclass(frozen=True)
class FrictionCone:
    """Coulomb cone of coefficient ``mu`` held with a relative ``margin`` (see the module docstring)."""

    mu: float  # Coulomb coefficient of the physical contact (dimensionless)
    margin: float = 0.0  # fraction of mu kept in reserve, in [0, 1)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.mu) and self.mu > 0.0):
            raise ValueError(f"friction cone: mu must be a finite number > 0, got {self.mu!r}")
        if not (math.isfinite(self.margin) and 0.0 <= self.margin < 1.0):
            raise ValueError(f"friction cone: the margin is a fraction of mu in [0, 1), got {self.margin!r}")

    @property
    def held(self) -> float:
        """The coefficient actually held: mu (1 - margin)."""
        return self.mu * (1.0 - self.margin)

    def with_margin(self, margin: float) -> "FrictionCone":
        """The same contact held with another relative margin."""
        return FrictionCone(self.mu, margin)

    def margin_of(self, fx: Any, fz: Any) -> Any:
        """mu_held f_z - |f_x| (N or N s): >= 0 inside the held cone (the slip guard's value)."""
        return self.held * fz - abs(fx)

    def rows(self, fx: Any, fz: Any) -> tuple[Any, Any]:
        """(mu_held f_z - f_x, mu_held f_z + f_x): both >= 0 inside the held cone. Linear in (f_x, f_z),
        so applied to force derivatives it gives the rows' derivatives."""
        mu = self.held
        return mu * fz - fx, mu * fz + fx

    @staticmethod
    def ratio_of(fx: float, fz: float) -> float:
        """|f_x| / f_z, the friction coefficient a force (or impulse) needs (inf when f_z <= 0)."""
        return float(abs(fx) / fz) if fz > 0 else math.inf

    def ratio(self, fx: float, fz: float) -> float:
        """|f_x| / f_z, the friction coefficient the force needs (inf when f_z <= 0)."""
        return self.ratio_of(fx, fz)

    def bound(self, fz: Any) -> Any:
        """mu_held f_z: the largest |f_x| the held cone allows at normal force f_z (N or N s)."""
        return self.held * fz

    def contains(self, fx: float, fz: float, tol: float = 0.0) -> bool:
        """Whether (f_x, f_z) lies in the held cone, |f_x| <= mu_held max(f_z, 0) + tol."""
        return abs(fx) <= self.held * max(fz, 0.0) + tol

    def bounded_rows(self, fx: Any, fz: Any) -> tuple[Any, Any]:
        """(f_x - mu_held f_z, f_x + mu_held f_z): inside the held cone the first is <= 0 and the
        second >= 0. The two rows of :meth:`rows` with f_x's coefficient +1, as a QP's two-sided rows
        l <= C x <= u hold them (the whole-body controller's); linear, like :meth:`rows`."""
        mu = self.held
        return fx - mu * fz, fx + mu * fz


def robot_cone(friction: float, margin: float = 0.0) -> FrictionCone:
    """The cone of a robot whose parameter file gives ``environment.friction`` = ``friction``."""
    return FrictionCone(float(friction), float(margin))


__all__ = ["FrictionCone", "robot_cone"]
