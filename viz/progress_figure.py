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
    """Figure of error, COT and speed against the run number (run 0 = the initial guess)."""
    if not records:
        raise ValueError("draw_progress: no runs to draw")
    runs = np.array([int(r["run"]) if isinstance(r, dict) and "run" in r else -1 for r in records])
    err, cot, speed = (_column(records, k) for k in ("error", "cot", "speed"))
    fig, axes = plt.subplots(3, 1, figsize=FIGSIZE, sharex=True, dpi=DPI)
    panels = [(axes[0], err, "error (2-norm)", "tab:red"), (axes[1], cot, "COT", "tab:blue"),
              (axes[2], speed, "speed (m/s)", "tab:green")]
    failed = np.isnan(err)
    for ax, y, label, color in panels:
        ax.plot(runs, y, "o-", color=color)
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
        if failed.any():
            lo = ax.get_ylim()[0] if np.isfinite(y).any() else 0.0
            ax.plot(runs[failed], np.full(failed.sum(), lo), "x", color="gray", label="no completed step")
    if np.isfinite(err).any() and np.nanmin(err) > 0:
        axes[0].set_yscale("log")
    if target_speed is not None:
        axes[2].axhline(target_speed, ls="--", color="gray", lw=1, label=f"target {target_speed} m/s")
        axes[2].legend(loc="best", fontsize=8)
    axes[2].set_xlabel("successive optimization (run 0 = initial guess)")
    axes[2].set_xticks(runs)
    fig.suptitle(title or "progress of the successive optimizations (paper Fig. 9)")
    fig.tight_layout()
    return fig


def write_progress_png(records: Sequence[dict], path: str | Path, title: str = "",
                       target_speed: float | None = 0.6) -> Path:
    from biped.control.formats.jsonio import save_figure

    path = Path(path)
    fig = draw_progress(records, title, target_speed)
    try:
        save_figure(fig, path)
    finally:
        plt.close(fig)
    return path
