"""The return map's numerics on a system with a known answer, and the closed-loop radius of a committed gait."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import scipy.linalg
from scipy.optimize import brentq

from biped.control.track.return_map import fd_jacobian

ROOT = Path(__file__).resolve().parents[1]


# ---- a linear hybrid system: affine flow xdot = A x + b, guard c.x = d, reset x+ = R x + r --------
A = np.array([[0.0, 0.1, 0.0], [0.3, -0.2, 1.5], [0.1, -1.5, 0.1]])  # x1 advances (x1dot = 1 + 0.1 x2)
b = np.array([1.0, 0.0, 0.2])
c = np.array([1.0, 0.0, 0.0])
d = 0.5
R = np.array([[1.0, 0.0, 0.0], [0.0, -0.8, 0.1], [0.0, 0.3, 0.9]])
r = np.array([-1.0, 0.0, 0.0])  # the reset puts x1 back at -0.5: the section is the plane x1 = -0.5


def flow(x0: np.ndarray, t: float) -> np.ndarray:
    """Exact affine flow: the augmented exponential of [[A, b], [0, 0]]."""
    G = np.zeros((4, 4))
    G[:3, :3], G[:3, 3] = A, b
    return (scipy.linalg.expm(G * t) @ np.r_[x0, 1.0])[:3]


def hit_time(x0: np.ndarray) -> float:
    """First t > 0 with c.x(t) = d, crossing upward (bracketed on a grid, then Brent)."""
    ts = np.linspace(1e-6, 3.0, 61)
    g = [c @ flow(x0, t) - d for t in ts]
    for i in range(len(ts) - 1):
        if g[i] < 0.0 <= g[i + 1]:
            return brentq(lambda t: c @ flow(x0, t) - d, ts[i], ts[i + 1], xtol=1e-15, rtol=1e-15)
    raise RuntimeError("no crossing")


def poincare(x0: np.ndarray) -> np.ndarray:
    return R @ flow(x0, hit_time(x0)) + r


def analytic_jacobian(x0: np.ndarray) -> np.ndarray:
    """D P = R (I - f c^T / (c^T f)) e^{A tau}: the flow's sensitivity with the hit-time
    correction of a hyperplane guard (f the vector field at the hit), then the reset."""
    tau = hit_time(x0)
    x_minus = flow(x0, tau)
    f = A @ x_minus + b
    Pi = np.eye(3) - np.outer(f, c) / (c @ f)
    return R @ Pi @ scipy.linalg.expm(A * tau)


def chart(y: np.ndarray) -> np.ndarray:
    """Reduced coordinates of the section x1 = -0.5: (x2, x3)."""
    return y[1:]


def lift(z: np.ndarray) -> np.ndarray:
    return np.r_[-0.5, z]


def fixed_point() -> np.ndarray:
    z = np.zeros(2)
    for _ in range(30):
        Pz = chart(poincare(lift(z)))
        Jz = analytic_jacobian(lift(z))[1:, 1:]
        dz = np.linalg.solve(np.eye(2) - Jz, Pz - z)
        z = z + dz
        if np.max(np.abs(dz)) < 1e-13:
            break
    return z


def test_linear_hybrid_return_map_jacobian():
    z_star = fixed_point()
    assert np.allclose(chart(poincare(lift(z_star))), z_star, atol=1e-11)
    J_exact = analytic_jacobian(lift(z_star))
    # the full Jacobian has the flow direction as its null direction: one multiplier 0
    assert min(abs(np.linalg.eigvals(J_exact))) < 1e-9
    J_red_exact = J_exact[1:, 1:]  # the section's own coordinates (c is e1: the chart is x2, x3)
    J_fd, f0, spread = fd_jacobian(lambda z: chart(poincare(lift(z))), z_star, 1e-5)
    assert np.allclose(f0, z_star, atol=1e-11)
    assert np.allclose(J_fd, J_red_exact, rtol=1e-6, atol=1e-7)
    mult_exact = np.sort_complex(np.linalg.eigvals(J_red_exact))
    mult_fd = np.sort_complex(np.linalg.eigvals(J_fd))
    assert np.allclose(mult_fd, mult_exact, atol=1e-6)
    # the nonzero multipliers of the full map are those of the section's map
    full = np.linalg.eigvals(J_exact)
    nonzero = np.sort_complex(full[np.abs(full) > 1e-9])
    assert np.allclose(nonzero, mult_exact, atol=1e-9)
    assert np.all(spread < 1e-3)


def test_fd_jacobian_discards_a_jump():
    """A jump in one of the four intervals of a column (a sampled controller's event crossing a
    tick) is discarded by the median of the interval slopes, and shows in the spread."""
    M = np.array([[0.5, 0.2], [-0.1, 0.3]])

    def fn(x):
        return M @ x + (np.array([1e-3, 0.0]) if x[0] > 1.5e-4 else 0.0)

    J, _, spread = fd_jacobian(fn, np.zeros(2), 1e-4)
    assert np.allclose(J, M, atol=1e-9)
    assert spread[0] > 1.0 and spread[1] < 1e-9


def test_rimless_wheel_multiplier():
    """The rimless wheel's analytic multiplier: its stance is an inverted pendulum, and the
    return map of the step's entry rate w -> cos(2a) sqrt(w^2 + 2 g/l (1 - cos(g_s + a) ... ))
    has the derivative cos^2(2a) w / w_next at the fixed point."""
    g_l, alpha, gamma = 9.81, math.radians(15), math.radians(4)  # g / l (1/s^2), half the spoke angle, slope

    def step(w):
        # energy over a stance from theta = gamma - alpha to gamma + alpha, then the impact's cos(2 alpha)
        w2 = w * w + 2 * g_l * (math.cos(gamma - alpha) - math.cos(gamma + alpha))
        return math.cos(2 * alpha) * math.sqrt(w2)

    w = 1.0
    for _ in range(200):
        w = step(w)
    c2 = math.cos(2 * alpha) ** 2
    exact = c2 * w / step(w)  # d step / d w at the fixed point
    assert exact == pytest.approx(c2, rel=1e-9)  # the fixed point: step(w) = w
    J, _, _ = fd_jacobian(lambda x: np.array([step(float(x[0]))]), np.array([w]), 1e-5)
    assert J[0, 0] == pytest.approx(c2, rel=1e-7)


@pytest.mark.slow
def test_closed_loop_radius_of_a_committed_gait(tmp_path):
    """semi_compass's closed-loop return map (plant + QP): a finite radius, the documented shape."""
    from biped.control.formats.gait import read_gait
    from biped.experiments.stability import SCHEMA, stability_report, write_stability

    gait = read_gait(ROOT / "gaits" / "semi_compass.json")
    doc = stability_report(gait, "gaits/semi_compass.json", loops=("closed",))
    path = write_stability(doc, tmp_path / "s.json")
    doc = json.loads(path.read_text())
    assert doc["schema"] == SCHEMA and doc["mechanism"] == "semi_compass"
    sec = doc["section"]
    d = sec["dim_q"] + sec["dim_v"]
    assert d == 4  # one toe and both knees held after the touch-down: 2 positions, 2 rates
    assert np.asarray(sec["Bq"]).shape == (6, sec["dim_q"])
    cl = doc["closed_loop"]
    assert np.asarray(cl["jacobian"]).shape == (d, d)
    assert len(cl["multipliers"]) == d and len(cl["residual"]) == d
    assert math.isfinite(cl["spectral_radius"]) and cl["spectral_radius"] == pytest.approx(cl["moduli"][0])
    assert 0.0 < cl["step_time"] < 2 * gait.period
    assert doc["open_loop"] is None and doc["step_to_step"] is None
    assert cl["spectral_radius"] < 1.0  # semi_compass walks every disturbed walk of issue 28 today


