"""The controller in its own process (control/controller_process.py): the same torques and tick
info as the controller in the loop, the same tracked walk, and a dead child reported, not hung on."""

from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np
import pytest

from biped.control.formats.gait import read_gait
from biped.control.track.controller_process import ControllerProcess, ControllerProcessError
from biped.control.track.loop import TrackOptions, run_tracking
from biped.control.track.reference import GaitReference
from biped.control.track.wbc import WBCGains, WholeBodyController
from biped.dynamics.model import load_model
from biped.dynamics.plant import Plant

GAIT = Path(__file__).resolve().parents[1] / "gaits" / "kneed.json"


def test_the_process_returns_the_in_loop_controllers_torques_and_info():
    """Both controllers see the same measurements of one plant for 0.45 s (a touch-down and a
    double support included): torques, phase, status and forces agree to the last bit."""
    gait = read_gait(GAIT)
    bm = load_model(gait.mechanism)
    ref = GaitReference(bm, gait)
    local = WholeBodyController(bm, ref)
    plant = Plant(bm, *ref.initial_state())
    with ControllerProcess(gait) as remote:
        while plant.t < 0.45 and plant.failed is None:
            m = plant.measure()
            tau = remote.compute(m.t, m.q, m.v, m.contacts, m.latched)
            tau_local = local.compute(m.t, m.q, m.v, m.contacts, m.latched)
            assert np.array_equal(tau, tau_local)
            a, b = remote.info, local.info
            assert (a.k, a.step, a.ok, a.status, a.iterations, a.margins) == (b.k, b.step, b.ok, b.status,
                                                                              b.iterations, b.margins)
            assert np.array_equal(a.q_ref, b.q_ref) and np.array_equal(a.forces, b.forces)
            assert remote.last_tick_us > 0 and remote.last_roundtrip_us >= remote.last_tick_us
            plant.advance(tau, 1e-3)
    assert plant.failed is None and local.transitions, "the window should cross a phase switch"
    assert remote.transitions == local.transitions
    assert remote.failures == local.failures and remote.statuses == local.statuses


def test_a_tracked_walk_with_the_controller_process_matches_the_in_loop_one():
    gait = read_gait(GAIT)
    a = run_tracking(gait, TrackOptions(steps=1))
    b = run_tracking(gait, TrackOptions(steps=1, controller_process=True))
    sa, sb = a["summary"], b["summary"]
    assert sb["controller"] == "process" and sa["controller"] == "in-loop"
    for key in ("steps_completed", "fell", "cot", "qp_failures", "ticks", "max_friction_ratio"):
        assert sa[key] == sb[key], key
    assert a["phase_switches"] == b["phase_switches"]
    assert a["ticks"]["tau"] == b["ticks"]["tau"]
    # the process's compute is timed in the child; the round trip here includes it
    assert all(r >= t for r, t in zip(b["ticks"]["tick_roundtrip_us"], b["ticks"]["tick_us"]))


def test_the_process_controllers_mass_estimate_is_the_in_loop_ones():
    """With the mass estimate on (a 10 % heavier plant), the process's per-tick estimate, final
    estimate and torques are the in-loop controller's."""
    from biped.control.track.loop import Disturbances

    gait = read_gait(GAIT)
    heavy = Disturbances(mass_scale=1.1)
    kw = dict(steps=2, gains=WBCGains(mass_rate=2.0), start_phase="double_support")
    a = run_tracking(gait, TrackOptions(**kw), heavy)
    b = run_tracking(gait, TrackOptions(**kw, controller_process=True), heavy)
    assert a["summary"]["steps_completed"] == 2
    assert a["ticks"]["tau"] == b["ticks"]["tau"]
    assert a["ticks"]["mass_scale"] == b["ticks"]["mass_scale"]
    assert a["summary"]["mass_scale_estimate"] == b["summary"]["mass_scale_estimate"] != 1.0
    assert abs(a["summary"]["mass_scale_estimate"] - 1.1) < 0.01


def test_a_dead_controller_process_raises_instead_of_hanging():
    gait = read_gait(GAIT)
    bm = load_model(gait.mechanism)
    q, v = GaitReference(bm, gait).initial_state()
    cp = ControllerProcess(gait, timeout=5.0)
    cp.compute(0.0, q, v, frozenset({"toe_left"}), frozenset())
    cp._proc.kill()
    cp._proc.wait()
    t0 = time.monotonic()
    with pytest.raises(ControllerProcessError, match="exited|closed|did not answer"):
        cp.compute(0.001, q, v, frozenset({"toe_left"}), frozenset())
    assert time.monotonic() - t0 < 5.0
    with pytest.raises(ControllerProcessError, match="closed"):
        cp.compute(0.002, q, v, frozenset({"toe_left"}), frozenset())


def test_a_failure_inside_the_process_is_reported_with_its_message():
    """A gain that only the controller (in the child) rejects: the parent gets the
    child's exception text as a ControllerProcessError at start-up."""
    gait = read_gait(GAIT)
    gains = WBCGains()
    object.__setattr__(gains, "phase_variable", "bogus")  # past WBCGains' own check, which refuses it
    with pytest.raises(ControllerProcessError, match="phase_variable"):
        ControllerProcess(gait, gains=gains)


def test_the_process_can_be_pinned_to_a_core():
    gait = read_gait(GAIT)
    cpu = max(os.sched_getaffinity(0))
    with ControllerProcess(gait, cpu=cpu) as cp:
        assert os.sched_getaffinity(cp._proc.pid) == {cpu}
    with pytest.raises(ValueError, match="not one this process may run on"):
        ControllerProcess(gait, cpu=10_000)
