"""A keyframe PD posture controller: the simplest torque law that walks one demonstration step.

Per phase, each listed motor tracks a piecewise-linear target (keyframes of time since the
phase started, s -> joint target, rad; with ``relative = true`` the targets are offsets from the
joint's value when the phase started) with a PD law, saturated at the motor limit:

    tau_j = clip(kp_j (target_j(s) - q_j) - kd_j qdot_j, -tau_max, tau_max)

A phase may also move the swing (right, canonical) toe along a path instead:
``[phase.<name>.swing_toe]`` with ``keys = [[t, x, z], ...]`` (s, m: the toe relative to the hip,
x forward, z up; the path starts from wherever the toe is when the phase begins, so the first
key's position is replaced by it). The path is turned into hip/knee targets by the leg's
analytic inverse kinematics (knee flexed back); past full extension the knee target is
``-overextend`` (rad), which drives a lockable knee into its lock. With the swing knee locked
the hip alone follows the path's direction. Target rates from the path feed the kd term.

Motors not listed in a phase get no torque. The controller and the documented initial state of
each mechanism's demonstration step are data (``robots/demo_steps/<mechanism>.toml``), in
canonical names (left = stance leg of the step). It is a demonstration, not the optimal gait:
``biped optimize`` (gait files) and ``biped track`` (the QP controller) are the real thing.
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass, field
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
class ToeTrack:
    times: np.ndarray  # s since the phase start, increasing, first 0
    points: np.ndarray  # (K, 2) toe (x, z) relative to the hip, m
    kp: float  # N m / rad
    kd: float  # N m s / rad
    overextend: float = 0.0  # rad, knee target below straight once the path is out of reach


@dataclass(frozen=True)
class DemoStep:
    joints: dict[str, float]  # initial leg joint values (rad, m)
    rates: dict[str, float]  # initial leg joint rates (rad/s)
    tracks: dict[str, tuple[Track, ...]]  # phase name -> tracks
    toe_tracks: dict[str, ToeTrack] = field(default_factory=dict)  # phase name -> swing toe path


def leg_ik(thigh: float, shin: float, x: float, z: float) -> tuple[float, float, bool]:
    """Hip and knee angles (rad) putting the toe at (x, z) m from the hip, knee flexed back.

    Returns (hip, knee, reachable); out of reach, the leg points straight at the target.
    """
    d = float(np.hypot(x, z))
    alpha = float(np.arctan2(x, -z))
    if d >= thigh + shin:
        return alpha, 0.0, False
    d = max(d, abs(thigh - shin) + 1e-9)
    cos_knee = (thigh**2 + shin**2 - d**2) / (2 * thigh * shin)
    knee = float(np.pi - np.arccos(np.clip(cos_knee, -1.0, 1.0)))
    cos_beta = (thigh**2 + d**2 - shin**2) / (2 * thigh * d)
    return alpha + float(np.arccos(np.clip(cos_beta, -1.0, 1.0))), knee, True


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
    toe_tracks: dict[str, ToeTrack] = {}
    for pname, table in raw.get("phase", {}).items():
        if pname not in phases:
            raise DemoStepError(f"{path}: phase.{pname}: {bm.name} has no such phase")
        out = []
        for joint, spec in table.items():
            where = f"{path}: phase.{pname}.{joint}"
            if joint == "swing_toe":
                toe_tracks[pname] = _toe_track(spec, where, phases[pname])
                continue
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
    return DemoStep(joints, rates, tracks, toe_tracks)


def _toe_track(spec, where: str, phase: Phase) -> ToeTrack:
    if "hip_right" not in phase.motors:
        raise DemoStepError(f"{where}: the swing hip (hip_right) is not a motor of phase {phase.name}")
    try:
        keys = np.asarray(spec["keys"], dtype=float)
        kp, kd = float(spec["kp"]), float(spec["kd"])
        over = float(spec.get("overextend", 0.0))
    except (KeyError, TypeError, ValueError) as exc:
        raise DemoStepError(f"{where}: needs keys = [[t, x, z], ...], kp, kd ({exc})") from exc
    if keys.ndim != 2 or keys.shape[1] != 3 or keys[0, 0] != 0.0 or np.any(np.diff(keys[:, 0]) <= 0):
        raise DemoStepError(f"{where}.keys: expected [[0, x, z], [t, x, z], ...] with increasing t")
    return ToeTrack(keys[:, 0], keys[:, 1:], kp, kd, over)


class KeyframePD:
    """Torque callable for :func:`biped.dynamics.replay.simulate`."""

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
        toe = self.demo.toe_tracks.get(phase.name)
        if toe is not None:
            self._swing(toe, s, q, v, q_entry, phase, tau)
        return np.clip(tau, -lim, lim)

    def _toe_targets(self, toe: ToeTrack, s: float, q_entry: np.ndarray, knee_locked: bool):
        p = self.bm.params
        start = self._toe_entry(q_entry)
        pts = toe.points.copy()
        pts[0] = start
        x = float(np.interp(s, toe.times, pts[:, 0]))
        z = float(np.interp(s, toe.times, pts[:, 1]))
        if knee_locked:
            return float(np.arctan2(x, -z)), None
        hip, knee, reachable = leg_ik(p.thigh.length, p.shin.length, x, z)
        return hip, (knee if reachable else -toe.overextend)

    def _toe_entry(self, q: np.ndarray) -> np.ndarray:
        """Swing toe (x, z) relative to the hip from the leg joints (m)."""
        p = self.bm.params
        h = q[self.bm.idx("hip_right")]
        k = q[self.bm.idx("knee_right")]
        return np.array([p.thigh.length * np.sin(h) + p.shin.length * np.sin(h - k),
                         -p.thigh.length * np.cos(h) - p.shin.length * np.cos(h - k)])

    def _swing(self, toe: ToeTrack, s: float, q, v, q_entry, phase: Phase, tau: np.ndarray) -> None:
        bm = self.bm
        knee_locked = "knee_right" in phase.locked
        ds = 1e-3
        h0, k0 = self._toe_targets(toe, s, q_entry, knee_locked)
        h1, k1 = self._toe_targets(toe, s + ds, q_entry, knee_locked)
        ih = bm.idx("hip_right")
        tau[ih] = toe.kp * (h0 - q[ih]) + toe.kd * ((h1 - h0) / ds - v[ih])
        if not knee_locked and "knee_right" in phase.motors:
            ik = bm.idx("knee_right")
            tau[ik] = toe.kp * (k0 - q[ik]) + toe.kd * ((k1 - k0) / ds - v[ik])
