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
    """One heat map per quantity on ``fig``; rows have stiffness, speed, status and the quantities.

    Every cell is written with its value (3 significant digits); a failed point is a grey cell
    with a black cross, a point not finished (still running or skipped) a grey cell with a dot;
    the lowest COT has a star. The key of these marks is the figure's legend."""
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    from biped.viz.figures import sig

    ks, cs = _grid_values(rows, "stiffness"), _grid_values(rows, "speed")
    axes = fig.subplots(1, len(QUANTITIES))
    for ax, (key, label) in zip(axes, QUANTITIES):
        m = np.full((len(ks), len(cs)), np.nan)
        for r in rows:
            if r["status"] == "converged" and r.get(key) is not None:
                m[ks.index(r["stiffness"]), cs.index(r["speed"])] = r[key]
        shown = np.log10(np.maximum(m, 1e-300)) if key == "error" else m
        ax.set_facecolor("0.82")
        im = ax.imshow(np.ma.masked_invalid(shown), origin="lower", aspect="auto", cmap="viridis",
                       extent=(-0.5, len(cs) - 0.5, -0.5, len(ks) - 0.5))
        cb = fig.colorbar(im, ax=ax, fraction=0.05, pad=0.03)
        cb.set_label(("log$_{10}$ " + label) if key == "error" else label, fontsize=9)
        lo, hi = (np.nanmin(shown), np.nanmax(shown)) if np.isfinite(shown).any() else (0.0, 1.0)
        for i in range(len(ks)):
            for j in range(len(cs)):
                if np.isfinite(m[i, j]):
                    light = (shown[i, j] - lo) / max(hi - lo, 1e-300) > 0.6  # viridis is light at the top
                    ax.text(j, i - 0.22 if key == "cot" else i, sig(float(m[i, j])), ha="center", va="center",
                            fontsize=9, color="black" if light else "white")
        for r in rows:
            x, y = cs.index(r["speed"]), ks.index(r["stiffness"])
            if r["status"] == "failed":
                ax.plot(x, y, "kx", ms=11, mew=2.2)
            elif r["status"] != "converged":
                ax.plot(x, y, "k.", ms=7)
        if key == "cot" and np.isfinite(m).any():  # the lowest COT of the study
            y, x = np.unravel_index(np.nanargmin(m), m.shape)
            ax.plot(x, y + 0.12, "w*", ms=15, mec="k")
        ax.set_xticks(range(len(cs)), [f"{c:g}" for c in cs])
        ax.set_yticks(range(len(ks)), [f"{k:g}" for k in ks])
        ax.set_xlabel("average speed (m/s)")
        ax.set_ylabel("spring stiffness (N/m)")
        ax.set_title(label, fontsize=10)
    handles = [Line2D([], [], ls="", marker="x", color="k", ms=9, mew=2, label="failed: no gait"),
               Line2D([], [], ls="", marker=".", color="k", ms=9, label=", ".join(
                   sorted({r["status"] for r in rows} - {"converged", "failed"}) or ["pending"]) + ": not run"),
               Patch(color="0.82", label="no value"),
               Line2D([], [], ls="", marker="*", color="w", mec="k", ms=13, label="lowest COT")]
    fig.legend(handles=handles, loc="lower center", ncol=4, fontsize=9, frameon=False)
    fig.suptitle(f"{title}: {sum(r['status'] == 'converged' for r in rows)} of {len(rows)} points converged",
                 fontsize=11)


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
        fig = plt.figure(figsize=(6.2 * len(QUANTITIES), 1.4 + 1.3 * max(nk, 3)))
        draw_heatmaps(fig, rows, title)
        path = out / "study_heatmaps.png"
    else:
        axis = "stiffness" if nk > 1 else "speed"
        fig = plt.figure(figsize=(6, 8))
        fixed = (f", k = {d['stiffness'][0]:g} N/m" if axis == "speed" and d["stiffness"][0] is not None
                 else f", {d['speed'][0]:g} m/s" if axis == "stiffness" else "")
        draw_curves(fig, rows, axis, title + fixed)
        path = out / f"study_{axis}_curves.png"
    fig.tight_layout(rect=(0, 0.07 if nk > 1 and nc > 1 else 0, 1, 1))
    from biped.viz.figures import _save

    return [_save(fig, path)]


__all__ = ["draw_curves", "draw_heatmaps", "write_study_figures"]
