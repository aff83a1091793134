"""Parameters -> MJCF: the four mechanisms as MuJoCo models, a second plant beside the rigid one.

The same links, inertias, joint order and frames as the URDF export (:mod:`biped.robots.generate`)
and the Pinocchio model (:func:`biped.dynamics.model.build_pin_model`): the torso carries the two
slide joints ``base_x``, ``base_z`` (it cannot pitch), each leg a hip (axis -y), a knee (axis +y,
range [knee_min, knee_max]: its straight stop at 0 is the joint limit) and, on the springy
mechanisms, the shin's slide joint along the shin (coordinate = compression, + shortens the leg)
with the spring as joint stiffness (``springref`` 0 = full length; the hard stop at 0 is the joint
limit). MuJoCo adds what URDF has not:

- a toe sphere (radius ``ContactOptions.toe_radius``) centred on each toe frame, the only contact
  geoms; the ground is a plane ``toe_radius`` below z = 0, so a toe frame on the ground is at z = 0
  as in the rigid model. Every geom has contype = conaffinity = 0: the only contacts are the two
  explicit toe-ground ``<pair>`` s (friction mu from the parameters, condim 3);
- sites ``toe_left`` / ``toe_right`` at the toe frames;
- torque-limited motors on hips and knees (gear 1, ``ctrlrange`` = the torque limit);
- an equality constraint ``latch_<joint>`` (inactive at the start) for every joint whose lock the
  schedule declares a latch (``[locks]`` in ``robots/phases/*.toml``): the plant toggles it
  (``MjData.eq_active``) when the joint latches at its stop and when it is released.

Contact and stop parameters are :class:`ContactOptions` (defaults documented there). The committed
files ``robots/mjcf/<mechanism>.xml`` are this module's output for the default parameters and
options (``python -m biped.robots.mjcf`` rewrites them; a test checks they are up to date).
"""

from __future__ import annotations

import math
import sys
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

from biped.robots.generate import MECHANISMS, SIDES, SPRINGY, generator_main, write_mechanism_files
from biped.robots.mechanisms import load_mechanism
from biped.robots.params import RobotParams

MJCF_DIR = Path(__file__).with_name("mjcf")
INTEGRATORS = ("RK4", "implicitfast", "implicit", "Euler")
CONES = ("elliptic", "pyramidal")
GROUND_SIZE = 50.0  # m, half length of the ground boxes of a ground step


