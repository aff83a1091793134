"""Physics invariants of the Pinocchio model, checked against an independent planar Lagrangian.

The reference (``tests/lagrangian.py``) is written from the parameter values and the frame
conventions only; Pinocchio is never used to compute it.
"""

from __future__ import annotations

import copy
import tomllib
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from lagrangian import SPRINGY, PlanarBiped, joint_names

from biped.dynamics.constraints import dof
from biped.dynamics.initial import stance_state
from biped.dynamics.model import TOES, BipedModel, StateError, load_model
from biped.robots.mechanisms import PHASES_DIR, ScheduleError, schedule_from_dict

ALL = ("kneed", "springy_shin", "semi_telescopic", "semi_compass")
N_STATES = 4


@pytest.fixture(scope="module", params=ALL)
def bm(request) -> BipedModel:
    return load_model(request.param)


@pytest.fixture(scope="module")
def ref(bm) -> PlanarBiped:
    return PlanarBiped(bm.params, bm.name)


def random_state(bm: BipedModel, rng: np.random.Generator, vscale: float = 2.0):
    """A generic (q, v) inside the joint limits: no special angles, nonzero everything."""
    q = np.zeros(bm.nv)
    for name, i in bm.index.items():
        if name.startswith("base_"):
            q[i] = rng.uniform(-0.5, 0.5) + (0.4 if name == "base_z" else 0.0)
        elif name.startswith("hip_"):
            q[i] = rng.uniform(-1.2, 1.2)
        elif name.startswith("knee_"):
            q[i] = rng.uniform(0.1, 2.0)
        elif name.startswith("shin_"):
            q[i] = rng.uniform(0.0, bm.params.springy_shin.stroke)
        else:  # pragma: no cover
            raise AssertionError(name)
    v = vscale * rng.normal(size=bm.nv)
    return q, v


def states(bm, seed=0, n=N_STATES, vscale=2.0):
    rng = np.random.default_rng(seed + ALL.index(bm.name))
    return [random_state(bm, rng, vscale) for _ in range(n)]


def rel_err(a, b) -> float:
    return float(np.max(np.abs(a - b)) / max(np.max(np.abs(b)), 1e-300))


def test_lagrangian_helper_is_imported_from_tests_dir():
    """No conftest or __init__: pytest's rootdir insertion puts tests/ on sys.path."""
    import lagrangian

    assert Path(lagrangian.__file__).resolve() == Path(__file__).resolve().with_name("lagrangian.py")
    assert not Path(__file__).with_name("__init__.py").exists()  # rootdir insertion needs no package


# ---- model basics -------------------------------------------------------------------------
def test_joint_order_and_sizes(bm):
    assert bm.joint_names == joint_names(bm.name)
    assert bm.nv == bm.model.nq == (8 if bm.name in SPRINGY else 6)
    assert abs(bm.total_mass - 4.076) < 1e-12
    assert np.array_equal(bm.model.gravity.linear, np.array([0.0, 0.0, -9.81]))
    assert set(bm.toe_frame) == set(TOES)


def test_mass_matrix_symmetric_positive_definite(bm):
    data = bm.create_data()
    for q, _ in states(bm, n=6):
        M = pin.crba(bm.model, data, q).copy()
        assert np.allclose(M, M.T, rtol=0, atol=1e-14), "crba is not symmetric"
        ev = np.linalg.eigvalsh(M)
        assert ev.min() > 0, f"{bm.name}: M not positive definite at q={q}: eigenvalues {ev}"


# ---- independent kinematics ---------------------------------------------------------------
def test_toe_positions_match_independent_fk(bm, ref):
    data = bm.create_data()
    half = bm.params.visual.hip_half_width
    for q, _ in states(bm, n=6):
        pin.forwardKinematics(bm.model, data, q)
        pin.updateFramePlacements(bm.model, data)
        for side, y in (("left", half), ("right", -half)):
            p = data.oMf[bm.model.getFrameId(f"toe_{side}")].translation
            mine = ref.toe(q, side)
            assert abs(p[0] - mine[0]) < 1e-12 and abs(p[2] - mine[1]) < 1e-12, (side, p, mine)
            assert abs(p[1] - y) < 1e-12  # lateral offset only
            assert np.allclose(bm.toe_position(data, q, f"toe_{side}"), mine, atol=1e-12)
            knee = data.oMi[bm.model.getJointId(f"knee_{side}")].translation
            assert np.allclose(knee[[0, 2]], ref.knee(q, side), atol=1e-12)


