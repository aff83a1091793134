"""The `biped` command end to end: info, urdf, simulate, and its errors."""

import json

import numpy as np
import pytest

from biped.cli.main import main
from biped.dynamics.model import load_model
from biped.robots.generate import MECHANISMS


def test_info_prints_the_schedule_with_dofs(capsys):
    assert main(["info", "--mechanism", "semi_telescopic"]) == 0
    out = capsys.readouterr().out
    assert "single_support_kneed     n = 4, m = 3" in out
    assert "double_support           n = 2" in out
    assert "4.076000 kg" in out


def test_bad_parameter_file_is_a_one_line_error_naming_the_field(tmp_path, capsys):
    from biped.robots.params import DEFAULT_PARAMS

    text = DEFAULT_PARAMS.read_text().replace("mass = 0.55 ", "# mass removed ")
    bad = tmp_path / "bad.toml"
    bad.write_text(text)
    assert main(["info", "--params", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "thigh.mass" in err and "Traceback" not in err


def test_urdf_command_writes_four_files(tmp_path):
    assert main(["urdf", "--out", str(tmp_path)]) == 0
    assert sorted(p.stem for p in tmp_path.glob("*.urdf")) == sorted(MECHANISMS)


# The mechanisms whose committed demo step completes (see the README at 5a8fcbd, "The demonstration step").
COMPLETE = ["semi_compass", "springy_shin"]


@pytest.mark.parametrize("mech", COMPLETE)
def test_simulate_walks_the_demo_step_and_writes_its_trajectory(mech, tmp_path, capsys):
    out = tmp_path / "run.json"
    assert main(["simulate", "--mechanism", mech, "--demo", "--out", str(out)]) == 0
    rec = json.loads(out.read_text())
    assert rec["schema"] == "biped-sim/1" and rec["mechanism"] == mech
    assert rec["steps_completed"] == 1 and not rec["fell"] and rec["flags"] == []
    kinds = [e["kind"] for e in rec["events"]]
    assert "touch_down" in kinds
    assert rec["segments"][-1]["phase"] == load_model(mech).mechanism.phases[-1].name
    # samples are at most 1 ms apart and time never goes back
    for s in rec["segments"]:
        t = s["t"]
        assert all(b - a <= 1e-3 + 1e-12 and b >= a for a, b in zip(t, t[1:]))
    assert "COT (Eq. 12)" in capsys.readouterr().out


def test_optimize_rejects_an_unknown_stage_and_a_foreign_warm_start(capsys, tmp_path):
    assert main(["optimize", "--mechanism", "kneed", "--stages", "feasible,fastest"]) == 2
    assert "unknown stage 'fastest'" in capsys.readouterr().err
    # a gait file of another mechanism is not a warm start for this one
    assert main(["optimize", "--mechanism", "semi_compass", "--gait", "gaits/kneed.json",
                 "--checkpoint-dir", str(tmp_path)]) == 2
    assert "gait file is for kneed" in capsys.readouterr().err


def test_optimize_rejects_malformed_per_stage_settings(capsys):
    """--stage-substeps and --accept name their item; a stage that is not run is refused."""
    for argv, msg in ((["--stage-substeps", "feasible"], "--stage-substeps: expected NAME=VALUE"),
                      (["--stage-substeps", "feasible=three"], "--stage-substeps: expected NAME=VALUE"),
                      (["--accept", "feasible=1e-8"], "--accept: expected NAME=VALUE"),
                      (["--stages", "min_cot", "--stage-substeps", "feasible=3"], "not among the stages run"),
                      (["--accept", "feasible=0:1e-5"], "must be positive"),
                      (["--tracking-gain", "frictoin_margin=0.2"], "frictoin_margin"),
                      (["--tracking-gain", "friction_margin=tight"], "friction_margin takes a float"),
                      (["--mass-scales", "0.9,heavy"], "--mass-scales: expected comma-separated numbers"),
                      (["--mass-scales", "0.9,0"], "mass scales: each must be a positive number"),
                      (["--mass-scales", "0.9", "--hold-nominal"], "--hold-nominal needs --mass-scales and --gait"),
                      (["--gait", "gaits/kneed.json", "--hold-nominal"], "--hold-nominal needs"),
                      (["--approach-impulse"], "approach_impulse: needs touchdown_approach")):
        assert main(["optimize", "--mechanism", "kneed", *argv]) == 2
        assert msg in capsys.readouterr().err


def test_optimize_writes_the_tracking_gains_into_the_gait_file(tmp_path):
    """--tracking-gain NAME=VALUE lands in the written file's tracking_gains (as the controller's
    type), where biped track reads it, the file marked ``"cone_margins": "relative"`` (its friction
    margins fractions of mu, read as they are); a warm start from the converged step-ready
    semi_compass gait with its own options converges in a few iterations."""
    from biped.control.formats.gait import read_gait, tracking_gains

    out = tmp_path / "g.json"
    assert main(["optimize", "-m", "semi_compass", "--touchdown-steepness", "1", "--straight-clearance", "0.01",
                 "--gait", "gaits/robust/semi_compass_step.json", "--stages", "min_cot",
                 "--tracking-gain", "friction_margin=0.2", "--tracking-gain", "lift_below=5",
                 "--out", str(out), "--checkpoint-dir", str(tmp_path / "ck")]) == 0
    gait = read_gait(out)
    assert tracking_gains(gait) == {"friction_margin": 0.2, "lift_below": 5.0}
    assert gait.extra["cone_margins"] == "relative"
    # the file names the numerical stack it was made with (control/provenance.py)
    assert gait.extra["software"]["numpy"] == np.__version__ and "pin" in gait.extra["software"]


# (event time s, stride and COT rel.) a replay may drift from its file over the step. springy_shin's
# bouncing stance spring, optimized at 6 RK4 substeps (shooting defect 3.2e-4 against the accurate
# integration; the 20 ms re-simulation bar holds: 7e-6 m, 3.1e-4 m/s), drifts 2.5 ms
# and 1.1 % over its 0.45 s open-loop step (the README at 5a8fcbd, "Gait optimization").
REPLAY_DRIFT = {"springy_shin": (3e-3, 1.5e-2, 2e-2)}


# every committed gait file: the optimum of each mechanism, and the robust variants
GAIT_FILES = [(m, f"gaits/{m}.json") for m in MECHANISMS] + [("kneed", "gaits/robust/kneed.json"),
                                                             ("kneed", "gaits/robust/kneed_steep.json"),
                                                             ("kneed", "gaits/robust/kneed_push_ready.json"),
                                                             ("springy_shin", "gaits/robust/springy_shin.json"),
                                                             ("springy_shin", "gaits/robust/springy_shin_step.json"),
                                                             ("semi_compass", "gaits/robust/semi_compass_step.json"),
                                                             ("semi_telescopic", "gaits/robust/semi_telescopic_mass.json"),
                                                             ("semi_telescopic", "gaits/robust/semi_telescopic_step.json")]


@pytest.mark.parametrize("mech, path", GAIT_FILES)
def test_simulate_replays_the_committed_gait_open_loop_through_a_whole_step(mech, path, tmp_path, capsys):
    """`biped simulate -m NAME` replays gaits/NAME.json (`--gait` another file). The gait file's
    trajectory is the dynamics' own: replayed open loop from its first sample through the hybrid
    simulator (events detected, not taken from the file) it completes the step with the file's
    phase durations, stride and COT."""
    from biped.control.formats.gait import read_gait

    out = tmp_path / "replay.json"
    extra = [] if path == f"gaits/{mech}.json" else ["--gait", path]
    assert main(["simulate", "--mechanism", mech, "--out", str(out)] + extra) == 0
    assert f"the first sample of {path}" in capsys.readouterr().out
    rec = json.loads(out.read_text())
    gait = read_gait(path)
    assert rec["steps_completed"] == 1 and not rec["fell"] and rec["flags"] == []
    # the events of the step, in the schedule's order, at the file's phase ends (an instant
    # phase of the file ends where it starts)
    ends = [p.end.kind for p in load_model(mech).mechanism.phases]
    assert [e["kind"] for e in rec["events"] if not e["kind"].startswith("stop_")] == ends
    dt, rel, rel_cot = REPLAY_DRIFT.get(mech, (1e-3, 5e-3, 1e-2))
    assert [e["t"] for e in rec["events"] if not e["kind"].startswith("stop_")] == pytest.approx(
        [p.t[-1] for p in gait.phases], abs=dt)
    # the open-loop unstable gait drifts off its file over the step (the README at 5a8fcbd, "Simulating a step")
    stride = rec["segments"][-1]["q"][-1][0] - rec["segments"][0]["q"][0][0]
    assert stride == pytest.approx(gait.stride, rel=rel)
    cot = sum(rec["work"]) / (4.076 * 9.81 * stride)
    assert cot == pytest.approx(gait.cot, rel=rel_cot)


def test_simulate_takes_either_a_gait_or_the_demo(capsys):
    with pytest.raises(SystemExit):
        main(["simulate", "--mechanism", "kneed", "--gait", "gaits/kneed.json", "--demo"])
    assert "not allowed with argument" in capsys.readouterr().err


def test_simulate_replays_a_gait_of_another_stiffness_on_the_files_springs(tmp_path, capsys):
    """A co-optimized gait records its spring stiffness; `biped simulate --gait` replays it on the
    robot with the file's k (here the committed gait with k moved by 1e-6 N/m, which replays as
    the original does, event for event), and refuses springs that differ in anything else,
    naming the field."""
    raw = json.loads(open("gaits/semi_telescopic.json").read())
    for s in raw["springs"]:
        s["stiffness"] += 1e-6
    moved = tmp_path / "k.json"
    moved.write_text(json.dumps(raw))
    rc0 = main(["simulate", "-m", "semi_telescopic", "--out", str(tmp_path / "r0.json")])
    assert "the file's springs" not in capsys.readouterr().out
    assert main(["simulate", "-m", "semi_telescopic", "--gait", str(moved), "--out", str(tmp_path / "r.json")]) == rc0
    assert "the file's springs: k = 2000.000001 N/m" in capsys.readouterr().out
    r0, r1 = (json.loads((tmp_path / f).read_text()) for f in ("r0.json", "r.json"))
    assert [e["kind"] for e in r1["events"]] == [e["kind"] for e in r0["events"]]
    assert [f["name"] for f in r1["flags"]] == [f["name"] for f in r0["flags"]]
    t0, t1 = (r["segments"][-1]["t"][-1] for r in (r0, r1))
    assert t0 > 0.1 and t1 == pytest.approx(t0, abs=1e-6)
    raw["springs"][0]["damping"] += 1.0
    moved.write_text(json.dumps(raw))
    assert main(["simulate", "-m", "semi_telescopic", "--gait", str(moved), "--out", str(tmp_path / "r.json")]) == 2
    assert "springs[0].damping" in capsys.readouterr().err


def test_a_solver_failure_is_exit_3_with_the_resume_hint(monkeypatch, tmp_path, capsys):
    """IPOPT not converging is exit 3, one line (and where the last iterate is, for a resume);
    a failed refinement names itself."""
    from biped.control.optimize import pipeline

    def fail(exc):
        def optimize_to_gait(*args, **kwargs):
            raise exc
        return optimize_to_gait

    argv = ["optimize", "-m", "semi_compass", "--checkpoint-dir", str(tmp_path), "--out", str(tmp_path / "g.json")]
    monkeypatch.setattr(pipeline, "optimize_to_gait", fail(pipeline.OptimizationFailed("min_cot: no convergence", None)))
    assert main(argv) == 3
    err = capsys.readouterr().err.splitlines()
    assert err == ["biped: optimization failed: min_cot: no convergence",
                   f"  the last iterate is in {tmp_path}; run the same command again to resume"]
    monkeypatch.setattr(pipeline, "optimize_to_gait", fail(pipeline.RefinementFailed("refine16: no convergence", None)))
    assert main(argv) == 3
    assert capsys.readouterr().err.splitlines() == ["biped: refinement failed: refine16: no convergence"]
    assert not (tmp_path / "g.json").exists()


def test_a_missing_input_file_is_a_one_line_error(tmp_path, capsys):
    for argv in (["simulate", "-m", "kneed", "--gait", str(tmp_path / "nope.json")],
                 ["track", "-m", "kneed", "--gait", str(tmp_path / "nope.json")],
                 ["optimize", "-m", "kneed", "--gait", str(tmp_path / "nope.json"),
                  "--checkpoint-dir", str(tmp_path)]):
        assert main(argv + ["--out", str(tmp_path / "x.json")]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "nope.json: no such gait file" in err, argv
