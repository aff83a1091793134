"""Closed-loop walking (control/tracking.py, `biped track`): a few tracked steps of the kneed gait,
fault injection in the loop, the run record and the command's errors."""

from __future__ import annotations

import json
from functools import cache
from pathlib import Path

import pytest

from biped.cli.main import main
from biped.control.formats.gait import read_gait
from biped.control.track.loop import TrackOptions, run_tracking
from biped.control.track.wbc import WBCGains

# a fixed kneed gait (the first one the optimizer wrote), so these tests do not move when
# gaits/kneed.json is regenerated
GAIT = Path(__file__).resolve().parents[1] / "gaits" / "kneed.json"  # the committed optimal gait
SUMMARY_KEYS = {"steps_completed", "fell", "tick_us_p50", "tick_us_p99", "qp_solve_us_p50", "qp_failures",
                "max_friction_ratio", "cot", "deadline_misses"}


@cache
def nominal_run():
    return run_tracking(read_gait(GAIT), TrackOptions(steps=3))


def test_tracked_kneed_gait_walks_several_steps():
    rec = nominal_run()
    s = rec["summary"]
    assert s["steps_completed"] == 3 and not s["fell"] and s["failure"] is None
    assert s["qp_failures"] == 0
    assert s["max_friction_ratio"] <= s["friction"]
    gait = read_gait(GAIT)
    assert s["speed"] == pytest.approx(gait.velocity, rel=0.1)
    assert s["cot"] > 0
    kinds = [e["kind"] for e in rec["events"]]
    assert kinds.count("touch_down") == 3


def test_run_record_has_the_summary_and_per_tick_series():
    rec = nominal_run()
    assert rec["schema"] == "biped-track/1"
    assert SUMMARY_KEYS <= set(rec["summary"])
    ticks = rec["ticks"]
    n = rec["summary"]["ticks"]
    assert n > 0 and all(len(v) == n for v in ticks.values())
    assert all(len(f) == 2 for f in ticks["forces"][0])
    json.dumps(rec)  # JSON-ready


def test_fault_injection_in_the_loop_is_reported_not_raised():
    """Every QP asks for an impossible 10 kN normal force: the fallback runs each tick, the run ends
    (whatever the robot does) and the record counts the failures."""
    rec = run_tracking(read_gait(GAIT), TrackOptions(steps=1, max_time=0.03, gains=WBCGains(f_min=1e4)))
    s = rec["summary"]
    assert s["qp_failures"] == s["ticks"] > 0
    assert sum(s["qp_failure_reasons"].values()) == s["qp_failures"]


def test_track_command_writes_the_record(tmp_path, capsys):
    out = tmp_path / "run.json"
    assert main(["track", "-m", "kneed", "--gait", str(GAIT), "--steps", "1", "--out", str(out)]) == 0
    rec = json.loads(out.read_text())
    assert rec["summary"]["steps_completed"] == 1
    assert "tick (state in -> torque out)" in capsys.readouterr().out


def test_track_command_bad_input_is_a_one_line_error(tmp_path, capsys):
    assert main(["track", "-m", "kneed", "--gait", str(GAIT), "--mass-scale", "-1", "--out", str(tmp_path / "x.json")]) == 2
    err = capsys.readouterr().err
    assert "mass_scale" in err and "Traceback" not in err
    assert main(["track", "-m", "semi_compass", "--gait", str(GAIT), "--out", str(tmp_path / "x.json")]) == 2
    assert "kneed gait" in capsys.readouterr().err


def _walks(path: Path, steps: int) -> dict:
    s = run_tracking(read_gait(path), TrackOptions(steps=steps))["summary"]
    assert s["steps_completed"] == steps and not s["fell"], s["failure"]
    assert s["max_friction_ratio"] <= s["friction"]
    return s


