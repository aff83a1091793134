"""The gait NLP's row families (biped.control.optimize.rows), each on its own."""

import dataclasses

import numpy as np
import pytest

from biped.control.optimize.initial_guess import kinematic_guess
from biped.control.optimize.nlp import GaitNLP, TranscriptionOptions
from biped.control.optimize.options import upgrade_option_names
from biped.control.optimize.rows import DefectRows, RowAssembler, SpeedRows
from biped.dynamics.contact import FrictionCone
from biped.dynamics.model import load_model

OPTS = TranscriptionOptions(segments=4, substeps=2)
MECHANISMS = ["kneed", "semi_compass", "springy_shin", "semi_telescopic"]


@pytest.fixture(scope="module", params=MECHANISMS)
def setup(request):
    bm = load_model(request.param)
    nlp = GaitNLP(bm, OPTS)
    return bm, nlp, nlp.with_slacks(kinematic_guess(nlp))


def _rk4_exact(nlp, z, p):
    """z with phase p's nodes after the first replaced by the RK4 integration of its segments."""
    z = z.copy()
    S = nlp.opts.segments
    T, X, U = nlp.unpack(z)[p]
    x = X[0]
    for i in range(S):
        x = nlp.rk4_segment(p, x, U[i], U[i + 1], T / S, k=nlp.stiffness(z))
        z[nlp.X_idx[p][i + 1]] = x
    return nlp.with_slacks(z)


def test_row_blocks_cover_every_row_in_order_with_their_names_and_bounds(setup):
    _bm, nlp, z = setup
    rbs = nlp.row_blocks
    assert np.array_equal(np.concatenate([rb.rows for rb in rbs]), np.arange(nlp.m))
    assert sum((rb.names for rb in rbs), []) == nlp.row_names
    c = nlp.constraints(z)
    for rb in rbs:
        assert np.array_equal(rb.values(z), c[rb.rows])
        assert np.array_equal(rb.lower, nlp.cl[rb.rows]) and np.array_equal(rb.upper, nlp.cu[rb.rows])
    fams = {rb.family for rb in rbs}
    assert {"defect", "path", "event", "impact", "map", "start", "periodic", "speed"} <= fams
    # one defect block per segment of every phase, found by phase and node
    for ph in nlp.phases:
        for i in range(nlp.opts.segments):
            (rb,) = nlp.blocks_named("defect", phase=ph.name, node=i)
            assert rb.names[0] == f"defect[{ph.name},{i}].0"
    assert len(nlp.rows_of("speed")) == 1 and nlp.row_names[nlp.rows_of("speed")[0]] == "speed"
    assert len(nlp.rows_of("no_such_family")) == 0


@pytest.mark.parametrize("mechanism", ["kneed", "springy_shin"])
def test_the_defect_family_vanishes_on_an_exact_rk4_trajectory_and_sees_a_kick(mechanism):
    bm = load_model(mechanism)
    nlp = GaitNLP(bm, OPTS)
    z = nlp.with_slacks(kinematic_guess(nlp))
    p = 0
    ph, nx = nlp.phases[p], nlp.nx
    before = [nlp.blocks_named("defect", ph.name, i)[0].values(z)[:nx] for i in range(OPTS.segments)]
    assert max(np.abs(d).max() for d in before) > 1e-3  # the guess is not a trajectory
    ze = _rk4_exact(nlp, z, p)
    for i in range(OPTS.segments):
        vals = nlp.blocks_named("defect", ph.name, i)[0].values(ze)
        assert np.abs(vals[:nx]).max() < 1e-12  # the defect
        npow = OPTS.substeps + 1 if nlp.has_power else 0
        assert np.abs(vals[nx: nx + npow * len(nlp.motor_idx[p])]).max(initial=0.0) < 1e-12  # power - (s+ - s-)
    # a kick of the last node shows in the last segment's defect only, as itself
    kicked = ze.copy()
    kicked[nlp.X_idx[p][-1][nlp.nv + 2]] += 0.01
    last = nlp.blocks_named("defect", ph.name, OPTS.segments - 1)[0].values(kicked)[:nx]
    assert last[nlp.nv + 2] == pytest.approx(0.01, abs=1e-12)
    assert np.abs(np.delete(last, nlp.nv + 2)).max() < 1e-12


