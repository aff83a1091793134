"""Motions to play: load a run record or a gait file, validate it, resample it to a frame rate.

Three file schemas are accepted (JSON):

- ``biped-sim/1``: the run record of :meth:`biped.dynamics.replay.SimResult.write_json`.
  Top level ``mechanism``, ``joints``, ``segments``; each segment has ``step``, ``phase``,
  ``contacts``, ``t`` (s, N), ``q`` (N x nq; m and rad), ``v`` (N x nv; m/s and rad/s), ``tau``
  (N x nv; N and N m), ``rows`` (names of the force columns: ``'toe_left.x'``, ``'toe_left.z'``,
  locked joints) and ``forces`` (N x rows; N and N m).
- ``biped-gait/1``: a gait file (:mod:`biped.control.formats.gait`, which validates it here). Top
  level ``mechanism``, ``joints``, ``actuated``, ``phases`` (and the gait's figures); each phase
  has ``name``, ``contacts``, ``locked``, ``t``, ``q``, ``v``, ``tau``, and may add ``rows`` and
  ``forces`` (same meaning as in a segment) for the ground-force arrows and figure.
- ``biped-track/1``: a tracked walk of ``biped track`` (validated by
  :mod:`biped.viz.tracking_figures`): one sample per controller tick, its true ``ticks.q`` and
  the toe forces ``ticks.forces``.

All become a :class:`Motion`: all samples concatenated in time order (an event's instant
appears twice, before and after its map), the ground force on each toe per sample (world x and
z, N, force of the ground on the robot, zero while the toe is off the ground) and the phase
spans. A malformed file raises :class:`TrajectoryError` naming the bad field, e.g.
``run.json: segments[2].q[5]: expected 8 numbers (one per joint), got 7``.

:func:`resample` turns a motion into frames at a uniform rate (default 60 fps) by linear
interpolation (q, v, tau and the forces) for playback and animation export.
"""

from __future__ import annotations

import json
import math
import re
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

SIM_SCHEMA = "biped-sim/1"
GAIT_SCHEMA = "biped-gait/1"
TRACK_SCHEMA = "biped-track/1"
SCHEMAS = (SIM_SCHEMA, GAIT_SCHEMA, TRACK_SCHEMA)
DEFAULT_FPS = 60.0  # frames per second of playback and exported animations

_FORCE_ROW = re.compile(r"^(?P<point>toe_\w+)\.(?P<axis>[xz])$")


class TrajectoryError(ValueError):
    """A run record or gait file is malformed; the message names the file and the bad field."""


@dataclass(frozen=True)
class PhaseSpan:
    """One phase of the motion: [t0, t1] in s, the toes on the ground, the step index."""

    name: str
    t0: float  # s
    t1: float  # s
    contacts: tuple[str, ...]
    step: int = 0


@dataclass(frozen=True)
class Motion:
    """Samples of a motion in time order, in the model's joint order.

    ``forces[toe]`` is (N, 2): the ground's force on that toe, world (f_x, f_z) in N, zero where
    the toe is not in contact; ``contact[toe]`` is (N,) bool. ``instant`` marks the samples of
    parts that last no time: the simulator records the state at a mode switch that way (e.g. the
    take-off instant, whose forces are those that made the toe leave: a pulling f_z). ``v`` and ``tau`` may be ``None``
    for a motion that has only positions (a resampled still pose keeps them).
    """

    mechanism: str
    joints: tuple[str, ...]
    t: np.ndarray  # s, (N,), non-decreasing
    q: np.ndarray  # (N, nq): m (base, shins), rad (hips, knees)
    v: np.ndarray | None = None  # (N, nv): m/s, rad/s
    tau: np.ndarray | None = None  # (N, nv): applied generalized torque, N / N m
    forces: dict[str, np.ndarray] = field(default_factory=dict)  # toe -> (N, 2) N
    contact: dict[str, np.ndarray] = field(default_factory=dict)  # toe -> (N,) bool
    instant: np.ndarray | None = None  # (N,) bool: sample of a zero-duration part (a mode switch)
    phases: tuple[PhaseSpan, ...] = ()
    motors: tuple[str, ...] = ()
    schema: str = SIM_SCHEMA
    source: str = "<memory>"
    friction: float | None = None  # the Coulomb coefficient of the motion's own robot (None: not recorded)

    def __len__(self) -> int:
        return len(self.t)

    @property
    def duration(self) -> float:
        """s, from the first to the last sample."""
        return float(self.t[-1] - self.t[0]) if len(self.t) else 0.0

    def index(self, joint: str) -> int:
        try:
            return self.joints.index(joint)
        except ValueError:
            raise KeyError(f"{self.source}: no joint {joint!r}; joints are {', '.join(self.joints)}") from None

    def joint(self, name: str) -> np.ndarray:
        """Position of one joint over the samples (m or rad)."""
        return self.q[:, self.index(name)]

    def boundaries(self) -> list[tuple[float, str]]:
        """(t, name of the phase that starts there) for every phase start after the first sample."""
        out: list[tuple[float, str]] = []
        t_start = float(self.t[0]) if len(self.t) else 0.0
        for span in self.phases:
            if span.t0 > t_start + 1e-12 and (not out or span.t0 > out[-1][0] + 1e-12):
                out.append((span.t0, span.name))
        return out

    def at(self, t: float) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        """q and the toe forces at time t (s), linearly interpolated; after an event's instant."""
        frame = resample_at(self, np.array([float(t)]))
        return frame.q[0], {k: f[0] for k, f in frame.forces.items()}


