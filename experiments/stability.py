"""Orbital stability of a gait: the Poincare return map at the touch-down and its Floquet multipliers.

**Section** (:mod:`biped.control.track.return_map`): the post-impact state of the schedule's one
touch-down, in the step's canonical names (stance = left), base_x removed. Why there: the
touch-down is the one event every schedule has, sensed by a foot switch on the robot (the
step-to-step controller acts there), and its impact projects the state onto a smaller manifold
(the new toe held: its velocity rows vanish), so the section needs no transversality argument
and no phase direction is left in it: the reduced coordinates are a chart of the post-impact
manifold (positions: held toes on the ground, joints locked before or by the impact at their
values; velocities: the impact's J v = 0), of dimension d = 4 (kneed, semi_compass,
semi_telescopic: 5, 4, 5) to 9 (springy_shin). Multipliers of directions the section leaves
are not computed (there is no such direction); a chart direction the map does not reach (e.g. a
joint the next impact locks again) shows as a multiplier 0.

**Maps.** *Closed loop*: the plant and the whole-body controller over one step
(:func:`biped.control.track.return_map.closed_loop_step`), the controller's model nominal.
*Open loop*: the replay simulator (:func:`biped.dynamics.replay.simulate`, DOP853, located
events) with the gait's torques on the gait's own clock re-timed to the simulated events
(:class:`biped.control.open_loop.gait.GaitReplay`), stopped at the first state of the section's
phase in the next step.

**Jacobian.** Finite differences in the chart at the gait's section state x* = 0
(:func:`biped.control.track.return_map.fd_jacobian`: per column the map at x* + s h e_j,
s = -2..2, and the median of the four interval slopes: the central difference for a smooth map,
with a jump in one interval discarded). Steps, closed loop: ``h_q`` = 2e-5 (m, rad), ``h_v`` =
2e-4 (m/s, rad/s). The closed loop is sampled at 1 kHz: a perturbation that moves an event (the
sensed touch-down, knee lock, the controller's lift-off) across a tick changes the map by a jump
of ~1e-4 (a scan of semi_compass's map at 2e-4 spacing shows them), so the step is kept small
enough that few columns straddle one (and the median discards a single one), and large enough
that the plant's rounding (events located to 1e-10 s, the QP solved to 1e-9: differences ~1e-9 /
h ~ 1e-4 relative) and the truncation (O(h^2)) stay negligible against multipliers of 0.01 to
100; perturbations of 1e-4 already make semi_compass's swing toe scuff. Open loop: the steps
x 0.1 (``OPEN_STEP_SCALE``): its multipliers reach 100 (kneed), so the perturbed orbit leaves
the linear range sooner, and the replay's DOP853 at rtol 1e-10 allows it. The replay's failure
tests are relaxed for the open-loop map (friction 10, an impact's pull below 1e-2 N s counted as
none): the minimum-COT gaits touch down with the old toe's impulse at zero and the new toe's at
the cone's edge, so the strict tests would fail half the perturbed steps; the map is that of the
gait's hybrid dynamics, not a test of its admissibility. Each column's spread (largest minus
smallest slope) is written: a column much more spread than the others straddles jumps. The gait
is a fixed point of the open-loop map (up to the file's re-integration: the open loop's
Jacobian is taken at x* = 0); the closed loop's orbit is not exactly the file's (its fixed point
differs by ~1e-3), and its map's Jacobian changes at that scale (the sampled loop's event
timing), so the closed loop's Jacobian is taken at its own fixed point x_fp, found by iterating
the map from x* (it contracts; :func:`fixed_point`), and the step-to-step gain is designed and
checked there too (its target is x_fp).

**Step-to-step** (:mod:`biped.control.track.step_to_step`): B = dR/dp by central differences
(the same stencil, ``h_p`` = 5e-4 rad, a quarter of that when a perturbed step fails: kneed's
touch-down impulse leaves the cone for offsets of 4 mrad) with the parameters held for one step; the DLQR gain K
on (A, B) with
Q = diag(1/sq^2, 1/sv^2) (sq = 1e-3, sv = 1e-2) and R = 1/sp^2 (sp = 0.02 rad); the predicted
multipliers eig(A - B K) and, when asked, the multipliers of the closed loop *with* the
controller running, by the same central differences (the map then includes the clip and the
sampled update: its own Jacobian, not a prediction).

**File** ``biped-stability/1`` (:func:`write_stability`), JSON:

- ``schema``: "biped-stability/1"; ``mechanism``; ``gait``: the gait file's path; ``period`` (s);
  ``gain_options``: the controller gains asked over the file's own (``biped stability --gain``);
- ``section``: ``phase`` (index and name of the phase the touch-down starts), ``dim_q``, ``dim_v``
  (chart dimensions), ``q_star``, ``v_star`` (the chart's origin: canonical section state, m,
  rad, m/s, rad/s), ``Bq``, ``Bv`` (the chart's bases, n x dim, rows in ``joints`` order),
  ``joints``; ``h_q``, ``h_v`` (the difference steps);
- ``open_loop``, ``closed_loop``, ``step_to_step`` (each present when computed, else null):
  ``jacobian`` (d x d), ``multipliers`` (list of [re, im]), ``moduli`` (sorted, descending),
  ``spectral_radius``, ``residual`` (R(x0) - x0 at the Jacobian's point x0, the chart), ``step_time`` (s, the map's step
  duration at x*), ``asymmetry`` (per column: the spread of its slopes), ``failed_columns`` (columns whose step
  failed: the
  Jacobian is then not computed, ``spectral_radius`` null), ``wall_s`` (s of CPU time);
  ``closed_loop`` also ``fixed_point`` (x_fp, chart; the Jacobian's point) and
  ``fixed_point_iterations`` (the iteration's step sizes); ``step_to_step`` also
  ``B`` (d x m), ``predicted_multipliers``, ``predicted_radius`` (of A - B K), ``gain``
  (:meth:`biped.control.track.step_to_step.StepToStepGain.to_dict`: K, the target, the joints,
  the bump duration, the clip).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import scipy.linalg

from biped.control.formats.gait import Gait
from biped.control.formats.jsonio import write_json
from biped.control.open_loop.gait import GaitReplay
from biped.control.track.return_map import ClosedLoop, Section, StepFailed, closed_loop_step, fd_jacobian
from biped.control.track.step_to_step import StepToStep, StepToStepGain
from biped.dynamics.hybrid import Tolerances
from biped.dynamics.model import load_model
from biped.dynamics.replay import SimOptions, simulate
from biped.robots.variants import variant

SCHEMA = "biped-stability/1"
H_Q, H_V, H_P = 2e-5, 2e-4, 5e-4
OPEN_FRICTION = 10.0  # the open-loop map's toes: the cone is a failure test, not the dynamics
OPEN_STEP_SCALE = 0.1  # the open loop's difference steps: h_q, h_v x this
OPEN_IMPULSE_TOL = 1e-2  # N s: an impact's pull on a held toe below this counts as none (open loop)


class _AtSection(Exception):
    def __init__(self, t, q, v):
        self.t, self.q, self.v = t, q.copy(), v.copy()


def open_loop_step(cl: ClosedLoop, q0: np.ndarray, v0: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """One step of the open-loop replay from a section state: (duration s, q, v) at the next section."""
    sec = cl.section
    bm = _open_loop_model(cl)
    replay = GaitReplay(bm, cl.gait)

    def torque(t, q, v, phase, step):
        if step == 1 and phase.name == cl.bm.mechanism.phases[sec.k].name:
            raise _AtSection(t, q, v)  # the first evaluation of the phase: its entry state
        return replay(t, q, v, phase, step)

    try:
        res = simulate(bm, q0, v0, torque, steps=2, options=SimOptions(tol=Tolerances(impulse_tol=OPEN_IMPULSE_TOL)),
                       t0=sec.t_star, start_phase=sec.k)
    except _AtSection as hit:
        return hit.t - sec.t_star, hit.q, hit.v
    why = f"{res.flags[0].name}: {res.flags[0].message}" if res.flags else "the replay ended before the section"
    raise StepFailed(why)


def _open_loop_model(cl: ClosedLoop):
    """The replay's model: the gait's robot with a friction of OPEN_FRICTION (see the module docstring)."""
    bm = getattr(cl, "_open_bm", None)
    if bm is None:
        bm = cl._open_bm = load_model(cl.gait.mechanism, variant(cl.bm.params, friction=OPEN_FRICTION))
    return bm


def _map(cl: ClosedLoop, step: Callable) -> Callable[[np.ndarray], np.ndarray]:
    sec = cl.section

    def fn(x):
        q, v = sec.state(x)
        _, q1, v1 = step(q, v)
        return sec.coords(q1, v1)
    return fn


def _steps(sec: Section, h_q: float, h_v: float) -> np.ndarray:
    return np.r_[np.full(sec.Bq.shape[1], h_q), np.full(sec.Bv.shape[1], h_v)]


def _multipliers(J: np.ndarray) -> dict:
    ev = np.linalg.eigvals(J)
    mod = np.sort(np.abs(ev))[::-1]
    return {"multipliers": [[float(e.real), float(e.imag)] for e in ev], "moduli": mod.tolist(),
            "spectral_radius": float(mod[0]) if len(mod) else 0.0}


def analyze(cl: ClosedLoop, step: Callable, h_q: float = H_Q, h_v: float = H_V, x0: np.ndarray | None = None) -> dict:
    """The return map's Jacobian at x0 (default: the gait's section state) and its multipliers."""
    sec = cl.section
    fn = _map(cl, step)
    x0 = np.zeros(sec.dim) if x0 is None else x0
    wall = time.process_time()
    out: dict = {"failed_columns": []}
    try:
        q, v = sec.state(x0)
        T, q1, v1 = step(q, v)
        out["step_time"] = float(T)
        out["residual"] = (sec.coords(q1, v1) - x0).tolist()
        J, _, asym = _fd_robust(fn, x0, _steps(sec, h_q, h_v), out)
    except StepFailed as exc:
        out.update(jacobian=None, multipliers=None, moduli=None, spectral_radius=None, error=str(exc))
        out["wall_s"] = time.process_time() - wall
        return out
    out["jacobian"] = J.tolist() if J is not None else None
    out["asymmetry"] = asym.tolist() if asym is not None else None
    out.update(_multipliers(J) if J is not None else {"multipliers": None, "moduli": None, "spectral_radius": None})
    out["wall_s"] = time.process_time() - wall
    return out


def fixed_point(cl: ClosedLoop, step: Callable, x0: np.ndarray | None = None, iterations: int = 8,
                tol: float = 1e-6) -> tuple[np.ndarray, list[float]]:
    """The map's fixed point by iteration from x0 (default the gait's section state): x <- R(x),
    until a change below ``tol`` or ``iterations``; the changes' sizes too. A map that does not
    contract (the changes grow twice in a row) returns x0 (its fixed point is not reached so)."""
    sec = cl.section
    fn = _map(cl, step)
    x = np.zeros(sec.dim) if x0 is None else np.asarray(x0, float)
    start, sizes = x.copy(), []
    for _ in range(iterations):
        x_new = fn(x)
        sizes.append(float(np.max(np.abs(x_new - x))))
        x = x_new
        if sizes[-1] < tol:
            break
        if len(sizes) >= 3 and sizes[-1] > sizes[-2] > sizes[-3]:
            return start, sizes
    return x, sizes


def _fd_robust(fn, x0, h, out):
    """fd_jacobian, noting the columns whose perturbed step fails (the Jacobian is then None)."""
    failed = []

    def safe(x):
        try:
            return fn(x)
        except StepFailed as exc:
            j = int(np.argmax(np.abs(x - x0)))
            failed.append((j, str(exc)))
            return np.full(len(x0), np.nan)
    J, _, asym = fd_jacobian(safe, x0, h)  # asym: the slopes' spread
    out["failed_columns"] = [{"column": j, "error": e} for j, e in failed]
    if failed:
        return None, None, None
    return J, None, asym


def closed_loop_map(cl: ClosedLoop, s2s_factory: Callable | None = None) -> Callable:
    """The closed-loop step as a function of (q0, v0); with ``s2s_factory()`` -> StepToStep, that
    controller runs in the loop (a fresh one per step)."""
    def step(q, v):
        if s2s_factory is None:
            return closed_loop_step(cl, q, v)
        s2s = s2s_factory()
        return closed_loop_step(cl, q, v, reference=s2s.reference,
                                on_tick=lambda t, meas, ctrl: s2s.after_tick(t, meas.q, meas.v, ctrl))
    return step


def open_loop_map(cl: ClosedLoop) -> Callable:
    return lambda q, v: open_loop_step(cl, q, v)


def dlqr(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray) -> np.ndarray:
    """The discrete LQR gain K (u = -K x) of x+ = A x + B u."""
    P = scipy.linalg.solve_discrete_are(A, B, Q, R)
    return np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)


def design_step_to_step(cl: ClosedLoop, A: np.ndarray, x_fp: np.ndarray, joints: tuple[str, ...] | None = None,
                        h_p: float = H_P, sq: float = 1e-3, sv: float = 1e-2, sp: float = 0.02,
                        p_max: float = 0.05) -> tuple[StepToStepGain, np.ndarray, dict]:
    """B = dR/dp at the gait's section state by central differences, and the DLQR gain: (gain, B, predicted)."""
    sec, bm = cl.section, cl.bm
    joints = tuple(joints) if joints is not None else tuple(bm.motors)
    q0, v0 = sec.state(x_fp)  # B at the fixed point, where A is
    duration = float(cl.gait.period)

    def of_p(p):
        s2s = StepToStep(bm, cl.ref, fixed=p, control_dt=cl.control_dt, joints=joints, section_phase=sec.k,
                         duration=duration)
        _, q1, v1 = closed_loop_step(cl, q0, v0, reference=s2s.reference,
                                     on_tick=lambda t, meas, ctrl: s2s.after_tick(t, meas.q, meas.v, ctrl))
        return sec.coords(q1, v1)

    for h in (h_p, h_p / 4):
        try:
            B, _, _ = fd_jacobian(of_p, np.zeros(len(joints)), h)
            break
        except StepFailed:
            continue
    else:
        raise StepFailed("the offsets' steps fail (the touch-down's margins): no B")
    nq = sec.Bq.shape[1]
    Q = np.diag(np.r_[np.full(nq, sq ** -2), np.full(sec.Bv.shape[1], sv ** -2)])
    R = np.eye(len(joints)) * sp ** -2
    K = dlqr(A, B, Q, R)
    gain = StepToStepGain(bm.name, sec.k, joints, duration, sec.q_star.copy(), sec.v_star.copy(), sec.Bq.copy(),
                          sec.Bv.copy(), np.asarray(x_fp, float), K, p_max)
    pred = _multipliers(A - B @ K)
    return gain, B, {"predicted_multipliers": pred["multipliers"], "predicted_radius": pred["spectral_radius"]}


