"""viz/robustness_figure.py: the grid's colours are the cells' fractions walked."""

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from biped.viz.robustness_figure import draw_robustness, robustness_figure  # noqa: E402


def _pixel(fig, ax, x, y):
    """RGB (0-255) of the rendered figure at data coordinates (x, y)."""
    fig.canvas.draw()
    img = np.asarray(fig.canvas.buffer_rgba())
    px, py = ax.transData.transform((x, y))
    return img[img.shape[0] - int(round(py)), int(round(px)), :3].astype(int)


def test_a_cell_that_always_walked_is_green_one_that_never_did_red_and_one_not_run_grey():
    fig, ax = plt.subplots(figsize=(4, 3))
    walked = np.array([[1.0, 0.0], [0.5, np.nan]])
    draw_robustness(ax, walked, [["3/3", "0/3\nslip"], ["1/2\nscuff", ""]], ["nominal", "mass x0.9"], ["a", "b"])
    green, red = _pixel(fig, ax, 0.35, 0.35), _pixel(fig, ax, 1.35, 0.35)
    half, grey = _pixel(fig, ax, 0.35, 1.35), _pixel(fig, ax, 1.35, 1.35)
    plt.close(fig)
    assert green[1] > green[0] + 60 and green[1] > green[2] + 60
    assert red[0] > red[1] + 100 and red[0] > red[2] + 100
    assert abs(grey[0] - grey[1]) < 5 and abs(grey[1] - grey[2]) < 5 and grey[0] > 150
    assert half[0] > 200 and half[1] > 180  # the pale middle of the scale


def test_the_png_is_written_and_a_grid_of_the_wrong_shape_is_refused(tmp_path):
    path = robustness_figure(np.ones((2, 3)), [["3/3"] * 3] * 2, ["r1", "r2"], ["a", "b", "c"], tmp_path / "g.png")
    assert path.is_file() and path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    with pytest.raises(ValueError, match=r"walked is \(2, 3\), expected \(3, 2\)"):
        robustness_figure(np.ones((2, 3)), [["x"] * 2] * 3, ["r1", "r2", "r3"], ["a", "b"], tmp_path / "h.png")
    with pytest.raises(ValueError, match="one text per cell"):
        robustness_figure(np.ones((2, 2)), [["x"] * 2], ["r1", "r2"], ["a", "b"], tmp_path / "h.png")
