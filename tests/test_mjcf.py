"""MJCF generation (robots/mjcf.py): committed files up to date, deterministic, loadable; lock declarations."""

from __future__ import annotations

from pathlib import Path

import pytest

from biped.dynamics.model import load_model
from biped.robots.mechanisms import STOP, Lock, ScheduleError, schedule_from_dict
from biped.robots.mjcf import ContactOptions, mjcf_path, mjcf_string, write_all
from biped.robots.params import load_params

ALL = ("kneed", "springy_shin", "semi_telescopic", "semi_compass")
REPO = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("mech", ALL)
def test_committed_mjcf_is_up_to_date(mech):
    path = REPO / "robots" / "mjcf" / f"{mech}.xml"
    assert mjcf_path(mech) == path
    assert path.is_file(), f"{path} is missing: run `python -m biped.robots.mjcf`"
    assert path.read_bytes() == mjcf_string(load_params(), mech).encode(), (
        f"{path} differs from mjcf_string(load_params(), {mech!r}): run `python -m biped.robots.mjcf`")


def test_mjcf_is_deterministic_and_rejects_unknown():
    p = load_params()
    assert mjcf_string(p, "kneed") == mjcf_string(p, "kneed")
    with pytest.raises(ValueError, match="kneed"):
        mjcf_string(p, "wheeled")
    with pytest.raises(ValueError, match="integrator"):
        ContactOptions(integrator="leapfrog")
    with pytest.raises(ValueError, match="solref"):
        ContactOptions(solref=(0.0005, 1.0))  # below 2 x timestep


def test_write_all(tmp_path):
    paths = write_all(load_params(), tmp_path)
    assert [p.name for p in paths] == [f"{m}.xml" for m in ALL]
    for m, p in zip(ALL, paths):
        assert p.read_bytes() == mjcf_path(m).read_bytes()


@pytest.mark.parametrize("mech", ALL)
def test_mjcf_loads_in_mujoco(mech):
    mujoco = pytest.importorskip("mujoco")
    m = mujoco.MjModel.from_xml_path(str(mjcf_path(mech)))
    bm = load_model(mech)
    assert m.npair == 2 and m.nu == 4
    latches = bm.mechanism.latched_joints(bm.joint_names)
    assert [m.equality(i).name for i in range(m.neq)] == [f"latch_{j}" for j in latches]
    assert not m.eq_active0.any()  # engaged by the plant, at the stop
    # every geom is out of collision but through the explicit toe-ground pairs
    assert not m.geom_contype.any() and not m.geom_conaffinity.any()
    assert m.opt.timestep == 5e-4 and m.opt.integrator == mujoco.mjtIntegrator.mjINT_RK4
    assert m.opt.cone == mujoco.mjtCone.mjCONE_ELLIPTIC


def test_ground_step_is_two_boxes():
    mujoco = pytest.importorskip("mujoco")
    m = mujoco.MjModel.from_xml_string(mjcf_string(load_params(), "kneed", ground_step=(1.0, 0.02)))
    assert m.npair == 4


# ---- the [locks] table of a schedule --------------------------------------------------------
def _schedule(locks):
    raw = {"mechanism": "semi_compass", "phase": [
        {"name": "a", "contacts": ["toe_left"], "locked": ["knee_left"], "motors": ["hip_left"],
         "end": {"event": "knee_lock", "target": "knee_right"}},
        {"name": "b", "contacts": ["toe_left"], "locked": ["knee_left", "knee_right"], "motors": ["hip_left"],
         "end": {"event": "touch_down", "target": "toe_right", "impact_contacts": ["toe_right"],
                 "impact_locked": ["knee_left", "knee_right"]}}]}
    if locks is not None:
        raw["locks"] = locks
    names = ("base_x", "base_z", "hip_left", "knee_left", "hip_right", "knee_right")
    return schedule_from_dict(raw, names, ("toe_left", "toe_right"), "test.toml")


def test_locks_default_to_stops_and_parse_latches():
    assert _schedule(None).lock("knee_left") == STOP
    m = _schedule({"knee": {"kind": "latch", "capacity": 12}})
    assert m.lock("knee_right") == Lock("latch", 12.0)
    assert m.latched_joints(("knee_left", "hip_left", "knee_right")) == ("knee_left", "knee_right")


@pytest.mark.parametrize("locks, fragment", [
    ({"shin": {"kind": "stop"}}, "locks.shin: unknown joint family"),
    ({"knee": {"kind": "glue"}}, "locks.knee.kind"),
    ({"knee": {"kind": "latch"}}, "locks.knee.capacity: required"),
    ({"knee": {"kind": "latch", "capacity": -1.0}}, "locks.knee.capacity"),
    ({"knee": {"kind": "stop", "capacity": 5.0}}, "locks.knee.capacity: a stop"),
    ({"knee": {"kind": "stop", "hold": 1}}, "locks.knee.hold: unknown field"),
    ({"knee": "latch"}, "locks.knee: expected a table"),
])
def test_lock_errors_name_the_field(locks, fragment):
    with pytest.raises(ScheduleError, match=fragment.replace(".", r"\.")):
        _schedule(locks)


def test_committed_schedules_declare_their_locks():
    assert load_model("kneed").mechanism.locks == ()
    assert load_model("springy_shin").mechanism.lock("shin_left") == STOP
    for mech in ("semi_telescopic", "semi_compass"):
        assert load_model(mech).mechanism.lock("knee_left").kind == "latch"
    assert load_model("semi_telescopic").mechanism.lock("shin_right") == Lock("latch", 5.0)  # see its schedule
