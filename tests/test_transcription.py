"""The gait NLP's pieces: layout, objective gradient and sparse Jacobian against finite differences."""

import dataclasses

import numpy as np
import pytest

from biped.control.optimize.initial_guess import kinematic_guess
from biped.control.optimize.nlp import GaitNLP, TranscriptionOptions
from biped.dynamics.hybrid import Tolerances
from biped.dynamics.model import load_model

OPTS = TranscriptionOptions(segments=4, substeps=2, torque_weight=1e-2)


@pytest.fixture(scope="module", params=["kneed", "semi_compass", "springy_shin", "semi_telescopic"])
def problem(request):
    bm = load_model(request.param)
    nlp = GaitNLP(bm, OPTS)
    rng = np.random.default_rng(0)
    z = kinematic_guess(nlp)
    for p in range(len(nlp.phases)):
        z[nlp.U_idx[p]] = rng.uniform(-2, 2, z[nlp.U_idx[p]].shape)
    return nlp, nlp.with_slacks(z)


def test_layout_and_sparsity(problem):
    nlp, z = problem
    rows, cols = nlp.jacobianstructure()
    assert len(set(zip(rows.tolist(), cols.tolist()))) == len(rows), "duplicate Jacobian entries"
    assert rows.max() < nlp.m and cols.max() < nlp.n
    assert len(nlp.row_names) == nlp.m
    assert np.all(nlp.lower <= nlp.upper)
    # the torque variables are bounded by the motor limit, the power slacks are non-negative
    for p in range(len(nlp.phases)):
        assert np.all(nlp.upper[nlp.U_idx[p]] == nlp.bm.torque_limit)
        if nlp.instant[p]:  # an instant has no torques and no power
            assert nlp.U_idx[p].size == 0 and nlp.P_idx[p].size == 0
            continue
        assert nlp.P_idx[p].size > 0 and np.all(nlp.lower[nlp.P_idx[p]] == 0.0)


