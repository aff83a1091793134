"""Plots of a design study (``biped study``): COT, error and peak |torque| over the grid.

Two axes of more than one value: one heat map per quantity (stiffness N/m upwards, speed m/s
across), failed points drawn as a black cross on a grey cell, unfinished ones as a dot, the
lowest COT as a star. One axis of more than one value (or none): one curve per quantity against
it, failed points as red crosses along the bottom edge. Everything from ``study.json`` alone
(``draw_*`` take plain rows; matplotlib Agg).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

QUANTITIES = (("cot", "cost of transport (Eq. 12)"), ("error", "periodicity error"),
              ("peak_torque", "peak |torque| (N m)"))


def _grid_values(rows: list[dict], key: str) -> list:
    seen = []
    for r in rows:
        if r[key] not in seen:
            seen.append(r[key])
    return sorted(seen, key=lambda x: (x is None, x if x is not None else 0.0))


def draw_heatmaps(fig, rows: list[dict], title: str) -> None:
    """One heat map per quantity on ``fig``; rows have stiffness, speed, status and the quantities."""
    ks, cs = _grid_values(rows, "stiffness"), _grid_values(rows, "speed")
    axes = fig.subplots(1, len(QUANTITIES))
    for ax, (key, label) in zip(axes, QUANTITIES):
        m = np.full((len(ks), len(cs)), np.nan)
        for r in rows:
            if r["status"] == "converged" and r.get(key) is not None:
                m[ks.index(r["stiffness"]), cs.index(r["speed"])] = r[key]
        shown = np.log10(np.maximum(m, 1e-300)) if key == "error" else m
        ax.set_facecolor("0.8")
        im = ax.imshow(np.ma.masked_invalid(shown), origin="lower", aspect="auto", cmap="viridis",
                       extent=(-0.5, len(cs) - 0.5, -0.5, len(ks) - 0.5))
        fig.colorbar(im, ax=ax, label=("log10 " + label) if key == "error" else label)
        for r in rows:
            x, y = cs.index(r["speed"]), ks.index(r["stiffness"])
            if r["status"] == "failed":
                ax.plot(x, y, "kx", ms=9, mew=2)
            elif r["status"] != "converged":
                ax.plot(x, y, "k.", ms=4)
        if key == "cot" and np.isfinite(m).any():  # the lowest COT of the study
            y, x = np.unravel_index(np.nanargmin(m), m.shape)
            ax.plot(x, y, "w*", ms=14, mec="k")
        ax.set_xticks(range(len(cs)), [f"{c:.3g}" for c in cs], rotation=90)
        ax.set_yticks(range(len(ks)), [f"{k:.4g}" for k in ks])
        ax.set_xlabel("average speed (m/s)")
        ax.set_ylabel("spring stiffness (N/m)")
        ax.set_title(label)
    fig.suptitle(f"{title} (x: failed, grey: no gait, star: lowest COT)")


def draw_curves(fig, rows: list[dict], axis: str, title: str) -> None:
    """One curve per quantity against ``axis`` ("speed" or "stiffness")."""
    xlabel = "average speed (m/s)" if axis == "speed" else "spring stiffness (N/m)"
    rows = sorted(rows, key=lambda r: r[axis])
    axes = fig.subplots(len(QUANTITIES), 1, sharex=True)
    for ax, (key, label) in zip(axes, QUANTITIES):
        ok = [r for r in rows if r["status"] == "converged" and r.get(key) is not None]
        ax.plot([r[axis] for r in ok], [r[key] for r in ok], "o-", label="converged")
        bad = [r[axis] for r in rows if r["status"] == "failed"]
        if bad:  # at the bottom edge of the axes: a failed point has no value to plot
            ax.plot(bad, [0.04] * len(bad), "rx", ms=9, mew=2, label="failed", transform=ax.get_xaxis_transform(),
                    clip_on=False)
        if key == "error" and ok and all(r[key] > 0 for r in ok):
            ax.set_yscale("log")
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
    axes[0].legend(loc="best")
    axes[-1].set_xlabel(xlabel)
    fig.suptitle(title)


def write_study_figures(study_json: str | Path, out_dir: str | Path) -> list[Path]:
    """The study's plot(s) as PNG in ``out_dir``; returns their paths."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    d = json.loads(Path(study_json).read_text())
    rows = d["points"]
    nk, nc = len(d["stiffness"]), len(d["speed"])
    title = f"{d['mechanism']}: design study"
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    if nk > 1 and nc > 1:
        fig = plt.figure(figsize=(6 * len(QUANTITIES), 5))
        draw_heatmaps(fig, rows, title)
        path = out / "study_heatmaps.png"
    else:
        axis = "stiffness" if nk > 1 else "speed"
        fig = plt.figure(figsize=(6, 8))
        fixed = (f", k = {d['stiffness'][0]:g} N/m" if axis == "speed" and d["stiffness"][0] is not None
                 else f", {d['speed'][0]:g} m/s" if axis == "stiffness" else "")
        draw_curves(fig, rows, axis, title + fixed)
        path = out / f"study_{axis}_curves.png"
    fig.tight_layout()
    from biped.control.formats.jsonio import save_figure

    try:
        save_figure(fig, path, dpi=110)
    finally:
        plt.close(fig)
    return [path]


__all__ = ["draw_curves", "draw_heatmaps", "write_study_figures"]