def test_toe_position_simple_poses(bm):
    """Hand-computed poses: straight leg down, and thigh horizontal forward with shin straight down."""
    data = bm.create_data()
    th, sh = bm.params.thigh.length, bm.params.shin.length
    q = np.zeros(bm.nv)
    q[bm.idx("base_z")] = 1.0
    assert np.allclose(bm.toe_position(data, q, "toe_left"), [0.0, 1.0 - th - sh], atol=1e-15)
    q[bm.idx("hip_left")] = np.pi / 2
    q[bm.idx("knee_left")] = np.pi / 2
    assert np.allclose(bm.toe_position(data, q, "toe_left"), [th, 1.0 - sh], atol=1e-15)
    if bm.name in SPRINGY:
        q[bm.idx("shin_left")] = 0.03
        assert np.allclose(bm.toe_position(data, q, "toe_left"), [th, 1.0 - sh + 0.03], atol=1e-15)


# ---- energies ---------------------------------------------------------------------------
def test_energies_match_independent_lagrangian(bm, ref):
    data = bm.create_data()
    for q, v in states(bm, seed=10):
        T = pin.computeKineticEnergy(bm.model, data, q, v)
        assert abs(T - ref.kinetic(q, v)) < 1e-9 * max(1.0, T)
        V = pin.computePotentialEnergy(bm.model, data, q) + bm.spring_energy(q)
        assert abs(V - ref.potential(q)) < 1e-12 * max(1.0, abs(V))
        assert abs(bm.spring_energy(q) - ref.spring_energy(q)) < 1e-15
        if bm.name in SPRINGY:
            assert bm.spring_energy(q) > 0


# ---- mass matrix and bias forces ------------------------------------------------------------
def test_mass_matrix_matches_independent_lagrangian(bm, ref):
    data = bm.create_data()
    for q, _ in states(bm, seed=20):
        M = pin.crba(bm.model, data, q).copy()
        assert rel_err(ref.mass_matrix(q), M) < 1e-7
        assert rel_err(ref.mass_matrix_polarized(q), M) < 1e-7


def test_bias_forces_match_independent_lagrangian(bm, ref):
    assert bm.params.springy_shin.damping == 0.0  # the Lagrangian below has no damping
    data = bm.create_data()
    zero = np.zeros(bm.nv)
    for q, v in states(bm, seed=30):
        nle = pin.nonLinearEffects(bm.model, data, q, v) - bm.spring_force(q, v)
        h = ref.bias(q, v)
        assert np.max(np.abs(h - nle)) < 1e-5, (h, nle)
        # the velocity-dependent part alone (gravity dominates the sum)
        nle0 = pin.nonLinearEffects(bm.model, data, q, zero) - bm.spring_force(q, zero)
        h0 = ref.bias(q, zero)
        assert np.max(np.abs(h0 - nle0)) < 1e-5
        assert np.max(np.abs((h - h0) - (nle - nle0))) < 1e-5
        assert np.max(np.abs(nle - nle0)) > 1e-2  # the Coriolis part is really exercised


def test_rnea_and_aba_consistent_with_crba_and_nle(bm):
    data = bm.create_data()
    rng = np.random.default_rng(40)
    for q, v in states(bm, seed=40):
        M = pin.crba(bm.model, data, q).copy()
        nle = pin.nonLinearEffects(bm.model, data, q, v).copy()
        a = rng.normal(size=bm.nv)
        tau = pin.rnea(bm.model, data, q, v, a).copy()
        assert np.allclose(tau, M @ a + nle, rtol=0, atol=1e-10)
        tau2 = rng.normal(size=bm.nv)
        acc = pin.aba(bm.model, data, q, v, tau2).copy()
        assert np.allclose(M @ acc + nle, tau2, rtol=0, atol=1e-10)
        assert np.allclose(acc, np.linalg.solve(M, tau2 - nle), rtol=1e-9, atol=1e-9)