@dataclass(frozen=True)
class ContactOptions:
    """MuJoCo's contact, stop and integration parameters (SI units).

    - ``toe_radius`` (m, 1 mm): the toe sphere. A point foot's stand-in: it rolls by radius x
      shin rotation (0.5 mm over a stance of 0.5 rad; the MuJoCo plant's slip removes it).
    - ``solref`` (timeconst s, dampratio; 0.002 s, 1): the toe-ground contact as a critically damped
      mass-spring of time constant 2 ms (MuJoCo's default is 0.02 s, far softer than a hard floor);
      it must stay above 2 x ``timestep``.
    - ``solimp`` (MuJoCo's default 0.9, 0.95, 1 mm, 0.5, 2): the impedance rising from 0.9 to 0.95
      over 1 mm of penetration.
    - ``stop_solref``, ``stop_solimp``: the same for the joint limits (the knee's straight stop, the
      shin's hard stop, the ranges) and the latches.
    - ``cone``: "elliptic" (the Coulomb cone itself; "pyramidal" approximates it).
    - ``impratio`` (1, MuJoCo's default): the friction rows' impedance over the normal row's. MuJoCo's
      soft friction has no position reference: a loaded toe creeps at a speed ~ its tangential force
      x the regularization; at 1 a springy stance toe (a light effective mass: the 0.1 kg lower shin)
      creeps to and fro by ~0.9 mm over a stance with |f_x| / f_z ~ 0.2, a rigid one by ~0.1 mm;
      larger values make friction harder (impratio 10: 0.1-0.25 mm on the springy gaits, the walks'
      COT unchanged). Kept at 1 here, the setting of the first MuJoCo figures (the contact sweep,
      ``bench/mujoco_sweep.py``, varies the solref time constant and the timestep, not this).
    - ``timestep`` (s, 0.5 ms): two MuJoCo steps per 1 ms control tick.
    - ``integrator``: "RK4" (default) or "implicitfast". RK4: the robot has no velocity-dependent
      passive force (the springs are undamped), so the implicit integrators' one advantage
      (stability under stiff damping) buys nothing, while RK4 is 4th order in the smooth dynamics
      (a passive swing conserves energy to ~1e-9 relative over 0.5 s, tests/test_mujoco_model.py,
      where semi-implicit Euler drifts at first order), as the rigid plant's RK4 is; the soft
      contact at 2 ms (h / timeconst = 0.25) is well inside RK4's stability region.
    """

    toe_radius: float = 1e-3
    solref: tuple[float, float] = (0.002, 1.0)
    solimp: tuple[float, float, float, float, float] = (0.9, 0.95, 0.001, 0.5, 2.0)
    stop_solref: tuple[float, float] = (0.002, 1.0)
    stop_solimp: tuple[float, float, float, float, float] = (0.9, 0.95, 0.001, 0.5, 2.0)
    cone: str = "elliptic"
    impratio: float = 1.0
    timestep: float = 5e-4
    integrator: str = "RK4"

    def __post_init__(self) -> None:
        for name in ("toe_radius", "timestep", "impratio"):
            x = getattr(self, name)
            if not (isinstance(x, (int, float)) and math.isfinite(x) and x > 0):
                raise ValueError(f"ContactOptions.{name}: must be a finite number > 0, got {x!r}")
        for name, n in (("solref", 2), ("stop_solref", 2), ("solimp", 5), ("stop_solimp", 5)):
            x = getattr(self, name)
            if len(x) != n or not all(isinstance(a, (int, float)) and math.isfinite(a) for a in x):
                raise ValueError(f"ContactOptions.{name}: expected {n} finite numbers, got {x!r}")
        for name in ("solref", "stop_solref"):
            tc = getattr(self, name)[0]
            if tc > 0 and tc < 2 * self.timestep:
                raise ValueError(f"ContactOptions.{name}: time constant {tc} s is below 2 x timestep "
                                 f"({self.timestep} s): MuJoCo would stiffen it silently")
        if self.cone not in CONES:
            raise ValueError(f"ContactOptions.cone: expected one of {', '.join(CONES)}, got {self.cone!r}")
        if self.integrator not in INTEGRATORS:
            raise ValueError(f"ContactOptions.integrator: expected one of {', '.join(INTEGRATORS)}, "
                             f"got {self.integrator!r}")


def _fmt(x: float) -> str:
    return repr(float(x))


def _vec(*xs: float) -> str:
    return " ".join(_fmt(x) for x in xs)


def _joint_names(mechanism: str) -> tuple[str, ...]:
    names = ["base_x", "base_z"]
    for side in SIDES:
        names += [f"hip_{side}", f"knee_{side}"] + ([f"shin_{side}"] if mechanism in SPRINGY else [])
    return tuple(names)


