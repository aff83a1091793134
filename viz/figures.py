"""The paper's figures from a motion, as PNG files (matplotlib, Agg backend: no display needed).

Each figure has two layers:

- ``draw_*(ax, ...)`` draws on a matplotlib axes from plain arrays (s, m, rad, N, N m), so a
  gait file, a tracked run or anything else with the same arrays can reuse it;
- ``<figure>(record, path, ...) -> path`` takes a run record (a path to a ``biped-sim/1`` or
  ``biped-gait/1`` JSON file, its parsed dict, or a :class:`~biped.viz.trajectory.Motion`) and
  writes the PNG.

Figures (numbers of Dadashzadeh et al.):

- :func:`stick_diagram`: the legs at evenly spaced instants of one step and the path of the
  centre of mass (``pin.centerOfMass`` on every sample) and of the hip (Figs. 10, 12, 14, 16);
- :func:`torque_profiles`: the motor torques over the step, phase boundaries as vertical lines,
  the motor limit dashed (Figs. 8, 13, 15);
- :func:`thigh_phase_portrait`: each thigh's angle against its rate; an impact's velocity jump is
  dotted (Fig. 11);
- :func:`ground_forces`: each toe's ground force against the friction cone, ``|f_x|`` beside
  ``mu f_z`` over time, and ``f_x`` against ``f_z`` inside the cone ``|f_x| <= mu f_z``. The
  samples of zero-duration mode switches are left out (at the take-off instant the record holds
  the pulling force that released the toe, not a force the ground applied).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pinocchio as pin  # noqa: E402

from biped.dynamics.contact import FrictionCone  # noqa: E402
from biped.dynamics.model import BipedModel, load_model  # noqa: E402
from biped.viz.trajectory import Motion, TrajectoryError, load_motion, motion_from_dict  # noqa: E402

SIDE_COLORS = {"left": "#3366cc", "right": "#cc4d33"}  # the URDF's leg colours
COM_COLOR = "black"
DPI = 120
FIGSIZE = (8.0, 4.5)  # in


# ---------------------------------------------------------------- inputs
def as_motion(record: Any) -> Motion:
    """A Motion from a Motion, a parsed record dict, or a path to a record file."""
    if isinstance(record, Motion):
        return record
    if isinstance(record, dict):
        return motion_from_dict(record)
    return load_motion(record)


def model_for(motion: Motion, bm: BipedModel | None = None, params=None) -> BipedModel:
    """The model of the motion's mechanism (checked against its joint order)."""
    bm = bm if bm is not None else load_model(motion.mechanism, params)
    if tuple(bm.joint_names) != tuple(motion.joints):
        raise TrajectoryError(
            f"{motion.source}: joints {', '.join(motion.joints)} do not match the {bm.name} model's "
            f"({', '.join(bm.joint_names)})")
    return bm


def side_of(name: str) -> str:
    return "left" if name.endswith("_left") else "right" if name.endswith("_right") else ""


def _step_mask(motion: Motion, step: int | None) -> np.ndarray:
    if step is None:
        return np.ones(len(motion), dtype=bool)
    spans = [s for s in motion.phases if s.step == step]
    if not spans:
        raise ValueError(f"{motion.source}: no step {step} in the motion (steps "
                         f"{sorted({s.step for s in motion.phases})})")
    t0, t1 = min(s.t0 for s in spans), max(s.t1 for s in spans)
    return (motion.t >= t0 - 1e-12) & (motion.t <= t1 + 1e-12)


OUTPUT = {"format": "png", "dpi": DPI}  # what _save writes: set by set_output (biped figures --format/--dpi)
VECTOR_FORMATS = ("svg", "pdf")


def set_output(format: str = "png", dpi: float | None = None) -> None:
    """Every figure written from now on: ``format`` png, svg or pdf (vector), ``dpi`` for PNG
    (and the raster parts of a vector file); None keeps :data:`DPI`."""
    if format not in ("png", *VECTOR_FORMATS):
        raise ValueError(f"figure format must be png, svg or pdf, got {format!r}")
    if dpi is not None and not 20 <= dpi <= 1200:
        raise ValueError(f"--dpi must be between 20 and 1200, got {dpi}")
    OUTPUT["format"] = format
    OUTPUT["dpi"] = float(dpi) if dpi is not None else DPI


def output_path(path: str | Path) -> Path:
    """``path`` with the suffix of the current output format (a ``.png`` name becomes ``.svg``...)."""
    path = Path(path)
    return path.with_suffix("." + OUTPUT["format"]) if path.suffix.lower() in (".png", ".svg", ".pdf") else path


