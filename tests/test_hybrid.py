"""The hybrid core (dynamics/hybrid.py): transitions, relabelling and records, on its own.

Both integrators (the replay simulator and the plant) are built over HybridCore; these tests drive
the core directly, at states taken from the committed gaits, and check what every transition must
do whatever integrates the phases: the phase advances through the schedule, the legs are
relabelled at the step's end (a name swap of q and v, base_x unchanged), records are in physical
names on odd steps, the event map is the plastic impact (kinetic energy does not increase,
the new constraint rows hold), and one set of tolerances is validated once.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from biped.control.formats.gait import read_gait
from biped.dynamics.constraints import jacobian_at
from biped.dynamics.hybrid import HybridCore, Tolerances, physical_name, physical_row, swap_sides
from biped.dynamics.model import load_model
from biped.robots.paths import committed_gait


def _end_of(gait, k):
    ph = gait.phases[k]
    return ph.q[-1].copy(), ph.v[-1].copy()


@pytest.mark.parametrize("mechanism", ["kneed", "springy_shin", "semi_telescopic", "semi_compass"])
def test_a_step_of_phase_ends_walks_the_schedule_and_relabels_the_legs(mechanism):
    gait = read_gait(committed_gait(mechanism))
    bm = load_model(mechanism)
    core = HybridCore(bm, bm.create_data(), Tolerances(), unilateral=False)
    phases = bm.mechanism.phases
    for k in range(len(phases)):
        assert core.k == k and core.step == 0
        q, v = _end_of(gait, k)
        q_new, v_new = core.end_phase(0.1 * k, q, v, np.zeros(bm.nv))
        assert core.failed is None, core.failed
        ev = core.events[-1]
        assert (ev.kind, ev.phase_before) == (phases[k].end.kind, phases[k].name)
        if k + 1 < len(phases):
            assert np.array_equal(q_new, q)  # an impact does not move the configuration
            # the next phase starts where the file's next phase starts (the same event map, from the
            # file's accurately re-integrated end: within the gait's shooting defect)
            assert np.max(np.abs(v_new - gait.phases[k + 1].v[0])) < 1e-3
        else:
            # the step's end: the legs swap names, base_x is kept
            q_sw, v_sw = bm.swap_state(q, ev.v_plus)
            assert np.array_equal(q_new, q_sw) and np.array_equal(v_new, v_sw)
            assert (core.k, core.step) == (0, 1)
    # kinetic energy never rises at an event, and the events' impulses are those of their rows
    data = bm.create_data()
    for ev, k in zip(core.events, range(len(phases))):
        q, _ = _end_of(gait, k)
        M = pin.crba(bm.model, data, q)
        ke = [0.5 * float(x @ M @ x) for x in (ev.v_minus, ev.v_plus)]
        assert ke[1] <= ke[0] * (1 + 1e-12) + 1e-12
        assert len(ev.impulse) == len(ev.rows)
        if ev.kind != "take_off":
            cset = bm.mechanism.impact_constraints(k)
            assert np.max(np.abs(jacobian_at(bm, data, q, cset) @ ev.v_plus)) < 1e-9  # the new rows hold


def test_records_are_in_physical_names_on_odd_steps():
    bm = load_model("kneed")
    core = HybridCore(bm, bm.create_data(), Tolerances(), unilateral=True)
    core.step = 1  # legs relabelled: canonical left is the physical right leg
    core.fail(0.5, "slip:toe_left", "toe_left left the friction cone, knee_right folds")
    assert core.failed.name == "slip:toe_right"
    assert core.failed.message == "toe_right left the friction cone, knee_left folds"
    assert physical_name(1, "hip_left") == "hip_right" and physical_name(2, "hip_left") == "hip_left"
    assert physical_row(1, "toe_left.z") == "toe_right.z" and physical_row(0, "knee_left") == "knee_left"
    assert swap_sides("base_x") == "base_x"
    q = np.arange(bm.nv, dtype=float)
    assert np.array_equal(core.physical(q), q[bm.swap_permutation])


def test_a_stop_strike_holds_the_joint_and_its_release_frees_it():
    """semi_compass's kneed swing: the swing knee reaching its straight stop inside the phase is a
    stop strike (a plastic lock map: the knee's rate goes to 0, energy is lost); the release frees it
    without an impulse."""
    gait = read_gait(committed_gait("semi_compass"))
    bm = load_model("semi_compass")
    core = HybridCore(bm, bm.create_data(), Tolerances(), unilateral=False)
    q, v = _end_of(gait, 0)  # the swing knee at its straight stop, extending: the knee lock's state
    j = bm.idx("knee_right")
    assert v[j] < 0
    q2, v2 = core.switch_stop(0.01, "stop", "knee_right", q, v, np.zeros(bm.nv))
    assert core.failed is None and core.held == ("knee_right",) and "knee_right" in core.mode.locked
    assert abs(v2[j]) < 1e-12 and core.events[-1].kind == "stop_strike" and core.events[-1].energy_loss > 0
    q3, v3 = core.switch_stop(0.02, "release", "knee_right", q2, v2, np.zeros(bm.nv))
    assert core.held == () and "knee_right" not in core.mode.locked and np.array_equal(v3, v2)
    assert core.events[-1].kind == "stop_release" and len(core.events[-1].impulse) == 0


@pytest.mark.parametrize("field,value", [("impulse_tol", -1.0), ("rest_tol", float("nan")), ("hop_tol", float("inf")),
                                         ("max_switches", -3)])
def test_the_tolerances_are_checked_once(field, value):
    with pytest.raises(ValueError, match=field):
        Tolerances(**{field: value})
