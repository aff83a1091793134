"""``biped optimize --optimize-stiffness``: its input checks, and checkpoints that know their stiffness."""

import dataclasses

import numpy as np
import pytest

from biped.control.cli import main
from biped.control.gaitfile import model_with_stiffness
from biped.control.optimize import load_checkpoint, save_checkpoint
from biped.control.transcription import GaitNLP, TranscriptionOptions
from biped.dynamics.model import load_model


@pytest.mark.parametrize("mechanism", ["kneed", "semi_compass"])
def test_a_mechanism_without_springs_is_refused(mechanism, capsys, tmp_path):
    assert main(["optimize", "-m", mechanism, "--optimize-stiffness", "500:8000", "--checkpoint-dir", str(tmp_path),
                 "--out", str(tmp_path / "g.json")]) == 2
    assert f"--optimize-stiffness: {mechanism} has no springs" in capsys.readouterr().err
    assert not (tmp_path / "g.json").exists()


@pytest.mark.parametrize("text", ["8000:500", "500", "0:800", "a:b", "500:inf"])
def test_malformed_bounds_are_refused(text, capsys, tmp_path):
    assert main(["optimize", "-m", "springy_shin", "--optimize-stiffness", text, "--checkpoint-dir", str(tmp_path),
                 "--out", str(tmp_path / "g.json")]) == 2
    assert "--optimize-stiffness: expected LO:HI" in capsys.readouterr().err


def test_a_checkpoint_is_resumed_only_by_the_nlp_of_its_stiffness(tmp_path):
    bm = load_model("springy_shin")
    opts = TranscriptionOptions(segments=2, substeps=1)
    wide = GaitNLP(bm, dataclasses.replace(opts, stiffness_bounds=(500.0, 8000.0)))
    narrow = GaitNLP(bm, dataclasses.replace(opts, stiffness_bounds=(1000.0, 3000.0)))
    path = tmp_path / "ck.npz"
    z = np.linspace(0.0, 1.0, wide.n)
    save_checkpoint(path, z, wide)
    assert np.array_equal(load_checkpoint(path, wide), z)
    assert narrow.n == wide.n and load_checkpoint(path, narrow) is None
    fixed = GaitNLP(bm, opts)
    other = GaitNLP(model_with_stiffness(bm, 3000.0), opts)
    save_checkpoint(path, z[: fixed.n], fixed)
    assert load_checkpoint(path, fixed) is not None and load_checkpoint(path, other) is None
