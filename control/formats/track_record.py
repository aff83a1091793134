"""Run records of tracked walks, schema ``biped-track/1``: the writer, the reader and its validation.

A record is written by :func:`biped.control.track.loop.run_tracking` (through :func:`write_record`)
as one JSON object (physical joint names; SI units; times in s, compute in us)::

    schema        "biped-track/1"
    mechanism     the gait's mechanism
    joints        names in q order; motors: the actuated joints; toes: the toe frames
    options       the TrackOptions of the walk (steps, control_dt, plant_dt, gains, ...)
    disturbances  mass_scale, push_time / push_impulse / push_duration, ground step, noise, seed
                  (null where not set, e.g. ground_step_x = inf)
    summary       steps_completed, steps_asked, fell, failure {t, step, phase, name, message},
                  tick and QP compute percentiles (us), qp_failures and their reasons,
                  max_friction_ratio, friction (mu of the plant's robot), cot, work (J), mean |power|
                  (W), distance (m), duration (s), speed (m/s), hops, ...
    events        [{t, step, kind, target, phase_before, phase_after, impulse, rows, energy_loss}]:
                  the plant's events (biped.dynamics.hybrid.Event)
    phase_switches [{t, step, left, cause}]: the controller's phase tracker
    ticks         per control tick: t, tick_us, tick_roundtrip_us, qp_update_us, qp_solve_us, qp_iter,
                  mass_scale, qp_ok, phase, step, err_joint (rad), err_hip_x, err_hip_z (m), tau (N m per
                  motor), forces ([f_x, f_z] N per toe), q and q_ref (m, rad per joint)

:func:`load_track` validates a record and fails with a :class:`TrackRecordError` (a ``ValueError``)
naming the bad field, e.g. ``run.json: ticks.tick_us: expected 1277 numbers (one per tick), got 1276``.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from biped.control.formats.jsonio import write_json

TRACK_SCHEMA = "biped-track/1"
SCHEMA = TRACK_SCHEMA


def event_record(e) -> dict:
    """A plant event (:class:`biped.dynamics.hybrid.Event`) as the run record keeps it (physical names)."""
    return {"t": e.t, "step": e.step, "kind": e.kind, "target": e.target, "phase_before": e.phase_before,
            "phase_after": e.phase_after, "impulse": [float(x) for x in e.impulse], "rows": list(e.rows),
            "energy_loss": float(e.energy_loss)}


def write_record(record: dict, path: str | Path) -> Path:
    """Write a run record (strict JSON, atomically)."""
    return write_json(path, record)


class TrackRecordError(ValueError):
    """A tracking run record is malformed; the message names the file and the bad field."""


@dataclass(frozen=True)
class TrackRun:
    """The per-tick arrays of a tracked walk (N ticks of the controller, ``control_dt`` apart)."""

    mechanism: str
    joints: tuple[str, ...]
    motors: tuple[str, ...]
    toes: tuple[str, ...]
    t: np.ndarray  # s, (N,)
    tick_us: np.ndarray  # us, (N,): state in -> torque out, Python included
    qp_solve_us: np.ndarray  # us, (N,)
    qp_ok: np.ndarray  # (N,) bool: the QP solved (else the fallback torque was used)
    err_joint: np.ndarray  # rad, (N,): max over the motor joints of |q - q_ref|
    err_hip_x: np.ndarray  # m, (N,)
    err_hip_z: np.ndarray  # m, (N,)
    forces: np.ndarray  # N, (N, n_toes, 2): ground force (f_x, f_z) on each toe, zero off the ground
    friction: float  # mu of the plant
    events: tuple[tuple[float, str, str], ...] = ()  # plant events (t s, kind, target)
    switches: tuple[tuple[float, str, str], ...] = ()  # controller phase switches (t s, phase left, cause)
    q: np.ndarray | None = None  # measured (true) q, (N, nq), m and rad, physical names
    q_ref: np.ndarray | None = None  # reference q, (N, nq)
    summary: dict | None = None
    source: str = "<record>"

    def __len__(self) -> int:
        return len(self.t)

    def toe_forces(self) -> dict[str, np.ndarray]:
        return {toe: self.forces[:, i, :] for i, toe in enumerate(self.toes)}

    def contact(self) -> dict[str, np.ndarray]:
        return {toe: np.any(self.forces[:, i, :] != 0.0, axis=1) for i, toe in enumerate(self.toes)}

    def boundaries(self) -> list[tuple[float, str]]:
        """(t, kind) of the plant's events, for :func:`biped.viz.figures.draw_boundaries`."""
        return [(t, kind) for t, kind, _ in self.events]