def _fd(f, x, eps=1e-6):
    cols = []
    for i in range(len(x)):
        dx = np.zeros(len(x))
        dx[i] = eps
        cols.append((f(x + dx) - f(x - dx)) / (2 * eps))
    return np.array(cols).T


def test_aba_derivatives_match_finite_differences(bm):
    data, fd_data = bm.create_data(), bm.create_data()
    rng = np.random.default_rng(50)
    for q, v in states(bm, seed=50, n=2):
        tau = rng.normal(size=bm.nv)
        dq, dv, dtau = (np.array(x, copy=True) for x in pin.computeABADerivatives(bm.model, data, q, v, tau))
        aba = lambda q_, v_, t_: pin.aba(bm.model, fd_data, q_, v_, t_).copy()  # noqa: E731
        # nq == nv and every joint is 1-DOF Euclidean: q + dq is the integration
        assert rel_err(dq, _fd(lambda x: aba(x, v, tau), q)) < 1e-5
        assert rel_err(dv, _fd(lambda x: aba(q, x, tau), v)) < 1e-5
        assert rel_err(dtau, _fd(lambda x: aba(q, v, x), tau)) < 1e-5
        assert rel_err(dtau, np.linalg.inv(pin.crba(bm.model, fd_data, q))) < 1e-9


def test_rnea_derivatives_match_finite_differences(bm):
    data, fd_data = bm.create_data(), bm.create_data()
    rng = np.random.default_rng(60)
    for q, v in states(bm, seed=60, n=2):
        a = rng.normal(size=bm.nv)
        dq, dv, da = (np.array(x, copy=True) for x in pin.computeRNEADerivatives(bm.model, data, q, v, a))
        rnea = lambda q_, v_, a_: pin.rnea(bm.model, fd_data, q_, v_, a_).copy()  # noqa: E731
        assert rel_err(dq, _fd(lambda x: rnea(x, v, a), q)) < 1e-5
        assert rel_err(dv, _fd(lambda x: rnea(q, x, a), v)) < 1e-5
        da = np.triu(da) + np.triu(da, 1).T  # Pinocchio may fill only the upper triangle of M
        assert rel_err(da, _fd(lambda x: rnea(q, v, x), a)) < 1e-5


# ---- relabelling ---------------------------------------------------------------------------
def test_joint_names_left_right_differ_by_suffix_only(bm):
    left = [n[: -len("_left")] for n in bm.joint_names if n.endswith("_left")]
    right = [n[: -len("_right")] for n in bm.joint_names if n.endswith("_right")]
    assert left == right and len(left) == (3 if bm.name in SPRINGY else 2)
    assert [n for n in bm.joint_names if not n.endswith(("_left", "_right"))] == ["base_x", "base_z"]
    assert bm.model.getFrameId("toe_left") != bm.model.getFrameId("toe_right")


def test_swap_state(bm):
    data = bm.create_data()
    for q, v in states(bm, seed=70):
        q2, v2 = bm.swap_state(q, v)
        assert not np.allclose(q2, q)  # generic state: the swap really moves values
        q3, v3 = bm.swap_state(q2, v2)
        assert np.array_equal(q3, q) and np.array_equal(v3, v)
        # the relabelled robot is the same physical robot
        for a, b in (("toe_left", "toe_right"), ("toe_right", "toe_left")):
            assert np.allclose(bm.toe_position(data, q2, a), bm.toe_position(data, q, b), atol=1e-14)
        assert q2[bm.idx("hip_left")] == q[bm.idx("hip_right")]
        assert v2[bm.idx("knee_right")] == v[bm.idx("knee_left")]
        T = pin.computeKineticEnergy(bm.model, data, q, v)
        assert abs(pin.computeKineticEnergy(bm.model, data, q2, v2) - T) < 1e-12 * max(1.0, T)
        P = bm.swap_permutation
        M = pin.crba(bm.model, data, q).copy()
        assert np.allclose(pin.crba(bm.model, data, q2), M[np.ix_(P, P)], atol=1e-14)
        # shift_x moves the base back
        q4, _ = bm.swap_state(q, v, shift_x=0.25)
        assert abs(q4[bm.idx("base_x")] - (q[bm.idx("base_x")] - 0.25)) < 1e-15


