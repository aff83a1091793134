"""One Pinocchio model per mechanism, with names, indices, springs and the left/right swap.

All joints are one-DOF (prismatic base, revolute hips and knees, prismatic springy shins), so
``nq == nv`` and a joint's name gives one index into both ``q`` and ``v``.
Units: q in m (base, shins) and rad (hips, knees); v in m/s and rad/s; tau in N and N m.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import numpy as np
import pinocchio as pin

from biped.dynamics.contact import FrictionCone
from biped.robots.generate import MECHANISMS, SPRINGY, urdf_string
from biped.robots.mechanisms import Mechanism, load_mechanism, swap_name
from biped.robots.params import RobotParams, load_params

TOES = ("toe_left", "toe_right")


class StateError(ValueError):
    """A state is not usable: wrong size, NaN/inf, or it violates the active constraints."""


@dataclass(frozen=True)
class Spring:
    """A linear spring-damper on one joint: generalized force -stiffness (q - rest) - damping v."""

    joint: str
    index: int
    stiffness: float  # N/m
    rest: float  # m
    damping: float  # N s/m


@dataclass
class BipedModel:
    """Pinocchio model of one mechanism plus everything the phases need by name.

    Build with :func:`load_model`. Holds no simulation state: create a ``pin.Data`` per
    thread/loop with :meth:`create_data` and pass it to the physics functions.
    """

    mechanism: Mechanism
    params: RobotParams
    model: pin.Model
    urdf: str
    joint_names: tuple[str, ...]
    springs: tuple[Spring, ...]
    motors: tuple[str, ...]
    toe_frame: dict[str, int] = field(default_factory=dict)

    # ---- sizes and lookups -------------------------------------------------------------
    @property
    def name(self) -> str:
        return self.mechanism.name

    @property
    def nv(self) -> int:
        return self.model.nv

    @property
    def gravity(self) -> float:
        return self.params.environment.gravity

    @property
    def friction(self) -> float:
        return self.params.environment.friction

    @cached_property
    def cone(self) -> FrictionCone:
        """The physical friction cone of this robot's toes (mu from its parameters, margin 0)."""
        return FrictionCone(self.friction)

    @property
    def torque_limit(self) -> float:
        return self.params.motors.torque_limit

    @property
    def velocity_limit(self) -> float:
        return self.params.motors.velocity_limit

    @cached_property
    def index(self) -> dict[str, int]:
        """Joint name -> index in q and v."""
        return {n: i for i, n in enumerate(self.joint_names)}

    def idx(self, joint: str) -> int:
        try:
            return self.index[joint]
        except KeyError:
            raise KeyError(f"{self.name}: no joint {joint!r}; joints are {', '.join(self.joint_names)}") from None

    @cached_property
    def motor_indices(self) -> np.ndarray:
        return np.array([self.idx(m) for m in self.motors], dtype=int)

    @cached_property
    def total_mass(self) -> float:
        """kg, sum of all link masses in the Pinocchio model."""
        return float(sum(inertia.mass for inertia in self.model.inertias))

    @cached_property
    def swap_permutation(self) -> np.ndarray:
        """Index array P with (relabelled q) = q[P]: the value of joint ``swap_name(n)`` goes to ``n``."""
        return np.array([self.idx(swap_name(n)) for n in self.joint_names], dtype=int)

    @cached_property
    def lower_limit(self) -> np.ndarray:
        return np.array(self.model.lowerPositionLimit, dtype=float)

    @cached_property
    def upper_limit(self) -> np.ndarray:
        return np.array(self.model.upperPositionLimit, dtype=float)

    def create_data(self) -> pin.Data:
        return self.model.createData()

    # ---- state helpers -----------------------------------------------------------------
    def swap_state(self, q: np.ndarray, v: np.ndarray, shift_x: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """Relabel the legs by name and shift base_x back by ``shift_x`` (m)."""
        P = self.swap_permutation
        q2 = np.asarray(q, dtype=float)[P].copy()
        v2 = np.asarray(v, dtype=float)[P].copy()
        q2[self.idx("base_x")] -= shift_x
        return q2, v2

    def check_state(self, q: np.ndarray, v: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray | None]:
        """Return q, v as float arrays; raise :class:`StateError` on a wrong size or NaN/inf."""
        q = np.asarray(q, dtype=float)
        if q.shape != (self.nv,):
            raise StateError(f"{self.name}: q must have shape ({self.nv},) ordered {self.joint_names}, got {q.shape}")
        if not np.all(np.isfinite(q)):
            bad = [self.joint_names[i] for i in np.flatnonzero(~np.isfinite(q))]
            raise StateError(f"{self.name}: q is not finite at {', '.join(bad)}")
        if v is not None:
            v = np.asarray(v, dtype=float)
            if v.shape != (self.nv,):
                raise StateError(f"{self.name}: v must have shape ({self.nv},), got {v.shape}")
            if not np.all(np.isfinite(v)):
                bad = [self.joint_names[i] for i in np.flatnonzero(~np.isfinite(v))]
                raise StateError(f"{self.name}: v is not finite at {', '.join(bad)}")
        return q, v

    def spring_force(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """Generalized spring-damper forces (N on shin joints), full length nv."""
        f = np.zeros(self.nv)
        for s in self.springs:
            f[s.index] = -s.stiffness * (q[s.index] - s.rest) - s.damping * v[s.index]
        return f

    def spring_energy(self, q: np.ndarray) -> float:
        """J, elastic energy of all springs."""
        return float(sum(0.5 * s.stiffness * (q[s.index] - s.rest) ** 2 for s in self.springs))

    def toe_position(self, data: pin.Data, q: np.ndarray, toe: str) -> np.ndarray:
        """World (x, z) of a toe, m. Runs forward kinematics on ``data``."""
        fid = self.toe_frame[toe]
        pin.forwardKinematics(self.model, data, q)
        pin.updateFramePlacement(self.model, data, fid)
        return data.oMf[fid].translation[[0, 2]].copy()


def load_model(mechanism: str, params: RobotParams | str | Path | None = None) -> BipedModel:
    """Build the Pinocchio model of ``mechanism`` from a parameter set (default: TARMER).

    The URDF is generated from the parameters (it equals the committed ``robots/urdf`` file for
    the default set); springs, gravity and limits come from the same parameters.
    """
    if mechanism not in MECHANISMS:
        raise ValueError(f"unknown mechanism {mechanism!r}; choose one of {', '.join(MECHANISMS)}")
    if not isinstance(params, RobotParams):
        params = load_params(params)
    urdf = urdf_string(params, mechanism)
    model = pin.buildModelFromXML(urdf)
    model.gravity.linear = np.array([0.0, 0.0, -params.environment.gravity])
    names = tuple(model.names[j] for j in range(1, model.njoints))
    for j in range(1, model.njoints):
        if model.joints[j].nq != 1 or model.joints[j].nv != 1:
            raise ValueError(f"{mechanism}: joint {model.names[j]} is not one-DOF")
        if model.joints[j].idx_q != j - 1:
            raise ValueError(f"{mechanism}: joint {model.names[j]} is out of order in q")
    springs: list[Spring] = []
    if mechanism in SPRINGY:
        sp = params.springy_shin
        for side in ("left", "right"):
            jn = f"shin_{side}"
            springs.append(Spring(jn, names.index(jn), sp.stiffness, 0.0, sp.damping))
    motors = tuple(n for n in names if n.startswith(("hip_", "knee_")))
    toe_frame = {}
    for toe in TOES:
        if not model.existFrame(toe):
            raise ValueError(f"{mechanism}: URDF has no frame {toe}")
        toe_frame[toe] = model.getFrameId(toe)
    mech = load_mechanism(mechanism, joint_names=names, toes=TOES)
    return BipedModel(
        mechanism=mech, params=params, model=model, urdf=urdf, joint_names=names,
        springs=tuple(springs), motors=motors, toe_frame=toe_frame,
    )