def test_tracked_springy_gaits_take_off_at_the_rear_stop_strike():
    """The committed springy gaits in closed loop: each step's double support ends at the rear
    spring's stop strike, which releases the rear toe; semi_telescopic's new swing knee, straight
    and still on its stop after the strike, rests there until the controller's torque would pull
    the stop (a stop release), then flexes, instead of "locking" at the phase's first instant."""
    root = Path(__file__).resolve().parents[1] / "gaits"
    for mech in ("springy_shin", "semi_telescopic"):
        rec = run_tracking(read_gait(root / f"{mech}.json"), TrackOptions(steps=2))
        s = rec["summary"]
        assert s["steps_completed"] == 2 and not s["fell"], (mech, s["failure"])
        ev = [(e["kind"], e["target"], e["t"]) for e in rec["events"]]
        strikes = [e for e in ev if e[0] == "joint_stop"]
        assert len(strikes) == 2 and {e[1] for e in strikes} == {"shin_left", "shin_right"}
        assert not any(e[0] == "take_off" for e in ev)
        if mech == "semi_telescopic":
            for _, shin, t in strikes[:-1]:  # (the walk ends at its last strike)
                knee = "knee_" + shin.split("_", 1)[1]  # the rear leg's knee: the next swing knee
                rel = [e for e in ev if e[0] == "stop_release" and e[1] == knee]
                assert rel and 0 <= rel[0][2] - t <= 2e-3
                lock = next(e for e in ev if e[0] == "knee_lock" and e[1] == knee and e[2] > t)
                assert lock[2] - t > 0.1  # it swings bent before it locks


@pytest.mark.slow
def test_the_seed_kneed_gait_walks_twenty_tracked_steps():
    """gaits/seeds/kneed.json (the current NLP's kneed optimum) slipped at its first take-off before
    the controller lifted its toes itself."""
    s = _walks(Path(__file__).resolve().parents[1] / "gaits" / "seeds" / "kneed.json", 20)
    assert s["power_ratio"] < 1.2


def test_track_command_takes_controller_gains(tmp_path, capsys):
    out = tmp_path / "run.json"
    assert main(["track", "-m", "kneed", "--gait", str(GAIT), "--steps", "1", "--gain", "kp=900", "--gain", "kd=60",
                 "--out", str(out)]) == 0
    assert json.loads(out.read_text())["options"]["gains"]["kp"] == 900.0
    assert main(["track", "-m", "kneed", "--gait", str(GAIT), "--gain", "no_such_gain=1", "--out", str(out)]) == 2
    assert "no_such_gain" in capsys.readouterr().err


def test_a_walk_started_in_double_support_counts_whole_steps_only(tmp_path, capsys):
    """--start-phase double_support: the plant and the controller start at that phase's first
    sample (both toes held), the partial first step is walked but not counted, and an unknown
    phase is a one-line error naming the schedule's phases."""
    gait = read_gait(GAIT)
    rec = run_tracking(gait, TrackOptions(steps=1, start_phase="double_support"))
    s = rec["summary"]
    assert s["steps_completed"] == 1 and not s["fell"], s["failure"]
    ds = gait.phases[1]
    assert rec["ticks"]["t"][0] == pytest.approx(ds.t[0])
    assert rec["phase_switches"][0]["left"] == "double_support"
    # the partial step (the rest of the double support) and one whole step
    assert s["duration"] == pytest.approx(ds.t[-1] - ds.t[0] + gait.period, abs=0.02)
    assert main(["track", "-m", "kneed", "--gait", str(GAIT), "--start-phase", "flight",
                 "--out", str(tmp_path / "x.json")]) == 2
    err = capsys.readouterr().err
    assert "single_support, double_support" in err and "Traceback" not in err


@pytest.mark.parametrize("scale", [0.9, 1.1])
def test_the_robust_kneed_gait_walks_on_a_plant_with_10_percent_mass_error(scale):
    """gaits/robust/kneed.json (its touch-down and forces inside 0.8 mu) on a plant whose links
    are 10 % lighter or heavier than the controller's model, started in double support (a state
    consistent for any mass): 3 whole steps. The lighter plant needs the 6 N lift threshold
    (WBCGains.lift_below; at 2 N its unloading toe slid in the first double support)."""
    from biped.control.track.loop import Disturbances

    gait = read_gait(Path(__file__).resolve().parents[1] / "gaits" / "robust" / "kneed.json")
    s = run_tracking(gait, TrackOptions(steps=3, start_phase="double_support"), Disturbances(mass_scale=scale))["summary"]
    assert s["steps_completed"] == 3 and not s["fell"], s["failure"]
    assert s["max_friction_ratio"] <= s["friction"]


