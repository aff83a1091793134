"""The open-loop replay of a gait file refuses a file whose springs are not the simulated model's."""

import pytest

from biped.control.formats.gait import GaitFileError, model_with_stiffness, read_gait
from biped.control.open_loop.gait import GaitReplay
from biped.dynamics.model import load_model


def test_a_replay_runs_only_on_the_file_s_springs():
    bm = load_model("springy_shin")
    g = read_gait("gaits/springy_shin.json")
    GaitReplay(bm, g)  # the committed gait is the model's own
    for s in g.springs:
        s["stiffness"] = 3500.0
    with pytest.raises(GaitFileError, match=r"springs\[0\]\.stiffness: the file's 3500.0 N/m"):
        GaitReplay(bm, g)
    GaitReplay(model_with_stiffness(bm, 3500.0), g)  # on a model with the file's stiffness it runs
