"""The paper's method (baseline): parametrization, FOH torques, objective, checkpoints, CLI errors."""

import json
from functools import lru_cache

import numpy as np
import pytest

from biped.control.formats.gait import read_gait
from biped.control.optimize import baseline as pm
from biped.dynamics.model import load_model
from biped.dynamics.replay import SimOptions, simulate
from biped.robots.generate import MECHANISMS


@lru_cache(maxsize=None)
def model(name):
    return load_model(name)


def random_x(bm, layout, seed=0):
    lo, hi = pm.bounds(bm, layout)
    rng = np.random.default_rng(seed)
    return lo + (hi - lo) * rng.random(layout.size)


# ---------------------------------------------------------------- parametrization (Eq. 19)
@pytest.mark.parametrize("mech", MECHANISMS)
def test_parametrization_round_trips(mech):
    bm = model(mech)
    lay = pm.layout_for(bm)
    x = random_x(bm, lay)
    joints, rates, torques = lay.unpack(x)
    assert np.array_equal(lay.pack(joints, rates, torques), x)
    assert len(lay.names()) == lay.size
    # 4 knots per motor per phase, after 2 state entries per free leg joint of the first phase
    assert lay.size == 2 * len(lay.state_joints) + 4 * sum(len(p.motors) for p in bm.mechanism.phases)
    assert not any(j.startswith("base_") or j in bm.mechanism.phases[0].locked for j in lay.state_joints)


def test_kneed_decision_vector_is_eq19():
    lay = pm.layout_for(model("kneed"))
    # 4 angles + 4 rates, then 4 motors x 4 points in each of the two phases
    assert lay.state_joints == ("hip_left", "knee_left", "hip_right", "knee_right")
    assert lay.size == 8 + 16 + 16


def test_bad_decision_vectors_are_clear_errors():
    lay = pm.layout_for(model("kneed"))
    with pytest.raises(pm.BaselineError, match="40 entries"):
        lay.unpack(np.zeros(39))
    with pytest.raises(pm.BaselineError, match="not finite"):
        lay.unpack(np.full(40, np.nan))
    with pytest.raises(pm.BaselineError, match="shape"):
        lay.pack({}, {}, [np.zeros((4, 3)), np.zeros((4, 4))])
    with pytest.raises(pm.BaselineError, match="method"):
        pm.BaselineOptions(method="fminsearch")


def test_initial_state_puts_the_stance_toe_still_at_the_origin():
    bm = model("semi_compass")
    lay = pm.layout_for(bm)
    q, v = pm.initial_state(bm, lay, random_x(bm, lay, 3))
    data = bm.create_data()
    assert np.allclose(bm.toe_position(data, q, "toe_left"), 0.0, atol=1e-12)
    assert q[bm.idx("knee_left")] == 0.0 and v[bm.idx("knee_left")] == 0.0  # locked in the first phase


# ---------------------------------------------------------------- first-order hold
def test_foh_is_the_knots_at_the_knots_and_linear_between():
    tk = np.array([0.0, 0.1, 0.2, 0.3])
    u = np.array([[1.0, -2.0, 4.0, 0.5], [0.0, 1.0, 1.0, -3.0]])
    for j in range(4):
        assert np.allclose(pm.foh(tk, u, tk[j]), u[:, j])
    for j in range(3):
        for a in (0.25, 0.5, 0.9):
            t = (1 - a) * tk[j] + a * tk[j + 1]
            assert np.allclose(pm.foh(tk, u, t), (1 - a) * u[:, j] + a * u[:, j + 1])
    assert np.allclose(pm.foh(tk, u, 0.5), u[:, -1])  # held after the last knot


def test_knot_times_span_the_phase_and_an_empty_phase_gets_the_minimum_span():
    assert np.allclose(pm.knot_times(0.3, 4, 5e-3), [0.0, 0.1, 0.2, 0.3])
    assert np.allclose(pm.knot_times(0.0, 4, 5e-3), np.linspace(0, 5e-3, 4))