# ---- degrees of freedom of each phase -------------------------------------------------------
EXPECTED_DOF = {
    "kneed": {"single_support": 4, "double_support": 2},
    "springy_shin": {"single_support": 5, "double_support": 4},
    "semi_telescopic": {"single_support_kneed": 4, "single_support_straight": 3, "double_support": 2},
    "semi_compass": {"single_support_kneed": 3, "single_support_straight": 2},
}


def test_phase_dof(bm):
    phases = bm.mechanism.phases
    assert [ph.name for ph in phases] == list(EXPECTED_DOF[bm.name])
    data = bm.create_data()
    generic = {"hip_left": -0.31, "knee_left": 0.27, "hip_right": 0.44, "knee_right": 0.93}
    if bm.name in SPRINGY:
        generic |= {"shin_left": 0.013, "shin_right": 0.021}
    for ph in phases:
        if len(ph.contacts) == 1:
            q, v = stance_state(bm, generic, toe=ph.contacts[0], x_toe=0.1)
            assert abs(bm.toe_position(data, q, ph.contacts[0])[1]) < 1e-12  # toe on the ground
        else:
            q = np.zeros(bm.nv)
            for name, val in generic.items():
                q[bm.idx(name)] = val
            q[bm.idx("base_z")] = 0.4
        got = dof(bm, data, q, ph.constraints)
        assert got == EXPECTED_DOF[bm.name][ph.name], f"{bm.name}/{ph.name}: {got} DOF"
        assert got == bm.nv - ph.constraints.rows  # full-rank constraints at a generic q


# ---- errors --------------------------------------------------------------------------------
def test_load_model_unknown_mechanism():
    with pytest.raises(ValueError) as exc:
        load_model("nonsense")
    msg = str(exc.value)
    assert "nonsense" in msg
    for m in ALL:
        assert m in msg


def test_check_state(bm):
    q = np.zeros(bm.nv)
    v = np.zeros(bm.nv)
    q_ok, v_ok = bm.check_state(list(q), v)
    assert isinstance(q_ok, np.ndarray) and q_ok.dtype == float and v_ok.shape == (bm.nv,)
    assert bm.check_state(q)[1] is None
    bad = q.copy()
    bad[bm.idx("knee_right")] = np.nan
    with pytest.raises(StateError, match="knee_right"):
        bm.check_state(bad, v)
    with pytest.raises(StateError):
        bm.check_state(np.zeros(bm.nv + 1), v)
    with pytest.raises(StateError):
        bm.check_state(np.zeros((bm.nv, 1)))
    badv = v.copy()
    badv[0] = np.inf
    with pytest.raises(StateError, match="base_x"):
        bm.check_state(q, badv)
    with pytest.raises(StateError):
        bm.check_state(q, np.zeros(bm.nv - 1))
    assert issubclass(StateError, ValueError)


# ---- phase schedules -------------------------------------------------------------------------
def _raw_schedule(mech: str) -> dict:
    return tomllib.loads((PHASES_DIR / f"{mech}.toml").read_text())


def _schedule(mech: str, raw: dict):
    return schedule_from_dict(raw, joint_names(mech), TOES, source=f"test:{mech}")


@pytest.mark.parametrize("mech", ALL)
def test_committed_schedules_are_valid(mech):
    m = _schedule(mech, _raw_schedule(mech))
    assert m.name == mech
    assert [ph.name for ph in m.phases] == list(EXPECTED_DOF[mech])
    assert m.phases == load_model(mech).mechanism.phases


def _set(path, value):
    def mutate(raw):
        node = raw
        for key in path[:-1]:
            node = node[key]
        if value is _DELETE:
            del node[path[-1]]
        else:
            node[path[-1]] = value

    return mutate


_DELETE = object()