def mjcf_string(params: RobotParams, mechanism: str, contact: ContactOptions = ContactOptions(),
                ground_step: tuple[float, float] | None = None) -> str:
    """The MJCF text of one mechanism for these parameters (deterministic, byte-stable).

    ``ground_step`` (x m, height m): the ground changes height beyond x (two ground boxes instead of
    the plane; :class:`biped.dynamics.plant.Ground`)."""
    if mechanism not in MECHANISMS:
        raise ValueError(f"unknown mechanism {mechanism!r}; choose one of {', '.join(MECHANISMS)}")
    p, c = params, contact
    r = c.toe_radius
    mech = load_mechanism(mechanism, _joint_names(mechanism), ("toe_left", "toe_right"))
    root = ET.Element("mujoco", model=f"{p.name}_{mechanism}")
    root.append(ET.Comment(f" generated by biped.robots.mjcf from {Path(p.source).name}: do not edit "))
    ET.SubElement(root, "compiler", angle="radian", autolimits="true")
    ET.SubElement(root, "option", timestep=_fmt(c.timestep), integrator=c.integrator, cone=c.cone,
                  impratio=_fmt(c.impratio), gravity=_vec(0, 0, -p.environment.gravity))
    default = ET.SubElement(root, "default")
    ET.SubElement(default, "geom", contype="0", conaffinity="0", rgba="0.6 0.6 0.65 1")
    ET.SubElement(default, "joint", solreflimit=_vec(*c.stop_solref), solimplimit=_vec(*c.stop_solimp))
    world = ET.SubElement(root, "worldbody")
    if ground_step is None:
        ET.SubElement(world, "geom", name="ground", type="plane", pos=_vec(0, 0, -r), size=_vec(0, 0, 1))
        grounds = ["ground"]
    else:
        x, h = ground_step
        ET.SubElement(world, "geom", name="ground", type="box", size=_vec(GROUND_SIZE, 1, 1),
                      pos=_vec(x - GROUND_SIZE, 0, -1 - r))
        ET.SubElement(world, "geom", name="ground_step", type="box", size=_vec(GROUND_SIZE, 1, 1),
                      pos=_vec(x + GROUND_SIZE, 0, h - 1 - r))
        grounds = ["ground", "ground_step"]
    vis = p.visual
    torso = ET.SubElement(world, "body", name="torso")
    ET.SubElement(torso, "joint", name="base_x", type="slide", axis=_vec(1, 0, 0))
    ET.SubElement(torso, "joint", name="base_z", type="slide", axis=_vec(0, 0, 1))
    ET.SubElement(torso, "inertial", pos=_vec(0, 0, 0), mass=_fmt(p.torso.mass),
                  diaginertia=_vec(*(p.torso.inertia,) * 3))
    ET.SubElement(torso, "geom", type="sphere", size=_fmt(vis.torso_radius), rgba="0.15 0.15 0.15 1")
    th, sh, sp = p.thigh, p.shin, p.springy_shin
    for side in SIDES:
        y = vis.hip_half_width if side == "left" else -vis.hip_half_width
        rgba = "0.2 0.4 0.8 1" if side == "left" else "0.8 0.3 0.2 1"
        thigh = ET.SubElement(torso, "body", name=f"thigh_{side}", pos=_vec(0, y, 0))
        ET.SubElement(thigh, "joint", name=f"hip_{side}", type="hinge", axis=_vec(0, -1, 0),
                      range=_vec(p.limits.hip_min, p.limits.hip_max))
        ET.SubElement(thigh, "inertial", pos=_vec(0, 0, -th.com), mass=_fmt(th.mass),
                      diaginertia=_vec(th.inertia, th.inertia, th.inertia_axial))
        ET.SubElement(thigh, "geom", type="capsule", fromto=_vec(0, 0, 0, 0, 0, -th.length),
                      size=_fmt(vis.link_radius), rgba=rgba)
        lower = ET.SubElement(thigh, "body", name=f"lower_leg_{side}", pos=_vec(0, 0, -th.length))
        ET.SubElement(lower, "joint", name=f"knee_{side}", type="hinge", axis=_vec(0, 1, 0),
                      range=_vec(p.limits.knee_min, p.limits.knee_max))
        if mechanism in SPRINGY:
            ET.SubElement(lower, "inertial", pos=_vec(0, 0, -sp.upper_com), mass=_fmt(sp.upper_mass),
                          diaginertia=_vec(sp.upper_inertia, sp.upper_inertia, sp.inertia_axial))
            ET.SubElement(lower, "geom", type="capsule", fromto=_vec(0, 0, 0, 0, 0, -sh.length),
                          size=_fmt(vis.link_radius), rgba=rgba)
            foot = ET.SubElement(lower, "body", name=f"foot_slider_{side}", pos=_vec(0, 0, -sh.length))
            ET.SubElement(foot, "joint", name=f"shin_{side}", type="slide", axis=_vec(0, 0, 1),
                          range=_vec(0.0, sp.stroke), stiffness=_fmt(sp.stiffness), springref="0",
                          damping=_fmt(sp.damping))
            ET.SubElement(foot, "inertial", pos=_vec(0, 0, sp.lower_com), mass=_fmt(sp.lower_mass),
                          diaginertia=_vec(sp.lower_inertia, sp.lower_inertia, sp.inertia_axial))
            ET.SubElement(foot, "geom", type="capsule", fromto=_vec(0, 0, 0, 0, 0, 2 * sp.stroke),
                          size=_fmt(0.6 * vis.link_radius))
            toe_body, toe_z = foot, 0.0
        else:
            ET.SubElement(lower, "inertial", pos=_vec(0, 0, -sh.com), mass=_fmt(sh.mass),
                          diaginertia=_vec(sh.inertia, sh.inertia, sh.inertia_axial))
            ET.SubElement(lower, "geom", type="capsule", fromto=_vec(0, 0, 0, 0, 0, -sh.length),
                          size=_fmt(vis.link_radius), rgba=rgba)
            toe_body, toe_z = lower, -sh.length
        ET.SubElement(toe_body, "geom", name=f"toe_{side}", type="sphere", size=_fmt(r), pos=_vec(0, 0, toe_z),
                      rgba="0.15 0.15 0.15 1")
        ET.SubElement(toe_body, "site", name=f"toe_{side}", pos=_vec(0, 0, toe_z), size=_fmt(r))
    pairs = ET.SubElement(root, "contact")
    mu = p.environment.friction
    for g in grounds:
        for side in SIDES:
            ET.SubElement(pairs, "pair", name=f"{g}_toe_{side}", geom1=g, geom2=f"toe_{side}", condim="3",
                          friction=_vec(mu, mu, 0.0, 0.0, 0.0), solref=_vec(*c.solref), solimp=_vec(*c.solimp))
    latches = mech.latched_joints(_joint_names(mechanism))
    if latches:
        eq = ET.SubElement(root, "equality")
        for j in latches:
            ET.SubElement(eq, "joint", name=f"latch_{j}", joint1=j, polycoef=_vec(0, 0, 0, 0, 0), active="false",
                          solref=_vec(*c.stop_solref), solimp=_vec(*c.stop_solimp))
    act = ET.SubElement(root, "actuator")
    lim = p.motors.torque_limit
    for side in SIDES:
        for j in (f"hip_{side}", f"knee_{side}"):
            ET.SubElement(act, "motor", name=j, joint=j, gear="1", ctrlrange=_vec(-lim, lim))
    ET.indent(root, space="  ")
    return ET.tostring(root, encoding="unicode") + "\n"


def mjcf_path(mechanism: str) -> Path:
    """Path of the committed MJCF file of a mechanism (default parameters and options)."""
    if mechanism not in MECHANISMS:
        raise ValueError(f"unknown mechanism {mechanism!r}; choose one of {', '.join(MECHANISMS)}")
    return MJCF_DIR / f"{mechanism}.xml"


def write_all(params: RobotParams, out_dir: Path, contact: ContactOptions = ContactOptions()) -> list[Path]:
    """Write the four MJCF files into ``out_dir``; return their paths."""
    return write_mechanism_files(out_dir, ".xml", lambda mech: mjcf_string(params, mech, contact))


def main(argv: list[str] | None = None) -> int:
    return generator_main(argv, "MJCF", MJCF_DIR, write_all)


if __name__ == "__main__":
    sys.exit(main())


__all__ = ["ContactOptions", "MJCF_DIR", "mjcf_path", "mjcf_string", "write_all"]
