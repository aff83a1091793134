"""Figures of a tracked walk (a ``biped-track/1`` run record of ``biped track``), as PNG files.

Same two layers as :mod:`biped.viz.figures`:

- ``draw_*(ax, ...)`` draws on a matplotlib axes from plain arrays (s, m, rad, N, us);
- ``<figure>(record, path) -> path`` takes a run record (a path to the JSON file, its parsed dict
  or a :class:`TrackRun`) and writes the PNG.

Figures:

- :func:`joint_tracking`: each joint's measured position beside its reference over time (m for
  the base and shins, rad for hips and knees), the plant's events and the controller's phase
  switches marked. Needs the per-tick ``ticks.q`` and ``ticks.q_ref`` (nq numbers each, physical
  joint names); a record without them has no such figure (:func:`missing_figures` says why);
- :func:`tracking_errors`: the errors the record always holds: the largest motor-joint error
  ``max_j |q_j - q_ref_j|`` (rad) and the hip's x and z errors (m), events marked;
- :func:`track_ground_forces`: each toe's ground force against the friction cone: ``|f_x|``
  beside ``mu f_z`` over time, and ``f_x`` against ``f_z`` inside ``|f_x| <= mu f_z`` (a toe is in
  contact on the ticks where its recorded force is not zero);
- :func:`compute_times`: histograms of the per-tick compute (state in -> torque out) and of the
  QP solve alone, in us, with the targets of issue 4 (median <= 100 us, 99th percentile <= 300 us)
  and the measured median and 99th percentile.

:func:`biped.control.formats.track_record.load_track` validates a record and fails with a
:class:`TrackRecordError` (a ``ValueError``) naming the bad field, e.g.
``run.json: ticks.tick_us: expected 1277 numbers (one per tick), got 1276``.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from biped.control.formats.track_record import (  # noqa: E402,F401  (the reader, re-exported for the figures' users)
    TRACK_SCHEMA,
    TrackRecordError,
    TrackRun,
    as_track,
    is_track_file,
    load_track,
    track_from_dict,
)
from biped.viz.figures import SIDE_COLORS, _save, draw_friction_cone, draw_friction_time, draw_phases, side_of, sig  # noqa: E402

TICK_MEDIAN_TARGET_US = 100.0  # issue 4: median per-tick compute
TICK_P99_TARGET_US = 300.0  # issue 4: 99th percentile per-tick compute
EVENT_COLORS = {"touch_down": "#2e9e3f", "take_off": "#d08a00", "knee_lock": "#7a3fb0",
                "stop_strike": "#888888", "stop_release": "#bbbbbb"}
FIGSIZE = (8.0, 4.5)  # in


# ---------------------------------------------------------------- drawing from arrays
def draw_events(ax, events: Sequence[tuple[float, str, str]] = (), switches: Sequence[tuple[float, str, str]] = (),
                legend: bool = True) -> None:
    """Plant events (t s, kind, target) as coloured vertical lines, controller phase switches dashed grey."""
    seen: set[str] = set()
    for t, kind, _target in events:
        label = kind.replace("_", "-") if legend and kind not in seen else None
        seen.add(kind)
        ax.axvline(t, color=EVENT_COLORS.get(kind, "0.4"), lw=0.9, ls=":", label=label)
    for i, (t, _left, _cause) in enumerate(switches):
        ax.axvline(t, color="0.55", lw=0.7, ls="--", label="controller switch" if legend and i == 0 else None)


def draw_joint_tracking(ax, t: np.ndarray, q: np.ndarray, q_ref: np.ndarray, name: str,
                        events: Sequence[tuple[float, str, str]] = (),
                        switches: Sequence[tuple[float, str, str]] = (), legend: bool = False) -> None:
    """Measured (solid) and reference (dashed) position of one joint over t (s); m or rad by joint kind."""
    color = SIDE_COLORS.get(side_of(name), "0.2")
    ax.plot(t, q_ref, "--", color="0.35", lw=1.1, label="reference")
    ax.plot(t, q, "-", color=color, lw=1.4, label="measured")
    draw_events(ax, events, switches, legend=legend)
    unit = "m" if name.startswith(("base_", "shin_")) else "rad"
    ax.set_ylabel(f"{name} ({unit})", fontsize=8)
    ax.tick_params(labelsize=7)


def draw_tracking_errors(ax, t: np.ndarray, error: np.ndarray, label: str,
                         events: Sequence[tuple[float, str, str]] = (),
                         switches: Sequence[tuple[float, str, str]] = (), legend: bool = False, color=None) -> None:
    """One recorded tracking error over t (s), events marked."""
    ax.plot(t, error, "-", color=color or "0.15", lw=1.2)
    ax.axhline(0.0, color="0.7", lw=0.6)
    draw_events(ax, events, switches, legend=legend)
    ax.set_ylabel(label, fontsize=8)
    ax.tick_params(labelsize=7)


def percentile_or_none(a: np.ndarray, p: float) -> float | None:
    return float(np.percentile(a, p)) if len(a) else None


def draw_compute_histogram(ax, samples: dict[str, np.ndarray], targets: Sequence[tuple[float, str]] = (
        (TICK_MEDIAN_TARGET_US, "median target"), (TICK_P99_TARGET_US, "p99 target")), bins: int = 60) -> None:
    """Histograms of compute times {label: (N,) us} on log-spaced bins, targets (us, label) as vertical lines."""
    vals = np.concatenate([np.asarray(v, float).ravel() for v in samples.values()] + [np.zeros(0)])
    vals = vals[vals > 0] if np.any(vals > 0) else np.array([1.0])
    lo = min(float(vals.min()), min((x for x, _ in targets), default=1.0)) * 0.8
    hi = max(float(vals.max()), max((x for x, _ in targets), default=1.0)) * 1.25
    edges = np.geomspace(lo, hi, bins + 1)
    colors = ("tab:blue", "tab:orange", "tab:green")
    for (label, v), c in zip(samples.items(), colors):
        v = np.asarray(v, float)
        if not len(v):
            continue
        p50, p99 = np.percentile(v, 50), np.percentile(v, 99)
        ax.hist(v, bins=edges, histtype="stepfilled", alpha=0.35, color=c)
        ax.hist(v, bins=edges, histtype="step", color=c, lw=1.2,
                label=f"{label}: median {sig(p50)} \u00b5s, p99 {sig(p99)} \u00b5s, max {sig(float(v.max()))} \u00b5s "
                      f"(n = {len(v)})")
    for (x, label), ls in zip(targets, ("--", "-.")):
        ax.axvline(x, color="crimson", lw=1.2, ls=ls, label=f"{label} {x:g} \u00b5s")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("compute time per tick (\u00b5s)")
    ax.set_ylabel("ticks (log scale)")


# ---------------------------------------------------------------- figures from a record
def _grid(n: int) -> tuple[int, int]:
    cols = 2 if n > 3 else 1
    return (n + cols - 1) // cols, cols


def joint_tracking(record: Any, path: str | Path) -> Path:
    """PNG: measured vs reference position of every joint over time (needs ticks.q and ticks.q_ref)."""
    r = as_track(record)
    if r.q is None:
        raise TrackRecordError(f"{r.source}: ticks.q: the record has no per-joint positions (needed with ticks.q_ref "
                               "for the reference-vs-measured figure)")
    rows, cols = _grid(len(r.joints))
    fig, axes = plt.subplots(rows, cols, figsize=(10.0, 1.9 * rows + 0.9), sharex=True, squeeze=False)
    for i, name in enumerate(r.joints):
        ax = axes[i // cols][i % cols]
        draw_joint_tracking(ax, r.t, r.q[:, i], r.q_ref[:, i], name, r.events, r.switches, legend=i == 0)
    for j in range(len(r.joints), rows * cols):
        axes[j // cols][j % cols].set_visible(False)
    for ax in axes[-1]:
        ax.set_xlabel("t (s)")
    handles, labels = axes[0][0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="upper center", ncol=min(6, len(labels)), fontsize=7, frameon=False,
               bbox_to_anchor=(0.5, 0.995))
    fig.suptitle(f"{r.mechanism}: tracked walk, measured vs reference joints", y=0.965, fontsize=10)
    fig.tight_layout(rect=(0, 0, 1, 0.95))
    return _save(fig, path)


def tracking_errors(record: Any, path: str | Path) -> Path:
    """PNG: the recorded tracking errors (largest motor-joint error, hip x and z) over time."""
    r = as_track(record)
    # the hip's x error is left out: the reference is indexed by the hip's own x (the phase
    # variable), so that error is zero by construction apart from spikes at the phase switches
    fig, axes = plt.subplots(2, 1, figsize=(8.0, 5.0), sharex=True)
    panels = ((r.err_joint * 1000.0, "max |motor joint error| (mrad)", "tab:blue"),
              (r.err_hip_z * 1000.0, "hip height error (mm)", "tab:green"))
    for k, (e, label, c) in enumerate(panels):
        draw_tracking_errors(axes[k], r.t, e, label, r.events, r.switches, legend=k == 0, color=c)
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=min(5, len(labels)), fontsize=7, frameon=False)
    axes[-1].set_xlabel("t (s)")
    fig.suptitle(f"{r.mechanism}: tracking errors (measured \u2212 reference); largest joint error "
                 f"{sig(float(np.max(r.err_joint)) * 1000)} mrad, hip height "
                 f"{sig(float(np.max(np.abs(r.err_hip_z))) * 1000)} mm"
                 "\n(the reference follows the hip's x, so the hip has no x error to show)", fontsize=9)
    fig.tight_layout(rect=(0, 0.05, 1, 1))
    return _save(fig, path)


def track_ground_forces(record: Any, path: str | Path) -> Path:
    """PNG: each toe's ground force over the walk against the friction cone (mu of the record)."""
    r = as_track(record)
    forces, contact, mu = r.toe_forces(), r.contact(), r.friction
    ratio = [np.abs(f[c, 0]) / f[c, 1] for (toe, f), c in zip(forces.items(), contact.values()) if c.any()]
    ratio = [x[np.isfinite(x)] for x in ratio]
    worst = max((float(x.max()) for x in ratio if len(x)), default=float("nan"))
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(11.0, 4.5), gridspec_kw={"width_ratios": [1.6, 1.0]})
    draw_friction_time(a1, r.t, forces, contact, mu, r.boundaries())
    a1.set_title(f"{r.mechanism} tracked: $|f_x|$ against $\\mu f_z$ ($\\mu$ = {mu:g})", fontsize=10)
    a1.legend(loc="best", fontsize=7)
    draw_friction_cone(a2, forces, contact, mu)
    a2.set_title(f"$f_x$ against $f_z$; max $|f_x|/f_z$ = {sig(worst)}", fontsize=10)
    a2.legend(loc="upper left", fontsize=7)
    fig.tight_layout()
    return _save(fig, path)