def test_foh_torque_runs_on_each_phase_clock_and_only_on_its_motors():
    bm = model("semi_telescopic")
    lay = pm.layout_for(bm)
    x = random_x(bm, lay, 1)
    spans = [0.0, 0.12, 0.09]  # a zero span gets its knots over the 5 ms minimum
    ctl = pm.FohTorque(bm, lay, x, spans)
    _, _, torques = lay.unpack(x)
    for k, ph in enumerate(bm.mechanism.phases):
        t0 = 1.0 + k  # the clock of a phase starts at its first call
        tk = pm.knot_times(spans[k], 4, 5e-3)
        cols = [bm.idx(m) for m in ph.motors]
        others = [i for i in range(bm.nv) if i not in cols]
        for j in range(4):  # the first call (j = 0, at t0) starts the phase's clock
            tau = ctl(t0 + tk[j], None, None, ph, 0)
            assert np.allclose(tau[cols], torques[k][:, j])
            assert np.all(tau[others] == 0.0)
        # the next step's phase has its own clock
        assert np.allclose(ctl(50.0, None, None, ph, 1)[cols], torques[k][:, 0])


def test_simulator_applies_the_foh_linearly_between_knots():
    bm = model("kneed")
    lay = pm.layout_for(bm)
    x, spans = pm.gait_guess(bm, lay, read_gait("gaits/kneed.json"), pm.BaselineOptions())
    q0, v0 = pm.initial_state(bm, lay, x)
    opts = SimOptions(rtol=1e-7, atol=1e-7)
    res = simulate(bm, q0, v0, pm.FohTorque(bm, lay, x, spans), options=opts)
    seg = res.segments[0]
    assert seg.phase == "single_support"
    _, _, torques = lay.unpack(x)
    tk = pm.knot_times(spans[0], 4, 5e-3)
    cols = [bm.idx(m) for m in bm.mechanism.phases[0].motors]
    for i, t in enumerate(seg.t - seg.t[0]):
        j = min(int(np.searchsorted(tk, t, side="right")) - 1, 2)
        a = (t - tk[j]) / (tk[j + 1] - tk[j])
        if a <= 1.0:
            assert np.allclose(seg.tau[i, cols], (1 - a) * torques[0][:, j] + a * torques[0][:, j + 1], atol=1e-12)
    assert np.all(seg.tau[:, [bm.idx("base_x"), bm.idx("base_z")]] == 0.0)


# ---------------------------------------------------------------- objective
def test_objective_has_zero_error_on_an_exactly_periodic_state():
    """The kneed gait's first sample, carried to the step's end by relabelling and the stride shift."""
    bm = model("kneed")
    g = read_gait("gaits/kneed.json")
    q0, v0 = g.phases[0].q[0], g.phases[0].v[0]
    stride, period, work = 0.124, 0.2, 0.3  # m, s, J: any forward step
    # kneed ends with a take-off (no impulse): the end state before the map is the start relabelled
    q_end, v_end = bm.swap_state(q0, v0, shift_x=-stride)
    opts = pm.BaselineOptions()
    ev = pm.score(bm, q0, v0, q_end, v_end, work, period, opts)
    assert ev.completed and ev.error <= 1e-12
    cot = work / (bm.total_mass * bm.gravity * stride)
    assert ev.cot == pytest.approx(cot)
    assert ev.objective == pytest.approx(cot + opts.speed_weight * (stride / period - 0.6) ** 2)
    # a perturbation of one joint rate shows up as exactly its size in the 2-norm error
    v_bad = v_end.copy()
    v_bad[bm.idx("hip_right")] += 0.01  # becomes hip_left after the relabelling
    assert pm.score(bm, q0, v0, q_end, v_bad, work, period, opts).error == pytest.approx(0.01)


def test_a_step_that_goes_nowhere_or_fails_scores_worse_than_any_completed_one():
    bm = model("kneed")
    lay = pm.layout_for(bm)
    opts = pm.BaselineOptions()
    q0, v0 = model("kneed").swap_state(*pm.initial_state(bm, lay, random_x(bm, lay)))
    ev = pm.score(bm, q0, v0, q0, v0, 1.0, 0.2, opts)
    assert not ev.completed and ev.objective >= opts.fail_penalty
    bad = pm.evaluate(bm, lay, random_x(bm, lay, 5), [0.2, 0.05], opts)
    assert not bad.completed and opts.fail_penalty <= bad.objective <= 2 * opts.fail_penalty and bad.failure