def test_the_robust_springy_shin_gait_walks_on_a_10_percent_lighter_plant():
    """gaits/robust/springy_shin.json keeps a grounded spring 1 cm from its stop (--spring-margin
    0.01): on a 10 % lighter plant its stance spring no longer extends to the stop, which the
    committed min-COT gait's does in its first step: the strike lifts the toe (a hop), which is
    still in the air when the swing toe touches down. That touch-down jerks the airborne rear
    shin off its stop (1.8e-4 m/s) and its acceleration brings it back: it strikes ~70 us later,
    pushing into the stop (before, it was struck at once, moving out of it, ``impact:joint_stop``),
    and the walk goes on into the next step. There the swing shin's stop would have to pull: it lets
    go (``lock_release``, the shin's declared lock is a stop) and strikes again, and the light
    plant's touch-down fails (before the plant held the locks both ways, it slipped there)."""
    from biped.control.track.loop import Disturbances

    root = Path(__file__).resolve().parents[1] / "gaits"
    light = Disturbances(mass_scale=0.9)
    s = run_tracking(read_gait(root / "robust" / "springy_shin.json"), TrackOptions(steps=2), light)["summary"]
    assert s["steps_completed"] == 2 and not s["fell"], s["failure"]
    run = run_tracking(read_gait(root / "springy_shin.json"), TrackOptions(steps=2), light)
    s, ev = run["summary"], run["events"]
    assert s["fell"] and s["hops"] >= 1 and s["steps_completed"] == 1 and s["failure"]["name"] == "impact:touch_down"
    released = [k for k, e in enumerate(ev) if e["kind"] == "lock_release"]
    assert released and ev[released[0]]["step"] == 1 and ev[released[0]]["target"].startswith("shin_")
    assert any(e["kind"] == "stop_strike" and e["target"] == ev[released[0]]["target"] for e in ev[released[0]:])
    hop = next(k for k, e in enumerate(ev) if e["kind"] == "hop")
    td, stop = ev[hop + 1], ev[hop + 2]
    assert td["kind"] == "touch_down" and stop["kind"] == "joint_stop" and 1e-5 < stop["t"] - td["t"] < 1e-3
    lock = dict(zip(stop["rows"], stop["impulse"]))[stop["target"]]
    assert lock >= 0.0  # it strikes pushing into its stop


def test_the_step_robust_kneed_gait_walks_up_a_1_cm_step():
    """gaits/robust/kneed_steep.json touches down steeply (--touchdown-steepness 1), so landing
    1 cm early on a raised ground is an admissible impact; the controller takes the ground to be
    at the stance toe's height, so once both feet are up it predicts the next touch-down there
    (with z = 0 assumed it held a single-support torque into that touch-down, and the double
    support slipped at once, at 2.815 s). 5 steps: the step at x = 1 m is met at the 3rd."""
    from biped.control.track.loop import Disturbances

    gait = read_gait(Path(__file__).resolve().parents[1] / "gaits" / "robust" / "kneed_steep.json")
    s = run_tracking(gait, TrackOptions(steps=5), Disturbances(ground_step_x=1.0, ground_step_height=0.01))["summary"]
    assert s["steps_completed"] == 5 and not s["fell"], s["failure"]
    assert s["distance"] > 2.0  # m: past the edge, both feet on the raised ground


def test_the_push_ready_kneed_gait_lets_its_front_toe_go_after_a_forward_push():
    """gaits/robust/kneed_push_ready.json after +0.5 N s at 1.0 s: at the next touch-down the
    faster robot's new front toe would need a pulling force at once; the plant lets it go (a hop
    at the touch-down, no impulse), it lands 0.5 ms later and the walk goes on. With the
    simulator's strict rule (a pull inside a phase is ``toe_lift``) it ends there."""
    from biped.control.track.loop import Disturbances

    gait = read_gait(Path(__file__).resolve().parents[1] / "gaits" / "robust" / "kneed_push_ready.json")
    push = Disturbances(push_time=1.0, push_impulse=0.5)
    run = run_tracking(gait, TrackOptions(steps=5), push)
    s = run["summary"]
    assert s["steps_completed"] == 5 and not s["fell"], s["failure"]
    kinds = [(e["kind"], e["target"]) for e in run["events"] if 1.0 < e["t"] < 1.2]
    i = kinds.index(("touch_down", "toe_left"))
    assert kinds[i + 1: i + 3] == [("hop", "toe_left"), ("land", "toe_left")]
    strict = run_tracking(gait, TrackOptions(steps=5, release_pulling_toe=False), push)["summary"]
    assert strict["fell"] and strict["failure"]["name"] == "toe_lift:toe_left"