def test_a_defect_family_built_on_its_own_gives_the_nlps_rows(setup):
    _bm, nlp, z = setup
    asm = RowAssembler()
    DefectRows(nlp).build(asm, 0)
    rows = np.concatenate([rb.rows for rb in nlp.blocks_named("defect", phase=nlp.phases[0].name)])
    assert asm.row_names == [nlp.row_names[r] for r in rows]
    assert np.array_equal(asm.values(z), nlp.constraints(z)[rows])
    assert np.array_equal(np.asarray(asm.cl), nlp.cl[rows])


def test_the_interior_rows_lower_bounds_are_the_floors_at_their_points():
    bm = load_model("springy_shin")
    opts = dataclasses.replace(OPTS, spring_margin=0.002, substeps=3)
    nlp = GaitNLP(bm, opts)
    fam = nlp.families["defect"]
    seen_toe = seen_spring = False
    for p, ph in enumerate(nlp.phases):
        for i in range(opts.segments):
            spec = fam.spec(p, i)
            names, lo = fam.interior_rows(p, i, spec)
            rb = nlp.blocks_named("defect", ph.name, i)[0]
            assert rb.names[-len(names):] == names if names else True
            for k in range(opts.substeps - 1):
                s = (i + (k + 1) / opts.substeps) / opts.segments
                for t in spec.toes_in:
                    floor = lo[names.index(f"inner[{ph.name},{i},{k}].{t}_z")]
                    assert floor == float(nlp.clearance_floor(ph, s))
                    seen_toe |= floor > 0
                for j in spec.shins:
                    name = bm.joint_names[j]
                    floor = lo[names.index(f"inner[{ph.name},{i},{k}].{name}_stop")]
                    assert floor == float(nlp.spring_floor(p, name, s))
                    assert lo[names.index(f"inner[{ph.name},{i},{k}].{name}_stroke")] == 0.0
                    seen_spring |= floor > 0
    assert seen_toe and seen_spring  # the test saw real floors


def test_the_start_row_is_the_stance_toes_x(setup):
    bm, nlp, z = setup
    (rb,) = nlp.blocks_named("start")
    toe = nlp.phases[0].contacts[0]
    x0 = z[nlp.X_idx[0][0]]
    assert rb.names == [f"start.{toe}.x"]
    assert rb.values(z)[0] == nlp.toe_state(x0, toe)[0][0]
    shifted = z.copy()
    shifted[nlp.X_idx[0][0][bm.idx("base_x")]] += 0.1
    assert rb.values(shifted)[0] == pytest.approx(rb.values(z)[0] + 0.1, abs=1e-12)
    assert rb.lower[0] == rb.upper[0] == 0.0


def test_periodicity_rows_are_zero_on_a_state_and_its_relabelled_copy(setup):
    bm, nlp, z = setup
    P, nv = len(nlp.phases), nlp.nv
    (rb,) = nlp.blocks_named("periodic")
    xe = z[nlp.X_idx[P - 1][-1]]
    v_plus, _ = nlp.event_velocity(P - 1, xe)
    q1, v1 = bm.swap_state(xe[:nv], v_plus)
    zp = z.copy()
    zp[nlp.X_idx[0][0]] = np.concatenate([q1, v1])
    assert np.array_equal(rb.values(zp), np.zeros(len(rb.rows)))
    # base_x is not held (it is the stride); any other entry is, as start - relabelled end
    ib = bm.idx("base_x")
    moved = zp.copy()
    moved[nlp.X_idx[0][0][ib]] += 0.3
    assert np.array_equal(rb.values(moved), np.zeros(len(rb.rows)))
    k = bm.idx("hip_left")
    moved = zp.copy()
    moved[nlp.X_idx[0][0][k]] += 0.02
    vals = rb.values(moved)
    assert vals[rb.names.index(f"periodic.{k}")] == pytest.approx(-0.02, abs=1e-15)
    assert np.count_nonzero(vals) == 1