def stability_report(gait: Gait, gait_path: str = "", loops: tuple[str, ...] = ("open", "closed", "step_to_step"),
                     h_q: float = H_Q, h_v: float = H_V, progress: Callable[[str], None] | None = None,
                     cl: ClosedLoop | None = None, previous: dict | None = None) -> dict:
    """The ``biped-stability/1`` document of a gait (see the module docstring). ``previous``: a
    document of the same gait and section whose open-loop result is kept (not computed again)."""
    cl = cl if cl is not None else ClosedLoop.build(gait)
    sec, bm = cl.section, cl.bm
    say = progress or (lambda s: None)
    doc = {"schema": SCHEMA, "mechanism": gait.mechanism, "gait": str(gait_path), "period": float(gait.period),
           "joints": list(bm.joint_names),
           "section": {"phase": sec.k, "phase_name": bm.mechanism.phases[sec.k].name, "dim_q": sec.Bq.shape[1],
                       "dim_v": sec.Bv.shape[1], "q_star": sec.q_star.tolist(), "v_star": sec.v_star.tolist(),
                       "Bq": sec.Bq.tolist(), "Bv": sec.Bv.tolist()},
           "h_q": h_q, "h_v": h_v, "open_loop": None, "closed_loop": None, "step_to_step": None}
    if previous is not None and previous.get("section", {}).get("q_star") == doc["section"]["q_star"] \
            and previous.get("section", {}).get("v_star") == doc["section"]["v_star"]:
        for key, name in (("open_loop", "open"),):
            if previous.get(key) and name in loops:
                doc[key] = previous[key]
                say(f"{name} loop: kept from the previous file")
    if "open" in loops and doc["open_loop"] is None:
        say("open loop: the replay's return map ...")
        doc["open_loop"] = analyze(cl, open_loop_map(cl), h_q * OPEN_STEP_SCALE, h_v * OPEN_STEP_SCALE)
    if ("closed" in loops or "step_to_step" in loops) and doc["closed_loop"] is None:
        say("closed loop: plant + controller: its fixed point ...")
        step = closed_loop_map(cl)
        try:
            x_fp, sizes = fixed_point(cl, step)
        except StepFailed as exc:
            x_fp, sizes = np.zeros(sec.dim), [f"failed: {exc}"]  # type: ignore[list-item]
        say("closed loop: the Jacobian at it ...")
        c = analyze(cl, step, h_q, h_v, x0=x_fp)
        c["fixed_point"] = x_fp.tolist()
        c["fixed_point_iterations"] = sizes
        doc["closed_loop"] = c
    if "step_to_step" in loops and doc["closed_loop"].get("jacobian") is not None:
        say("step-to-step: B and the gain ...")
        c = doc["closed_loop"]
        A = np.asarray(c["jacobian"])
        x_fp = np.asarray(c["fixed_point"] if c.get("fixed_point") is not None else np.zeros(sec.dim))
        wall = time.process_time()
        try:
            gain, B, pred = design_step_to_step(cl, A, x_fp)
        except StepFailed as exc:
            doc["step_to_step"] = {"error": str(exc), "spectral_radius": None, "failed_columns": []}
            return doc
        say(f"  predicted radius with it {pred['predicted_radius']:.3f}; its own return map ...")
        s = analyze(cl, closed_loop_map(cl, lambda: StepToStep(bm, cl.ref, gain, control_dt=cl.control_dt)), h_q, h_v,
                    x0=x_fp)
        s.update(pred)
        s["B"] = B.tolist()
        s["gain"] = gain.to_dict()
        s["wall_s"] += time.process_time() - wall
        doc["step_to_step"] = s
    return doc