@pytest.mark.parametrize(
    "mech, mutate, fragments",
    [
        ("kneed", _set(["phase", 0, "end", "event"], "teleport"), ["'single_support'.end.event", "teleport"]),
        ("kneed", _set(["phase", 0, "end", "target"], "toe_left"),
         ["'single_support'.end.target", "already in contact"]),
        ("kneed", _set(["phase", 0, "locked"], ["ankle_left"]), ["'single_support'.locked", "ankle_left"]),
        ("springy_shin", _set(["phase", 0, "locked"], ["shin_right", "elbow"]), ["'single_support'.locked", "elbow"]),
        ("kneed", _set(["phase", 1, "end"], _DELETE), ["'double_support'.end"]),
        ("semi_compass", _set(["phase", 1, "locked"], ["knee_left"]),
         ["'single_support_kneed'.end", "must lock knee_right"]),
        ("semi_telescopic", _set(["phase", 1, "locked"], ["knee_left", "shin_right"]),
         ["'single_support_kneed'.end", "must lock knee_right"]),
        ("springy_shin", _set(["phase", 1, "end", "impact_locked"], []),
         ["'double_support'.end", "impact set must lock shin_left"]),
        ("springy_shin", _set(["phase", 1, "end", "impact_contacts"], ["toe_right", "toe_left"]),
         ["'double_support'.end.impact_contacts", "next phase does not hold toe_left"]),
        ("semi_compass", _set(["phase", 0, "end"], {"event": "knee_lock", "target": "knee_right",
                                                     "impact_contacts": ["toe_right"],
                                                     "impact_locked": ["knee_left", "knee_right"]}),
         ["'single_support_kneed'.end.impact_contacts", "toe_right is not on the ground"]),
        ("kneed", _set(["mechanism"], "wheeled"), ["mechanism", "wheeled"]),
        ("kneed", _set(["phase", 0, "contacts"], []), ["'single_support'.contacts"]),
    ],
)
def test_schedule_errors_name_the_field(mech, mutate, fragments):
    raw = _raw_schedule(mech)
    _schedule(mech, copy.deepcopy(raw))  # unmodified: valid
    mutate(raw)
    with pytest.raises(ScheduleError) as exc:
        _schedule(mech, raw)
    msg = str(exc.value)
    assert f"test:{mech}" in msg
    for frag in fragments:
        assert frag in msg, f"{frag!r} not in {msg!r}"


def test_the_in_memory_model_equals_the_parsed_urdf_bit_for_bit():
    """The model built from the parameters (no URDF text) is the URDF export parsed by Pinocchio:
    the same inertias, placements, limits and frames, and M, h and toe positions equal to the bit
    at random states, for every mechanism."""
    from biped.dynamics.model import build_pin_model
    from biped.robots.generate import MECHANISMS, urdf_string
    from biped.robots.params import load_params

    params = load_params()
    rng = np.random.default_rng(7)
    for mech in MECHANISMS:
        built, parsed = build_pin_model(params, mech), pin.buildModelFromXML(urdf_string(params, mech))
        assert [f.name for f in built.frames] == [f.name for f in parsed.frames]
        for attr in ("lowerPositionLimit", "upperPositionLimit", "velocityLimit", "effortLimit", "damping"):
            assert np.array_equal(getattr(built, attr), getattr(parsed, attr)), attr
        for a, b in zip(built.inertias, parsed.inertias):
            assert a.mass == b.mass and np.array_equal(a.lever, b.lever) and np.array_equal(a.inertia, b.inertia)
        d1, d2 = built.createData(), parsed.createData()
        for _ in range(10):
            q, v = rng.normal(size=built.nq), rng.normal(size=built.nv)
            assert np.array_equal(pin.crba(built, d1, q), pin.crba(parsed, d2, q))
            assert np.array_equal(pin.nonLinearEffects(built, d1, q, v), pin.nonLinearEffects(parsed, d2, q, v))
            pin.framesForwardKinematics(built, d1, q)
            pin.framesForwardKinematics(parsed, d2, q)
            for toe in ("toe_left", "toe_right"):
                assert np.array_equal(d1.oMf[built.getFrameId(toe)].translation, d2.oMf[parsed.getFrameId(toe)].translation)


def test_a_robot_is_built_once_per_parameter_set():
    from biped.dynamics.model import load_model
    from biped.robots.params import load_params
    from biped.robots.variants import variant

    p = load_params()
    assert load_model("kneed", p) is load_model("kneed", p)
    heavy = variant(p, mass_scale=1.1)
    assert load_model("kneed", heavy) is load_model("kneed", variant(p, mass_scale=1.1))
    assert load_model("kneed", heavy).total_mass == pytest.approx(1.1 * load_model("kneed", p).total_mass)