def _save(fig, path: str | Path) -> Path:
    """Write the figure in the current output format (see :func:`set_output`); returns the path written."""
    from biped.control.formats.jsonio import save_figure

    path = output_path(path)
    try:  # atomic: rendered in memory, written to a temp file, renamed
        save_figure(fig, path, dpi=OUTPUT["dpi"], metadata={"Date": None} if path.suffix == ".svg" else None)
    finally:
        plt.close(fig)
    return path


def sig(x: float, digits: int = 3) -> str:
    """A number with ``digits`` significant digits (the figures' one convention), e.g. 0.0807, 12.3, 1.21e+03."""
    if x is None or not np.isfinite(x):
        return "n/a"
    if x == 0:
        return "0"
    x = float(f"{x:.{digits}g}")  # rounded first: 9.9995 is 10.0, not 10.00
    if 1e-3 <= abs(x) < 1e5:
        d = max(0, digits - 1 - int(np.floor(np.log10(abs(x)))))
        return f"{x:.{d}f}"
    return f"{x:.{digits - 1}e}"


# ---------------------------------------------------------------- kinematics of the samples
def leg_points(bm: BipedModel, q: np.ndarray) -> dict[str, np.ndarray]:
    """World (x, z) of the hip, knees and toes and the CoM for each sample q (N, nq); each (N, 2) m.

    Keys: ``hip``, ``knee_left``, ``knee_right``, ``toe_left``, ``toe_right``, ``com``.
    """
    q = np.atleast_2d(np.asarray(q, dtype=float))
    data = bm.create_data()
    jid = {n: bm.model.getJointId(n) for n in ("hip_left", "knee_left", "knee_right")}
    out = {k: np.zeros((len(q), 2)) for k in ("hip", "knee_left", "knee_right", "toe_left", "toe_right", "com")}
    for k, qk in enumerate(q):
        com = pin.centerOfMass(bm.model, data, qk)  # also runs forward kinematics
        pin.updateFramePlacements(bm.model, data)
        out["com"][k] = com[[0, 2]]
        out["hip"][k] = data.oMi[jid["hip_left"]].translation[[0, 2]]
        for side in ("left", "right"):
            out[f"knee_{side}"][k] = data.oMi[jid[f"knee_{side}"]].translation[[0, 2]]
            out[f"toe_{side}"][k] = data.oMf[bm.toe_frame[f"toe_{side}"]].translation[[0, 2]]
    return out


# ---------------------------------------------------------------- drawing from arrays
def draw_stick_diagram(ax, hip: np.ndarray, knees: dict[str, np.ndarray], toes: dict[str, np.ndarray],
                       com: np.ndarray | None = None, n_sticks: int = 10, ground: bool = True) -> list[int]:
    """Sticks hip-knee-toe of each leg at ``n_sticks`` evenly spaced samples, older ones lighter.

    ``hip`` (N, 2), ``knees`` / ``toes`` {side: (N, 2)} and ``com`` (N, 2) are world (x, z) in m.
    Draws the CoM path (solid black) and the hip path (dashed). Returns the sample indices drawn.
    """
    n = len(hip)
    idx = sorted(set(np.linspace(0, n - 1, max(2, min(n_sticks, n))).round().astype(int).tolist()))
    for rank, k in enumerate(idx):
        alpha = 0.25 + 0.75 * rank / max(1, len(idx) - 1)
        for side in ("right", "left"):
            pts = np.array([hip[k], knees[side][k], toes[side][k]])
            ax.plot(pts[:, 0], pts[:, 1], "-o", color=SIDE_COLORS[side], alpha=alpha, lw=2.0, ms=2.5,
                    label=f"{side} leg" if rank == len(idx) - 1 else None)
    ax.plot(hip[:, 0], hip[:, 1], "--", color="0.45", lw=1.0, label="hip path")
    if com is not None:
        ax.plot(com[:, 0], com[:, 1], "-", color=COM_COLOR, lw=1.6, label="CoM path")
        ax.plot(com[[0, -1], 0], com[[0, -1], 1], "o", color=COM_COLOR, ms=4)
    if ground:
        xs = np.concatenate([hip[:, 0], *(t[:, 0] for t in toes.values())])
        ax.axhline(0.0, color="0.3", lw=1.0)
        ax.fill_between([xs.min() - 0.1, xs.max() + 0.1], -0.02, 0.0, color="0.85", zorder=0)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("z (m)")
    return idx


