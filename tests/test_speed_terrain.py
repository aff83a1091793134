"""Speed on command (control/track/speed_schedule.py) and uneven ground (control/track/terrain.py)."""

from __future__ import annotations

import itertools
import math
from dataclasses import asdict, replace
from types import SimpleNamespace

import numpy as np
import pinocchio as pin
import pytest

from biped.cli.main import main
from biped.control.formats.gait import read_gait
from biped.control.track.loop import Disturbances, TrackOptions, run_tracking
from biped.control.track.reference import GaitReference
from biped.control.track.speed_schedule import (
    SpeedCommandError,
    SpeedSchedule,
    blend,
    library_dir,
    library_gaits,
    parse_speed_command,
)
from biped.control.track.terrain import Terrain, random_terrain, sloped_model
from biped.dynamics.model import load_model
from biped.dynamics.plant import Ground
from biped.robots import validate
from biped.robots.paths import committed_gait

MECHANISMS = ("kneed", "springy_shin", "semi_telescopic", "semi_compass")


# ---- the command ---------------------------------------------------------------------------
def test_a_speed_command_reads_a_speed_then_changes_at_times():
    c = parse_speed_command("0.4,0.8@5,0.5@10")
    assert c.changes == ((0.0, 0.4), (5.0, 0.8), (10.0, 0.5))
    assert [c.at(t) for t in (0.0, 4.999, 5.0, 9.0, 10.0, 1e3)] == [0.4, 0.4, 0.8, 0.8, 0.5, 0.5]
    assert parse_speed_command(c.to_text()) == c
    assert parse_speed_command("0.6").changes == ((0.0, 0.6),)


@pytest.mark.parametrize("spec, word", [("0.4@1", "first item"), ("0.4,0.8", "speed@time"), ("0.4,abc@2", "'abc@2'"),
                                        ("0.4,0.8@5,0.5@5", "increase"), ("0.4,0.8@-1", "> 0 s"),
                                        ("-0.4", "> 0 m/s"), ("0.4,0.8@nan", "> 0 s")])
def test_a_bad_speed_command_is_an_error_naming_the_item(spec, word):
    with pytest.raises(SpeedCommandError, match=word.replace("@", ".").replace("(", r"\(")):
        parse_speed_command(spec)


