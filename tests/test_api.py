"""``import biped``: the entry points (biped.api), lazily imported; their results' figures."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

import biped


def test_import_biped_is_cheap_and_lists_its_entry_points():
    code = "import sys, biped; print(sorted(m for m in ('numpy', 'pinocchio', 'biped.api') if m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"
    assert {"load_robot", "read_gait", "simulate", "track", "optimize"} <= set(dir(biped))
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        biped.nope  # noqa: B018


def test_load_robot_and_read_gait_by_mechanism():
    bm = biped.load_robot("semi_compass")
    assert bm.name == "semi_compass" and bm.total_mass == pytest.approx(4.076)
    g = biped.read_gait("semi_compass")  # the committed gait
    assert g.mechanism == "semi_compass" and g.cot > 0
    with pytest.raises(ValueError, match="unknown mechanism"):
        biped.load_robot("hexapod")


def test_simulate_one_step_of_the_committed_semi_compass_gait(tmp_path):
    run = biped.simulate("semi_compass", steps=1)
    assert run.steps == 1 and not run.fell
    gait = biped.read_gait("semi_compass")
    assert run.stride == pytest.approx(gait.stride, rel=5e-3)
    path = run.to_json(tmp_path / "run.json")
    rec = json.loads(path.read_text())
    assert rec["schema"] == "biped-sim/1" and rec["steps_completed"] == 1
    stride = rec["segments"][-1]["q"][-1][0] - rec["segments"][0]["q"][0][0]
    bm = biped.load_robot("semi_compass")
    assert run.cot == pytest.approx(sum(rec["work"]) / (bm.total_mass * bm.gravity * stride), rel=1e-12)
    duration = rec["segments"][-1]["t"][-1] - rec["segments"][0]["t"][0]
    assert run.speed == pytest.approx(stride / duration)


def test_track_two_steps(tmp_path):
    walk = biped.track("semi_compass", steps=2, mass_scale=1.0)
    assert walk.steps == 2 and not walk.fell and walk.cot > 0 and walk.speed > 0
    rec = json.loads(walk.to_json(tmp_path / "walk.json").read_text())
    assert rec["schema"] == "biped-track/1" and rec["summary"]["steps_completed"] == 2
    with pytest.raises(TypeError, match="unknown disturbance 'mass'"):
        biped.track("semi_compass", steps=1, mass=1.1)


def test_optimize_rejects_an_unknown_option():
    with pytest.raises(TypeError, match="unknown option 'speeed'"):
        biped.optimize("semi_compass", speeed=0.5)