def draw_boundaries(ax, boundaries: Sequence[tuple[float, str]], label: bool = True) -> None:
    """Vertical lines at phase starts (t in s), each labelled with the phase that starts there."""
    for t, name in boundaries:
        ax.axvline(t, color="0.4", lw=0.9, ls=":")
        if label:
            ax.annotate(name.replace("_", " "), (t, 1.0), xycoords=("data", "axes fraction"), xytext=(3, -3),
                        textcoords="offset points", fontsize=7, color="0.3", va="top", rotation=90)


PHASE_SHADES = ("#f2f2f2", "#dde8f5", "#f7e6d0", "#e3f0dc", "#efe0f0")


def draw_phases(ax, spans: Sequence[tuple[float, float, str]], legend: bool = True) -> None:
    """Shade each phase span (t0, t1 s, name): one light colour per phase name, named in the legend."""
    colours: dict[str, str] = {}
    for t0, t1, name in spans:
        first = name not in colours
        c = colours.setdefault(name, PHASE_SHADES[len(colours) % len(PHASE_SHADES)])
        ax.axvspan(t0, t1, color=c, lw=0, zorder=0, label=name.replace("_", " ") if legend and first else None)


def draw_torques(ax, t: np.ndarray, torques: dict[str, np.ndarray], boundaries: Sequence[tuple[float, str]] = (),
                 limit: float | None = None, spans: Sequence[tuple[float, float, str]] = ()) -> None:
    """Torque profiles {motor: (N,) N m} over t (s), phases shaded (``spans``) or their starts
    dotted (``boundaries``), the motor limit +-limit dashed and named in the legend."""
    styles = {"hip": "-", "knee": "--"}
    if spans:
        draw_phases(ax, spans)
    for name, tau in torques.items():
        ax.plot(t, tau, styles.get(name.split("_")[0], "-"), color=SIDE_COLORS.get(side_of(name), None),
                lw=1.5, label=name.replace("_", " "))
    if limit is not None:
        for s in (-1, 1):
            ax.axhline(s * limit, color="crimson", lw=0.9, ls=(0, (5, 3)),
                       label=f"motor limit \u00b1{limit:g} N m" if s > 0 else None)
    if not spans:
        draw_boundaries(ax, boundaries)
    ax.axhline(0.0, color="0.7", lw=0.6)
    ax.set_xlabel("t (s)")
    ax.set_ylabel("motor torque (N m)")


def draw_phase_portrait(ax, t: np.ndarray, angle: np.ndarray, rate: np.ndarray, label: str, color=None,
                        marks: Sequence[float] = ()) -> None:
    """Angle (rad) against rate (rad/s); jumps at repeated times (impacts) dotted; marks at times ``marks``."""
    cut = np.flatnonzero(np.diff(t) <= 0) + 1  # a repeated time: the sample after an event map
    pieces = np.split(np.arange(len(t)), cut)
    for p, piece in enumerate(pieces):
        ax.plot(angle[piece], rate[piece], "-", color=color, lw=1.5, label=label if p == 0 else None)
    for k in cut:
        ax.plot(angle[[k - 1, k]], rate[[k - 1, k]], ":", color=color, lw=1.2)
    ax.plot(angle[0], rate[0], "o", color=color, ms=5)
    ax.plot(angle[-1], rate[-1], "s", color=color, ms=5)
    for tm in marks:
        k = int(np.clip(np.searchsorted(t, tm, side="left"), 0, len(t) - 1))
        ax.plot(angle[k], rate[k], "x", color=color, ms=6)
    ax.set_xlabel("thigh angle $\\theta$ (rad)")
    ax.set_ylabel("thigh rate $\\dot\\theta$ (rad/s)")


def draw_friction_time(ax, t: np.ndarray, forces: dict[str, np.ndarray], contact: dict[str, np.ndarray], mu: float,
                       boundaries: Sequence[tuple[float, str]] = ()) -> None:
    """|f_x| (solid) and mu f_z (dashed) of each toe over t (s), N, while it is in contact."""
    for toe, f in forces.items():
        c = SIDE_COLORS.get(side_of(toe))
        on = contact.get(toe, np.ones(len(t), dtype=bool))
        fx = np.where(on, np.abs(f[:, 0]), np.nan)
        fz = np.where(on, FrictionCone(mu).bound(f[:, 1]), np.nan)
        ax.plot(t, fz, "--", color=c, lw=1.3, label=f"{toe.replace('_', ' ')}: $\\mu f_z$")
        ax.plot(t, fx, "-", color=c, lw=1.5, label=f"{toe.replace('_', ' ')}: $|f_x|$")
    draw_boundaries(ax, boundaries, label=False)
    ax.set_xlabel("t (s)")
    ax.set_ylabel("force (N)")