def test_event_map_rows_are_zero_when_the_next_phase_starts_from_the_map(setup):
    _bm, nlp, z = setup
    nv = nlp.nv
    for p, ph in enumerate(nlp.phases[:-1]):
        (rb,) = nlp.blocks_named("map", phase=ph.name)
        xe = z[nlp.X_idx[p][-1]]
        zp = z.copy()
        zp[nlp.X_idx[p + 1][0]] = np.concatenate([xe[:nv], nlp.event_velocity(p, xe)[0]])
        assert np.array_equal(rb.values(zp), np.zeros(nlp.nx))
    assert not nlp.blocks_named("map", phase=nlp.phases[-1].name)  # periodicity closes the step


def test_the_speed_row_is_linear_with_the_expected_coefficients(setup):
    bm, nlp, z = setup
    (rb,) = nlp.blocks_named("speed")
    cols, lin = SpeedRows(nlp).coefficients()
    P = len(nlp.phases)
    ib = bm.idx("base_x")
    assert np.array_equal(cols, [nlp.X_idx[-1][-1][ib], nlp.X_idx[0][0][ib], *nlp.T_idx])
    assert np.array_equal(lin, [[1.0, -1.0] + [-OPTS.speed] * P])
    assert np.array_equal(rb.parts[0].linear, lin)
    stride = z[nlp.X_idx[-1][-1][ib]] - z[nlp.X_idx[0][0][ib]]
    assert rb.values(z)[0] == pytest.approx(stride - OPTS.speed * sum(z[t] for t in nlp.T_idx), abs=1e-14)
    # linear: the value of a combination is the combination of the values
    z2 = z + 0.1
    assert rb.values(0.3 * z + 0.7 * z2)[0] == pytest.approx(0.3 * rb.values(z)[0] + 0.7 * rb.values(z2)[0],
                                                             abs=1e-14)


def test_the_cone_rows_are_non_negative_exactly_inside_the_held_cone():
    cone = FrictionCone(0.8, 0.05)
    rng = np.random.default_rng(3)
    for fx, fz in rng.uniform(-10, 10, size=(500, 2)):
        rows = cone.rows(fx, fz)
        assert (min(rows) >= 0.0) == (cone.contains(fx, fz) and fz >= 0)
    # on the cone's edge both ways
    assert min(cone.rows(0.76 * 5.0, 5.0)) == 0.0 and min(cone.rows(0.77 * 5.0, 5.0)) < 0.0


def test_the_nlps_path_rows_hold_the_forces_in_its_cone(setup):
    bm, nlp, z = setup
    assert nlp.cone == FrictionCone(bm.friction, OPTS.friction_margin)
    assert nlp.mu == bm.friction * (1.0 - OPTS.friction_margin)
    checked = 0
    for p, ph in enumerate(nlp.phases):
        for rb in nlp.blocks_named("path", phase=ph.name):
            i = rb.node
            f = nlp.forces(p, z[nlp.X_idx[p][i]], z[nlp.U_idx[p][i]], nlp.stiffness(z))
            vals = rb.values(z)
            for k, toe in enumerate(ph.constraints.contacts):
                fx, fz = f[2 * k], f[2 * k + 1]
                plus = vals[rb.names.index(f"cone+[{ph.name},{i}].{toe}")]
                minus = vals[rb.names.index(f"cone-[{ph.name},{i}].{toe}")]
                assert (plus, minus) == nlp.cone.rows(fx, fz)
                assert (min(plus, minus) >= 0.0) == nlp.cone.contains(fx, fz)
                checked += 1
    assert checked > 0


