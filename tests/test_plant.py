"""The stepping plant (dynamics/plant.py) against the hybrid simulator, and its disturbances, by invariants."""

from __future__ import annotations

import math
from functools import cache
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from states import model, single_support_state

from biped.control.formats.gait import read_gait
from biped.dynamics.constraints import jacobian_at
from biped.dynamics.hybrid import Tolerances
from biped.dynamics.plant import Ground, Plant, PlantOptions, plant_model
from biped.dynamics.replay import simulate
from biped.robots.params import load_params
from biped.robots.variants import variant

# a fixed kneed gait (the first one the optimizer wrote), so these tests do not move when
# gaits/kneed.json is regenerated
GAIT = Path(__file__).resolve().parent / "data" / "kneed_gait_session1.json"
DT = 1e-3  # s, control period of the zero-order hold


@cache
def zoh_ticks():
    """The kneed gait's torque sampled at each 1 ms tick (the zero-order hold a controller would apply)."""
    g = read_gait(GAIT)
    T = np.concatenate([p.t for p in g.phases])
    TAU = np.vstack([p.tau for p in g.phases])
    ticks = np.array([[np.interp(k * DT, T, TAU[:, j]) for j in range(TAU.shape[1])] for k in range(260)])
    return g, ticks


def test_plant_matches_the_simulator_under_a_zero_order_hold_torque():
    """Same physics: with the same piecewise-constant torque the plant (RK4 0.1 ms, located events)
    and the simulator (DOP853 1e-10) end the step at the same instant, with the same motor work
    and the same (strict) impact verdict."""
    g, ticks = zoh_ticks()
    bm = model("kneed")
    q0, v0 = g.phases[0].q[0], g.phases[0].v[0]
    res = simulate(bm, q0, v0, lambda t, q, v, ph, st: ticks[min(math.floor(t / DT + 1e-9), len(ticks) - 1)])
    plant = Plant(bm, q0, v0, PlantOptions(release_pulling_toe=False))
    for k in range(len(ticks)):
        plant.advance(ticks[k], DT)
        if plant.failed:
            break
    assert res.flags and plant.failed is not None
    assert plant.failed.name == res.flags[0].name
    assert plant.failed.t == pytest.approx(res.flags[0].t, abs=1e-7)
    assert plant.work == pytest.approx(res.work, abs=1e-5)


def test_released_touch_down_keeps_the_new_toe_and_lifts_the_old():
    """With the unilateral rule, the same touch-down releases the pulled toe: double support lasts
    zero time, the new toe holds (J v+ = 0) and the old toe is off the ground, not through it."""
    g, ticks = zoh_ticks()
    bm = model("kneed")
    plant = Plant(bm, g.phases[0].q[0], g.phases[0].v[0])
    for k in range(len(ticks)):
        evs = plant.advance(ticks[k], DT)
        if evs:
            break
    assert plant.failed is None
    assert [e.kind for e in evs] == ["touch_down", "take_off"] and evs[0].t == evs[1].t
    assert evs[0].impulse[1] > 0 and abs(evs[0].impulse[0]) <= bm.friction * evs[0].impulse[1]
    assert plant.step == 1 and plant.k == 0
    q, v = plant.canonical_state()  # legs relabelled: the old stance toe is toe_right now
    data = bm.create_data()
    J = jacobian_at(bm, data, q, bm.mechanism.phases[0].constraints)
    assert np.max(np.abs(J @ v)) < 1e-9
    assert bm.toe_position(data, q, "toe_right")[1] > 0.0


