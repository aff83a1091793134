"""One Pinocchio model per mechanism, with names, indices, springs and the left/right swap.

All joints are one-DOF (prismatic base, revolute hips and knees, prismatic springy shins), so
``nq == nv`` and a joint's name gives one index into both ``q`` and ``v``.
Units: q in m (base, shins) and rad (hips, knees); v in m/s and rad/s; tau in N and N m.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property, lru_cache
from pathlib import Path

import numpy as np
import pinocchio as pin

from biped.dynamics.contact import FrictionCone
from biped.robots.generate import BASE_RANGE, BASE_VELOCITY, MECHANISMS, SIDES, SPRINGY, urdf_string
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
    joint_names: tuple[str, ...]
    springs: tuple[Spring, ...]
    motors: tuple[str, ...]
    toe_frame: dict[str, int] = field(default_factory=dict)

    # ---- sizes and lookups -------------------------------------------------------------
    @cached_property
    def urdf(self) -> str:
        """The URDF text of this robot (an export, :func:`biped.robots.generate.urdf_string`; the
        model itself is built in memory from the parameters)."""
        return urdf_string(self.params, self.name)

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


def _inertia(mass: float, com: tuple[float, float, float], diag: tuple[float, float, float]) -> pin.Inertia:
    """kg, CoM (m) in the link frame, principal moments (kg m^2) about the CoM, axes of the link frame."""
    return pin.Inertia(float(mass), np.array(com, dtype=float), np.diag(np.array(diag, dtype=float)))


def build_pin_model(params: RobotParams, mechanism: str) -> pin.Model:
    """The Pinocchio model of ``mechanism`` built in memory from the parameters.

    The same kinematic tree, inertias, limits and frames as the URDF export
    (:func:`biped.robots.generate.urdf_string`) parsed by Pinocchio, operation for operation, so the
    two models are equal bit for bit (``tests/test_model.py`` checks M, h and the toes' positions);
    no URDF text is generated or parsed."""
    p = params
    m = pin.Model()
    m.name = f"{p.name}_{mechanism}"
    eye = pin.SE3.Identity()

    def one(x: float) -> np.ndarray:
        return np.array([float(x)])

    def joint(parent: int, model, xyz, name: str, lower: float, upper: float, effort: float, velocity: float,
              damping: float = 0.0) -> int:
        placement = pin.SE3(np.eye(3), np.array(xyz, dtype=float))
        return m.addJoint(parent, model, placement, name, one(-effort), one(effort), one(-velocity), one(velocity),
                          one(lower), one(upper), one(-0.0), one(0.0), one(damping))

    def body(jid: int, name: str, inertia: pin.Inertia | None, parent_frame: int) -> int:
        if inertia is not None:
            m.appendBodyToJoint(jid, inertia, eye)
        return m.addBodyFrame(name, jid, eye, parent_frame)

    f_world = m.addFrame(pin.Frame("world", 0, 0, eye, pin.FrameType.BODY))
    jx = joint(0, pin.JointModelPX(), (0, 0, 0), "base_x", -BASE_RANGE, BASE_RANGE, 0.0, BASE_VELOCITY)
    f_bx = body(jx, "base_x_link", None, m.addJointFrame(jx, f_world))
    jz = joint(jx, pin.JointModelPZ(), (0, 0, 0), "base_z", -BASE_RANGE, BASE_RANGE, 0.0, BASE_VELOCITY)
    f_torso = body(jz, "torso", _inertia(p.torso.mass, (0, 0, 0), (p.torso.inertia,) * 3), m.addJointFrame(jz, f_bx))
    th, sh, sp = p.thigh, p.shin, p.springy_shin
    effort, velocity = p.motors.torque_limit, p.motors.velocity_limit
    for side in SIDES:
        y = p.visual.hip_half_width if side == "left" else -p.visual.hip_half_width
        jh = joint(jz, pin.JointModelRevoluteUnaligned(np.array([0.0, -1.0, 0.0])), (0, y, 0), f"hip_{side}",
                   p.limits.hip_min, p.limits.hip_max, effort, velocity)
        f_th = body(jh, f"thigh_{side}", _inertia(th.mass, (0, 0, -th.com), (th.inertia, th.inertia, th.inertia_axial)),
                    m.addJointFrame(jh, f_torso))
        jk = joint(jh, pin.JointModelRY(), (0, 0, -th.length), f"knee_{side}", p.limits.knee_min, p.limits.knee_max,
                   effort, velocity)
        f_knee = m.addJointFrame(jk, f_th)
        if mechanism in SPRINGY:
            f_up = body(jk, f"lower_leg_{side}", _inertia(sp.upper_mass, (0, 0, -sp.upper_com),
                                                        (sp.upper_inertia, sp.upper_inertia, sp.inertia_axial)), f_knee)
            js = joint(jk, pin.JointModelPZ(), (0, 0, -sh.length), f"shin_{side}", 0.0, sp.stroke, 0.0, BASE_VELOCITY,
                       sp.damping)
            f_parent = body(js, f"foot_slider_{side}", _inertia(sp.lower_mass, (0, 0, sp.lower_com),
                                                               (sp.lower_inertia, sp.lower_inertia, sp.inertia_axial)),
                            m.addJointFrame(js, f_up))
            toe_joint, offset = js, 0.0
        else:
            f_parent = body(jk, f"lower_leg_{side}", _inertia(sh.mass, (0, 0, -sh.com),
                                                            (sh.inertia, sh.inertia, sh.inertia_axial)), f_knee)
            toe_joint, offset = jk, -sh.length
        at_toe = pin.SE3(np.eye(3), np.array([0.0, 0.0, offset]))
        f_fixed = m.addFrame(pin.Frame(f"toe_joint_{side}", toe_joint, f_parent, at_toe, pin.FrameType.FIXED_JOINT))
        m.addFrame(pin.Frame(f"toe_{side}", toe_joint, f_fixed, at_toe, pin.FrameType.BODY))
    return m


def load_model(mechanism: str, params: RobotParams | str | Path | None = None) -> BipedModel:
    """The robot model of ``mechanism`` for a parameter set (default: TARMER), built in memory.

    Springs, gravity and limits come from the same parameters. Models are cached per
    (mechanism, parameters): loading the same robot again returns the same model, so a walk
    that needs a variant (:func:`biped.robots.variants.variant`) several times builds it once.
    A model holds no simulation state (create a ``pin.Data`` per user).
    """
    if mechanism not in MECHANISMS:
        raise ValueError(f"unknown mechanism {mechanism!r}; choose one of {', '.join(MECHANISMS)}")
    if not isinstance(params, RobotParams):
        params = load_params(params)
    return _model(mechanism, params)


@lru_cache(maxsize=128)
def _model(mechanism: str, params: RobotParams) -> BipedModel:
    model = build_pin_model(params, mechanism)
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
        for side in SIDES:
            jn = f"shin_{side}"
            springs.append(Spring(jn, names.index(jn), sp.stiffness, 0.0, sp.damping))
    motors = tuple(n for n in names if n.startswith(("hip_", "knee_")))
    toe_frame = {}
    for toe in TOES:
        if not model.existFrame(toe):
            raise ValueError(f"{mechanism}: the model has no frame {toe}")
        toe_frame[toe] = model.getFrameId(toe)
    mech = load_mechanism(mechanism, joint_names=names, toes=TOES)
    return BipedModel(mechanism=mech, params=params, model=model, joint_names=names, springs=tuple(springs),
                      motors=motors, toe_frame=toe_frame)


def mass_scaled_models(bm: BipedModel, scales) -> list[BipedModel]:
    """The robot of ``bm`` with every link's mass and inertia x each of ``scales`` (``bm`` itself for
    1): :func:`biped.robots.variants.variant` per scale, built (once) by :func:`load_model`."""
    from biped.robots.variants import variant

    return [bm if s == 1.0 else load_model(bm.name, variant(bm.params, mass_scale=s)) for s in scales]
