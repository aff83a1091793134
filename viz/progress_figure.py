"""The paper's Fig. 9: error, cost of transport and speed over the successive optimizations.

:func:`draw_progress` takes the per-run records of the baseline (dicts with ``run``, ``error``,
``cot``, ``speed``, ``completed``; what ``biped baseline`` writes in ``runs`` of
``<mechanism>_progress.json``) and returns a matplotlib figure (Agg backend, no display) with
three panels sharing the run axis: the periodicity error (mixed-unit 2-norm, log scale), the COT
(Eq. 12) and the average speed (m/s, the target dashed). Runs that did not complete a step have
no figures and are marked with a cross on the run axis.
"""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

DPI = 120
FIGSIZE = (6.0, 7.0)  # in


def _column(records: Sequence[dict], key: str) -> np.ndarray:
    out = []
    for i, r in enumerate(records):
        if not isinstance(r, dict) or "run" not in r:
            raise ValueError(f"progress record {i}: expected a dict with 'run', got {r!r}")
        val = r.get(key)
        ok = r.get("completed", True) and isinstance(val, (int, float)) and np.isfinite(val)
        out.append(float(val) if ok else np.nan)
    return np.asarray(out, float)


def draw_progress(records: Sequence[dict], title: str = "", target_speed: float | None = 0.6):
    """Figure of the objective, error, COT and speed against the run number (run 0 = the initial guess).

    A run that did not complete a step has no error, COT or speed: it is not drawn as a value
    (a zero would read as a perfect gait) but as a grey cross on a strip under each panel, and a
    panel with no value at all says so; the objective (the method's penalty, which every run has)
    shows whether the runs progressed anyway.
    """
    if not records:
        raise ValueError("draw_progress: no runs to draw")
    runs = np.array([int(r["run"]) if isinstance(r, dict) and "run" in r else -1 for r in records])
    err, cot, speed = (_column(records, k) for k in ("error", "cot", "speed"))
    objective = np.array([float(r["objective"]) if isinstance(r.get("objective"), (int, float)) else np.nan
                          for r in records])
    has_objective = np.isfinite(objective).any()
    n = 4 if has_objective else 3
    fig, axes = plt.subplots(n, 1, figsize=(6.4, 2.0 * n + 1.4), sharex=True, dpi=DPI)
    panels = [(err, "periodicity error\n(2-norm)", "tab:red"), (cot, "COT (Eq. 12)", "tab:blue"),
              (speed, "speed (m/s)", "tab:green")]
    if has_objective:
        panels.insert(0, (objective, "objective\n(the method's cost)", "0.3"))
    failed = np.isnan(err)
    for ax, (y, label, color) in zip(axes, panels):
        ok = np.isfinite(y)
        first = label.startswith("periodicity") and ok.any()
        ax.plot(runs[ok], y[ok], "o-", color=color, label="completed a step" if first else None)
        ax.set_ylabel(label, fontsize=9)
        ax.grid(True, alpha=0.3)
        if failed.any() and not label.startswith("objective"):
            ax.plot(runs[failed], np.full(failed.sum(), 0.06), "x", color="0.45", ms=7, mew=1.6,
                    transform=ax.get_xaxis_transform(), clip_on=False,
                    label="no completed step (no value)")
        if not ok.any():
            ax.set_yticks([])
            ax.text(0.5, 0.55, "no run completed a step: no value to plot", transform=ax.transAxes, ha="center",
                    va="center", fontsize=9, color="0.35")
    if np.isfinite(err).any() and np.nanmin(err) > 0:
        axes[-3].set_yscale("log")
    if has_objective and np.nanmin(objective) > 0:
        axes[0].set_yscale("log")
    from matplotlib.ticker import FuncFormatter

    from biped.viz.figures import sig

    for ax in axes:  # plain numbers of 3 significant digits on the log axes (no 1.9 x 10^3 minor labels)
        if ax.get_yscale() == "log":
            lo, hi = ax.get_ylim()
            fmt = FuncFormatter(lambda v, _pos: sig(v))
            ax.yaxis.set_major_formatter(fmt)
            ax.yaxis.set_minor_formatter(fmt if hi / max(lo, 1e-300) < 20 else FuncFormatter(lambda v, _p: ""))
    if target_speed is not None and np.isfinite(speed).any():
        axes[-1].axhline(target_speed, ls="--", color="gray", lw=1, label=f"target {target_speed:g} m/s")
    handles, labels = [], []
    for ax in axes:
        for h, lab in zip(*ax.get_legend_handles_labels()):
            if lab not in labels:
                handles.append(h)
                labels.append(lab)
    if handles:
        fig.legend(handles, labels, loc="lower center", ncol=len(labels), fontsize=8, frameon=False)
    axes[-1].set_xlabel("successive optimization (run 0 = initial guess)")
    axes[-1].set_xticks(runs)
    fig.suptitle(title or "progress of the successive optimizations (paper Fig. 9)", fontsize=10)
    fig.tight_layout(rect=(0, 0.04, 1, 1))
    return fig


def write_progress_png(records: Sequence[dict], path: str | Path, title: str = "",
                       target_speed: float | None = 0.6) -> Path:
    """Write the figure (PNG, or SVG / PDF by :func:`biped.viz.figures.set_output`); returns the path."""
    from biped.viz.figures import _save

    return _save(draw_progress(records, title, target_speed), path)