def test_push_is_a_contact_consistent_velocity_jump():
    """M (v+ - v-) = P e_x + J^T Lambda with J v+ = 0: the stance toe stays put, and the robot's
    horizontal momentum changes by the push plus the ground's horizontal impulse."""
    bm = model("kneed")
    cset = bm.mechanism.phases[0].constraints
    q, v = single_support_state(bm, cset)
    plant = Plant(bm, q, v)
    data = bm.create_data()
    M = pin.crba(bm.model, data, q)
    ev = plant.push(0.5)
    assert plant.failed is None and ev.kind == "push"
    v1 = plant.canonical_state()[1]
    J = jacobian_at(bm, data, q, cset)
    assert np.max(np.abs(J @ v1)) < 1e-12
    ix = bm.idx("base_x")
    dp = (M @ (v1 - v))[ix]  # the base_x row of M is the total horizontal momentum
    assert dp == pytest.approx(0.5 + ev.impulse[0], abs=1e-12)


def test_a_push_that_would_pull_the_stance_toe_lifts_it_off():
    """Unilateral contact: a backward push whose held map needs a pulling ground impulse releases
    the stance toe instead (a hop): no ground impulse, so the horizontal momentum changes by the
    push alone and the vertical by nothing; the toe leaves the ground (vz >= 0); the kinetic energy
    changes by the push's work P (v_x- + v_x+) / 2 (locks do no work). The simulator's rule
    (``release_pulling_toe=False``) fails it as ``push_lift``."""
    from states import energy

    for mech in ("kneed", "semi_compass"):
        bm = model(mech)
        cset = bm.mechanism.phases[0].constraints
        q, v = single_support_state(bm, cset)
        data = bm.create_data()
        M = pin.crba(bm.model, data, q)
        plant = Plant(bm, q, v)
        ev = plant.push(-0.5)
        assert plant.failed is None and [e.kind for e in plant.events] == ["push", "hop"]
        assert plant.airborne == ("toe_left",) and plant.measure().contacts == frozenset()
        assert not any(r.startswith("toe_") for r in ev.rows)
        v1 = plant.canonical_state()[1]
        ix, iz = bm.idx("base_x"), bm.idx("base_z")
        assert (M @ (v1 - v))[ix] == pytest.approx(-0.5, abs=1e-12)
        assert (M @ (v1 - v))[iz] == pytest.approx(0.0, abs=1e-12)
        pin.computeJointJacobians(bm.model, data, q)
        pin.updateFramePlacements(bm.model, data)
        Jz = pin.getFrameJacobian(bm.model, data, bm.toe_frame["toe_left"], pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)[2]
        assert Jz @ v1 >= 0.0
        dke = energy(bm, data, q, v1) - energy(bm, data, q, v)  # same q: the potential cancels
        assert dke == pytest.approx(-0.5 * (v[ix] + v1[ix]) / 2, abs=1e-12)

        strict = Plant(bm, q, v, PlantOptions(release_pulling_toe=False))
        assert strict.push(-0.5) is None and strict.failed.name == "push_lift"


def test_ground_step_everywhere_is_the_flat_walk_shifted_up():
    """A ground raised by H everywhere (step at x = -inf... here x = -100 m) with the state raised by
    H is the flat-ground walk: same events at the same times."""
    g, ticks = zoh_ticks()
    bm = model("kneed")
    q0, v0 = g.phases[0].q[0].copy(), g.phases[0].v[0]
    runs = []
    for H in (0.0, 0.01):
        q = q0.copy()
        q[bm.idx("base_z")] += H
        plant = Plant(bm, q, v0, PlantOptions(ground=Ground(-100.0, H)))
        for k in range(60):
            plant.advance(ticks[k], DT)
        runs.append(plant)
    assert runs[0].failed is None and runs[1].failed is None
    q_a, q_b = runs[0].canonical_state()[0], runs[1].canonical_state()[0]
    q_b[bm.idx("base_z")] -= 0.01
    assert q_a == pytest.approx(q_b, abs=1e-12)


def test_a_toe_that_meets_the_step_edge_is_a_failure():
    """A 3 cm step just ahead of the swing toe: it hits the step's face, not its top (a stub)."""
    g, ticks = zoh_ticks()
    bm = model("kneed")
    plant = Plant(bm, g.phases[0].q[0], g.phases[0].v[0], PlantOptions(ground=Ground(0.10, 0.03)))
    for k in range(len(ticks)):
        plant.advance(ticks[k], DT)
        if plant.failed:
            break
    assert plant.failed is not None
    assert plant.failed.name.startswith(("stub:", "scuff:"))