def draw_friction_cone(ax, forces: dict[str, np.ndarray], contact: dict[str, np.ndarray], mu: float) -> None:
    """f_x against f_z (N) of each toe in contact, inside the shaded cone |f_x| <= mu f_z."""
    on = {toe: contact.get(toe, np.ones(len(f), dtype=bool)) for toe, f in forces.items()}
    fz_max = 1.1 * max([float(f[on[toe], 1].max()) for toe, f in forces.items() if on[toe].any()] + [1.0])
    edge = FrictionCone(mu).bound(fz_max)
    ax.fill([0, fz_max, fz_max], [0, edge, -edge], color="0.9", zorder=0, label=f"cone $\\mu$ = {mu:g}")
    ax.plot([0, fz_max], [0, edge], color="0.5", lw=0.8)
    ax.plot([0, fz_max], [0, -edge], color="0.5", lw=0.8)
    for toe, f in forces.items():
        if on[toe].any():
            ax.plot(np.where(on[toe], f[:, 1], np.nan), np.where(on[toe], f[:, 0], np.nan), "-", lw=1.5,
                    color=SIDE_COLORS.get(side_of(toe)), label=toe.replace("_", " "))
    ax.set_xlabel("$f_z$ (N)")
    ax.set_ylabel("$f_x$ (N)")


# ---------------------------------------------------------------- figures from a record
def stick_diagram(record: Any, path: str | Path, bm: BipedModel | None = None, step: int | None = 0,
                  n_sticks: int = 10) -> Path:
    """PNG: stick diagram of one step (``step``; None = the whole motion) with the CoM path."""
    m = as_motion(record)
    bm = model_for(m, bm)
    mask = _step_mask(m, step)
    pts = leg_points(bm, m.q[mask])
    fig, ax = plt.subplots(figsize=FIGSIZE)
    draw_stick_diagram(ax, pts["hip"], {s: pts[f"knee_{s}"] for s in ("left", "right")},
                       {s: pts[f"toe_{s}"] for s in ("left", "right")}, pts["com"], n_sticks)
    adv = pts["hip"][-1, 0] - pts["hip"][0, 0]
    ax.set_title(f"{m.mechanism}: stick diagram, {sig(m.t[mask][-1] - m.t[mask][0])} s, hip advance {sig(adv)} m",
                 fontsize=10)
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.14), fontsize=8, ncol=4, frameon=False)
    fig.tight_layout()
    return _save(fig, path)