def compute_times(record: Any, path: str | Path) -> Path:
    """PNG: histogram of the per-tick compute and of the QP solve (solved ticks), us, with the targets."""
    r = as_track(record)
    fig, ax = plt.subplots(figsize=(8.0, 5.2))
    draw_compute_histogram(ax, {"tick (state in \u2192 torque out)": r.tick_us, "QP solve": r.qp_solve_us[r.qp_ok]})
    fails = int(np.count_nonzero(~r.qp_ok))
    ax.set_title(f"{r.mechanism}: per-tick compute, {len(r)} ticks" + (f", {fails} QP failures (fallback)" if fails
                                                                       else ", no QP failure"), fontsize=10)
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.13), fontsize=7, ncol=2, frameon=False)
    fig.tight_layout()
    return _save(fig, path)


# ---------------------------------------------------------------- actuation: torque, rate, power, COT
@dataclass
class Actuation:
    """The motors of a tracked walk per tick: torque (N m, ``ticks.tau``), rate (rad/s, by central
    differences of the true ``ticks.q``), power tau * rate (W), the step index (``ticks.step``)."""

    t: np.ndarray
    motors: tuple[str, ...]
    tau: np.ndarray  # (N, n_motors)
    rate: np.ndarray  # (N, n_motors)
    step: np.ndarray  # (N,) int
    hip_x: np.ndarray  # (N,) m
    torque_limit: float | None
    velocity_limit: float | None
    mass: float
    gravity: float

    @property
    def power(self) -> np.ndarray:
        return self.tau * self.rate

    def step_cot(self) -> list[tuple[int, float, float, float]]:
        """(step, work J, advance m, COT) per completed step: COT = sum |tau rate| dt / (m g advance) (Eq. 12)."""
        dt = np.gradient(self.t) if len(self.t) > 1 else np.zeros(1)
        out = []
        for k in np.unique(self.step):
            on = self.step == k
            if on.sum() < 3:
                continue
            work = float(np.sum(np.abs(self.power[on]).sum(axis=1) * dt[on]))
            adv = float(self.hip_x[on][-1] - self.hip_x[on][0])
            out.append((int(k), work, adv, work / (self.mass * self.gravity * adv) if adv > 1e-6 else float("nan")))
        return out