def test_mass_scale_scales_every_body():
    p = load_params()
    bm = plant_model("springy_shin", p, 1.1)
    assert bm.total_mass == pytest.approx(1.1 * model("springy_shin").total_mass, rel=1e-12)
    assert variant(p, mass_scale=0.9).thigh.inertia == pytest.approx(0.9 * p.thigh.inertia)
    with pytest.raises(ValueError, match="positive"):
        variant(p, mass_scale=-1.0)


def test_a_passive_robot_falls_and_the_plant_reports_it():
    bm = model("kneed")
    q, v = single_support_state(bm, bm.mechanism.phases[0].constraints)
    plant = Plant(bm, q, v)
    for _ in range(2000):
        plant.advance(np.zeros(bm.nv), DT)
        if plant.failed:
            break
    assert plant.failed is not None
    t = plant.t
    assert plant.advance(np.zeros(bm.nv), DT) == [] and plant.t == t


def test_failure_texts_are_relabelled_to_physical_names():
    from biped.dynamics.hybrid import swap_sides

    assert swap_sides("slip:toe_left") == "slip:toe_right"
    assert swap_sides("touch-down of toe_right needs a pulling impulse on toe_left, knee_left") == \
        "touch-down of toe_left needs a pulling impulse on toe_right, knee_right"
    assert swap_sides("hip fell below 0.2 m") == "hip fell below 0.2 m"


def test_a_hip_force_is_a_generalized_force_on_base_x():
    from biped.dynamics.phase import forward_dynamics

    g = read_gait(GAIT)
    bm = model("kneed")
    q0, v0 = g.phases[0].q[0], g.phases[0].v[0]
    plant = Plant(bm, q0, v0)
    plant.set_hip_force(7.5)
    tau = np.zeros(bm.nv)
    tau[bm.idx("base_x")] = 7.5
    acc = forward_dynamics(bm, bm.create_data(), q0, v0, tau, bm.mechanism.phases[0].constraints)
    assert plant._f0[bm.nv: 2 * bm.nv] == pytest.approx(acc.qdd, abs=1e-9)
    assert plant.toe_forces()["toe_left"] == pytest.approx(acc.forces[:2], abs=1e-9)


def test_a_push_of_whole_ticks_delivers_its_impulse():
    from biped.control.track.loop import Disturbances, push_force

    dist = Disturbances(push_time=0.5, push_impulse=-0.4, push_duration=0.02)
    ticks = [0.5 + 1e-3 * i for i in range(-5, 40)]
    assert sum(push_force(dist, t, 1e-3) * 1e-3 for t in ticks) == pytest.approx(-0.4, rel=1e-12)
    assert push_force(dist, 0.499, 1e-3) == 0.0 and push_force(dist, 0.52, 1e-3) == 0.0


def _hop_strike():
    """semi_telescopic at its rear spring's stop strike (shin_left at the stop, extending at 1 m/s):
    the strike loads the front toe, behind its own free spring, by a pull of ~4e-4 N s."""
    from states import stop_strike_state

    bm = model("semi_telescopic")
    q, v = stop_strike_state(bm, 2, rate=-1.0)
    return bm, q, v


