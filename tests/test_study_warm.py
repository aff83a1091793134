"""A study point started from a converged gait continues it (min_cot at the seed's substeps)."""

from __future__ import annotations

import json

import pytest

from biped.experiments.study import solve_point
from biped.experiments.study_setup import seed_options, warm_stages
from biped.robots.params import load_params
from biped.robots.paths import committed_gait


def test_warm_stages_is_min_cot_at_the_seeds_substeps():
    seed = json.loads(committed_gait("springy_shin").read_text())
    assert warm_stages(seed) == {"stages": ["min_cot"], "stage_substeps": {"min_cot": seed["substeps"]}}
    for bad in (None, 0, "6", True):
        with pytest.raises(ValueError, match="substeps"):
            warm_stages({**seed, "substeps": bad})


def test_solve_point_uses_warm_stages_only_from_a_warm_start(monkeypatch):
    import biped.control.optimize.solve as solve

    seen = []

    def fake(bm, opts, stages, **kw):
        seen.append([(st.name, st.substeps) for st in stages])
        raise RuntimeError("stop here")

    monkeypatch.setattr(solve, "optimize_gait", fake)
    seed = json.loads(committed_gait("semi_compass").read_text())
    options = {"segments": seed["segments"], "stages": ["feasible", "min_cot"],
               "warm_stages": {"stages": ["min_cot"], "stage_substeps": {"min_cot": 5}},
               "transcription": seed_options(seed)}
    params = load_params(None).as_dict()
    cold = solve_point("semi_compass", params, 0.6, None, options)
    warm = solve_point("semi_compass", params, 0.6, seed, options)
    assert cold["status"] == warm["status"] == "failed" and "stop here" in warm["reason"]
    assert seen == [[("feasible", 3), ("min_cot", 3)], [("min_cot", 5)]]


@pytest.mark.slow
def test_the_seeds_own_point_returns_the_seed():
    seed = json.loads(committed_gait("springy_shin").read_text())
    params = load_params(None).as_dict()
    params["springy_shin"]["stiffness"] = seed["springs"][0]["stiffness"]
    options = {"segments": seed["segments"], "stages": ["feasible", "min_cot", "refine"],
               "warm_stages": warm_stages(seed), "transcription": seed_options(seed)}
    res = solve_point("springy_shin", params, seed["velocity"], seed, options)
    assert res["status"] == "converged"
    assert res["cot"] == pytest.approx(seed["cot"], rel=1e-6)
    assert res["iterations"] <= 30