def actuation(record: Any) -> Actuation | None:
    """The motors' torque, rate and power of a tracked walk; None if the record has no
    ``ticks.tau`` or ``ticks.q`` (the reason: :func:`missing_figures`)."""
    r = as_track(record)
    raw = _raw(record, r)
    ticks = (raw or {}).get("ticks", {})
    if r.q is None or "tau" not in ticks:
        return None
    tau = np.asarray(ticks["tau"], dtype=float)
    if tau.shape != (len(r), len(r.motors)):
        raise TrackRecordError(f"{r.source}: ticks.tau: expected {len(r)} rows of {len(r.motors)} numbers "
                               "(N m per motor)")
    idx = [r.joints.index(j) for j in r.motors]
    rate = np.gradient(r.q[:, idx], r.t, axis=0) if len(r) > 1 else np.zeros_like(tau)
    step = np.asarray(ticks.get("step", np.zeros(len(r))), dtype=int)
    from biped.dynamics.model import load_model

    try:
        bm = load_model(r.mechanism)
        tl, vl, g = bm.torque_limit, bm.velocity_limit, bm.gravity
        mass = float((r.summary or {}).get("plant_mass") or bm.total_mass)
    except (ValueError, KeyError):
        tl, vl, g, mass = None, None, 9.81, float((r.summary or {}).get("plant_mass") or 1.0)
    return Actuation(r.t, r.motors, tau, rate, step, r.q[:, r.joints.index("base_x")], tl, vl, mass, g)