def test_bad_speed_input_on_the_command_line_is_one_line_and_exit_2(capsys, tmp_path):
    out = str(tmp_path / "r.json")
    for argv, word in [(["--speed", "0.4,fast@3"], "not a speed"), (["--library", str(tmp_path)], "needs --speed"),
                       (["--speed", "0.6", "--gait", str(committed_gait("semi_compass"))], "not with --gait"),
                       (["--speed", "3.0"], "outside"), (["--speed", "0.6", "--library", str(tmp_path)],
                                                         "no gait library")]:
        assert main(["track", "-m", "semi_compass", "--steps", "1", "--out", out, *argv]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and word in err[0], (argv, err)


# ---- the library ---------------------------------------------------------------------------
#: mechanisms whose library scripts/make_library.sh has not finished yet (their lines are there)
INCOMPLETE = {"kneed": "0.8 m/s", "semi_telescopic": "0.4 m/s"}


@pytest.mark.parametrize("mech", [pytest.param(m, marks=pytest.mark.xfail(
    strict=True, reason=f"library not yet built at {INCOMPLETE[m]}")) if m in INCOMPLETE else m for m in MECHANISMS])
def test_the_committed_library_spans_04_to_08_m_s_with_periodic_gaits(mech):
    gaits = library_gaits(mech)
    speeds = [g.velocity for g in gaits]
    assert speeds == sorted(speeds) and speeds[0] == pytest.approx(0.4, abs=1e-6)
    assert speeds[-1] == pytest.approx(0.8, abs=1e-6)
    assert np.max(np.diff(speeds)) <= 0.1 + 1e-6  # the switch moves 0.1 m/s at a time
    for g in gaits:
        assert g.mechanism == mech and g.error < 1e-6
        assert g.stride / g.period == pytest.approx(g.velocity, rel=1e-6)


def test_a_library_file_of_another_mechanism_is_refused_naming_it(tmp_path):
    (tmp_path / "x.json").write_text(committed_gait("kneed").read_text())
    with pytest.raises(SpeedCommandError, match="x.json: mechanism: a kneed gait"):
        library_gaits("semi_compass", tmp_path)


class _Ctrl:
    """The controller as the schedule sees it: a phase tracker and use_reference."""

    def __init__(self):
        self.tracker = SimpleNamespace(step=0, k=0)
        self.used = []

    def use_reference(self, ref):
        self.used.append(ref)


@pytest.mark.parametrize("hold, rungs", [(1, 2), (2, 1), (1, 1)])
def test_the_schedule_climbs_the_ladder_one_rung_per_hold_and_measures_each_step(hold, rungs):
    base = read_gait(committed_gait("semi_compass"))
    gaits = [replace(base, velocity=v) for v in (0.4, 0.5, 0.6, 0.7, 0.8)]
    bm = load_model("semi_compass")
    sched = SpeedSchedule(bm, gaits, parse_speed_command("0.4,0.8@1,0.5@4"), hold=hold, rungs=rungs)
    assert sched.gait.velocity == 0.4 and sched.k_sec == 0  # semi_compass: the touch-down starts the next step
    assert len(sched.refs) == 5 + 4 * (rungs - 1)
    ctrl, q, ix = _Ctrl(), np.zeros(bm.nv), bm.idx("base_x")
    x, tracked = 0.0, []
    for step, t in enumerate(np.arange(0.0, 7.0, 0.25)):
        ctrl.tracker.step, ctrl.tracker.k = step, 0
        for _ in range(2):  # a second tick in the same phase is not a new section
            q[ix] = x
            sched.after_tick(float(t), q, ctrl)
        tracked.append(sched.speed)
        x += 0.25 * sched.speed  # the robot walks the rung it tracks
    assert tracked[:4] == [0.4] * 4 and tracked[4] > 0.4  # the first switch at the first section after t = 1 s
    assert all(abs(b - a) <= 0.1 / rungs + 1e-9 for a, b in zip(tracked, tracked[1:]))  # one rung at a time
    runs = [len(list(g)) for _, g in itertools.groupby(tracked)]
    assert min(runs[1:-1]) >= hold  # each rung walked `hold` steps before the next switch
    assert max(tracked) == pytest.approx(0.8) and tracked[-1] == pytest.approx(0.5)
    assert len(ctrl.used) == len(sched.switches) == (4 + 3) * rungs
    for s in sched.steps:  # per step: the command at its start, the rung tracked, the hip's advance / duration
        assert s["achieved"] == pytest.approx(s["gait_speed"])
        assert s["commanded"] == sched.command.at(s["t"])


def test_a_blend_rung_lies_between_its_two_gaits_on_normalized_phase_time():
    bm = load_model("semi_compass")
    a = GaitReference(bm, read_gait(library_dir("semi_compass") / "semi_compass_0.50.json"))
    b = GaitReference(bm, read_gait(committed_gait("semi_compass")))
    one = blend(a, b, 1.0)
    for k in range(len(b.t)):
        assert np.array_equal(one.table[k], b.table[k]) and one.duration[k] == pytest.approx(b.duration[k])
    half = blend(a, b, 0.5)
    for k in range(len(b.t)):
        assert half.duration[k] == pytest.approx(0.5 * (a.duration[k] + b.duration[k]))
        lo, hi = np.minimum(a.row(k, 0.0), b.row(k, 0.0)), np.maximum(a.row(k, 0.0), b.row(k, 0.0))
        assert np.all(half.row(k, 0.0) >= lo - 1e-12) and np.all(half.row(k, 0.0) <= hi + 1e-12)
        assert half.table[k][-1] == pytest.approx(0.5 * (a.table[k][-1] + b.table[k][-1]))  # the ends meet


# ---- the ground ----------------------------------------------------------------------------
def test_a_terrain_is_its_profile_plus_the_single_step():
    g = Terrain(profile=((0.5, 0.01), (1.0, -0.005)), step_x=2.0, step_height=0.002)
    assert [g.height(x) for x in (0.0, 0.5, 0.9, 1.0, 2.5)] == pytest.approx([0.0, 0.01, 0.01, -0.005, -0.003])
    assert isinstance(g, Ground) and Terrain().height(3.0) == Ground().height(3.0) == 0.0
    with pytest.raises(validate.SettingError, match=r"profile\[1\]: x must increase"):
        Terrain(profile=((0.5, 0.0), (0.5, 0.01)))
    with pytest.raises(validate.SettingError, match=r"profile\[0\] height"):
        Terrain(profile=((0.5, 0.5),))


@pytest.mark.parametrize("seed", range(10))
def test_random_terrain_keeps_every_step_and_level_within_the_height(seed):
    h, spacing = 0.01, 0.2
    g = random_terrain(seed, -0.1, spacing, length=5.0, height=h)
    xs, zs = np.array([p[0] for p in g.profile]), np.array([p[1] for p in g.profile])
    assert xs[0] == pytest.approx(-0.1 + spacing) and g.height(xs[0] - 1e-9) == 0.0  # one flat stride
    assert np.all(np.abs(zs) <= h + 1e-12)  # every level ...
    assert np.all(np.abs(np.diff(np.r_[0.0, zs])) <= h + 1e-6)  # ... and every step within +-h
    d = np.diff(xs)
    assert np.all(d >= 0.5 * spacing - 1e-6) and np.all(d <= 1.5 * spacing + 1e-6) and xs[-1] >= -0.1 + spacing + 5.0 - 1.5 * spacing
    assert random_terrain(seed, -0.1, spacing, 5.0, h) == g and random_terrain(seed + 10, -0.1, spacing, 5.0, h) != g


@pytest.mark.parametrize("deg", [3.0, -2.0])
def test_a_slope_turns_the_plants_gravity_and_not_the_controllers(deg):
    bm = load_model("semi_compass")
    g0 = bm.model.gravity.linear.copy()
    sb = sloped_model(bm, deg)
    assert np.array_equal(bm.model.gravity.linear, g0)  # the controller's (cached) model is untouched
    q = np.zeros(bm.nv)
    data = sb.model.createData()
    gen = pin.computeGeneralizedGravity(sb.model, data, q)  # the weight's generalized force: uphill along +x
    m, g = bm.total_mass, bm.gravity
    assert gen[bm.idx("base_x")] == pytest.approx(m * g * math.sin(math.radians(deg)), rel=1e-9)
    assert gen[bm.idx("base_z")] == pytest.approx(m * g * math.cos(math.radians(deg)), rel=1e-9)
    assert sloped_model(bm, 0.0) is bm
    with pytest.raises(validate.SettingError, match="slope"):
        sloped_model(bm, 40.0)


def test_a_default_walks_record_has_no_terrain_fields():
    """The default walk's record is the one it was before the terrain existed (bit-identical tracks)."""
    d = Disturbances()
    assert not d.uneven
    keys = {k for k in asdict(d) if d.uneven or k not in ("terrain_seed", "terrain_height", "slope")}
    assert keys == {"mass_scale", "push_time", "push_impulse", "push_duration", "ground_step_x",
                    "ground_step_height", "noise", "noise_rate", "seed"}
    with pytest.raises(validate.SettingError, match="terrain_seed"):
        Disturbances(terrain_seed=1.5)


@pytest.mark.slow
def test_a_speed_change_walks_and_the_record_shows_commanded_and_achieved_speed():
    gait = read_gait(committed_gait("semi_compass"))
    rec = run_tracking(gait, TrackOptions(steps=6, speed_command=parse_speed_command("0.6,0.7@0.8")))
    s, sc = rec["summary"], rec["speed_command"]
    assert s["steps_completed"] == 6 and not s["fell"]
    assert [w["to"] for w in sc["switches"]] == [pytest.approx(0.65), pytest.approx(0.7)]
    steps = sc["steps"]
    assert [st["commanded"] for st in steps] == [sc_at for sc_at in (0.6 if st["t"] < 0.8 else 0.7 for st in steps)]
    assert s["speed_per_step"] == [[st["commanded"], st["gait_speed"], st["achieved"]] for st in steps]
    assert steps[-1]["gait_speed"] == pytest.approx(0.7)
    for st in steps:  # every step, the rungs passed through too, walks near the speed of what it tracks
        assert st["achieved"] == pytest.approx(st["gait_speed"], abs=0.03)


@pytest.mark.slow
def test_a_walk_over_random_ground_steps_records_its_ground():
    gait = read_gait(committed_gait("semi_compass"))
    rec = run_tracking(gait, TrackOptions(steps=2), Disturbances(terrain_seed=3, terrain_height=0.002))
    prof = rec["terrain"]["profile"]
    assert prof and all(abs(z) <= 0.002 for _, z in prof) and rec["disturbances"]["terrain_seed"] == 3
    assert rec["summary"]["steps_completed"] >= 1


# ---- the terrain bench ---------------------------------------------------------------------
def test_the_terrain_bench_walks_each_cell_once_and_resumes(tmp_path):
    from concurrent.futures import ThreadPoolExecutor

    from biped.experiments.terrain import cell_disturbance, cell_names, run_terrain, terrain_table

    calls = []

    def walk(mech, cell, mode, steps, height, gains):
        calls.append((mech, cell, mode))
        ok = cell_disturbance(cell, height).get("terrain_seed", 0) % 2 == 0
        return {"gait": mech, "cell": cell, "mode": mode, "steps": steps if ok else 3, "asked": steps,
                "fell": not ok, "failure": "" if ok else "scuff:toe_left"}

    cells = cell_names(range(4), (2.0,))
    assert cells == ["seed 0", "seed 1", "seed 2", "seed 3", "slope +2 deg"]
    assert cell_disturbance("slope -2 deg") == {"slope": -2.0}
    with pytest.raises(ValueError, match="unknown terrain cell 'seed x'"):
        cell_disturbance("seed x")
    csv_path = tmp_path / "terrain.csv"
    with ThreadPoolExecutor(2) as ex:
        rows = run_terrain(ex, csv_path, ["semi_compass"], cells, steps=20, walk=walk, progress=None)
        assert len(rows) == len(calls) == 2 * len(cells)
        again = run_terrain(ex, csv_path, ["semi_compass"], cells, steps=20, walk=walk, progress=None)
    assert len(calls) == 2 * len(cells) and [r["cell"] for r in again] == [r["cell"] for r in rows]
    text = terrain_table(again)
    line = next(ln for ln in text.splitlines() if ln.startswith("| semi_compass | off"))
    assert line.endswith("| 2/4 |") and "3 scuff:toe_left" in line
    with pytest.raises(ValueError, match="steps"):  # a run with other settings is refused, not mixed
        run_terrain(ThreadPoolExecutor(1), csv_path, ["semi_compass"], cells, steps=10, walk=walk, progress=None)