def test_a_negligible_hop_keeps_the_toe_on_the_ground_with_its_small_pull():
    """The rear stop strike would pull the front toe by more than impulse_tol. Released, its lower
    shin would rise and slide far less than hop_tol before its spring pressed it down: the plant
    holds it with that pull and walks on. With hop_tol = 0 the same toe hops (sensed off the
    ground), and its landing, sliding, is flagged; the strict rule fails at the strike."""
    bm, q, v = _hop_strike()
    plant = Plant(bm, q, v, start_phase=2)
    evs = plant.advance(np.zeros(bm.nv), 1e-4)
    assert plant.failed is None and evs[0].kind == "joint_stop" and "hop" not in [e.kind for e in evs]
    lz = dict(zip(evs[0].rows, evs[0].impulse))["toe_right.z"]
    assert -1e-3 < lz < -plant.opts.tol.impulse_tol
    assert plant.measure().contacts == frozenset({"toe_right"})

    hopping = Plant(bm, q, v, PlantOptions(tol=Tolerances(hop_tol=0.0)), start_phase=2)
    evs = hopping.advance(np.zeros(bm.nv), 1e-5)
    assert [e.kind for e in evs][:2] == ["joint_stop", "hop"] and evs[1].target == "toe_right"
    assert hopping.failed is None and hopping.measure().contacts == frozenset()
    hopping.advance(np.zeros(bm.nv), 1e-3)
    assert hopping.failed is not None and hopping.failed.name == "impact:land:toe_right"

    strict = Plant(bm, q, v, PlantOptions(release_pulling_toe=False), start_phase=2)
    strict.advance(np.zeros(bm.nv), 1e-4)
    assert strict.failed is not None and strict.failed.name == "impact:joint_stop"


def test_a_stance_spring_strike_is_a_hop_that_flies_and_lands():
    """The stance spring of semi_telescopic reaching its stop while still extending lifts the whole
    robot: the toe is released (a hop, no contact sensed), the flight is passive (zero torque: the
    mechanical energy is conserved), and the landing is a plastic touch-down with a pushing impulse
    inside the friction cone, after which the toe is held again."""
    from states import energy

    bm = model("semi_telescopic")
    ph = bm.mechanism.phases[0]
    q, v = single_support_state(bm, ph.constraints,
                                {"hip_left": 0.1, "knee_left": 0.0, "shin_left": 2e-4, "hip_right": -0.3, "knee_right": 0.5},
                                {"hip_left": -0.8, "shin_left": -0.2, "hip_right": 1.2, "knee_right": -0.5})
    plant = Plant(bm, q, v)
    data = bm.create_data()
    kinds, energies, sensed = [], [], set()
    for _ in range(60):
        evs = plant.advance(np.zeros(bm.nv), 1e-3)
        kinds += [e.kind for e in evs]
        if plant.airborne and not evs:
            energies.append(energy(bm, data, *plant.canonical_state()))
            sensed.add(plant.measure().contacts)
        if plant.failed or "land" in kinds:
            break
    assert plant.failed is None
    assert kinds[:2] == ["stop_strike", "hop"] and "land" in kinds
    assert sensed == {frozenset()} and len(energies) > 10
    assert max(energies) - min(energies) < 1e-6 * abs(np.mean(energies))
    land = next(e for e in plant.events if e.kind == "land")
    lx, lz = dict(zip(land.rows, land.impulse))["toe_left.x"], dict(zip(land.rows, land.impulse))["toe_left.z"]
    assert lz > 0 and abs(lx) <= bm.friction * lz and land.energy_loss >= 0
    assert plant.measure().contacts == frozenset({"toe_left"}) and not plant.airborne


@pytest.mark.parametrize("bad", [-1e-6, math.nan, math.inf])
def test_a_bad_hop_tolerance_is_a_clear_error(bad):
    bm, q, v = _hop_strike()
    with pytest.raises(ValueError, match="hop_tol"):
        Plant(bm, q, v, PlantOptions(tol=Tolerances(hop_tol=bad)), start_phase=2)