# ---------------------------------------------------------------- loading and validation
def load_motion(path: str | Path) -> Motion:
    """Read a ``biped-sim/1`` run record, a ``biped-gait/1`` gait file or a ``biped-track/1``
    tracked walk (JSON)."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise TrajectoryError(f"{path}: cannot read: {exc.strerror or exc}") from None
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise TrajectoryError(f"{path}: not JSON: {exc.msg} at line {exc.lineno}") from None
    return motion_from_dict(data, source=str(path))


def motion_from_dict(data: Any, source: str = "<record>") -> Motion:
    """Validate a parsed record (see the module docstring) and build its :class:`Motion`."""
    where = _Where(source)
    if not isinstance(data, dict):
        raise where.error("", "the file must hold a JSON object")
    schema = data.get("schema")
    if schema is None:
        raise where.error("schema", f"required field is missing (one of {', '.join(SCHEMAS)})")
    if schema not in SCHEMAS:
        raise where.error("schema", f"unknown schema {schema!r}; expected one of {', '.join(SCHEMAS)}")
    if schema == TRACK_SCHEMA:
        return _motion_of_track(data, source)
    if schema == GAIT_SCHEMA:
        _check_gait(data, source)
    mechanism = _string(where, data, "mechanism")
    joints = _strings(where, data, "joints")
    if not joints:
        raise where.error("joints", "must list at least one joint")
    if len(set(joints)) != len(joints):
        raise where.error("joints", "joint names repeat")
    motor_key = "motors" if schema == SIM_SCHEMA else "actuated"
    motors = tuple(_strings(where, data, motor_key)) if motor_key in data else tuple(
        j for j in joints if j.startswith(("hip_", "knee_")))
    key = "segments" if schema == SIM_SCHEMA else "phases"
    parts = data.get(key)
    if parts is None:
        raise where.error(key, "required field is missing")
    if not isinstance(parts, list) or not parts:
        raise where.error(key, "must be a non-empty list")

    nq = len(joints)
    ts, qs, vs, taus, spans = [], [], [], [], []
    force_parts: list[tuple[int, dict[str, np.ndarray]]] = []
    contact_parts: list[tuple[int, tuple[str, ...]]] = []
    t_last = -math.inf
    for i, part in enumerate(parts):
        w = f"{key}[{i}]"
        if not isinstance(part, dict):
            raise where.error(w, "must be an object")
        t = _array(where, part, w, "t", (None,))
        n = len(t)
        if n == 0:
            raise where.error(f"{w}.t", "must hold at least one sample")
        if np.any(np.diff(t) < 0):
            k = int(np.flatnonzero(np.diff(t) < 0)[0]) + 1
            raise where.error(f"{w}.t[{k}]", "time goes back")
        if t[0] < t_last - 1e-12:
            raise where.error(f"{w}.t[0]", f"starts at {float(t[0])!r} s, before the previous part ends ({t_last!r} s)")
        t_last = float(t[-1])
        q = _array(where, part, w, "q", (n, nq))
        v = _array(where, part, w, "v", (n, nq))
        tau = _array(where, part, w, "tau", (n, nq))
        contacts = tuple(_strings(where, part, "contacts", w))
        name = part.get("phase" if schema == SIM_SCHEMA else "name", key[:-1] + str(i))
        if not isinstance(name, str):
            raise where.error(f"{w}.{'phase' if schema == SIM_SCHEMA else 'name'}", "must be a string")
        step = part.get("step", 0)
        if not isinstance(step, int) or isinstance(step, bool):
            raise where.error(f"{w}.step", "must be an integer")
        if schema == SIM_SCHEMA or "rows" in part or "forces" in part:
            rows = _strings(where, part, "rows", w)
            f = _array(where, part, w, "forces", (n, len(rows)))
            force_parts.append((n, toe_force_columns(rows, f)))
        else:
            force_parts.append((n, {}))
        contact_parts.append((n, contacts))
        ts.append(t), qs.append(q), vs.append(v), taus.append(tau)
        spans.append(PhaseSpan(name, float(t[0]), float(t[-1]), contacts, step))

    toes = sorted({toe for _, fp in force_parts for toe in fp} | {c for _, cs in contact_parts for c in cs})
    forces = {toe: np.vstack([fp.get(toe, np.zeros((n, 2))) for n, fp in force_parts]) for toe in toes}
    contact = {toe: np.concatenate([np.full(n, toe in cs) for n, cs in contact_parts]) for toe in toes}
    instant = np.concatenate([np.full(len(t), t[-1] == t[0]) for t in ts])
    friction = data.get("friction")  # a gait file's (required there), a simulation record's (since 0.2)
    if friction is not None and not (_is_number(friction) and friction > 0):
        raise where.error("friction", f"must be a positive Coulomb coefficient, got {friction!r}")
    return Motion(
        mechanism=mechanism, joints=tuple(joints), t=np.concatenate(ts), q=np.vstack(qs), v=np.vstack(vs),
        tau=np.vstack(taus), forces=forces, contact=contact, instant=instant, phases=_merge_spans(spans), motors=motors,
        schema=schema, source=source, friction=None if friction is None else float(friction),
    )


def _motion_of_track(data: dict, source: str) -> Motion:
    """The measured walk of a ``biped-track/1`` record (validated by its own reader): its per-tick
    true q and the toe forces, one sample per controller tick."""
    from biped.control.formats.track_record import TrackRecordError, track_from_dict

    try:
        run = track_from_dict(data, source=source)
    except TrackRecordError as exc:
        raise TrajectoryError(str(exc)) from None
    if run.q is None:
        raise TrajectoryError(f"{source}: ticks.q: required field is missing (a record of an older biped track)")
    contact = run.contact()
    return Motion(mechanism=run.mechanism, joints=run.joints, t=run.t, q=run.q, forces=run.toe_forces(),
                  contact=contact, motors=run.motors, schema=TRACK_SCHEMA, source=source, friction=run.friction,
                  phases=(PhaseSpan("tracked walk", float(run.t[0]), float(run.t[-1]), ()),))


def _check_gait(data: dict, source: str) -> None:
    """Validate a gait file with the schema's own reader (:mod:`biped.control.formats.gait`)."""
    from biped.control.formats.gait import GaitFileError, gait_from_dict

    try:
        gait_from_dict(data, source)
    except GaitFileError as exc:
        msg = str(exc)
        raise TrajectoryError(msg if msg.startswith(source) else f"{source}: {msg}") from None


