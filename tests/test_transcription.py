"""The gait NLP's pieces: layout, objective gradient and sparse Jacobian against finite differences."""

import dataclasses

import numpy as np
import pytest

from biped.control.initial_guess import kinematic_guess
from biped.control.optimize import set_works
from biped.control.transcription import GaitNLP, TranscriptionOptions
from biped.dynamics.model import load_model

OPTS = TranscriptionOptions(segments=4, substeps=2, torque_weight=1e-2)


@pytest.fixture(scope="module", params=["kneed", "semi_compass"])
def problem(request):
    bm = load_model(request.param)
    nlp = GaitNLP(bm, OPTS)
    rng = np.random.default_rng(0)
    z = kinematic_guess(nlp)
    for p in range(len(nlp.phases)):
        z[nlp.U_idx[p]] = rng.uniform(-2, 2, z[nlp.U_idx[p]].shape)
    return nlp, set_works(nlp, z)


def test_layout_and_sparsity(problem):
    nlp, z = problem
    rows, cols = nlp.jacobianstructure()
    assert len(set(zip(rows.tolist(), cols.tolist()))) == len(rows), "duplicate Jacobian entries"
    assert rows.max() < nlp.m and cols.max() < nlp.n
    assert len(nlp.row_names) == nlp.m
    assert np.all(nlp.lower <= nlp.upper)
    # the torque variables are bounded by the motor limit, the works are non-negative
    for p in range(len(nlp.phases)):
        assert np.all(nlp.upper[nlp.U_idx[p]] == nlp.bm.torque_limit)
        assert np.all(nlp.lower[nlp.W_idx[p]] == 0.0)


def test_segment_works_satisfy_their_rows(problem):
    nlp, z = problem
    c = nlp.constraints(z)
    work_rows = [i for i, n in enumerate(nlp.row_names) if n.startswith("work[")]
    assert np.max(np.abs(c[work_rows])) < 1e-12
    # the smoothed work is at least the exact trapezoid-free lower bound 0 and finite
    assert nlp.work(z) > 0.0


def test_objective_gradient_matches_finite_differences(problem):
    nlp, z = problem
    nlp2 = GaitNLP(nlp.bm, dataclasses.replace(OPTS, cot_weight=1.0, torque_weight=1e-2))
    g = nlp2.gradient(z)
    rng = np.random.default_rng(1)
    for k in rng.choice(nlp2.n, 25, replace=False):
        e = 1e-6 * max(1.0, abs(z[k]))
        zp, zm = z.copy(), z.copy()
        zp[k] += e
        zm[k] -= e
        fd = (nlp2.objective(zp) - nlp2.objective(zm)) / (2 * e)
        assert g[k] == pytest.approx(fd, rel=1e-5, abs=1e-8)


def test_sparse_jacobian_matches_central_differences(problem):
    nlp, z = problem
    rows, cols = nlp.jacobianstructure()
    vals = nlp.jacobian(z)
    J = np.zeros((nlp.m, nlp.n))
    np.add.at(J, (rows, cols), vals)
    rng = np.random.default_rng(2)
    for k in rng.choice(nlp.n, 20, replace=False):
        e = 1e-6 * max(1.0, abs(z[k]))
        zp, zm = z.copy(), z.copy()
        zp[k] += e
        zm[k] -= e
        fd = (nlp.constraints(zp) - nlp.constraints(zm)) / (2 * e)
        scale = max(1.0, float(np.max(np.abs(fd))))
        assert np.max(np.abs(J[:, k] - fd)) < 1e-4 * scale, nlp.row_names[int(np.argmax(np.abs(J[:, k] - fd)))]
        # no dependence outside the declared sparsity
        undeclared = np.setdiff1d(np.flatnonzero(np.abs(fd) > 1e-9), rows[cols == k])
        assert undeclared.size == 0, [nlp.row_names[i] for i in undeclared]


def test_springy_return_phase_is_refused_with_a_reason():
    with pytest.raises(NotImplementedError, match="swing-shin return"):
        GaitNLP(load_model("springy_shin"), OPTS)


@pytest.mark.slow
def test_feasibility_stage_finds_an_exactly_periodic_gait():
    """A short solve: the regularized stage converges and its exported gait is periodic."""
    from biped.control.export import export_gait
    from biped.control.optimize import DEFAULT_STAGES, optimize_gait

    bm = load_model("kneed")
    nlp, z, res = optimize_gait(bm, TranscriptionOptions(segments=10), stages=DEFAULT_STAGES[:1], progress=None)
    assert res[0].success and res[0].violation < 1e-8
    g, defect = export_gait(nlp, z, "robots/urdf/kneed.urdf")
    assert g.error < 1e-6
    assert g.velocity == pytest.approx(0.6, rel=1e-6)


def test_an_unconverged_solve_fails_clearly_and_its_checkpoint_resumes(tmp_path):
    from biped.control.optimize import OptimizationFailed, load_checkpoint, optimize

    bm = load_model("semi_compass")
    nlp = GaitNLP(bm, TranscriptionOptions(segments=3, substeps=1, torque_weight=1e-2, cot_weight=0.0))
    z0 = set_works(nlp, kinematic_guess(nlp))
    ck = tmp_path / "ck.npz"
    with pytest.raises(OptimizationFailed, match="did not converge") as info:
        optimize(nlp, z0, max_iter=3, checkpoint=ck, progress=None)
    saved = load_checkpoint(ck, nlp)
    assert saved is not None and np.array_equal(saved, info.value.result.z)
    lines = []
    with pytest.raises(OptimizationFailed):
        optimize(nlp, z0, max_iter=1, checkpoint=ck, progress=lines.append)
    assert any("resuming from checkpoint" in s for s in lines)
    # a checkpoint of another problem size is ignored, not loaded
    other = GaitNLP(bm, TranscriptionOptions(segments=4, substeps=1))
    assert load_checkpoint(ck, other) is None