# ---------------------------------------------------------------- loading and validation
def _err(source: str, name: str, message: str) -> TrackRecordError:
    return TrackRecordError(f"{source}: {name}: {message}")


def _get(source: str, d: dict, key: str, prefix: str = ""):
    if not isinstance(d, dict) or key not in d:
        raise _err(source, prefix + key, "required field is missing")
    return d[key]


def _names(source: str, d: dict, key: str) -> tuple[str, ...]:
    val = _get(source, d, key)
    if not isinstance(val, list) or not val or not all(isinstance(x, str) for x in val):
        raise _err(source, key, "expected a non-empty list of names")
    return tuple(val)


def _numbers(source: str, ticks: dict, key: str, n: int, shape: tuple = (), unit: str = "", required: bool = True):
    """ticks[key] as a float array (n, *shape); None if absent and not required."""
    if key not in ticks:
        if required:
            raise _err(source, f"ticks.{key}", "required field is missing")
        return None
    val = ticks[key]
    what = "numbers" if not shape else " x ".join(str(s) for s in shape) + " numbers"
    if not isinstance(val, list) or len(val) != n:
        got = len(val) if isinstance(val, list) else type(val).__name__
        raise _err(source, f"ticks.{key}", f"expected {n} entries (one per tick) of {what}{unit}, got {got}")
    try:
        arr = np.asarray(val, dtype=float)
    except (TypeError, ValueError):
        arr = None
    if arr is None or arr.shape != (n, *shape):
        for i, x in enumerate(val):
            try:
                ok = np.asarray(x, dtype=float).shape == tuple(shape)
            except (TypeError, ValueError):
                ok = False
            if not ok:
                raise _err(source, f"ticks.{key}[{i}]", f"expected {what}{unit}, got {x!r:.60}")
        raise _err(source, f"ticks.{key}", f"expected {what}{unit} per tick")
    if not np.all(np.isfinite(arr)):
        i = int(np.flatnonzero(~np.isfinite(arr.reshape(n, -1)).all(axis=1))[0])
        raise _err(source, f"ticks.{key}[{i}]", "not a finite number")
    return arr


def _events(source: str, data: dict, key: str, fields: tuple[str, ...]) -> tuple:
    items = data.get(key, [])
    if not isinstance(items, list):
        raise _err(source, key, "expected a list")
    out = []
    for i, e in enumerate(items):
        if not isinstance(e, dict):
            raise _err(source, f"{key}[{i}]", "expected an object")
        row = []
        for f in fields:
            if f not in e:
                raise _err(source, f"{key}[{i}].{f}", "required field is missing")
            row.append(e[f])
        if not isinstance(row[0], (int, float)) or not np.isfinite(row[0]):
            raise _err(source, f"{key}[{i}].{fields[0]}", f"expected a time in s, got {row[0]!r}")
        out.append((float(row[0]), str(row[1]), str(row[2])))
    return tuple(out)