def test_power_slacks_satisfy_their_rows_and_bound_the_absolute_power(problem):
    nlp, z = problem
    c = nlp.constraints(z)
    rows = [i for i, n in enumerate(nlp.row_names) if n.startswith("power[")]
    assert len(rows) == sum(P.size // 2 for P in nlp.P_idx)
    assert np.max(np.abs(c[rows])) < 1e-12
    # any feasible slack pair bounds |power| from above: raising both parts keeps the rows
    # satisfied and only increases the work, so the minimum is the |power| trapezoid
    z2 = z.copy()
    z2[nlp.P_idx[nlp.instant.index(False)]] += 0.5
    assert np.max(np.abs(nlp.constraints(z2)[rows])) < 1e-12
    assert nlp.work(z2) > nlp.work(z) > 0.0


def test_slack_work_converges_to_the_exact_integral_of_absolute_power():
    """Eq. 11 on fine substeps against an independent accurate integration of |qdot u|."""
    from scipy.integrate import solve_ivp

    bm = load_model("kneed")
    nlp = GaitNLP(bm, TranscriptionOptions(segments=4, substeps=40, torque_weight=1e-2))
    z = kinematic_guess(nlp)
    rng = np.random.default_rng(3)
    for p in range(len(nlp.phases)):
        z[nlp.U_idx[p]] = rng.uniform(-2, 2, z[nlp.U_idx[p]].shape)
    z = nlp.with_slacks(z)
    exact = 0.0
    S, nv = nlp.opts.segments, nlp.nv
    for p in range(len(nlp.phases)):
        T, X, U = nlp.unpack(z)[p]
        mi = nlp.motor_idx[p]
        h = T / S
        for i in range(S):
            def rhs(t, y, p=p, i=i):
                u = U[i] + (t / h) * (U[i + 1] - U[i])
                return np.concatenate([nlp.xdot(p, y[:-1], u), [np.sum(np.abs(y[nv:-1][mi] * u))]])

            sol = solve_ivp(rhs, (0.0, h), np.concatenate([X[i], [0.0]]), method="DOP853", rtol=1e-10, atol=1e-12)
            exact += sol.y[-1, -1]
    assert nlp.work(z) == pytest.approx(exact, rel=2e-3)


def test_objective_gradient_matches_finite_differences(problem):
    nlp, z = problem
    nlp2 = GaitNLP(nlp.bm, dataclasses.replace(OPTS, cot_weight=1.0, torque_weight=1e-2))
    g = nlp2.gradient(z)
    rng = np.random.default_rng(1)
    for k in rng.choice(nlp2.n, 25, replace=False):
        e = 1e-6 * max(1.0, abs(z[k]))
        zp, zm = z.copy(), z.copy()
        zp[k] += e
        zm[k] -= e
        fd = (nlp2.objective(zp) - nlp2.objective(zm)) / (2 * e)
        assert g[k] == pytest.approx(fd, rel=1e-5, abs=1e-8)


def test_sparse_jacobian_matches_central_differences(problem):
    nlp, z = problem
    rows, cols = nlp.jacobianstructure()
    vals = nlp.jacobian(z)
    J = np.zeros((nlp.m, nlp.n))
    np.add.at(J, (rows, cols), vals)
    rng = np.random.default_rng(2)
    for k in rng.choice(nlp.n, 20, replace=False):
        e = 1e-6 * max(1.0, abs(z[k]))
        zp, zm = z.copy(), z.copy()
        zp[k] += e
        zm[k] -= e
        fd = (nlp.constraints(zp) - nlp.constraints(zm)) / (2 * e)
        scale = max(1.0, float(np.max(np.abs(fd))))
        assert np.max(np.abs(J[:, k] - fd)) < 1e-4 * scale, nlp.row_names[int(np.argmax(np.abs(J[:, k] - fd)))]
        # no dependence outside the declared sparsity
        undeclared = np.setdiff1d(np.flatnonzero(np.abs(fd) > 1e-9), rows[cols == k])
        assert undeclared.size == 0, [nlp.row_names[i] for i in undeclared]


# A user schedule with a swing-shin return (a phase the schedule allows to be empty): the new
# swing shin, still compressed at take-off, springs back to its stop. The shipped schedules have
# none (their rear spring reaches its stop in double support), but the NLP supports it.
RETURN_SCHEDULE = """
mechanism = "springy_shin"
[[phase]]
name = "swing_shin_return"
contacts = ["toe_left"]
locked = []
motors = ["hip_left", "knee_left", "hip_right", "knee_right"]
end = { event = "joint_stop", target = "shin_right" }
may_be_empty = true
[[phase]]
name = "single_support"
contacts = ["toe_left"]
locked = ["shin_right"]
motors = ["hip_left", "knee_left", "hip_right", "knee_right"]
end = { event = "touch_down", target = "toe_right" }
[[phase]]
name = "double_support"
contacts = ["toe_left", "toe_right"]
locked = []
motors = ["hip_left", "knee_left", "hip_right", "knee_right"]
end = { event = "take_off", target = "toe_left" }
"""


def _with_return(tmp_path):
    from biped.robots.mechanisms import load_mechanism

    bm = load_model("springy_shin")
    path = tmp_path / "springy_shin.toml"
    path.write_text(RETURN_SCHEDULE)
    m = load_mechanism("springy_shin", bm.joint_names, tuple(bm.toe_frame), path)
    return dataclasses.replace(bm, mechanism=m)


def test_a_swing_shin_return_is_a_short_phase_ending_on_its_stop(tmp_path):
    opts = dataclasses.replace(OPTS, instant_short=False)
    nlp = GaitNLP(_with_return(tmp_path), opts)
    ret = [p for p, ph in enumerate(nlp.phases) if ph.may_be_empty]
    assert ret == [0] and not any(nlp.instant)
    assert nlp.lower[nlp.T_idx[0]] == opts.min_short_duration < opts.min_duration
    assert nlp.upper[nlp.T_idx[0]] == opts.max_short_duration < opts.max_duration
    assert all(nlp.lower[nlp.T_idx[p]] == opts.min_duration for p in range(1, len(nlp.phases)))
    assert "event[swing_shin_return].shin_right" in nlp.row_names
    assert "event[swing_shin_return].shin_right_rate" in nlp.row_names  # the lock impulse's sign
    z = kinematic_guess(nlp)
    assert z[nlp.T_idx[0]] == pytest.approx(0.005)


def test_a_swing_shin_return_as_an_instant_holds_the_take_off_spring_at_its_stop(tmp_path):
    """Default: a return is an instant (duration 0, no torques, no path rows): the take-off leg's
    spring must be at its stop and extending when the step ends, then the stop strike."""
    nlp = GaitNLP(_with_return(tmp_path), OPTS)
    assert nlp.instant == [True] + [False] * (len(nlp.phases) - 1)
    assert nlp.lower[nlp.T_idx[0]] == nlp.upper[nlp.T_idx[0]] == 0.0
    assert nlp.U_idx[0].size == 0 and nlp.P_idx[0].size == 0
    assert not [n for n in nlp.row_names if n.startswith(("inner[swing_shin_return", "fz[swing_shin_return",
                                                           "toe_z[swing_shin_return", "release[swing_shin_return"))]
    assert "event[swing_shin_return].shin_right" in nlp.row_names
    assert "event[swing_shin_return].shin_right_rate" in nlp.row_names
    # no bound pins the spring that the stop event pins: not in the instant, not at the take-off
    ib = nlp.bm.idx("shin_left")
    assert np.all(np.isinf(nlp.lower[nlp.X_idx[0]]))
    assert np.isinf(nlp.lower[nlp.X_idx[-1][-1][ib]]) and nlp.lower[nlp.X_idx[-1][-2][ib]] == 0.0
    # with a floor off the stop (spring_margin), it falls to 0 towards that end: 4 (1 - s)^2 of it
    floored = GaitNLP(_with_return(tmp_path), dataclasses.replace(OPTS, spring_margin=1e-3))
    assert floored.lower[floored.X_idx[-1][-2][ib]] == pytest.approx(4 * (1 / OPTS.segments) ** 2 * 1e-3)
    # the instant's nodes are joined by the identity: a guess whose nodes are equal has no defect there
    z = kinematic_guess(nlp)
    assert z[nlp.T_idx[0]] == 0.0
    c = nlp.constraints(nlp.with_slacks(z))
    rows = [i for i, n in enumerate(nlp.row_names) if n.startswith("defect[swing_shin_return")]
    X = z[nlp.X_idx[0]]
    assert np.max(np.abs(c[rows])) <= np.max(np.abs(X[1:] - X[:-1])) + 1e-12


def test_shipped_springy_schedules_stop_the_rear_spring_in_double_support():
    """The step ends at the rear spring's stop strike, which releases the rear toe: the NLP holds
    the rate into the stop (which signs the lock's impulse, tests/test_impact.py), the front toe's
    impulse >= -strike_pull_tol and the released toe's vz >= 0."""
    for mech in ("springy_shin", "semi_telescopic"):
        nlp = GaitNLP(load_model(mech), OPTS)
        assert not any(nlp.instant)
        ds = nlp.phases[-1]
        assert (ds.end.kind, ds.end.target) == ("joint_stop", "shin_left") and len(ds.contacts) == 2
        for row in ("event[double_support].shin_left_rate", "impulse_z[double_support].toe_right",
                    "released_vz[double_support].toe_left"):
            assert row in nlp.row_names
        assert "impulse_z[double_support].toe_left" not in nlp.row_names


@pytest.mark.slow
def test_feasibility_stage_finds_an_exactly_periodic_gait():
    """A short solve: the regularized stage converges and its exported gait is periodic."""
    from biped.control.optimize.export import export_gait
    from biped.control.optimize.solve import DEFAULT_STAGES, optimize_gait

    bm = load_model("kneed")
    nlp, z, res = optimize_gait(bm, TranscriptionOptions(segments=10), stages=DEFAULT_STAGES[:1], progress=None)
    assert res[0].success and res[0].violation < 1e-8
    g, defect = export_gait(nlp, z, "robots/urdf/kneed.urdf")
    assert g.error < 1e-6
    assert g.velocity == pytest.approx(0.6, rel=1e-6)


def test_an_unconverged_solve_fails_clearly_and_its_checkpoint_resumes(tmp_path):
    from biped.control.optimize.solve import OptimizationFailed, load_checkpoint, optimize

    bm = load_model("semi_compass")
    nlp = GaitNLP(bm, TranscriptionOptions(segments=3, substeps=1, torque_weight=1e-2, cot_weight=0.0))
    z0 = nlp.with_slacks(kinematic_guess(nlp))
    ck = tmp_path / "ck.npz"
    with pytest.raises(OptimizationFailed, match="did not converge") as info:
        optimize(nlp, z0, max_iter=3, checkpoint=ck, progress=None)
    saved = load_checkpoint(ck, nlp)
    assert saved is not None and np.array_equal(saved, info.value.result.z)
    lines = []
    with pytest.raises(OptimizationFailed):
        optimize(nlp, z0, max_iter=1, checkpoint=ck, progress=lines.append)
    assert any("resuming from checkpoint" in s for s in lines)
    # a checkpoint of another problem size is ignored, not loaded
    other = GaitNLP(bm, TranscriptionOptions(segments=4, substeps=1))
    assert load_checkpoint(ck, other) is None
    # ... and one of other options of the same size (a finished solve would be returned as is)
    narrower = GaitNLP(bm, TranscriptionOptions(segments=3, substeps=1, torque_weight=1e-2, cot_weight=0.0,
                                                friction_margin=0.2))
    assert (narrower.n, narrower.m) == (nlp.n, nlp.m) and load_checkpoint(ck, narrower) is None


def test_margins_keep_the_cone_and_an_early_knee_lock_away():
    """The NLP holds a friction cone narrower than the model's and keeps a locking knee off its
    limit before the phase end, so a re-simulation's drift does not slip or lock early."""
    bm = load_model("semi_compass")
    o = TranscriptionOptions(segments=6, substeps=2, friction_margin=0.1, lock_margin=0.08)
    nlp = GaitNLP(bm, o)
    assert nlp.mu == pytest.approx(0.9 * bm.friction)
    p = 0
    assert nlp.phases[p].end.kind == "knee_lock"
    j = bm.idx(nlp.phases[p].end.target)
    lo = nlp.lower[nlp.X_idx[p][:, j]]
    s = np.arange(7) / 6
    np.testing.assert_allclose(lo[1:-1], 0.08 * (4 * s[1:-1] * (1 - s[1:-1])) ** 2)
    assert lo[-1] == -np.inf  # the lock itself is an equality at the end node
    # the interior rows of that knee use the same floor
    z = nlp.with_slacks(kinematic_guess(nlp))
    c = nlp.constraints(z)
    name = f"inner[{nlp.phases[p].name},2,0].{nlp.phases[p].end.target}"
    r = nlp.row_names.index(name)
    x_inner = []
    T, X, U = nlp.unpack(z)[p]
    nlp.rk4_segment(p, X[2], U[2], U[3], T / 6, inner=x_inner)
    assert c[r] == pytest.approx(x_inner[0][j] - 0.08 * (4 * (2.5 / 6) * (1 - 2.5 / 6)) ** 2, abs=1e-12)


def test_the_swing_toe_clears_a_bump_over_a_kneed_swing_only():
    o = TranscriptionOptions(segments=6, substeps=2, swing_clearance=0.02)
    nlp = GaitNLP(load_model("semi_compass"), o)
    kneed_swing, straight = nlp.phases[0].name, nlp.phases[1].name
    lo = dict(zip(nlp.row_names, nlp.cl))
    assert lo[f"toe_z[{kneed_swing},3].toe_right"] == pytest.approx(0.02)  # mid-swing: the full bump
    assert lo[f"toe_z[{kneed_swing},1].toe_right"] == pytest.approx(0.02 * (4 * (1 / 6) * (5 / 6)) ** 2)
    assert lo[f"inner[{kneed_swing},2,0].toe_right_z"] == pytest.approx(0.02 * (4 * (2.5 / 6) * (3.5 / 6)) ** 2)
    assert lo[f"toe_z[{straight},3].toe_right"] == 0.0  # the straight swing only stays above ground


def test_touchdown_steepness_rows_bound_the_toes_approach_angle_only_when_asked():
    """``touchdown_steepness`` s adds -v_z - s v_x >= 0 and -v_z + s v_x >= 0 on the landing toe's
    velocity at the touch-down node (checked against Pinocchio's frame velocity here)."""
    import pinocchio as pin

    bm = load_model("kneed")
    off = GaitNLP(bm, dataclasses.replace(OPTS, segments=2))
    assert not any("toe_approach" in n for n in off.row_names)
    nlp = GaitNLP(bm, dataclasses.replace(OPTS, segments=2, touchdown_steepness=2.5))
    p = next(k for k, ph in enumerate(nlp.phases) if ph.end.kind == "touch_down")
    ph = nlp.phases[p]
    names = [f"event[{ph.name}].toe_approach+", f"event[{ph.name}].toe_approach-"]
    rows = [nlp.row_names.index(n) for n in names]
    assert nlp.m == off.m + 2 and all(nlp.cl[r] == 0.0 and nlp.cu[r] == np.inf for r in rows)
    z = nlp.with_slacks(kinematic_guess(nlp))
    x = z[nlp.X_idx[p][-1]]
    data = bm.model.createData()
    pin.forwardKinematics(bm.model, data, x[: bm.nv], x[bm.nv:])
    fid = bm.toe_frame[ph.end.target]
    vel = pin.getFrameVelocity(bm.model, data, fid, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED).linear
    c = nlp.constraints(z)
    assert c[rows[0]] == pytest.approx(-vel[2] - 2.5 * vel[0], abs=1e-12)
    assert c[rows[1]] == pytest.approx(-vel[2] + 2.5 * vel[0], abs=1e-12)


def _with_approach_rows(bm, base, change: dict, prefix: str):
    """The kneed NLP with ``change`` over ``base`` (5 segments, approach fraction 0.4): it has
    exactly four rows more than without, ``prefix``+ and ``prefix``- at the touch-down phase's
    nodes 3 and 4. Returns (nlp, phase index, phase, landing toe, z of the kinematic guess, its
    constraint values)."""
    off = GaitNLP(bm, base)
    nlp = GaitNLP(bm, dataclasses.replace(base, **change))
    p = next(k for k, ph in enumerate(nlp.phases) if ph.end.kind == "touch_down")
    ph, toe = nlp.phases[p], nlp.phases[p].end.target
    added = [n for n in nlp.row_names if n.startswith((prefix + "+[", prefix + "-["))]
    assert sorted(added) == sorted(f"{prefix}{sg}[{ph.name},{i}].{toe}" for i in (3, 4) for sg in "+-")
    assert nlp.m == off.m + 4
    z = nlp.with_slacks(kinematic_guess(nlp))
    return nlp, p, ph, toe, z, nlp.constraints(z)


def test_touchdown_approach_extends_the_steepness_to_the_last_nodes_of_the_touch_down_phase():
    """``touchdown_approach`` F puts the same two steepness rows on the landing toe's velocity at
    every interior node i with i / segments >= 1 - F of a phase that ends at a touch-down (and
    nowhere else); checked against Pinocchio's frame velocity. A fraction outside [0, 1), or one
    without a steepness, is an error naming the field."""
    import pinocchio as pin

    bm = load_model("kneed")
    base = dataclasses.replace(OPTS, segments=5, touchdown_steepness=1.5)
    nlp, p, ph, toe, z, c = _with_approach_rows(bm, base, {"touchdown_approach": 0.4}, "approach")
    data = bm.model.createData()
    for i in (3, 4):
        x = z[nlp.X_idx[p][i]]
        pin.forwardKinematics(bm.model, data, x[: bm.nv], x[bm.nv:])
        vel = pin.getFrameVelocity(bm.model, data, bm.toe_frame[toe], pin.ReferenceFrame.LOCAL_WORLD_ALIGNED).linear
        r = nlp.row_names.index(f"approach+[{ph.name},{i}].{toe}")
        assert c[r] == pytest.approx(-vel[2] - 1.5 * vel[0], abs=1e-12)
        r = nlp.row_names.index(f"approach-[{ph.name},{i}].{toe}")
        assert c[r] == pytest.approx(-vel[2] + 1.5 * vel[0], abs=1e-12)
        assert nlp.cl[r] == 0.0 and nlp.cu[r] == np.inf
    with pytest.raises(ValueError, match="touchdown_approach"):  # refused when the options are made
        dataclasses.replace(base, touchdown_approach=1.0)
    with pytest.raises(ValueError, match="touchdown_steepness"):
        GaitNLP(bm, dataclasses.replace(OPTS, touchdown_approach=0.2))


def test_approach_impulse_keeps_an_early_touch_downs_impulse_in_the_cone_at_every_approach_node():
    """``approach_impulse`` adds, at every approach node, two rows mu L_z -/+ L_x >= 0 on the
    plastic touch-down impulse L the node's state would get (mu the NLP's cone). Checked against
    the impulse derived here from Pinocchio's mass matrix and toe Jacobians alone,
    L = -(J M^-1 J^T)^-1 J v (both toes held, kneed has no locks), which also stops both toes.
    Without an approach it is an error naming the field."""
    import pinocchio as pin

    bm = load_model("kneed")
    base = dataclasses.replace(OPTS, segments=5, touchdown_steepness=1.5, touchdown_approach=0.4)
    nlp, p, ph, toe, z, c = _with_approach_rows(bm, base, {"approach_impulse": True}, "approach_impulse")
    data = bm.model.createData()
    lwa = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
    for i in (3, 4):
        x = z[nlp.X_idx[p][i]]
        q, v = x[: bm.nv], x[bm.nv:]
        M = pin.crba(bm.model, data, q)
        M = np.triu(M) + np.triu(M, 1).T
        pin.computeJointJacobians(bm.model, data, q)
        pin.updateFramePlacements(bm.model, data)
        J = np.vstack([pin.getFrameJacobian(bm.model, data, bm.toe_frame[t], lwa)[[0, 2]]
                       for t in ("toe_left", "toe_right")])
        lam = -np.linalg.solve(J @ np.linalg.solve(M, J.T), J @ v)
        assert np.abs(J @ (v + np.linalg.solve(M, J.T @ lam))).max() < 1e-12  # both toes stopped
        lx, lz = lam[2:4] if toe == "toe_right" else lam[0:2]
        r = nlp.row_names.index(f"approach_impulse+[{ph.name},{i}].{toe}")
        assert c[r] == pytest.approx(nlp.mu * lz - lx, abs=1e-10)
        assert nlp.cl[r] == 0.0 and nlp.cu[r] == np.inf
        r = nlp.row_names.index(f"approach_impulse-[{ph.name},{i}].{toe}")
        assert c[r] == pytest.approx(nlp.mu * lz + lx, abs=1e-10)
    with pytest.raises(ValueError, match="approach_impulse"):
        GaitNLP(bm, dataclasses.replace(OPTS, approach_impulse=True))


def test_the_step_ready_semi_telescopic_gait_would_touch_down_inside_the_cone_early():
    """gaits/robust/semi_telescopic_step.json (--straight-clearance 0.01 --touchdown-approach 0.9
    --approach-impulse, three link-mass members): on every member's own robot, its straight
    swing starts with the toe over 1 cm up, and a touch-down at any exported sample from the
    first approach node on (between the nodes too) would get an impulse inside the NLP's cone,
    0.8 (1 - 0.2): a 1 cm raised ground meets the toe there, not before the knee lock."""
    import pinocchio as pin

    from biped.control.formats.gait import member_gaits, read_gait
    from biped.control.optimize.multi_plant import mass_scaled_models
    from biped.dynamics.impact import impact_map

    g = read_gait("gaits/robust/semi_telescopic_step.json")
    assert g.extra["options"]["approach_impulse"] and g.extra["options"]["touchdown_approach"] == 0.9
    bm = load_model("semi_telescopic")
    members = member_gaits(g)
    k = [p.name for p in bm.mechanism.phases].index("single_support_straight")
    td_set = bm.mechanism.impact_constraints(k)
    S = g.extra["segments"]
    for (s, mg), robot in zip(members, mass_scaled_models(bm, [s for s, _ in members])):
        data = robot.create_data()
        ph = mg.phases[k]
        pin.framesForwardKinematics(robot.model, data, ph.q[0])
        assert data.oMf[robot.toe_frame["toe_right"]].translation[2] > 0.01, s
        t = ph.t - ph.t[0]
        approach = t >= t[-1] / S - 1e-9
        ratios = [impact_map(robot, data, q, v, td_set).friction_ratio("toe_right")
                  for q, v in zip(ph.q[approach], ph.v[approach])]
        assert len(ratios) > 30 and max(ratios) <= 0.64 + 2e-3, (s, max(ratios))


def test_a_converged_checkpoint_is_returned_not_solved_again(tmp_path):
    from biped.control.optimize.solve import OptimizationResult, optimize, save_checkpoint

    nlp = GaitNLP(load_model("kneed"), TranscriptionOptions(segments=3, substeps=1, torque_weight=1e-2, cot_weight=0.0))
    z = kinematic_guess(nlp)
    ck = tmp_path / "ck.npz"
    done = OptimizationResult(z=z, status=0, message="solved", iterations=42, wall_time=1.0, cot=0.5, violation=0.0)
    save_checkpoint(ck, z, nlp, done)
    lines = []
    res = optimize(nlp, z + 1.0, max_iter=1, checkpoint=ck, progress=lines.append)  # max_iter=1 would fail
    assert res.success and res.iterations == 42 and np.array_equal(res.z, z)
    assert any("finished before" in s for s in lines)


@pytest.mark.parametrize("mechanism,margin", [("kneed", 1e-2), ("semi_compass", 1e-2), ("springy_shin", 0.0),
                                              ("semi_telescopic", 0.0)])
def test_held_toe_impulse_floor_defaults_to_zero_behind_a_spring(mechanism, margin):
    """A springy leg's touch-down stops only the new leg's lower shin, so the held toe's impulse
    is about zero by design: a positive floor there would be infeasible (or force a contorted
    touch-down); rigid legs keep the 0.01 N s floor. An explicit option overrides either."""
    bm = load_model(mechanism)
    nlp = GaitNLP(bm, OPTS)
    ends = {p.name: p.end.kind for p in bm.mechanism.phases}
    rows = [i for i, n in enumerate(nlp.row_names) if n.startswith("impulse_z[")]
    td = [i for i in rows if ends[nlp.row_names[i][len("impulse_z["):].split("]")[0]] == "touch_down"]
    assert td and nlp.impulse_floor == margin
    assert all(nlp.cl[i] == margin for i in td)
    # a knee or spring stop strike's held toes: pulled by at most strike_pull_tol (N s), without
    # the touch-down's floor; inside the simulator's tolerance, so a replay accepts them
    strikes = [i for i in rows if i not in td]
    assert all(nlp.cl[i] == -OPTS.strike_pull_tol for i in strikes)
    assert 0 < OPTS.strike_pull_tol < Tolerances().impulse_tol
    strict = GaitNLP(bm, dataclasses.replace(OPTS, strike_pull_tol=0.0))
    assert all(strict.cl[i] == 0.0 for i in strikes)
    assert GaitNLP(bm, dataclasses.replace(OPTS, impulse_floor=3e-3)).impulse_floor == 3e-3


# ---- the spring stiffness as a decision variable ----------------------------------------------

def _stiffness_problem(mechanism, bounds, k):
    """A small NLP with the stiffness optimized (variable at k N/m), random torques, its slacks set."""
    bm = load_model(mechanism)
    nlp = GaitNLP(bm, dataclasses.replace(OPTS, cot_weight=1.0, stiffness_bounds=bounds))
    z = kinematic_guess(nlp)
    rng = np.random.default_rng(4)
    for p in range(len(nlp.phases)):
        z[nlp.U_idx[p]] = rng.uniform(-2, 2, z[nlp.U_idx[p]].shape)
    z[nlp.k_idx] = nlp.stiffness_variable(k)
    return nlp, nlp.with_slacks(z)


def _dense_jacobian(nlp, z):
    rows, cols = nlp.jacobianstructure()
    J = np.zeros((nlp.m, nlp.n))
    np.add.at(J, (rows, cols), nlp.jacobian(z))
    return J


@pytest.mark.parametrize("mechanism", ["springy_shin", "semi_telescopic"])
def test_the_stiffness_column_matches_central_differences(mechanism):
    nlp, z = _stiffness_problem(mechanism, (500.0, 8000.0), 3100.0)
    k = nlp.k_idx
    assert nlp.stiffness(z) == pytest.approx(3100.0)
    J = _dense_jacobian(nlp, z)
    e = 1e-5
    zp, zm = z.copy(), z.copy()
    zp[k] += e
    zm[k] -= e
    fd = (nlp.constraints(zp) - nlp.constraints(zm)) / (2 * e)
    # the springs move the dynamics: defects, forces and events all depend on k
    assert np.max(np.abs(fd)) > 1.0
    scale = max(1.0, float(np.max(np.abs(fd))))
    worst = int(np.argmax(np.abs(J[:, k] - fd)))
    assert np.max(np.abs(J[:, k] - fd)) < 1e-6 * scale, nlp.row_names[worst]
    rows, cols = nlp.jacobianstructure()
    undeclared = np.setdiff1d(np.flatnonzero(np.abs(fd) > 1e-9), rows[cols == k])
    assert undeclared.size == 0, [nlp.row_names[i] for i in undeclared]
    # impact maps are velocity-level: their rows do not depend on the springs
    maps = [i for i, n in enumerate(nlp.row_names) if n.startswith(("map[", "impulse_", "periodic."))]
    assert np.max(np.abs(fd[maps])) < 1e-9


@pytest.mark.parametrize("mechanism", ["springy_shin", "semi_telescopic"])
def test_stiffness_bounds_fixed_at_the_model_value_give_the_fixed_stiffness_nlp(mechanism):
    k0 = load_model(mechanism).springs[0].stiffness
    nlp, z = _stiffness_problem(mechanism, (k0, k0), k0)
    fixed = GaitNLP(nlp.bm, dataclasses.replace(nlp.opts, stiffness_bounds=None))
    zf = fixed.with_slacks(z, nlp)
    assert nlp.n == fixed.n + 1 and nlp.m == fixed.m
    assert nlp.lower[nlp.k_idx] == nlp.upper[nlp.k_idx] == pytest.approx(k0 / 1e3)
    keep = np.arange(fixed.n)
    assert np.array_equal(z[keep], zf)
    assert np.array_equal(nlp.lower[keep], fixed.lower) and np.array_equal(nlp.upper[keep], fixed.upper)
    assert np.array_equal(nlp.cl, fixed.cl) and np.array_equal(nlp.cu, fixed.cu)
    assert nlp.row_names == fixed.row_names
    np.testing.assert_array_equal(nlp.constraints(z), fixed.constraints(zf))
    assert nlp.objective(z) == fixed.objective(zf)
    np.testing.assert_array_equal(nlp.gradient(z)[keep], fixed.gradient(zf))
    np.testing.assert_allclose(_dense_jacobian(nlp, z)[:, keep], _dense_jacobian(fixed, zf), rtol=0, atol=1e-9)


@pytest.mark.parametrize("mechanism", ["springy_shin", "semi_telescopic"])
def test_an_optimized_stiffness_is_the_nlp_of_the_model_with_that_stiffness(mechanism):
    """The stiffness variable at k against a fixed-k NLP of the robot rebuilt with k: same rows,
    same Jacobian (the spring force's own dependence on q at the new k included)."""
    from biped.control.formats.gait import model_with_stiffness

    nlp, z = _stiffness_problem(mechanism, (500.0, 8000.0), 5300.0)
    other = GaitNLP(model_with_stiffness(nlp.bm, 5300.0), dataclasses.replace(nlp.opts, stiffness_bounds=None))
    assert other.bm.springs[0].stiffness == 5300.0 != nlp.bm.springs[0].stiffness
    zo = other.with_slacks(z, nlp)
    c, co = nlp.constraints(z), other.constraints(zo)
    np.testing.assert_allclose(c, co, rtol=0, atol=1e-10 * max(1.0, float(np.max(np.abs(co)))))
    J, Jo = _dense_jacobian(nlp, z)[:, : other.n], _dense_jacobian(other, zo)
    np.testing.assert_allclose(J, Jo, rtol=0, atol=1e-7 * max(1.0, float(np.max(np.abs(Jo)))))
    assert nlp.model_at(z).springs[0].stiffness == 5300.0


def test_stiffness_bounds_need_springs():
    with pytest.raises(ValueError, match="kneed has no springs"):
        GaitNLP(load_model("kneed"), dataclasses.replace(OPTS, stiffness_bounds=(500.0, 8000.0)))
    with pytest.raises(ValueError, match="0 < lowest <= highest"):
        GaitNLP(load_model("springy_shin"), dataclasses.replace(OPTS, stiffness_bounds=(800.0, 500.0)))


def test_the_exported_gait_records_and_runs_the_optimized_stiffness():
    """Export of the stiffness variable at k = the export of the fixed-k NLP of the model with k."""
    from biped.control.formats.gait import model_with_stiffness
    from biped.control.optimize.export import export_gait

    nlp, z = _stiffness_problem("springy_shin", (500.0, 8000.0), 4200.0)
    other = GaitNLP(model_with_stiffness(nlp.bm, 4200.0), dataclasses.replace(nlp.opts, stiffness_bounds=None))
    g, defect = export_gait(nlp, z, "robots/urdf/springy_shin.urdf")
    go, defect_o = export_gait(other, other.with_slacks(z, nlp), "robots/urdf/springy_shin.urdf")
    assert [s["stiffness"] for s in g.springs] == [4200.0, 4200.0]
    assert g.springs == go.springs
    assert defect == pytest.approx(defect_o, rel=1e-6, abs=1e-9)
    for a, b in zip(g.phases, go.phases):
        np.testing.assert_allclose(a.q, b.q, rtol=0, atol=1e-8)
    assert g.error == pytest.approx(go.error, rel=1e-6, abs=1e-9)


def test_grounded_springs_keep_off_their_stop_inside_a_phase():
    """springy_shin: a springy shin whose toe is on the ground must not strike its stop inside a
    phase (the ground would have to pull its lower shin down), so its compression floor is
    spring_margin, falling to 0 only where the spring is at its stop by the schedule: the new
    leg's at the touch-down (double support's start), the rear leg's at its joint_stop (double
    support's end, the rear leg's take-off); none for a locked or airborne shin. The floor is a bound at the nodes and the
    lower bound of the interior rows."""
    bm = load_model("springy_shin")
    m = 1e-3
    nlp = GaitNLP(bm, dataclasses.replace(OPTS, spring_margin=m))
    names = [ph.name for ph in nlp.phases]
    ss, ds = (names.index(n) for n in ("single_support", "double_support"))
    s = np.array([0.0, 0.5, 1.0])
    np.testing.assert_allclose(nlp.spring_floor(ss, "shin_left", s), [m, m, m])
    np.testing.assert_allclose(nlp.spring_floor(ss, "shin_right", s), 0.0)  # swing shin, locked
    np.testing.assert_allclose(nlp.spring_floor(ds, "shin_right", s), [0.0, m, m])  # just touched down
    np.testing.assert_allclose(nlp.spring_floor(ds, "shin_left", s), [m, m, 0.0])  # ends at its stop
    j = bm.idx("shin_left")
    assert nlp.lower[nlp.X_idx[ss][OPTS.segments // 2][j]] == m
    rows = [i for i, n in enumerate(nlp.row_names) if n.startswith("inner[single_support,") and n.endswith("shin_left_stop")]
    assert rows and all(nlp.cl[i] == m for i in rows)


def test_grounded_knees_keep_their_margin_above_straight():
    """knee_margin (rad) holds a free knee of a grounded leg above straight inside a phase (node
    bounds and interior rows), so a stance knee does not graze its limit; the swing knee and a
    knee that locks at its phase's end keep the plain limit."""
    m = 0.02
    for mech in ("kneed", "springy_shin"):
        bm = load_model(mech)
        nlp = GaitNLP(bm, dataclasses.replace(OPTS, knee_margin=m))
        ss, ds = (next(p for p, ph in enumerate(nlp.phases) if len(ph.contacts) == n) for n in (1, 2))
        assert nlp.knee_margin(ss, "knee_left") == m and nlp.knee_margin(ss, "knee_right") == 0.0
        assert nlp.knee_margin(ds, "knee_left") == m == nlp.knee_margin(ds, "knee_right")
        j = bm.idx("knee_left")
        assert np.all(nlp.lower[nlp.X_idx[ss][:, j]] == m)
        assert np.all(nlp.lower[nlp.X_idx[ss][:, bm.idx("knee_right")]] == 0.0)
        rows = [i for i, n in enumerate(nlp.row_names) if n.startswith(f"inner[{nlp.phases[ss].name},") and n.endswith("knee_left")]
        assert rows
        z = kinematic_guess(nlp)
        g = nlp.constraints(z)
        # the rows read the knee minus the margin, against a lower bound of 0
        assert all(nlp.cl[i] == 0.0 for i in rows)
        plain = GaitNLP(bm, OPTS)
        gp = plain.constraints(plain.with_slacks(z, nlp) if plain.has_power else z)
        names = {n: i for i, n in enumerate(plain.row_names)}
        for i in rows[:3]:
            assert g[i] == pytest.approx(gp[names[nlp.row_names[i]]] - m, abs=1e-12)
    semi = GaitNLP(load_model("semi_compass"), dataclasses.replace(OPTS, knee_margin=m))
    assert semi.knee_margin(0, "knee_right") == 0.0  # the swing knee that locks


def test_a_stage_stops_at_its_acceptance_point_on_the_unmodified_path(tmp_path):
    """``accept = (violation, dual)`` stops IPOPT at the first iterate within both, as the full
    solve reports them: the iterates up to there are the full solve's own, the result counts as
    finished (and its checkpoint is returned, not solved again)."""
    from biped.control.optimize.solve import ACCEPTED, optimize

    nlp = GaitNLP(load_model("semi_compass"), TranscriptionOptions(segments=3, substeps=1, torque_weight=1e-2,
                                                                    cot_weight=0.0))
    z0 = nlp.with_slacks(kinematic_guess(nlp))
    full = optimize(nlp, z0, max_iter=300, progress=None)
    assert full.success
    # a point the full solve passes well before its end
    viol, dual = 1e-6, 1e-2
    first = next(k for k, h in enumerate(full.history) if h["inf_pr"] <= viol and h["inf_du"] <= dual)
    assert 0 < first < len(full.history) - 5
    ck = tmp_path / "ck.npz"
    res = optimize(nlp, z0, max_iter=300, progress=None, accept=(viol, dual), checkpoint=ck)
    assert res.status == ACCEPTED and res.success and "acceptance point" in res.message
    assert res.iterations == first + 1
    for a, b in zip(res.history, full.history[: first + 1]):
        assert (a["iter"], a["cot"], a["inf_pr"], a["inf_du"]) == (b["iter"], b["cot"], b["inf_pr"], b["inf_du"])
    assert res.violation <= 10 * viol
    lines = []
    again = optimize(nlp, z0 + 1.0, max_iter=1, checkpoint=ck, progress=lines.append, accept=(viol, dual))
    assert again.status == ACCEPTED and np.array_equal(again.z, res.z)
    assert any("finished before" in s for s in lines)


def test_stages_by_name_with_their_own_substeps_and_acceptance_points():
    from biped.control.optimize.solve import DEFAULT_STAGES, select_stages

    assert select_stages() == DEFAULT_STAGES
    st = select_stages(["feasible", "min_cot"], substeps=6)
    assert [(s.name, s.substeps) for s in st] == [("feasible", 6), ("min_cot", 6)]
    # a stage's own substeps are exact, after --substeps raised them all
    st = select_stages(["feasible", "min_cot"], substeps=6, stage_substeps={"feasible": 3},
                       accept={"feasible": (1e-8, 1e-5)})
    assert [(s.name, s.substeps, s.accept) for s in st] == [("feasible", 3, (1e-8, 1e-5)), ("min_cot", 6, None)]
    assert st[1] == dataclasses.replace(DEFAULT_STAGES[1], substeps=6)  # everything else is the default's
    with pytest.raises(ValueError, match="unknown stage 'fastest'"):
        select_stages(["feasible", "fastest"])
    with pytest.raises(ValueError, match="not among the stages run"):
        select_stages(["min_cot"], stage_substeps={"feasible": 3})
    with pytest.raises(ValueError, match="at least 1"):
        select_stages(["min_cot"], stage_substeps={"min_cot": 0})
    with pytest.raises(ValueError, match="must be positive"):
        select_stages(["feasible"], accept={"feasible": (0.0, 1e-5)})


def test_a_min_cot_warm_started_from_its_own_gait_file_stays_at_its_optimum():
    """Restarted at the committed optimum (no multipliers in a gait file), IPOPT starts its bound
    multipliers on the central path and converges back to the same COT; with multipliers of 1
    this start left the optimum within 5 iterations and wandered off (COT 12 after 40)."""
    from biped.control.formats.gait import read_gait
    from biped.control.optimize.initial_guess import guess_from_gait
    from biped.control.optimize.solve import DEFAULT_STAGES, optimize_gait

    gait = read_gait("gaits/semi_telescopic.json")
    bm = load_model("semi_telescopic")
    stage = dataclasses.replace(DEFAULT_STAGES[1], substeps=gait.extra["substeps"], max_iter=40, restarts=0)
    from biped.control.optimize.options import upgrade_option_names

    opts = TranscriptionOptions(**upgrade_option_names(gait.extra["options"]))  # the file records impulse_margin
    first = GaitNLP(bm, dataclasses.replace(opts, cot_weight=stage.cot_weight, torque_weight=stage.torque_weight,
                                            substeps=stage.substeps))
    z0 = first.with_slacks(guess_from_gait(first, gait))
    assert first.violation(z0) > 1e-7  # the file's samples are not exactly the NLP's point
    nlp, z, (res,) = optimize_gait(bm, opts, stages=(stage,), z0=z0, progress=None)
    assert res.success and res.violation < 1e-8
    assert nlp.cot_on_nodes(z) == pytest.approx(first.cot_on_nodes(z0), rel=1e-3)
    assert max(h["cot"] for h in res.history) < 1.1 * first.cot_on_nodes(z0)  # it never left


def test_straight_clearance_keeps_the_swing_toe_up_through_the_knee_lock_only_when_asked():
    """semi_compass: by default the kneed swing's toe floor is the bump (4 s (1 - s))^2 x 15 mm,
    0 at the knee lock, and the straight swing has none. With straight_clearance h the kneed
    swing's floor past mid-phase falls only to h, the straight swing's starts at h and falls to
    0 at the touch-down, (1 - s^2)^2 h: continuous at the lock. The rows' bounds are these."""
    bm = load_model("semi_compass")
    off = GaitNLP(bm, dataclasses.replace(OPTS, segments=4))
    on = GaitNLP(bm, dataclasses.replace(OPTS, segments=4, straight_clearance=0.01))
    kneed, straight = off.phases
    s = np.linspace(0.0, 1.0, 9)
    assert np.allclose(off.clearance_floor(kneed, s), 0.015 * (4 * s * (1 - s)) ** 2)
    assert np.allclose(off.clearance_floor(straight, s), 0.0)
    fk, fs = on.clearance_floor(kneed, s), on.clearance_floor(straight, s)
    assert np.allclose(fk[s <= 0.5], 0.015 * (4 * s[s <= 0.5] * (1 - s[s <= 0.5])) ** 2)
    assert fk[-1] == pytest.approx(0.01) and np.all(fk[s >= 0.5] >= 0.01 - 1e-15)
    assert fs[0] == pytest.approx(0.01) and fs[-1] == 0.0 and np.all(np.diff(fs) <= 0)
    # the bounds of the toe-height rows at the nodes are the floor
    for ph, floor in ((kneed, fk), (straight, fs)):
        for i in range(1, 4):
            r = on.row_names.index(f"toe_z[{ph.name},{i}].toe_right")
            assert on.cl[r] == pytest.approx(float(on.clearance_floor(ph, i / 4)))
    # the kneed mechanisms' swing (no straight swing follows) keeps its bump
    kn = GaitNLP(load_model("kneed"), dataclasses.replace(OPTS, segments=2, straight_clearance=0.01))
    assert np.allclose(kn.clearance_floor(kn.phases[0], s), 0.015 * (4 * s * (1 - s)) ** 2)


def test_push_ready_rows_hold_the_push_response_at_every_single_support_node_only_when_asked():
    """``push_ready`` m adds, at every node of each single-support phase, mu (1 - m) L_z -+ L_x >= 0
    on the stance toe's held impulse per N s of forward hip impulse and -v_z >= 0 on the free
    toe's response (:func:`~biped.dynamics.impact.push_response`); none in double support. A
    springy mechanism, or a margin outside [0, 1), is an error naming the field."""
    from biped.dynamics.impact import push_response

    bm = load_model("semi_compass")
    base = dataclasses.replace(OPTS, segments=3)
    off = GaitNLP(bm, base)
    assert not any(n.startswith("push_") for n in off.row_names)
    nlp = GaitNLP(bm, dataclasses.replace(base, push_ready=0.1))
    added = [n for n in nlp.row_names if n.startswith("push_")]
    single = [p for p, ph in enumerate(nlp.phases) if len(ph.contacts) == 1 and not nlp.instant[p]]
    assert single and len(added) == 3 * 4 * len(single) and nlp.m == off.m + len(added)
    z = nlp.with_slacks(kinematic_guess(nlp))
    c = nlp.constraints(z)
    data = bm.create_data()
    mu = bm.friction * 0.9
    for p in single:
        ph = nlp.phases[p]
        toe = ph.contacts[0]
        for i in range(4):
            r = push_response(bm, data, z[nlp.X_idx[p][i]][: bm.nv], ph.constraints, toe)
            got = [c[nlp.row_names.index(f"{kind}[{ph.name},{i}].{toe}")] for kind in ("push_cone+", "push_cone-", "push_lift")]
            assert got == pytest.approx([mu * r.held[1] - r.held[0], mu * r.held[1] + r.held[0], -r.free_vz], abs=1e-12)
    with pytest.raises(ValueError, match="push_ready"):  # refused when the options are made
        dataclasses.replace(base, push_ready=1.0)
    with pytest.raises(ValueError, match="push_ready.*spring"):
        GaitNLP(load_model("springy_shin"), dataclasses.replace(base, push_ready=0.1))