def _raw(record: Any, r: TrackRun) -> dict | None:
    if isinstance(record, dict):
        return record
    src = record if isinstance(record, (str, Path)) else r.source
    try:
        return json.loads(Path(src).read_text())
    except (OSError, ValueError):
        return None


def _step_spans(a: Actuation) -> list[tuple[float, float, str]]:
    out = []
    for k in np.unique(a.step):
        on = np.flatnonzero(a.step == k)
        out.append((float(a.t[on[0]]), float(a.t[on[-1]]), "even step" if k % 2 == 0 else "odd step"))
    return out


def track_actuation(record: Any, path: str | Path) -> Path:
    """PNG: each motor's torque against the torque limit and its rate against the rate limit, and
    the share of each limit used (peak / limit)."""
    r = as_track(record)
    a = actuation(record)
    if a is None:
        raise TrackRecordError(f"{r.source}: ticks.tau and ticks.q are needed for the torque and rate figure")
    fig, (at, av) = plt.subplots(2, 1, figsize=(9.0, 6.4), sharex=True)
    styles = {"hip": "-", "knee": "--"}
    for ax, y, lim, unit, what in ((at, a.tau, a.torque_limit, "N m", "torque"),
                                   (av, a.rate, a.velocity_limit, "rad/s", "rate")):
        draw_phases(ax, _step_spans(a), legend=False)
        for j, name in enumerate(a.motors):
            peak = float(np.max(np.abs(y[:, j])))
            use = f", peak {sig(100 * peak / lim, 2)} % of the limit" if lim else ""
            ax.plot(a.t, y[:, j], styles.get(name.split("_")[0], "-"), color=SIDE_COLORS.get(side_of(name)), lw=1.2,
                    label=f"{name.replace('_', ' ')}{use}")
        if lim:
            for sgn in (-1, 1):
                ax.axhline(sgn * lim, color="crimson", lw=0.9, ls=(0, (5, 3)),
                           label=f"{what} limit \u00b1{lim:g} {unit}" if sgn > 0 else None)
            ax.set_ylim(-1.15 * lim, 1.15 * lim)
        ax.axhline(0, color="0.7", lw=0.6)
        ax.set_ylabel(f"motor {what} ({unit})")
        ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=7, frameon=False)
    av.set_xlabel("t (s) (steps shaded alternately)")
    fig.suptitle(f"{r.mechanism} tracked: motor torques and rates against their limits", fontsize=10)
    fig.tight_layout()
    return _save(fig, path)


