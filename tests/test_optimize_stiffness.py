"""``biped optimize --optimize-stiffness``: its input checks, and checkpoints that know their stiffness."""

import dataclasses

import numpy as np
import pytest

from biped.cli.main import main
from biped.control.formats.gait import model_with_stiffness
from biped.control.optimize.nlp import GaitNLP, TranscriptionOptions
from biped.control.optimize.solve import load_checkpoint, save_checkpoint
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


@pytest.mark.slow
def test_co_optimizing_the_stiffness_from_the_committed_gait_converges_and_exports_it(tmp_path):
    """The staged solve with the stiffness free (semi_telescopic, ~3 min): it converges, k stays
    within its bounds, and the exported file records k and is the dynamics of that k."""
    from biped.control.formats.gait import read_gait
    from biped.control.formats.gait_check import resimulation_error
    from biped.control.optimize.export import export_gait
    from biped.control.optimize.initial_guess import guess_from_gait
    from biped.control.optimize.solve import DEFAULT_STAGES, optimize_gait

    bm = load_model("semi_telescopic")
    opts = TranscriptionOptions(segments=10, stiffness_bounds=(500.0, 8000.0))
    first = GaitNLP(bm, dataclasses.replace(opts, cot_weight=0.0, torque_weight=1e-2, substeps=3))
    z0 = first.with_slacks(guess_from_gait(first, read_gait("gaits/semi_telescopic.json")))
    nlp, z, res = optimize_gait(bm, opts, stages=DEFAULT_STAGES, z0=z0, checkpoint_dir=tmp_path, progress=None)
    k = nlp.stiffness(z)
    assert res[-1].success and res[-1].violation < 1e-8
    assert 500.0 <= k <= 8000.0
    g, _ = export_gait(nlp, z, "robots/urdf/semi_telescopic.urdf")
    assert [s["stiffness"] for s in g.springs] == [k, k]
    err = resimulation_error(bm, g, every=100)  # run on the file's k, not the model's 2000 N/m
    assert err.position < 1e-4 and err.velocity < 1e-3


def test_a_checkpoint_of_another_robot_is_never_resumed(tmp_path):
    """Issue 26, case 1: the checkpoint key is the content of the loaded parameters and schedule,
    not a file name: the same NLP size for a robot with friction 0.3, or one link heavier, does
    not resume (nor return as finished) the other robot's stage."""
    from biped.control.optimize.solve import OptimizationResult, problem_key
    from biped.robots.variants import variant

    bm = load_model("semi_compass")
    opts = TranscriptionOptions(segments=2, substeps=1)
    nlp = GaitNLP(bm, opts)
    z = np.linspace(0.0, 1.0, nlp.n)
    path = tmp_path / "ck.npz"
    done = OptimizationResult(z=z, status=0, message="solved", iterations=3, wall_time=0.1, cot=0.05, violation=0.0)
    save_checkpoint(path, z, nlp, done)
    assert np.array_equal(load_checkpoint(path, nlp), z)
    slippery = GaitNLP(load_model("semi_compass", variant(bm.params, friction=0.3)), opts)
    heavy = GaitNLP(load_model("semi_compass", variant(bm.params, mass_scale=1.01)), opts)
    for other in (slippery, heavy):
        assert other.n == nlp.n and problem_key(other) != problem_key(nlp)
        assert load_checkpoint(path, other) is None
    # a file written by another parameter FILE with the same numbers is the same problem
    import dataclasses as dc

    same = GaitNLP(load_model("semi_compass", dc.replace(bm.params, source="elsewhere.toml")), opts)
    assert problem_key(same) == problem_key(nlp) and load_checkpoint(path, same) is not None