# ---------------------------------------------------------------- checkpoints and resume
def test_checkpoint_resume_restores_completed_runs(tmp_path, monkeypatch):
    bm = model("semi_compass")
    lay = pm.layout_for(bm)
    opts = pm.BaselineOptions(runs=1, evals_per_run=3)
    guess = (random_x(bm, lay, 2), [0.2, 0.2])
    first = pm.run_baseline(bm, opts, checkpoint_dir=tmp_path, progress=None, guess=guess)
    assert [r.run for r in first.records] == [0, 1] and first.records[1].evaluations <= 3

    def no_optimizing(*a, **k):
        raise AssertionError("a completed run was optimized again")

    monkeypatch.setattr(pm, "optimize_run", no_optimizing)
    again = pm.run_baseline(bm, opts, checkpoint_dir=tmp_path, progress=None, guess=guess)
    from biped.control.formats.jsonio import strict

    assert strict([r.figures() for r in again.records]) == strict([r.figures() for r in first.records])
    assert again.records[1].x == first.records[1].x
    # a checkpoint of another problem (other weights) is not restored
    assert pm.load_run(tmp_path, bm, lay, pm.BaselineOptions(speed_weight=1.0), 1) is None


# ---------------------------------------------------------------- command line
def test_bad_mechanism_is_a_clear_error(capsys):
    from biped.cli.main import main

    with pytest.raises(SystemExit) as exc:
        main(["baseline", "--mechanism", "hexapod"])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "invalid choice: 'hexapod'" in err and "Traceback" not in err
    with pytest.raises(ValueError, match="unknown mechanism"):
        load_model("hexapod")


def test_progress_figure_draws_the_figures_of_completed_runs_and_marks_failed_ones():
    """Fig. 9: the objective of every run, and error, COT and speed of the runs that completed a step
    (a failed run is drawn as a failure mark, never as a zero)."""
    from biped.viz.progress_figure import draw_progress

    recs = [{"run": 0, "completed": False, "error": None, "cot": None, "speed": None, "objective": 2000.0},
            {"run": 1, "completed": True, "error": 0.5, "cot": 1.2, "speed": 0.55, "objective": 2.0},
            {"run": 2, "completed": True, "error": 0.05, "cot": 1.0, "speed": 0.6, "objective": 1.1}]
    fig = draw_progress(recs)
    assert len(fig.axes) == 4
    cot_panel = next(a for a in fig.axes if a.get_ylabel().startswith("COT"))
    assert np.allclose(cot_panel.lines[0].get_ydata(), [1.2, 1.0])  # the completed runs only
    assert all(0.0 not in list(line.get_ydata()) for a in fig.axes[1:] for line in a.lines
               if line.get_label().startswith("completed") or line.get_label() == "_child0")
    with pytest.raises(ValueError):
        draw_progress([])
    with pytest.raises(ValueError, match="record 0"):
        draw_progress([{"error": 1.0}])


@pytest.mark.slow
def test_short_baseline_from_the_kneed_gait_writes_its_progression(tmp_path):
    from biped.cli.main import main

    code = main(["baseline", "-m", "kneed", "--seed", "gaits/kneed.json", "--runs", "2", "--evals", "150",
                 "--out", str(tmp_path), "--checkpoint-dir", str(tmp_path / "ck")])
    doc = json.loads((tmp_path / "kneed_progress.json").read_text())
    assert [r["run"] for r in doc["runs"]] == [0, 1, 2]
    J = [r["objective"] for r in doc["runs"]]
    assert all(b <= a + 1e-12 for a, b in zip(J, J[1:]))  # each run starts from the previous optimum
    assert (tmp_path / "kneed_fig9.png").stat().st_size > 0
    assert (code == 0) == (tmp_path / "kneed_baseline.json").is_file()