def test_semi_telescopic_walks_a_10_percent_heavier_plant_holding_the_front_toe_through_the_rear_strike():
    """On a 10 % heavier plant the rear spring's stop strike pulls the front toe (behind its own
    free spring) by ~2e-4 N s, past the plant's impulse_tol, at every step. Released, its lower
    shin would hop far less than 1 um: the plant holds it (hop_tol) and the walk goes on. With
    every such toe released (hop_tol = 0) the first one lands microseconds later outside the
    friction cone, and the walk ends in the first step."""
    from biped.control.track.loop import Disturbances

    gait = read_gait(Path(__file__).resolve().parents[1] / "gaits" / "semi_telescopic.json")
    heavy = Disturbances(mass_scale=1.1)
    s = run_tracking(gait, TrackOptions(steps=3, start_phase="double_support"), heavy)["summary"]
    assert s["steps_completed"] == 3 and not s["fell"], s["failure"]
    assert s["hops"] == 0 and 1e-4 < s["max_held_pull"] < 1e-3
    s = run_tracking(gait, TrackOptions(steps=3, start_phase="double_support", hop_tol=0.0), heavy)["summary"]
    assert s["fell"] and s["failure"]["name"].startswith("impact:land:") and s["hops"] == 1


def test_the_phase_variable_never_lags_the_clock_by_more_than_phase_lag_max():
    """The step-robust kneed gait on a 10 % lighter plant: with the hip phase variable unbounded
    the hip stops over the stance toe after the first take-off, the reference freezes there (its
    hip error is zero by construction), and the robot stands balanced on one toe: no fall, no
    step. With the phase time at most 50 ms behind the clock (the default) it walks on. (Its file
    asks for the time as phase variable, tracking_gains; this is about the hip one.)"""
    import dataclasses
    import math

    from biped.control.track.loop import Disturbances

    gait = read_gait(Path(__file__).resolve().parents[1] / "gaits" / "robust" / "kneed_steep.json")
    light = Disturbances(mass_scale=0.9)
    opts = TrackOptions(steps=2, start_phase="double_support", gains=WBCGains())
    assert WBCGains().phase_lag_max == 0.05 and WBCGains().phase_variable == "hip"
    s = run_tracking(gait, opts, light)["summary"]
    assert s["steps_completed"] == 2 and not s["fell"], s["failure"]
    frozen = dataclasses.replace(opts, gains=WBCGains(phase_lag_max=math.inf))
    s = run_tracking(gait, frozen, light)["summary"]
    assert not s["fell"] and s["steps_completed"] == 0 and s["speed"] < 0.2



def test_the_step_ready_semi_compass_gait_walks_up_a_1_cm_step_where_the_min_cot_one_scuffs():
    """gaits/robust/semi_compass_step.json keeps its swing toe >= 1 cm up from mid-swing through
    the knee lock (--straight-clearance 0.01) and touches down steeply: it walks onto a ground
    raised 1 cm at x = 0.8 m. The committed min-COT gait's toe skims the ground around its knee
    lock and meets the step's edge (scuff)."""
    from biped.control.track.loop import Disturbances

    root = Path(__file__).resolve().parents[1] / "gaits"
    up = Disturbances(ground_step_x=0.8, ground_step_height=0.01)
    s = run_tracking(read_gait(root / "robust" / "semi_compass_step.json"), TrackOptions(steps=6), up)["summary"]
    assert s["steps_completed"] == 6 and not s["fell"], s["failure"]
    assert s["distance"] > 1.1  # m: both feet on the raised ground
    s = run_tracking(read_gait(root / "semi_compass.json"), TrackOptions(steps=6), up)["summary"]
    assert s["fell"] and s["failure"]["name"].startswith("scuff"), s["failure"]


def test_the_step_ready_semi_compass_gait_walks_a_lighter_plant_with_the_qp_cone_at_0_6_mu():
    """On a 10 % lighter plant the step-ready semi_compass gait slips right after its first knee
    lock with the default QP cone (0.7 mu): the swing hip's torque steps to its limit and the
    stance toe unloads. With friction_margin 0.25 (0.6 mu), which its file asks for
    (tracking_gains) and so the walk uses unless told otherwise, the stance hip keeps the toe's
    force in the cone and it walks on."""
    from biped.control.formats.gait import tracking_gains
    from biped.control.track.loop import Disturbances

    gait = read_gait(Path(__file__).resolve().parents[1] / "gaits" / "robust" / "semi_compass_step.json")
    assert tracking_gains(gait) == {"friction_margin": 0.25}
    light = Disturbances(mass_scale=0.9)
    s = run_tracking(gait, TrackOptions(steps=3, gains=WBCGains()), light)["summary"]
    assert s["fell"] and s["failure"]["name"].startswith("slip") and s["steps_completed"] == 1, s["failure"]
    rec = run_tracking(gait, TrackOptions(steps=3), light)
    s = rec["summary"]
    assert s["steps_completed"] == 3 and not s["fell"], s["failure"]
    assert s["max_friction_ratio"] <= s["friction"]
    assert rec["options"]["gains"]["friction_margin"] == 0.25
    assert rec["options"]["gait_tracking_gains"] == {"friction_margin": 0.25}