def track_power(record: Any, path: str | Path) -> Path:
    """PNG: the motors' mechanical power tau * rate (W) over the walk, and the cost of transport of
    each step (Eq. 12 on that step's work and advance) beside the walk's and the gait's."""
    r = as_track(record)
    a = actuation(record)
    if a is None:
        raise TrackRecordError(f"{r.source}: ticks.tau and ticks.q are needed for the power figure")
    fig, (ap, ac) = plt.subplots(1, 2, figsize=(11.0, 4.4), gridspec_kw={"width_ratios": [2.2, 1.0]})
    draw_phases(ap, _step_spans(a), legend=False)
    for j, name in enumerate(a.motors):
        ap.plot(a.t, a.power[:, j], "-" if name.startswith("hip") else "--", color=SIDE_COLORS.get(side_of(name)),
                lw=1.0, label=name.replace("_", " "))
    total = np.abs(a.power).sum(axis=1)
    ap.plot(a.t, total, "-", color="0.15", lw=1.3, label="$\\sum |\\tau \\dot q|$")
    ap.axhline(0, color="0.7", lw=0.6)
    ap.set_xlabel("t (s) (steps shaded alternately)")
    ap.set_ylabel("mechanical power $\\tau \\dot q$ (W)")
    ap.legend(loc="upper left", fontsize=7, ncol=3)
    ap.set_title(f"{r.mechanism} tracked: motor power, mean $\\sum|\\tau \\dot q|$ = {sig(float(total.mean()))} W",
                 fontsize=10)
    steps = a.step_cot()
    ks = [k for k, *_ in steps]
    cots = [c for *_, c in steps]
    ac.bar(ks, cots, color="tab:blue", alpha=0.75, label="per step")
    for k, c in zip(ks, cots):
        ac.annotate(sig(c), (k, c), ha="center", va="bottom", fontsize=7, xytext=(0, 2), textcoords="offset points")
    s = r.summary or {}
    if s.get("cot") is not None:
        ac.axhline(s["cot"], color="0.2", lw=1.0, ls="-", label=f"walk {sig(s['cot'])}")
    if s.get("gait_cot") is not None:
        ac.axhline(s["gait_cot"], color="crimson", lw=1.0, ls="--", label=f"gait file {sig(s['gait_cot'])}")
    ac.set_xticks(ks)
    ac.set_ylim(0, 1.25 * max([c for c in cots if np.isfinite(c)] + [s.get("cot") or 0, s.get("gait_cot") or 0, 1e-3]))
    ac.set_xlabel("step")
    ac.set_ylabel("cost of transport (Eq. 12)")
    ac.set_title("COT per step", fontsize=10)
    ac.legend(loc="lower right", fontsize=7)
    fig.tight_layout()
    return _save(fig, path)


FIGURES = {
    "track_joints": joint_tracking,
    "track_actuation": track_actuation,
    "track_power": track_power,
    "track_errors": tracking_errors,
    "track_ground_forces": track_ground_forces,
    "track_compute": compute_times,
}


def missing_figures(record: Any) -> dict[str, str]:
    """{figure name: reason} for the figures this record cannot give."""
    r = as_track(record)
    if r.q is None:
        why = ("the record has no per-joint ticks.q / ticks.q_ref (biped track records only the "
               "errors ticks.err_joint, err_hip_x, err_hip_z); the tracking errors figure is drawn")
        return {"track_joints": why, "track_actuation": why, "track_power": why}
    if actuation(record) is None:
        why = "the record has no ticks.tau (the motor torques)"
        return {"track_actuation": why, "track_power": why}
    return {}


def write_all(record: Any, out_dir: str | Path) -> list[Path]:
    """Write every figure the record allows into ``out_dir`` as ``<mechanism>_<figure>.png``; return the paths."""
    r = as_track(record)
    out_dir = Path(out_dir)
    src = record if isinstance(record, (str, Path, dict)) else r
    skip = missing_figures(src)
    return [fn(src if name in ("track_actuation", "track_power") else r, out_dir / f"{r.mechanism}_{name}.png")
            for name, fn in FIGURES.items() if name not in skip]


def figures_command(run: str | Path, out_dir: str | Path) -> int:
    """``biped figures --run RUN`` for a tracking record: print each PNG written, then what is missing."""
    r = load_track(run)
    for path in write_all(run, out_dir):
        print(path)
    for name, reason in missing_figures(r).items():
        print(f"not written: {r.mechanism}_{name}.png: {reason}")
    return 0