def write_stability(doc: dict, path: str | Path) -> Path:
    return write_json(path, doc)


def read_gain(path: str | Path, mechanism: str) -> StepToStepGain:
    """The step-to-step gain of a ``biped-stability/1`` file (ValueError when it has none, or is for another
    mechanism)."""
    import json

    doc = json.loads(Path(path).read_text())
    if doc.get("schema") != SCHEMA:
        raise ValueError(f"{path}: not a {SCHEMA} file")
    if doc.get("mechanism") != mechanism:
        raise ValueError(f"{path}: a {doc.get('mechanism')} file, not {mechanism}")
    s = doc.get("step_to_step")
    if not s or not s.get("gain"):
        raise ValueError(f"{path}: no step-to-step gain (run biped stability with the closed loop)")
    return StepToStepGain.from_dict(s["gain"])


def gain_for(gait: Gait, path: str | Path | None = None, progress: Callable[[str], None] | None = None
             ) -> StepToStepGain:
    """The step-to-step gain of ``gait``: from a ``biped-stability/1`` file when given (its section
    state must be the gait's own), else designed now (the closed loop's A, then B and the DLQR gain:
    ~4 (d + m) one-step walks, about a minute)."""
    cl = ClosedLoop.build(gait)
    sec = cl.section
    if path is not None:
        gain = read_gain(path, gait.mechanism)
        if gain.q_star.shape != sec.q_star.shape or not (np.allclose(gain.q_star, sec.q_star, atol=1e-9)
                                                           and np.allclose(gain.v_star, sec.v_star, atol=1e-9)):
            raise ValueError(f"{path}: its section state is not this gait's (a gain for another gait file)")
        return gain
    say = progress or (lambda s: None)
    say("designing the step-to-step gain: the closed loop's return map ...")
    step = closed_loop_map(cl)
    x_fp, _ = fixed_point(cl, step)
    c = analyze(cl, step, x0=x_fp)
    if c.get("jacobian") is None:
        raise StepFailed(f"the closed loop's return map failed: {c.get('error') or c['failed_columns']}")
    A = np.asarray(c["jacobian"])
    gain, _, pred = design_step_to_step(cl, A, x_fp)
    say(f"  closed-loop radius {c['spectral_radius']:.3f}, with the step-to-step gain (predicted) "
        f"{pred['predicted_radius']:.3f}")
    return gain