def _merge_spans(spans: list[PhaseSpan]) -> tuple[PhaseSpan, ...]:
    """Join consecutive parts of one phase (a stop strike splits a phase into several segments)."""
    out: list[PhaseSpan] = []
    for s in spans:
        if out and out[-1].name == s.name and out[-1].step == s.step and abs(out[-1].t1 - s.t0) <= 1e-12:
            out[-1] = replace(out[-1], t1=s.t1)
        else:
            out.append(s)
    return tuple(out)


def toe_force_columns(rows: list[str], f: np.ndarray) -> dict[str, np.ndarray]:
    """Force columns 'toe_left.x', 'toe_left.z', ... -> {toe: (N, 2)}; other rows (locks) are skipped."""
    out: dict[str, np.ndarray] = {}
    for col, row in enumerate(rows):
        m = _FORCE_ROW.match(row)
        if not m:
            continue
        arr = out.setdefault(m["point"], np.zeros((len(f), 2)))
        arr[:, 0 if m["axis"] == "x" else 1] = f[:, col]
    return out


class _Where:
    def __init__(self, source: str):
        self.source = source

    def error(self, field_name: str, message: str) -> TrajectoryError:
        return TrajectoryError(f"{self.source}: {field_name + ': ' if field_name else ''}{message}")


def _string(where: _Where, d: dict, key: str, prefix: str = "") -> str:
    name = f"{prefix}.{key}" if prefix else key
    if key not in d:
        raise where.error(name, "required field is missing")
    if not isinstance(d[key], str) or not d[key]:
        raise where.error(name, "must be a non-empty string")
    return d[key]


def _strings(where: _Where, d: dict, key: str, prefix: str = "") -> list[str]:
    name = f"{prefix}.{key}" if prefix else key
    if key not in d:
        raise where.error(name, "required field is missing")
    val = d[key]
    if not isinstance(val, list) or not all(isinstance(x, str) for x in val):
        raise where.error(name, "must be a list of strings")
    return list(val)