def torque_profiles(record: Any, path: str | Path, bm: BipedModel | None = None) -> Path:
    """PNG: the motor torques over the motion, phase boundaries as vertical lines."""
    m = as_motion(record)
    if m.tau is None:
        raise TrajectoryError(f"{m.source}: the motion has no torques")
    motors = m.motors or tuple(j for j in m.joints if j.startswith(("hip_", "knee_")))
    limit = bm.torque_limit if bm is not None else None
    if limit is None:
        try:
            limit = model_for(m).torque_limit
        except (TrajectoryError, ValueError):
            limit = None
    spans = [(s.t0, s.t1, s.name) for s in m.phases if s.t1 > s.t0]
    short = [sp for sp in spans if sp[1] - sp[0] < 0.1 * max(m.duration, 1e-9)]
    torques = {j: m.tau[:, m.index(j)] for j in motors}
    if short:  # a short phase (a 20 ms double support) gets its own zoomed panel
        fig, (ax, az) = plt.subplots(1, 2, figsize=(10.0, 4.6), gridspec_kw={"width_ratios": [2.6, 1.0]})
    else:
        fig, ax = plt.subplots(figsize=FIGSIZE)
        az = None
    draw_torques(ax, m.t, torques, m.boundaries(), limit, spans)
    ax.set_title(f"{m.mechanism}: motor torques over the step", fontsize=10)
    if limit is not None:
        peak = max(float(np.max(np.abs(v))) for v in torques.values())
        ax.set_ylim(-1.12 * max(limit, peak), 1.12 * max(limit, peak))
    if az is not None:
        t0, t1, name = short[0]
        pad = max(2.0 * (t1 - t0), 0.01)
        lo_t, hi_t = max(t0 - pad, float(m.t[0])), min(t1 + pad, float(m.t[-1]))
        keep = (m.t >= lo_t) & (m.t <= hi_t)
        draw_torques(az, m.t[keep], {j: v[keep] for j, v in torques.items()}, (), limit,
                     [sp for sp in spans if sp[1] >= lo_t and sp[0] <= hi_t])
        az.set_xlim(lo_t, hi_t)
        az.set_ylim(ax.get_ylim())
        az.set_ylabel("")
        az.set_title(f"zoom: {name.replace('_', ' ')} ({(t1 - t0) * 1000:.3g} ms)", fontsize=10)
        ax.axvspan(lo_t, hi_t, fill=False, ec="0.3", lw=0.8, ls=":")
    handles, labels = ax.get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=min(len(labels), 4), fontsize=8, frameon=False)
    fig.tight_layout(rect=(0, 0.06 + 0.045 * ((len(labels) - 1) // 4), 1, 1))
    return _save(fig, path)


def thigh_phase_portrait(record: Any, path: str | Path, joints: Sequence[str] = ("hip_left", "hip_right")) -> Path:
    """PNG: thigh angle against thigh rate for each hip joint."""
    m = as_motion(record)
    if m.v is None:
        raise TrajectoryError(f"{m.source}: the motion has no rates")
    fig, ax = plt.subplots(figsize=FIGSIZE)
    marks = [t for t, _ in m.boundaries()]
    for j in joints:
        i = m.index(j)
        draw_phase_portrait(ax, m.t, m.q[:, i], m.v[:, i], j.replace("_", " "), SIDE_COLORS.get(side_of(j)), marks)
    ax.set_title(f"{m.mechanism}: thigh phase portrait (\u25cb start, \u25a1 end, \u00d7 phase change, dotted: impact)",
                 fontsize=10)
    ax.legend(loc="best", fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    return _save(fig, path)


def ground_forces(record: Any, path: str | Path, mu: float | None = None, bm: BipedModel | None = None) -> Path:
    """PNG: each toe's ground force against the friction cone. mu: given, else the motion's own robot's
    (the record's ``friction``), else the model ``bm``'s; never a default robot's."""
    m = as_motion(record)
    if not m.forces:
        raise TrajectoryError(f"{m.source}: the motion has no ground forces")
    if mu is None:
        mu = m.friction if m.friction is not None else (bm.friction if bm is not None else None)
    if mu is None:
        raise TrajectoryError(f"{m.source}: friction: the record does not say its robot's friction coefficient "
                              "(simulate it again, or pass the model)")
    keep = ~m.instant if m.instant is not None else np.ones(len(m), dtype=bool)
    contact = {toe: c & keep for toe, c in m.contact.items()}
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(11.0, 4.5), gridspec_kw={"width_ratios": [1.6, 1.0]})
    draw_friction_time(a1, m.t, m.forces, contact, mu, m.boundaries())
    a1.set_title(f"{m.mechanism}: $|f_x|$ against $\\mu f_z$ ($\\mu$ = {mu:g})", fontsize=10)
    a1.legend(loc="best", fontsize=7)
    draw_friction_cone(a2, m.forces, contact, mu)
    a2.set_title("$f_x$ against $f_z$ in the friction cone", fontsize=10)
    a2.legend(loc="upper left", fontsize=7)
    fig.tight_layout()
    return _save(fig, path)


def filmstrip(record: Any, path: str | Path, bm: BipedModel | None = None, step: int | None = 0, n: int = 7) -> Path:
    """The step as overlaid instants in the side view (:func:`biped.viz.side_view.filmstrip`)."""
    from biped.viz.side_view import filmstrip as _filmstrip
    from biped.viz.side_view import step_window

    m = as_motion(record)
    bm = model_for(m, bm)
    return _filmstrip(bm, m, output_path(path), n=n, t_range=step_window(m, step), dpi=OUTPUT["dpi"] * 100 / DPI)


FIGURES = {
    "filmstrip": filmstrip,
    "stick_diagram": stick_diagram,
    "torques": torque_profiles,
    "thigh_phase_portrait": thigh_phase_portrait,
    "ground_forces": ground_forces,
}


def write_all(record: Any, out_dir: str | Path, bm: BipedModel | None = None) -> list[Path]:
    """Write every figure of a record into ``out_dir`` as ``<mechanism>_<figure>.png``; return the paths."""
    m = as_motion(record)
    bm = model_for(m, bm)
    out_dir = Path(out_dir)
    paths = [
        filmstrip(m, out_dir / f"{m.mechanism}_filmstrip.png", bm=bm),
        stick_diagram(m, out_dir / f"{m.mechanism}_stick_diagram.png", bm=bm),
        torque_profiles(m, out_dir / f"{m.mechanism}_torques.png", bm=bm),
        thigh_phase_portrait(m, out_dir / f"{m.mechanism}_thigh_phase_portrait.png"),
    ]
    if m.forces:
        paths.append(ground_forces(m, out_dir / f"{m.mechanism}_ground_forces.png", bm=bm))
    return paths