def test_track_command_takes_the_gait_file_s_gains_under_its_own(tmp_path, capsys):
    """biped track walks with the file's tracking_gains; --gain overrides one of them; a file
    gain the controller does not have is a one-line error naming the field."""
    import json

    gait = Path(__file__).resolve().parents[1] / "gaits" / "robust" / "semi_compass_step.json"
    out = tmp_path / "run.json"
    args = ["track", "-m", "semi_compass", "--gait", str(gait), "--steps", "1", "--out", str(out)]
    main(args)
    assert json.loads(out.read_text())["options"]["gains"]["friction_margin"] == 0.25
    main(args + ["--gain", "friction_margin=0.1875"])
    assert json.loads(out.read_text())["options"]["gains"]["friction_margin"] == 0.1875
    capsys.readouterr()
    raw = json.loads(gait.read_text())
    raw["tracking_gains"] = {"frictoin_margin": 0.2}
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(raw))
    assert main(["track", "-m", "semi_compass", "--gait", str(bad), "--steps", "1", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "tracking_gains.frictoin_margin" in err and "Traceback" not in err


def _hop_after_push(rec: dict) -> tuple[dict, dict]:
    """The run's push event and the landing that follows it: the push released one toe (a hop)
    and that toe came down again, the next two events."""
    kinds = [e["kind"] for e in rec["events"]]
    i = kinds.index("push")
    assert kinds[i + 1: i + 3] == ["hop", "land"] and rec["summary"]["hops"] == 1
    return rec["events"][i], rec["events"][i + 2]


def test_the_step_ready_semi_compass_gait_flies_an_impulsive_push_that_lifts_its_stance_toe():
    """A +0.5 N s impulse on the hip at t = 1.0 s, in the step-ready semi_compass gait's kneed
    single support, would need the ground to pull its stance toe: the plant's unilateral push
    releases it (a hop), the robot flies for ~4 ms, lands inside the friction cone and the closed
    loop walks on. With the simulator's rule (every pull a failure) the same push ends the walk."""
    from biped.control.track.loop import Disturbances

    gait = read_gait(Path(__file__).resolve().parents[1] / "gaits" / "robust" / "semi_compass_step.json")
    push = Disturbances(push_time=1.0, push_impulse=0.5)
    rec = run_tracking(gait, TrackOptions(steps=4), push)
    s = rec["summary"]
    assert s["steps_completed"] == 4 and not s["fell"], s["failure"]
    pushed, land = _hop_after_push(rec)
    lx, lz = land["impulse"][:2]
    assert lz > 0 and abs(lx) <= s["friction"] * lz
    s = run_tracking(gait, TrackOptions(steps=4, release_pulling_toe=False), push)["summary"]
    assert s["fell"] and s["failure"]["name"] == "push_lift", s["failure"]


def test_a_hopping_stance_toe_stops_sliding_and_lands_in_the_cone():
    """A -0.5 N s impulse on the hip of the robust kneed gait at t = 1.0 s lifts its stance toe
    (the plant's unilateral push). With ``landing_rate`` the QP drops the open contact and stops
    the toe's slide: it lands inside the friction cone a few ms later and the walk goes on. Without
    it the QP still holds the toe, which slides back, and its landing needs a pulling impulse."""
    from biped.control.track.loop import Disturbances

    gait = read_gait(Path(__file__).resolve().parents[1] / "gaits" / "robust" / "kneed.json")
    push = Disturbances(push_time=1.0, push_impulse=-0.5)
    rec = run_tracking(gait, TrackOptions(steps=4, gains=WBCGains(landing_rate=100.0)), push)
    s = rec["summary"]
    assert s["steps_completed"] == 4 and not s["fell"], s["failure"]
    pushed, land = _hop_after_push(rec)
    lx, lz = land["impulse"][:2]
    assert land["t"] - pushed["t"] > 1e-3 and lz > 0 and abs(lx) <= s["friction"] * lz
    s = run_tracking(gait, TrackOptions(steps=4, gains=WBCGains(landing_rate=0.0)), push)["summary"]
    assert s["fell"] and s["failure"]["name"] == "impact:land:toe_left", s["failure"]


def test_the_step_ready_springy_shin_gait_walks_up_a_1_cm_step_where_the_robust_one_stubs():
    """gaits/robust/springy_shin_step.json swings its toe over a 3 cm bump and comes down steeply
    over the last fifth of the swing (--touchdown-approach), so a ground raised 1 cm at x = 1 m
    meets the toe inside the cone; its file asks for the time as phase variable (and the mass
    estimate, below). The robust
    springy_shin gait's toe stubs the step's edge."""
    from biped.control.formats.gait import tracking_gains
    from biped.control.track.loop import Disturbances

    root = Path(__file__).resolve().parents[1] / "gaits" / "robust"
    gait = read_gait(root / "springy_shin_step.json")
    assert tracking_gains(gait) == {"phase_variable": "time", "mass_rate": 2.0}
    up = Disturbances(ground_step_x=1.0, ground_step_height=0.01)
    rec = run_tracking(gait, TrackOptions(steps=6), up)
    s = rec["summary"]
    assert s["steps_completed"] == 6 and not s["fell"], s["failure"]
    assert s["distance"] > 1.3 and rec["options"]["gains"]["phase_variable"] == "time"
    s = run_tracking(read_gait(root / "springy_shin.json"), TrackOptions(steps=6), up)["summary"]
    assert s["fell"] and s["failure"]["name"].startswith("stub"), s["failure"]


STIFF_SEED = Path(__file__).resolve().parents[1] / "gaits" / "seeds" / "semi_telescopic_stiffness.json"


def test_a_gait_with_a_co_optimized_stiffness_is_walked_on_the_robot_with_the_files_springs():
    """The file's k (2870 N/m) is the robot's, for the controller and the plant (not the
    parameters' 2000 N/m): the first 20 ms follow the file's samples as closely as the committed
    2000 N/m gait's do on its robot."""
    gait = read_gait(STIFF_SEED)
    k = float(gait.springs[0]["stiffness"])
    assert abs(k - 2000.0) > 500.0
    rec = run_tracking(gait, TrackOptions(steps=1, max_time=0.02))
    s = rec["summary"]
    assert s["spring_stiffness"] == k and s["failure"] is None
    ref = run_tracking(read_gait(GAIT.parent / "semi_telescopic.json"), TrackOptions(steps=1, max_time=0.02))
    assert ref["summary"]["spring_stiffness"] == 2000.0
    assert s["max_err_joint"] <= 2.0 * ref["summary"]["max_err_joint"] + 1e-4


def test_a_gait_file_whose_springs_differ_in_more_than_stiffness_is_refused_naming_the_field():
    from biped.control.formats.gait import GaitFileError

    gait = read_gait(GAIT.parent / "semi_telescopic.json")
    gait.springs[1]["damping"] = 0.5
    with pytest.raises(GaitFileError, match=r"springs\[1\]\.damping"):
        run_tracking(gait, TrackOptions(steps=1, max_time=0.01))


def test_the_mass_estimate_walks_the_step_ready_springy_shin_gait_on_a_lighter_plant_where_the_model_slips():
    """10 % lighter plant, 10 um measurement noise: with the controller's model at the nominal
    masses the rear toe slips by step 4; estimating the mass scale online (``mass_rate``, which
    the file asks for) it walks on, and the estimate is the plant's to 1 %."""
    from biped.control.formats.gait import tracking_gains
    from biped.control.track.loop import Disturbances
    from biped.control.track.wbc import parse_gains

    gait = read_gait(GAIT.parent / "robust" / "springy_shin_step.json")
    dist = Disturbances(mass_scale=0.9, noise=1e-5, seed=0)
    assert tracking_gains(gait)["mass_rate"] == 2.0
    off = run_tracking(gait, TrackOptions(steps=6, gains=parse_gains(["mass_rate=0"], tracking_gains(gait))), dist)
    off = off["summary"]
    assert off["fell"] and off["failure"]["name"].startswith("slip") and off["mass_scale_estimate"] is None
    on = run_tracking(gait, TrackOptions(steps=6), dist)["summary"]  # the file's gains
    assert on["steps_completed"] == 6 and not on["fell"]
    assert on["mass_scale_estimate"] == pytest.approx(0.9, rel=0.01)