def _array(where: _Where, d: dict, prefix: str, key: str, shape: tuple) -> np.ndarray:
    """A numeric array of the given shape (None = any length); errors name the first bad entry."""
    name = f"{prefix}.{key}"
    if key not in d:
        raise where.error(name, "required field is missing")
    val = d[key]
    if not isinstance(val, list):
        raise where.error(name, "must be a list")
    if shape[0] is not None and len(val) != shape[0]:
        raise where.error(name, f"expected {shape[0]} samples (one per time in t), got {len(val)}")
    if len(shape) == 1:
        for k, x in enumerate(val):
            if not _is_number(x):
                raise where.error(f"{name}[{k}]", f"not a finite number: {x!r}")
        return np.asarray(val, dtype=float)
    width = shape[1]
    what = "one per joint" if key != "forces" else "one per row"
    for k, row in enumerate(val):
        if not isinstance(row, list):
            raise where.error(f"{name}[{k}]", f"expected a list of {width} numbers ({what})")
        if len(row) != width:
            raise where.error(f"{name}[{k}]", f"expected {width} numbers ({what}), got {len(row)}")
        for j, x in enumerate(row):
            if not _is_number(x):
                raise where.error(f"{name}[{k}][{j}]", f"not a finite number: {x!r}")
    return np.asarray(val, dtype=float).reshape(len(val), width)


def _is_number(x: Any) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)


# ---------------------------------------------------------------- construction and resampling
def still(mechanism: str, joints: tuple[str, ...], q: np.ndarray, contacts: tuple[str, ...] = (),
          forces: dict[str, np.ndarray] | None = None) -> Motion:
    """A one-sample motion: the robot standing still at q (e.g. a demo step's initial state)."""
    q = np.asarray(q, dtype=float).reshape(1, -1)
    if q.shape[1] != len(joints):
        raise ValueError(f"q has {q.shape[1]} values for {len(joints)} joints")
    forces = {k: np.asarray(f, dtype=float).reshape(1, 2) for k, f in (forces or {}).items()}
    contact = {k: np.array([k in contacts]) for k in sorted(set(contacts) | set(forces))}
    return Motion(mechanism, tuple(joints), np.zeros(1), q, np.zeros_like(q), np.zeros_like(q), forces, contact,
                  (PhaseSpan("still", 0.0, 0.0, tuple(contacts)),), source="<still>")


def frame_times(t0: float, t1: float, fps: float = DEFAULT_FPS) -> np.ndarray:
    """Uniform times t0, t0 + 1/fps, ... up to t1 (s); t1 itself is included when it falls on the grid."""
    if not fps > 0:
        raise ValueError(f"fps must be positive, got {fps}")
    n = int(math.floor((t1 - t0) * fps + 1e-9)) + 1
    return t0 + np.arange(max(n, 1)) / fps


def resample(motion: Motion, fps: float = DEFAULT_FPS) -> Motion:
    """The motion at a uniform frame rate (frames/s) from its first sample, by linear interpolation."""
    if len(motion) == 0:
        raise ValueError(f"{motion.source}: the motion has no samples")
    return resample_at(motion, frame_times(float(motion.t[0]), float(motion.t[-1]), fps))


def resample_at(motion: Motion, times: np.ndarray) -> Motion:
    """The motion at the given times (s): linear interpolation between the samples around each.

    At an event's instant (a time recorded twice) the value after the event is taken. Times
    outside the motion hold its first or last sample. Contact flags take the earlier sample's.
    """
    t = motion.t
    times = np.asarray(times, dtype=float)
    if len(t) == 1:
        i = np.zeros(len(times), dtype=int)
        w = np.zeros(len(times))
        j = i
    else:
        i = np.clip(np.searchsorted(t, times, side="right") - 1, 0, len(t) - 2)
        j = i + 1
        dt = t[j] - t[i]
        with np.errstate(divide="ignore", invalid="ignore"):
            w = np.where(dt > 0, (times - t[i]) / np.where(dt > 0, dt, 1.0), 1.0)
        w = np.clip(w, 0.0, 1.0)

    def lerp(a: np.ndarray | None) -> np.ndarray | None:
        if a is None:
            return None
        ww = w.reshape(-1, *([1] * (a.ndim - 1)))
        return (1.0 - ww) * a[i] + ww * a[j]

    spans = tuple(s for s in motion.phases if s.t1 >= times[0] - 1e-12 and s.t0 <= times[-1] + 1e-12) or motion.phases
    return replace(
        motion, t=times.copy(), q=lerp(motion.q), v=lerp(motion.v), tau=lerp(motion.tau),
        forces={k: lerp(f) for k, f in motion.forces.items()},
        contact={k: np.where(w >= 1.0, c[j], c[i]) for k, c in motion.contact.items()},
        instant=np.zeros(len(times), dtype=bool) if len(times) > 1 or len(t) > 1 else motion.instant,
        phases=spans,
    )