def test_step_to_step_offsets_are_a_continuous_bump():
    """The reference with offsets: the base rows while inactive, q + p w, v + p w' / T, a + p w'' / T^2
    inside the bump, relabelled on the phases of the next step; the gain's file round trip."""
    from biped.control.formats.gait import read_gait
    from biped.control.track.reference import GaitReference
    from biped.control.track.step_to_step import OffsetReference, StepToStepGain, bump
    from biped.dynamics.model import load_model

    assert bump(0.0) == (0.0, 0.0, 0.0) and bump(1.0) == (0.0, 0.0, 0.0)
    w, dw, _ = bump(1e-6)
    assert w < 1e-10 and abs(dw) < 1e-4
    h = 1e-6
    for s in (0.2, 0.5, 0.9):
        assert bump(s)[1] == pytest.approx((bump(s + h)[0] - bump(s - h)[0]) / (2 * h), rel=1e-6)
        assert bump(s)[2] == pytest.approx((bump(s + h)[1] - bump(s - h)[1]) / (2 * h), rel=1e-5)
    bm = load_model("semi_compass")
    gait = read_gait(ROOT / "gaits" / "semi_compass.json")
    base = GaitReference(bm, gait)
    ref = OffsetReference.of(base)
    n = bm.nv
    assert np.array_equal(ref.row(0, 0.1), base.row(0, 0.1))
    off = np.zeros(n)
    off[bm.idx("hip_right")] = 0.01
    T = 0.33
    ref.set_offsets(off, 1.0, T, 1, bm.swap_permutation)  # section phase 1: phase 0 is the next step
    ref.now = 1.0 + 0.25 * T
    w, dw, ddw = bump(0.25)
    d = ref.row(1, 0.1) - base.row(1, 0.1)
    assert np.allclose(d[:n], w * off) and np.allclose(d[n:2 * n], dw / T * off)
    assert np.allclose(d[2 * n:3 * n], ddw / T ** 2 * off) and not np.any(d[3 * n:])
    d0 = ref.row(0, 0.1) - base.row(0, 0.1)  # the next step: the offset on the other (physical) leg
    assert np.allclose(d0[:n], w * off[bm.swap_permutation]) and d0[bm.idx("hip_left")] > 0
    ref.now = 1.0 + 1.1 * T
    assert np.array_equal(ref.row(1, 0.1), base.row(1, 0.1))
    g = StepToStepGain("semi_compass", 0, tuple(bm.motors), T, np.zeros(n), np.ones(n), np.eye(n)[:, :2],
                       np.eye(n)[:, 2:4], np.arange(4.0), np.arange(16.0).reshape(4, 4), 0.03)
    g2 = StepToStepGain.from_dict(json.loads(json.dumps(g.to_dict())))
    assert g2.joints == g.joints and np.array_equal(g2.K, g.K) and np.array_equal(g2.Bv, g.Bv) and g2.p_max == 0.03


def test_track_with_the_step_to_step_controller_starts_at_the_touch_down():
    """run_tracking with the committed kneed gain: the walk starts at the touch-down sample (double
    support, every toe held), updates at each section, records the updates and stays within the clip."""
    from biped.control.formats.gait import read_gait
    from biped.control.track.loop import TrackOptions, run_tracking
    from biped.experiments.stability import gain_for

    gait = read_gait(ROOT / "gaits" / "kneed.json")
    gain = gain_for(gait, ROOT / "bench" / "stability" / "kneed.json")
    rec = run_tracking(gait, TrackOptions(steps=1, step_to_step=gain))
    s = rec["summary"]
    assert rec["options"]["start_phase"] == "double_support" and rec["options"]["step_to_step"]
    assert not s["fell"] and s["steps_completed"] == 1
    ups = rec["step_to_step"]["updates"]
    assert len(ups) == s["step_to_step_updates"] == 2  # at the start and at the next touch-down
    assert all(abs(p) <= gain.p_max for u in ups for p in u["p"])
    with pytest.raises(ValueError):
        run_tracking(gait, TrackOptions(steps=1, step_to_step=gain, controller_process=True))
