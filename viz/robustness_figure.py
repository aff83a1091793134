"""The robustness grids as pictures: gaits across, disturbances down, each cell coloured by a
value from 0 (red) to 1 (green) and labelled: in ``bench/robustness.py``'s the fraction of the
cell's walks that walked (``k/N`` and the most common failure), in
``bench/largest_survived.py``'s the largest magnitude walked as a fraction of the bar (capped at 1).

Two layers, as :mod:`biped.viz.figures`:

- :func:`draw_robustness` draws on a matplotlib axes from a plain grid of fractions and labels;
- :func:`robustness_figure` writes the PNG.

Each bench writes its PNG beside its markdown table (from the walks of its CSV).
"""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.colors import LinearSegmentedColormap  # noqa: E402

from biped.viz.figures import _save  # noqa: E402

#: the failure kinds a cell can name (bench/robustness.py failure_kind), and what they mean
FAILURE_CODES = {
    "slip": "a stance toe's force left the friction cone",
    "scuff": "a swing toe went through the ground",
    "touch_down": "the touch-down impact could not hold (its impulse left the cone or pulled)",
    "land": "a toe landed where no phase expects it",
    "push_slip": "the push needs a ground impulse outside the cone",
    "push": "the push itself failed the walk",
    "stub": "a toe hit the edge of the ground step",
    "fell": "the robot fell",
}

#: fraction walked 0 -> 1
CMAP = LinearSegmentedColormap.from_list("walked", ["#d7301f", "#fdd49e", "#41ab5d"])


def draw_robustness(ax, walked: np.ndarray, labels: Sequence[Sequence[str]], rows: Sequence[str],
                    cols: Sequence[str], title: str = "", key: str | None = None) -> None:
    """``walked[i, j]``: the value (0 to 1) of cell (row i, column j), e.g. the fraction of its
    walks that walked, NaN for a cell not run (grey); ``labels[i][j]``: its text. ``key``: the
    colour bar's label (None: no colour bar)."""
    walked = np.asarray(walked, dtype=float)
    if walked.shape != (len(rows), len(cols)):
        raise ValueError(f"robustness grid: walked is {walked.shape}, expected {(len(rows), len(cols))} "
                         "(rows x columns)")
    if any(len(r) != len(cols) for r in labels) or len(labels) != len(rows):
        raise ValueError("robustness grid: labels must have one text per cell")
    shown = np.ma.masked_invalid(walked)
    cmap = CMAP.with_extremes(bad="#dddddd")
    im = ax.imshow(shown, cmap=cmap, vmin=0.0, vmax=1.0, aspect="auto")
    if key:
        cb = ax.figure.colorbar(im, ax=ax, fraction=0.025, pad=0.01, ticks=[0, 0.25, 0.5, 0.75, 1.0])
        cb.set_label(key, fontsize=8)
        cb.ax.tick_params(labelsize=7)
    for i in range(len(rows)):
        for j in range(len(cols)):
            ax.text(j, i, labels[i][j], ha="center", va="center", fontsize=7.5)
    ax.set_xticks(range(len(cols)), cols, rotation=30, ha="right", fontsize=8)
    ax.set_yticks(range(len(rows)), rows, fontsize=8)
    ax.set_xticks(np.arange(len(cols) + 1) - 0.5, minor=True)
    ax.set_yticks(np.arange(len(rows) + 1) - 0.5, minor=True)
    ax.grid(which="minor", color="white", linewidth=1.5)
    ax.tick_params(which="minor", length=0)
    if title:
        import textwrap

        ax.set_title("\n".join(textwrap.wrap(title, max(40, 11 * len(cols)))), fontsize=9)


def failure_key(labels: Sequence[Sequence[str]]) -> str:
    """The meaning of each failure code the labels use, one line: ``slip: ...; scuff: ...``."""
    used = []
    for row in labels:
        for text in row:
            for word in text.replace("\n", " ").split():
                if word in FAILURE_CODES and word not in used:
                    used.append(word)
    return "; ".join(f"{w}: {FAILURE_CODES[w]}" for w in used)


def robustness_figure(walked: np.ndarray, labels: Sequence[Sequence[str]], rows: Sequence[str],
                      cols: Sequence[str], path: str | Path, title: str = "",
                      key: str | None = "fraction of the cell's walks that walked") -> Path:
    """Write the grid of :func:`draw_robustness` to ``path`` (PNG; SVG / PDF by
    :func:`biped.viz.figures.set_output`), with the colour key and the failure codes' meanings."""
    import textwrap

    codes = failure_key(labels)
    width = 1.8 + 1.05 * len(cols)
    lines = textwrap.wrap(codes, int(width * 14)) if codes else []
    fig, ax = plt.subplots(figsize=(width, 1.3 + 0.5 * len(rows) + 0.18 * len(lines)), constrained_layout=True)
    draw_robustness(ax, walked, labels, rows, cols, title, key)
    notes = ["grey: not run"] + (["failure codes (the most common per cell): " + lines[0]] + lines[1:] if lines else [])
    ax.set_xlabel("\n".join(notes), fontsize=7.5, loc="left", labelpad=8)
    return _save(fig, path)
