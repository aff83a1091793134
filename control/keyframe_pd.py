"""A keyframe PD posture controller: the simplest torque law that walks one demonstration step.

Per phase, each listed motor tracks a piecewise-linear target (keyframes of time since the
phase started, s -> joint target, rad; with ``relative = true`` the targets are offsets from the
joint's value when the phase started) with a PD law, saturated at the motor limit:

    tau_j = clip(kp_j (target_j(s) - q_j) - kd_j qdot_j, -tau_max, tau_max)

Motors not listed in a phase get no torque. The controller and the documented initial state of
each mechanism's demonstration step are data (``robots/demo_steps/<mechanism>.toml``), in
canonical names (left = stance leg of the step). It is a demonstration, not the optimal gait:
``biped optimize`` (gait files) and ``biped track`` (the QP controller) are the real thing.
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from biped.dynamics.initial import stance_state
from biped.dynamics.model import BipedModel
from biped.robots.mechanisms import Phase



class DemoStepError(ValueError):
    """A demo-step file is malformed; the message names the bad field."""


@dataclass(frozen=True)
class Track:
    joint: str
    times: np.ndarray  # s since the phase start, increasing
    targets: np.ndarray  # rad
    kp: float  # N m / rad
    kd: float  # N m s / rad
    relative: bool = False  # targets are offsets from the joint's value at the phase start


@dataclass(frozen=True)
class DemoStep:
    joints: dict[str, float]  # initial leg joint values (rad, m)
    rates: dict[str, float]  # initial leg joint rates (rad/s)
    tracks: dict[str, tuple[Track, ...]]  # phase name -> tracks


def demo_path(mechanism: str) -> Path:
    from biped.robots import mechanisms as _m

    return Path(_m.__file__).with_name("demo_steps") / f"{mechanism}.toml"


def load_demo_step(bm: BipedModel, path: str | Path | None = None) -> DemoStep:
    path = Path(path) if path is not None else demo_path(bm.name)
    if not path.is_file():
        raise DemoStepError(f"{path}: no such demo-step file")
    try:
        raw = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise DemoStepError(f"{path}: not valid TOML: {exc}") from exc
    init = raw.get("initial")
    if not isinstance(init, dict) or not isinstance(init.get("joints"), dict):
        raise DemoStepError(f"{path}: initial.joints: required table")
    joints = {}
    for name, val in init["joints"].items():
        if name not in bm.index or name.startswith("base_"):
            raise DemoStepError(f"{path}: initial.joints.{name}: not a leg joint of {bm.name}")
        joints[name] = float(val)
    rates = {}
    for name, val in init.get("rates", {}).items():
        if name not in bm.index or name.startswith("base_"):
            raise DemoStepError(f"{path}: initial.rates.{name}: not a leg joint of {bm.name}")
        rates[name] = float(val)
    phases = {p.name: p for p in bm.mechanism.phases}
    tracks: dict[str, tuple[Track, ...]] = {}
    for pname, table in raw.get("phase", {}).items():
        if pname not in phases:
            raise DemoStepError(f"{path}: phase.{pname}: {bm.name} has no such phase")
        out = []
        for joint, spec in table.items():
            where = f"{path}: phase.{pname}.{joint}"
            if joint not in phases[pname].motors:
                raise DemoStepError(f"{where}: not a motor of phase {pname}")
            try:
                keys = np.asarray(spec["keys"], dtype=float)
                kp, kd = float(spec["kp"]), float(spec["kd"])
            except (KeyError, TypeError, ValueError) as exc:
                raise DemoStepError(f"{where}: needs keys = [[t, target], ...], kp, kd ({exc})") from exc
            if keys.ndim != 2 or keys.shape[1] != 2 or np.any(np.diff(keys[:, 0]) <= 0):
                raise DemoStepError(f"{where}.keys: expected [[t, target], ...] with increasing t")
            relative = spec.get("relative", False)
            if not isinstance(relative, bool):
                raise DemoStepError(f"{where}.relative: expected true or false")
            out.append(Track(joint, keys[:, 0], keys[:, 1], kp, kd, relative))
        tracks[pname] = tuple(out)
    return DemoStep(joints, rates, tracks)


class KeyframePD:
    """Torque callable for :func:`biped.dynamics.simulate.simulate`."""

    def __init__(self, bm: BipedModel, demo: DemoStep):
        self.bm, self.demo = bm, demo
        self._phase_start: dict[tuple[int, str], tuple[float, np.ndarray]] = {}

    def initial_state(self) -> tuple[np.ndarray, np.ndarray]:
        """The documented initial state: stance toe (left) at the origin, still."""
        return stance_state(self.bm, self.demo.joints, self.demo.rates, toe="toe_left", x_toe=0.0)

    def __call__(self, t: float, q: np.ndarray, v: np.ndarray, phase: Phase, step: int) -> np.ndarray:
        key = (step, phase.name)
        t0, q_entry = self._phase_start.setdefault(key, (t, np.array(q, dtype=float)))
        s = t - t0
        tau = np.zeros_like(q)
        lim = self.bm.torque_limit
        for tr in self.demo.tracks.get(phase.name, ()):
            i = self.bm.idx(tr.joint)
            target = float(np.interp(s, tr.times, tr.targets)) + (q_entry[i] if tr.relative else 0.0)
            tau[i] = tr.kp * (target - q[i]) - tr.kd * v[i]
        return np.clip(tau, -lim, lim)