def test_a_toe_whose_force_reaches_zero_inside_a_phase_lets_go_and_rises():
    """Unilateral contact inside a phase: the robust kneed gait's stance toe, under a knee torque
    raised tick by tick, would need a pulling force at the tick the strict plant fails it
    (``toe_lift``); the unilateral plant instead lets it go there, in the same state (no velocity
    jump, no impulse: a lift is not an impact) and it rises, airborne, with no ground force. A
    lift from which the toe does not rise (it would land at once) still fails ``toe_lift``."""
    bm = model("kneed")
    ph = read_gait(Path(__file__).resolve().parents[1] / "gaits" / "robust" / "kneed.json").phases[0]
    q, v = ph.q[172], ph.v[172]
    ik = bm.idx("knee_left")

    def run(opts, ticks, last=DT):
        p = Plant(bm, q, v, opts)
        for k in range(ticks):
            tau = ph.tau[172].copy()
            tau[ik] += 0.5 * min(k, 7)
            p.advance(tau, DT if k < ticks - 1 else last)
            if p.failed:
                break
        return p

    strict = run(PlantOptions(release_pulling_toe=False), 30)
    assert strict.failed is not None and strict.failed.name == "toe_lift:toe_left"
    t_lift = strict.failed.t
    p = run(PlantOptions(), 1 + round(t_lift / DT), last=1e-4)  # one plant step past the lift
    hop = [e for e in p.events if e.kind == "hop"]
    assert p.failed is None and len(hop) == 1 and hop[0].target == "toe_left"
    assert hop[0].t == pytest.approx(t_lift, abs=1e-12)
    assert len(hop[0].impulse) == 0 and hop[0].energy_loss == 0.0  # not an impact: v unchanged
    p = run(PlantOptions(), 1 + round(t_lift / DT) + 5)
    assert p.failed is None and p.airborne == ("toe_left",) and "toe_left" not in p.toe_forces()
    assert bm.toe_position(bm.create_data(), p.q, "toe_left")[1] > 0.0

    mid = ph.tau[172].copy()
    mid[bm.idx("hip_left")] += 8.0  # a stance toe that, let go, would go down: it lands at once
    p = Plant(bm, q, v)
    p.advance(mid, DT)
    assert p.failed is not None and p.failed.name == "toe_lift:toe_left" and "does not rise" in p.failed.message


def test_a_swing_knee_that_starts_at_rest_just_off_its_stop_is_held_there():
    """semi_telescopic's rear stop strike ends the double support and starts the next step's kneed
    swing, which ends when the new swing knee (the old rear one, locked through the double
    support) locks straight again. Locked 2.5e-8 rad off its stop, at rest, it starts the swing
    resting on its stop (held, sensed latched) within rest_tol, until its stop force would pull; held
    only within 1e-9 rad it falls back onto its stop at once and "locks": the straight swing starts
    with the toe on the ground (what made a gait 1e-8 off a walking one fall)."""
    from states import stop_strike_state

    bm = model("semi_telescopic")
    q, v = stop_strike_state(bm, 2, rate=-1.0)
    assert bm.mechanism.phases[0].end.kind == "knee_lock" and q[bm.idx("knee_left")] == 0.0
    q[bm.idx("knee_left")] = 2.5e-8  # the old rear knee, the next step's swing knee
    extend = np.zeros(bm.nv)
    extend[bm.idx("knee_left")] = -3.0  # N m, physical names: toward its stop
    plant = Plant(bm, q, v, start_phase=2)
    plant.advance(extend, 1e-3)
    kinds = [e.kind for e in plant.events]
    assert plant.failed is None and kinds[0] == "joint_stop" and "knee_lock" not in kinds
    assert plant.phase.name == "single_support_kneed" and "knee_left" in plant.measure().latched
    assert plant.q[bm.idx("knee_left")] == 2.5e-8  # held where it rests

    strict = Plant(bm, q, v, PlantOptions(tol=Tolerances(rest_tol=1e-9)), start_phase=2)
    strict.advance(extend, 1e-3)
    assert "knee_lock" in [e.kind for e in strict.events] and strict.phase.name != "single_support_kneed"
    with pytest.raises(ValueError, match="rest_tol"):
        Plant(bm, q, v, PlantOptions(tol=Tolerances(rest_tol=-1.0)), start_phase=2)