def test_impact_rows_floor_the_held_toes_and_hold_the_new_toe_in_the_cone(setup):
    bm, nlp, z = setup
    for p, ph in enumerate(nlp.phases):
        blocks = nlp.blocks_named("impact", phase=ph.name)
        if ph.end.kind == "take_off":
            assert not blocks
            continue
        (rb,) = blocks
        v_plus, res = nlp.event_velocity(p, z[nlp.X_idx[p][-1]])
        vals = rb.values(z)
        for toe in bm.mechanism.impact_constraints(p).contacts:
            r = rb.names.index(f"impulse_z[{ph.name}].{toe}")
            lx, lz = res.toe_impulse(toe)
            assert vals[r] == lz
            assert rb.lower[r] == (nlp.impulse_floor if ph.end.kind == "touch_down" else -OPTS.strike_pull_tol)
            if ph.end.kind == "touch_down" and toe == ph.end.target:
                assert (vals[r + 1], vals[r + 2]) == nlp.cone.rows(lx, lz)


def test_event_rows_put_the_touch_down_toe_on_the_ground(setup):
    _bm, nlp, z = setup
    for p, ph in enumerate(nlp.phases):
        (rb,) = nlp.blocks_named("event", phase=ph.name)
        if ph.end.kind == "touch_down":
            pos, vel = nlp.toe_state(z[nlp.X_idx[p][-1]], ph.end.target)
            assert list(rb.values(z)[:2]) == [pos[1], -vel[1]]
            assert list(rb.lower) == [0.0, 0.0] and list(rb.upper) == [0.0, np.inf]


def test_push_rows_use_the_push_cone():
    from biped.dynamics.impact import push_response

    bm = load_model("kneed")
    nlp = GaitNLP(bm, dataclasses.replace(OPTS, push_ready=0.1))
    assert nlp.push_cone == FrictionCone(bm.friction, 0.1)
    z = nlp.with_slacks(kinematic_guess(nlp))
    rbs = nlp.blocks_named("push_ready")
    single = [ph for ph in nlp.phases if len(ph.constraints.contacts) == 1]
    assert len(rbs) == len(single) * (OPTS.segments + 1)
    for rb in rbs:
        p = [ph.name for ph in nlp.phases].index(rb.phase)
        cs = nlp.phases[p].constraints
        r = push_response(bm, nlp.data, z[nlp.X_idx[p][rb.node]][: nlp.nv], cs, cs.contacts[0])
        assert list(rb.values(z)) == [*nlp.push_cone.rows(*r.held), -r.free_vz]
    assert not GaitNLP(bm, OPTS).blocks_named("push_ready")


def test_released_knees_must_flex():
    bm = load_model("semi_compass")
    nlp = GaitNLP(bm, OPTS)
    z = nlp.with_slacks(kinematic_guess(nlp))
    rbs = nlp.blocks_named("release")
    assert rbs  # semi_compass unlocks its swing knee
    for rb in rbs:
        p = [ph.name for ph in nlp.phases].index(rb.phase)
        qdd = nlp.xdot(p, z[nlp.X_idx[p][0]], z[nlp.U_idx[p][0]], nlp.stiffness(z))[nlp.nv:]
        knees = [n.split("].", 1)[1] for n in rb.names]
        assert np.array_equal(rb.values(z), qdd[[bm.idx(j) for j in knees]])
        assert np.all(rb.lower == OPTS.release_acceleration)


def test_the_old_name_of_impulse_floor_is_read_from_records():
    assert upgrade_option_names({"impulse_margin": 1e-4, "swing_clearance": 0.0}) == {
        "impulse_floor": 1e-4, "swing_clearance": 0.0}
    assert upgrade_option_names({"impulse_margin": 1.0, "impulse_floor": 2.0}) == {"impulse_floor": 2.0}
    with pytest.raises(TypeError):
        TranscriptionOptions(impulse_margin=1e-4)
