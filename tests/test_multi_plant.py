"""One gait for several mass scales: layout, coupling rows, and the physics of a mass scale.

The invariant used: scaling every link's mass and inertia by s scales M, the bias forces and
gravity by s, so a rigid robot (no springs) follows the same motion under s times the torques
with s times the ground forces, and its impacts (velocity maps) are unchanged. A spring's force
does not scale: the springy mechanisms' motion changes with s, which is what the coupled NLP is for.
"""

import numpy as np
import pytest

from biped.control.optimize.initial_guess import kinematic_guess
from biped.control.optimize.multi_plant import (
    MultiPlantNLP,
    check_mass_scales,
    mass_scaled_models,
    multi_plant_factory,
    parse_mass_scales,
)
from biped.control.optimize.nlp import GaitNLP, TranscriptionOptions
from biped.dynamics.model import load_model

OPTS = TranscriptionOptions(segments=4, substeps=2, torque_weight=1e-2)


def _start(nlp: GaitNLP, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    z = kinematic_guess(nlp)
    for p in range(len(nlp.phases)):
        z[nlp.U_idx[p]] = rng.uniform(-2, 2, z[nlp.U_idx[p]].shape)
    return z


@pytest.fixture(scope="module", params=["kneed", "semi_telescopic"])
def multi(request):
    bm = load_model(request.param)
    mp = multi_plant_factory(bm, (0.9, 1.1))(OPTS)
    single = mp.nominal
    return mp, single, _start(single)


def test_scales_are_checked_and_the_nominal_added():
    assert check_mass_scales([1.1, 0.9]) == (0.9, 1.0, 1.1)
    assert parse_mass_scales("0.95") == (0.95, 1.0)
    for bad in ("", "a,b", "0.9,-1", "0.9,0.9", "nan"):
        with pytest.raises(ValueError, match="mass.scales"):
            parse_mass_scales(bad)
    bm = load_model("kneed")
    with pytest.raises(ValueError, match="nominal"):
        MultiPlantNLP(mass_scaled_models(bm, (0.9, 1.1)), (0.9, 1.1), OPTS)
    with pytest.raises(ValueError, match="shared"):
        MultiPlantNLP(mass_scaled_models(bm, (0.9, 1.0)), (0.9, 1.0), OPTS, shared="stance")
    with pytest.raises(ValueError, match="weights"):
        MultiPlantNLP(mass_scaled_models(bm, (0.9, 1.0)), (0.9, 1.0), OPTS, weights=(1.0, -1.0))


def test_members_are_the_mass_scaled_robots():
    bm = load_model("semi_telescopic")
    models = mass_scaled_models(bm, (0.9, 1.0, 1.1))
    assert models[1] is bm
    for s, m in zip((0.9, 1.0, 1.1), models):
        assert m.total_mass == pytest.approx(s * bm.total_mass, rel=1e-12)
        assert [sp.stiffness for sp in m.springs] == [sp.stiffness for sp in bm.springs]  # springs as built


def test_layout_bounds_and_sparsity(multi):
    mp, single, _ = multi
    assert mp.n == 3 * single.n and mp.m == 3 * single.m + mp.n_coupling
    rows, cols = mp.jacobianstructure()
    assert len(set(zip(rows.tolist(), cols.tolist()))) == len(rows), "duplicate Jacobian entries"
    assert rows.max() < mp.m and cols.max() < mp.n and len(mp.row_names) == mp.m
    for k in range(3):
        sl = slice(mp.offsets[k], mp.offsets[k + 1])
        assert np.array_equal(mp.lower[sl], mp.members[k].lower) and np.array_equal(mp.upper[sl], mp.members[k].upper)


def test_shared_variables_are_durations_and_interior_single_support_joints(multi):
    mp, single, _ = multi
    idx, names = mp.shared_variables()
    bm, S = single.bm, single.opts.segments
    durations = [single.T_idx[p] for p in range(len(single.phases)) if not single.instant[p]]
    assert [i for i in idx if i in single.T_idx] == durations
    for i, name in zip(idx, names):
        if name.startswith("q["):
            phase, node = name[2:].split("]")[0].split(",")
            p = [ph.name for ph in single.phases].index(phase)
            ph = single.phases[p]
            joint = name.split("].", 1)[1]
            assert 1 <= int(node) < S, "no coupling at a phase's first or last node"
            assert len(ph.contacts) == 1 and joint not in ph.locked
            assert bm.idx(joint) in bm.motor_indices
            assert i == single.X_idx[p][int(node)][bm.idx(joint)]
    assert mp.n_coupling == 2 * len(idx)


def test_what_each_sharing_mode_shares():
    """"swing": only joints of a leg off the ground; "all": double support's joints too; every
    mode shares the durations and never a phase's end nodes."""
    bm = load_model("semi_telescopic")
    models = mass_scaled_models(bm, (0.9, 1.0))
    sets = {mode: MultiPlantNLP(models, (0.9, 1.0), OPTS, shared=mode).shared_variables()[1]
            for mode in ("motors", "all", "swing")}
    phase_of = {n: n[2:].split(",")[0] for names in sets.values() for n in names if n.startswith("q[")}
    ds = [p.name for p in bm.mechanism.phases if len(p.contacts) == 2]
    assert ds and not any(phase_of[n] in ds for n in sets["motors"] if n in phase_of)
    assert any(phase_of[n] in ds for n in sets["all"] if n in phase_of)
    assert set(sets["motors"]) < set(sets["all"]) and set(sets["swing"]) < set(sets["motors"])
    assert all(n.endswith("_right") for n in sets["swing"] if n.startswith("q["))  # the stance leg is left
    for names in sets.values():  # besides the joints: every phase's duration (no instants here)
        assert {n for n in names if not n.startswith("q[")} == {f"T[{p.name}]" for p in bm.mechanism.phases}


def test_replicated_gait_satisfies_the_coupling_and_its_jacobian_is_exact(multi):
    mp, single, z1 = multi
    z = mp.with_slacks(z1, single)
    c = mp.constraints(z)
    coupling = slice(mp.row_offsets[-1], mp.m)
    assert np.max(np.abs(c[coupling])) == 0.0
    for k, mb in enumerate(mp.members):  # each member's rows are its own NLP's
        assert np.array_equal(c[mp.row_offsets[k]: mp.row_offsets[k + 1]], mb.constraints(mp.member_z(z, k)))
    # the coupling block of the Jacobian against finite differences of the rows
    rng = np.random.default_rng(1)
    zp = z + 1e-3 * rng.standard_normal(mp.n)
    J = np.zeros((mp.m, mp.n))
    rows, cols = mp.jacobianstructure()
    np.add.at(J, (rows, cols), mp.jacobian(zp))
    for j in rng.choice(mp.n, 30, replace=False):
        e = np.zeros(mp.n)
        e[j] = 1e-6
        fd = (mp.constraints(zp + e) - mp.constraints(zp - e)) / 2e-6
        assert np.allclose(J[coupling, j], fd[coupling], atol=1e-9)


def test_objective_is_the_weighted_mean_of_the_members(multi):
    mp, single, z1 = multi
    z = mp.with_slacks(z1, single)
    vals = [mb.objective(mp.member_z(z, k)) for k, mb in enumerate(mp.members)]
    assert mp.objective(z) == pytest.approx(np.mean(vals), rel=1e-12)
    g = mp.gradient(z)
    for k, mb in enumerate(mp.members):
        assert np.allclose(g[mp.offsets[k]: mp.offsets[k + 1]], mb.gradient(mp.member_z(z, k)) / 3.0)
    assert mp.cot_on_nodes(z) == single.cot_on_nodes(mp.member_z(z))


def _defects(nlp: GaitNLP, z: np.ndarray) -> np.ndarray:
    c = nlp.constraints(z)
    return np.array([c[i] for i, n in enumerate(nlp.row_names) if n.startswith(("defect[", "map[", "periodic."))])


def _heavier_with_scaled_torques(mechanism: str, s: float = 1.1):
    """(nominal NLP, x s member's NLP, a nominal point, the same point with s times the torques)."""
    mp = multi_plant_factory(load_model(mechanism), (s,))(TranscriptionOptions(segments=4, substeps=2, cot_weight=0.0))
    nominal, heavy = mp.nominal, mp.members[1 - mp.nominal_index]
    z = _start(nominal)
    zs = z.copy()
    for p in range(len(nominal.phases)):
        zs[nominal.U_idx[p]] *= s
    return nominal, heavy, z, zs


def test_a_rigid_robot_follows_the_same_motion_under_scaled_torques():
    """kneed x1.1: the nominal's states with 1.1 times its torques leave every defect, impact map
    and periodicity row as the nominal's (an independent check of the scaled model and the NLP)."""
    nominal, heavy, z, zs = _heavier_with_scaled_torques("kneed")
    d0, d1 = _defects(nominal, z), _defects(heavy, zs)
    assert np.max(np.abs(d0)) > 1e-2  # a guess, not a gait: the comparison is not trivially 0 = 0
    assert np.allclose(d1, d0, atol=1e-9)
    # the ground forces scale by the same factor, so the cone rows' ratios do not change
    c0, c1 = nominal.constraints(z), heavy.constraints(zs)
    fz = [i for i, n in enumerate(nominal.row_names) if n.startswith("fz[") or ".fz." in n]
    assert fz and np.allclose(c1[fz], 1.1 * c0[fz], rtol=1e-8, atol=1e-9)


def test_a_springy_robot_does_not():
    """semi_telescopic x1.1: the springs' forces do not scale, so the same motion under 1.1 times
    the torques leaves defects the nominal does not have (why the members need their own states)."""
    nominal, heavy, z, zs = _heavier_with_scaled_torques("semi_telescopic")
    assert np.max(np.abs(_defects(heavy, zs) - _defects(nominal, z))) > 1e-3


@pytest.mark.slow
def test_a_rigid_robots_gait_for_lighter_plants_is_its_own_optimum(tmp_path):
    """kneed for x0.9 and x1: its stance joints fix the whole single-support motion, and x0.9 can
    follow any nominal motion with 0.9 times the torques (inside the limits the nominal meets) at
    the same COT. So in the coupled solve (from gaits/kneed.json, min_cot at 8 substeps) the light
    member's COT is at most the nominal's (its own parts, double support and the phase ends, may
    use the torque the nominal's 10 N m limit leaves it), and its single-support configuration,
    base included (held by the stance toe through its dynamics), is the nominal's."""
    from biped.control.formats.gait import read_gait
    from biped.control.optimize.initial_guess import guess_from_gait
    from biped.control.optimize.solve import optimize_gait, select_stages

    bm = load_model("kneed")
    stages = select_stages(["min_cot"], substeps=8)
    opts = TranscriptionOptions(segments=10, substeps=8, impulse_floor=1e-4, swing_clearance=0.0)
    first = GaitNLP(bm, opts)
    make = multi_plant_factory(bm, (0.9,))
    z0 = make(opts).with_slacks(guess_from_gait(first, read_gait("gaits/kneed.json")), first)
    mp, z, results = optimize_gait(bm, opts, stages=stages, z0=z0, checkpoint_dir=tmp_path, progress=None,
                                   make_nlp=make)
    assert results[-1].success and mp.violation(z) < 1e-8
    cots = mp.member_cots(z)
    assert cots[0.9] <= cots[1.0] * (1.0 + 1e-3)
    light, nominal = (mp.member_z(z, k) for k in (0, 1))
    for p, ph in enumerate(mp.phases):
        if len(ph.contacts) == 1:
            X = mp.nominal.X_idx[p][1:-1, : mp.nv]
            assert np.allclose(light[X], nominal[X], atol=1e-5)
    assert list(tmp_path.glob("kneed.mass-0.9-1.*.npz")), "checkpoints named by the scales"
    # the light member as a gait file's member (biped optimize writes them): replayed open loop
    # on the x0.9 robot through the hybrid simulator, it completes the step at its own phase times
    from biped.control.formats.gait import gait_from_dict, member_gaits
    from biped.control.open_loop.gait import GaitReplay
    from biped.control.optimize.export import export_gait, export_members
    from biped.dynamics.replay import simulate

    g, nominal_defect = export_gait(mp.nominal, nominal, "robots/urdf/kneed.urdf")
    g.extra["members"], defect = export_members(mp, z, "robots/urdf/kneed.urdf")
    assert defect < max(2 * nominal_defect, 1e-8)  # the shooting integrator's, as the nominal's
    (s, lg), = [m for m in member_gaits(gait_from_dict(g.to_dict())) if m[0] != 1.0]
    robot = mass_scaled_models(bm, [s])[0]
    replay = GaitReplay(robot, lg)
    res = simulate(robot, *replay.initial_state(), replay, steps=1)
    assert s == 0.9 and res.steps_completed == 1 and not res.flags
    assert [e.t for e in res.events] == pytest.approx([p.t[-1] for p in lg.phases], abs=1e-3)


def test_holding_the_nominal_fixes_its_durations_and_torques_only(multi):
    """``hold_nominal`` (``biped optimize --hold-nominal``): the nominal's phase durations and node
    torques get equal bounds at the given values; its states and every other member stay free."""
    mp0, single, z = multi
    mp = multi_plant_factory(mp0.bm, (0.9, 1.1), hold=[(T, U) for T, _, U in single.unpack(z)])(OPTS)
    assert mp.tag == mp0.tag + "-held"
    o = mp.offsets[mp.nominal_index]
    fixed = np.zeros(mp.n, dtype=bool)
    for p, (T, _, U) in enumerate(single.unpack(z)):
        fixed[o + single.U_idx[p]] = True
        fixed[o + single.T_idx[p]] = True
        assert mp.lower[o + single.T_idx[p]] == mp.upper[o + single.T_idx[p]] == pytest.approx(
            min(max(T, mp0.lower[o + single.T_idx[p]]), mp0.upper[o + single.T_idx[p]]))
        assert np.array_equal(mp.lower[o + single.U_idx[p]], np.clip(U, -mp.bm.torque_limit, mp.bm.torque_limit))
    assert np.array_equal(mp.lower[fixed], mp.upper[fixed])
    assert np.array_equal(mp.lower[~fixed], mp0.lower[~fixed]) and np.array_equal(mp.upper[~fixed], mp0.upper[~fixed])
    with pytest.raises(ValueError, match="phases given"):
        mp.hold_nominal([])
    T, _, U = single.unpack(z)[0]
    with pytest.raises(ValueError, match="torques are"):
        mp.hold_nominal([(T, U[:-1])] + [(T, U) for T, _, U in single.unpack(z)[1:]])