def track_from_dict(data: Any, source: str = "<record>") -> TrackRun:
    """Validate a parsed ``biped-track/1`` record and build its :class:`TrackRun`."""
    if not isinstance(data, dict):
        raise _err(source, "(top level)", "the file must hold a JSON object")
    schema = _get(source, data, "schema")
    if schema != TRACK_SCHEMA:
        raise _err(source, "schema", f"expected {TRACK_SCHEMA!r} (a run record of biped track), got {schema!r}")
    mech = _get(source, data, "mechanism")
    if not isinstance(mech, str):
        raise _err(source, "mechanism", f"expected a name, got {mech!r}")
    joints, motors, toes = (_names(source, data, k) for k in ("joints", "motors", "toes"))
    summary = _get(source, data, "summary")
    mu = _get(source, summary, "friction", "summary.")
    if not isinstance(mu, (int, float)) or not mu > 0:
        raise _err(source, "summary.friction", f"expected a positive friction coefficient, got {mu!r}")
    ticks = _get(source, data, "ticks")
    if not isinstance(ticks, dict):
        raise _err(source, "ticks", "expected an object of per-tick lists")
    t = _get(source, ticks, "t", "ticks.")
    if not isinstance(t, list) or not t:
        raise _err(source, "ticks.t", "expected a non-empty list of tick times (s)")
    n = len(t)
    t = _numbers(source, ticks, "t", n, unit=" (s)")
    if np.any(np.diff(t) < 0):
        raise _err(source, "ticks.t", f"times must not decrease (tick {int(np.flatnonzero(np.diff(t) < 0)[0]) + 1})")
    nq = len(joints)
    ok = ticks.get("qp_ok")
    if ok is None:
        ok = np.ones(n, dtype=bool)
    elif not isinstance(ok, list) or len(ok) != n or not all(isinstance(x, bool) for x in ok):
        raise _err(source, "ticks.qp_ok", f"expected {n} booleans (one per tick)")
    q = _numbers(source, ticks, "q", n, (nq,), " (m, rad)", required=False)
    q_ref = _numbers(source, ticks, "q_ref", n, (nq,), " (m, rad)", required=False)
    if (q is None) != (q_ref is None):
        present, absent = ("q", "q_ref") if q is not None else ("q_ref", "q")
        raise _err(source, f"ticks.{absent}", f"required with ticks.{present} (measured and reference go together)")
    return TrackRun(
        mechanism=mech, joints=joints, motors=motors, toes=toes, t=t,
        tick_us=_numbers(source, ticks, "tick_us", n, unit=" (us)"),
        qp_solve_us=_numbers(source, ticks, "qp_solve_us", n, unit=" (us)"),
        qp_ok=np.asarray(ok, dtype=bool),
        err_joint=_numbers(source, ticks, "err_joint", n, unit=" (rad)"),
        err_hip_x=_numbers(source, ticks, "err_hip_x", n, unit=" (m)"),
        err_hip_z=_numbers(source, ticks, "err_hip_z", n, unit=" (m)"),
        forces=_numbers(source, ticks, "forces", n, (len(toes), 2), " (N; [f_x, f_z] per toe)"),
        friction=float(mu),
        events=_events(source, data, "events", ("t", "kind", "target")),
        switches=_events(source, data, "phase_switches", ("t", "left", "cause")),
        q=q, q_ref=q_ref, summary=summary, source=source,
    )


def load_track(path: str | Path) -> TrackRun:
    """Read and validate a ``biped-track/1`` run record (JSON)."""
    path = Path(path)
    try:
        data = json.loads(path.read_text())
    except OSError as exc:
        raise TrackRecordError(f"{path}: cannot read: {exc.strerror or exc}") from None
    except json.JSONDecodeError as exc:
        raise TrackRecordError(f"{path}: not JSON: {exc.msg} at line {exc.lineno}") from None
    return track_from_dict(data, source=str(path))


def as_track(record: Any) -> TrackRun:
    """A TrackRun from a TrackRun, a parsed record dict, or a path to a record file."""
    if isinstance(record, TrackRun):
        return record
    if isinstance(record, dict):
        return track_from_dict(record)
    return load_track(record)


def is_track_file(path: str | Path) -> bool:
    """True when the file is JSON whose top-level ``schema`` is ``biped-track/1`` (no other check)."""
    try:
        data = json.loads(Path(path).read_text())
    except (OSError, ValueError):
        return False
    return isinstance(data, dict) and data.get("schema") == TRACK_SCHEMA
