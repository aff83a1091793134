"""The paper's gait optimization (Dadashzadeh et al., section 3), reproduced as the baseline.

Method, as the paper describes it:

- **Decision vector (Eq. 19)**: the initial state of the step (leg joint values and rates; the
  base is solved from the stance toe) followed by the motor torques, a first-order hold with
  ``K = 4`` points per motor per phase: in phase p, motor j's torque is linear between the knots
  ``u_pj1 .. u_pj4`` (N m).
- **Objective**: "the sum of the state error and energy expenditure" plus a penalty that keeps the
  speed at 0.6 m/s:  ``J = w_e error + w_c COT + w_v (speed - 0.6)^2``, with ``error`` the 2-norm
  periodicity error (:mod:`biped.dynamics.periodicity`) and COT of Eq. 12.
- **Single shooting**: every evaluation simulates one step through the hybrid simulator
  (:func:`biped.dynamics.replay.simulate`); the phase durations are whatever the events make them.
- **Successive optimizations** (Fig. 9): each run restarts from the previous run's optimum; the
  progression (error, COT, speed, objective, wall time) is recorded per run.

Choices the paper leaves open (docs/guide/baseline.md):

- weights: ``w_e = w_c = 1`` (the paper's "sum"), ``w_v = 100 s^2/m^2``;
- the state variables are every leg joint that the first phase leaves free (for the springy
  schedules that includes the returning swing shin); joints locked in the first phase start at
  their lock (0) and still;
- knot times: knot i of phase p sits at ``i T_p / (K - 1)`` after the phase start, ``T_p`` a
  *nominal* duration fixed during a run (the torque holds its last knot past ``T_p``). Run 1 takes
  ``T_p`` from the initial guess; each later run re-times the knots to the phase durations that
  the previous optimum actually produced, if that does not raise the objective (else it keeps
  the old timing). A phase that was empty gets ``T_p = min_span`` (5 ms);
- a step that does not complete (a flag, an impossible impact, an inconsistent start) scores
  ``fail_penalty (2 - progress)``, ``progress`` in [0, 1] the fraction of the schedule reached
  (phases completed plus a tent of the time t spent in the phase it failed in: ``t / T_p`` up
  to ``T_p``, then down with slope 1/2, so that lingering in a phase past its nominal duration
  does not pay), so every completed step beats every failed one;
- optimizer: Nelder-Mead (bounded, scipy), a derivative-free method, as MATLAB's ``fminsearch``
  would be for this penalty objective with discontinuities; each restart builds a fresh simplex
  around the previous optimum, which is what makes successive runs escape a collapsed simplex.
  SLSQP and Powell can be chosen instead;
- the initial guess is the mechanism's demonstration step (``robots/demo_steps``): its initial state,
  and the PD controller's torques at the knot times of each phase it reaches (zero in the others).

Units: s, m, rad, m/s, rad/s, N m, J; COT is dimensionless.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Callable

import numpy as np

from biped.control.formats.jsonio import write_json
from biped.control.formats.provenance import software_versions
from biped.dynamics.energy import cost_of_transport
from biped.dynamics.model import BipedModel, StateError
from biped.dynamics.periodicity import periodic_error
from biped.dynamics.replay import SimOptions, SimResult, simulate
from biped.robots.mechanisms import Phase
from biped.robots.paths import urdf_record

METHODS = ("Nelder-Mead", "Powell", "SLSQP")


class BaselineError(ValueError):
    """Bad input to the baseline (a decision vector of the wrong size, an unknown method, ...)."""


@dataclass(frozen=True)
class BaselineOptions:
    """Weights, discretization and budget of the paper's method."""

    speed: float = 0.6  # m/s, the target average speed
    error_weight: float = 1.0  # w_e, per unit of the mixed-unit 2-norm error
    cot_weight: float = 1.0  # w_c
    speed_weight: float = 100.0  # w_v, s^2/m^2
    knots: int = 4  # FOH points per motor per phase (the paper: 4)
    min_span: float = 5e-3  # s, nominal duration of a phase that was empty
    default_span: float = 0.05  # s, nominal duration of a phase the initial guess does not reach
    fail_penalty: float = 1e3
    method: str = "Nelder-Mead"
    runs: int = 5  # successive optimizations
    evals_per_run: int = 800  # objective evaluations per run (the optimizer's budget)
    run_time: float = 150.0  # s, wall-time budget per run
    rtol: float = 1e-8  # simulator tolerances during the optimization
    sample_dt: float = 0.05  # s, recorded sample spacing during the optimization (only the end matters)

    def __post_init__(self):
        if self.method not in METHODS:
            raise BaselineError(f"method {self.method!r}: choose one of {', '.join(METHODS)}")
        if self.knots < 2:
            raise BaselineError(f"knots must be >= 2 for a first-order hold, got {self.knots}")
        if self.runs < 1 or self.evals_per_run < 1:
            raise BaselineError("runs and evals_per_run must be >= 1")
        for name in ("speed", "min_span", "default_span", "run_time", "rtol", "sample_dt"):
            if not getattr(self, name) > 0:
                raise BaselineError(f"{name} must be positive, got {getattr(self, name)}")


# ------------------------------------------------------------------ parametrization (Eq. 19)
@dataclass(frozen=True)
class Layout:
    """Where each decision variable sits: state values, state rates, then torque knots per phase."""

    mechanism: str
    state_joints: tuple[str, ...]  # leg joints free in the first phase
    phases: tuple[str, ...]
    motors: tuple[tuple[str, ...], ...]  # per phase, the motors of that phase
    knots: int

    @property
    def n_state(self) -> int:
        return 2 * len(self.state_joints)

    @property
    def size(self) -> int:
        return self.n_state + self.knots * sum(len(m) for m in self.motors)

    def torque_slices(self) -> list[slice]:
        out, i = [], self.n_state
        for m in self.motors:
            out.append(slice(i, i + self.knots * len(m)))
            i += self.knots * len(m)
        return out

    def pack(self, joints: dict[str, float], rates: dict[str, float], torques: list[np.ndarray]) -> np.ndarray:
        """Decision vector from joint values (rad, m), rates (rad/s, m/s) and per-phase knots (motors, K) N m."""
        if len(torques) != len(self.phases):
            raise BaselineError(f"{self.mechanism}: {len(torques)} torque blocks for {len(self.phases)} phases")
        parts = [np.array([float(joints.get(j, 0.0)) for j in self.state_joints]),
                 np.array([float(rates.get(j, 0.0)) for j in self.state_joints])]
        for name, m, u in zip(self.phases, self.motors, torques):
            u = np.asarray(u, dtype=float)
            if u.shape != (len(m), self.knots):
                raise BaselineError(f"{self.mechanism}: phase {name}: torque knots must have shape "
                                    f"({len(m)}, {self.knots}), got {u.shape}")
            parts.append(u.ravel())
        return np.concatenate(parts)

    def unpack(self, x) -> tuple[dict[str, float], dict[str, float], list[np.ndarray]]:
        x = np.asarray(x, dtype=float)
        if x.shape != (self.size,):
            raise BaselineError(f"{self.mechanism}: decision vector must have {self.size} entries, got {x.shape}")
        if not np.all(np.isfinite(x)):
            raise BaselineError(f"{self.mechanism}: decision vector is not finite")
        n = len(self.state_joints)
        joints = dict(zip(self.state_joints, x[:n].tolist()))
        rates = dict(zip(self.state_joints, x[n: 2 * n].tolist()))
        torques = [x[s].reshape(len(m), self.knots) for s, m in zip(self.torque_slices(), self.motors)]
        return joints, rates, torques

    def names(self) -> list[str]:
        """One label per decision variable (for checkpoints and reports)."""
        out = [f"q:{j}" for j in self.state_joints] + [f"v:{j}" for j in self.state_joints]
        for p, m in zip(self.phases, self.motors):
            out += [f"u:{p}:{j}:{k + 1}" for j in m for k in range(self.knots)]
        return out


def layout_for(bm: BipedModel, knots: int = 4) -> Layout:
    first = bm.mechanism.phases[0]
    state = tuple(j for j in bm.joint_names if not j.startswith("base_") and j not in first.locked)
    return Layout(bm.name, state, tuple(p.name for p in bm.mechanism.phases),
                  tuple(tuple(p.motors) for p in bm.mechanism.phases), knots)


def bounds(bm: BipedModel, layout: Layout) -> tuple[np.ndarray, np.ndarray]:
    """Box bounds: joint limits, |rate| <= the motor rate limit (rad/s) or 2 m/s (shins), |u| <= torque limit."""
    lo, hi = [], []
    for j in layout.state_joints:
        i = bm.idx(j)
        lo.append(bm.lower_limit[i])
        hi.append(bm.upper_limit[i])
    for j in layout.state_joints:
        r = 2.0 if j.startswith("shin_") else bm.velocity_limit
        lo.append(-r)
        hi.append(r)
    nu = layout.size - layout.n_state
    lo += [-bm.torque_limit] * nu
    hi += [bm.torque_limit] * nu
    return np.asarray(lo, float), np.asarray(hi, float)


def scales(layout: Layout) -> np.ndarray:
    """Typical step of each variable (rad, m, rad/s, m/s, N m): the optimizer works in x / scale."""
    s = [0.005 if j.startswith("shin_") else 0.05 for j in layout.state_joints]
    s += [0.05 if j.startswith("shin_") else 0.3 for j in layout.state_joints]
    s += [0.5] * (layout.size - layout.n_state)
    return np.asarray(s, float)


def initial_state(bm: BipedModel, layout: Layout, x) -> tuple[np.ndarray, np.ndarray]:
    """(q0, v0): the decision vector's leg state with the stance toe at the origin, still."""
    from biped.dynamics.initial import stance_state

    joints, rates, _ = layout.unpack(x)
    toe = bm.mechanism.phases[0].contacts[0]
    return stance_state(bm, joints, rates, toe=toe)


# ------------------------------------------------------------------ first-order hold torques
def foh(knot_times: np.ndarray, knot_values: np.ndarray, t: float) -> np.ndarray:
    """Linear interpolation between knots (per row of ``knot_values``), held beyond the ends."""
    return np.array([np.interp(t, knot_times, row) for row in np.atleast_2d(knot_values)])


def knot_times(span: float, knots: int, min_span: float) -> np.ndarray:
    """s after the phase start: ``knots`` points evenly over max(span, min_span)."""
    return np.linspace(0.0, max(float(span), min_span), knots)


class FohTorque:
    """Torque callback of :func:`simulate`: the FOH schedule of each phase on its own clock.

    In phase p the clock starts when the simulator first asks for p's torque (the phase start);
    the knots sit at ``knot_times(spans[p])``. A phase of zero duration applies nothing.
    """

    def __init__(self, bm: BipedModel, layout: Layout, x, spans, min_span: float = 5e-3):
        _, _, self.torques = layout.unpack(x)
        if len(spans) != len(layout.phases):
            raise BaselineError(f"{layout.mechanism}: {len(spans)} spans for {len(layout.phases)} phases")
        self.times = [knot_times(s, layout.knots, min_span) for s in spans]
        self.cols = [np.array([bm.idx(m) for m in ms], dtype=int) for ms in layout.motors]
        self.index = {n: i for i, n in enumerate(layout.phases)}
        self.nv = bm.nv
        self._start: dict[tuple[int, str], float] = {}

    def __call__(self, t: float, q: np.ndarray, v: np.ndarray, phase: Phase, step: int) -> np.ndarray:
        k = self.index[phase.name]
        t0 = self._start.setdefault((step, phase.name), t)
        tau = np.zeros(self.nv)
        tau[self.cols[k]] = foh(self.times[k], self.torques[k], t - t0)
        return tau


# ------------------------------------------------------------------ single-shooting evaluation
@dataclass
class StepEvaluation:
    """One simulated step of a decision vector and its objective."""

    objective: float
    completed: bool
    error: float = math.nan  # mixed-unit 2-norm
    cot: float = math.nan
    speed: float = math.nan  # m/s
    stride: float = math.nan  # m
    period: float = math.nan  # s
    work: float = math.nan  # J
    durations: dict[str, float] = field(default_factory=dict)  # s per phase
    failure: str = ""  # why a step did not complete
    progress: float = 0.0  # fraction of the schedule reached

    def summary(self) -> dict:
        return asdict(self)


def phase_durations(bm: BipedModel, res: SimResult) -> dict[str, float]:
    """s per schedule phase of step 0 (stop modes of a phase summed; a skipped phase is 0)."""
    out = {p.name: 0.0 for p in bm.mechanism.phases}
    for s in res.segments:
        if s.step == 0:
            out[s.phase] += float(s.t[-1] - s.t[0])
    return out


def _progress(bm: BipedModel, res: SimResult | None, spans) -> float:
    if res is None or not res.segments:
        return 0.0
    names = [p.name for p in bm.mechanism.phases]
    last = res.segments[-1].phase
    k = names.index(last)
    t_in = sum(float(s.t[-1] - s.t[0]) for s in res.segments if s.phase == last and s.step == 0)
    r = t_in / max(spans[k], 1e-3)
    within = r if r <= 1.0 else max(0.0, 1.0 - 0.5 * (r - 1.0))
    return (k + within) / len(names)


def evaluate(bm: BipedModel, layout: Layout, x, spans, opts: BaselineOptions,
             sim: SimOptions | None = None, keep: bool = False):
    """Simulate one step of ``x`` and score it. Returns a StepEvaluation (and the SimResult if ``keep``)."""
    from biped.dynamics.impact import ImpactError
    from biped.dynamics.phase import SingularConstraintError

    sim = sim or SimOptions(rtol=opts.rtol, atol=opts.rtol, sample_dt=opts.sample_dt)
    res = None

    def failed(why: str):
        p = _progress(bm, res, spans)
        ev = StepEvaluation(opts.fail_penalty * (2.0 - p), False, failure=why, progress=p)
        return (ev, res) if keep else ev

    try:
        q0, v0 = initial_state(bm, layout, x)
        res = simulate(bm, q0, v0, FohTorque(bm, layout, x, spans, opts.min_span), steps=1, options=sim)
    except (StateError, ImpactError, SingularConstraintError, RuntimeError) as exc:
        return failed(f"{type(exc).__name__}: {exc}")
    if res.flags or res.steps_completed < 1:
        f = res.flags[0] if res.flags else None
        return failed(f"{f.name} at t = {f.t:.4f} s in {f.phase}" if f else "step not completed")
    last = [s for s in res.segments if s.step == 0][-1]
    ev = score(bm, q0, v0, last.q[-1], last.v[-1], res.total_work, float(res.t_end), opts)
    if not ev.completed:
        return failed(ev.failure)
    ev.durations = phase_durations(bm, res)
    return (ev, res) if keep else ev


def score(bm: BipedModel, q0, v0, q_end, v_end, work: float, period: float, opts: BaselineOptions) -> StepEvaluation:
    """The paper's objective of a completed step from its start and end states (pure).

    (q_end, v_end) is the state at the end of the step *before* its closing event map (canonical
    names, stance = left), ``work`` the motor work of Eq. 11 (J), ``period`` the step time (s).
    ``J = w_e error + w_c COT + w_v (speed - target)^2``.
    """

    ix = bm.idx("base_x")
    stride = float(q_end[ix] - q0[ix])
    if not stride > 1e-4 or not period > 0:
        return StepEvaluation(opts.fail_penalty, False, failure=f"no forward step (hip advance {stride:.2e} m)",
                              progress=1.0)
    err = periodic_error(bm, q0, v0, q_end, v_end, stride)
    cot = cost_of_transport(work, bm.total_mass, bm.gravity, stride)
    speed = stride / period
    J = opts.error_weight * err + opts.cot_weight * cot + opts.speed_weight * (speed - opts.speed) ** 2
    return StepEvaluation(float(J), True, err, cot, speed, stride, period, float(work), progress=1.0)


# ------------------------------------------------------------------ initial guess
def demo_guess(bm: BipedModel, layout: Layout, opts: BaselineOptions) -> tuple[np.ndarray, list[float]]:
    """(x, spans) from the demonstration step: its initial state and its PD torques at the knots."""
    from biped.control.open_loop.keyframe_pd import KeyframePD, load_demo_step

    demo = load_demo_step(bm, None)
    ctrl = KeyframePD(bm, demo)
    q0, v0 = ctrl.initial_state()
    res = simulate(bm, q0, v0, ctrl, steps=1, options=SimOptions(rtol=opts.rtol, atol=opts.rtol))
    segs = [s for s in res.segments if s.step == 0]
    reached = {s.phase for s in segs}
    durations = phase_durations(bm, res)
    spans, torques = [], []
    for name, motors in zip(layout.phases, layout.motors):
        span = durations[name] if name in reached else opts.default_span
        if res.flags and name == segs[-1].phase:  # the phase the demo failed in: at least default_span
            span = max(span, opts.default_span)
        spans.append(span)
        u = np.zeros((len(motors), layout.knots))
        if name in reached and durations[name] > 0:
            ps = [s for s in segs if s.phase == name]
            t = np.concatenate([s.t for s in ps])
            tau = np.vstack([s.tau for s in ps])
            tk = t[0] + knot_times(span, layout.knots, opts.min_span)
            for r, m in enumerate(motors):
                u[r] = np.interp(tk, t, tau[:, bm.idx(m)])
        torques.append(np.clip(u, -bm.torque_limit, bm.torque_limit))
    joints = {j: float(q0[bm.idx(j)]) for j in layout.state_joints}
    rates = {j: float(v0[bm.idx(j)]) for j in layout.state_joints}
    x = layout.pack(joints, rates, torques)
    lo, hi = bounds(bm, layout)
    return np.clip(x, lo, hi), spans


# ------------------------------------------------------------------ one run of the optimizer
class _Budget(Exception):
    pass


@dataclass
class RunRecord:
    """One successive optimization (run 0 is the initial guess)."""

    run: int
    objective_start: float
    objective: float
    completed: bool
    error: float
    cot: float
    speed: float
    stride: float
    period: float
    durations: dict[str, float]
    spans: list[float]  # s, nominal knot spans of the run
    evaluations: int
    wall_time: float  # s
    method: str
    message: str
    x: list[float]

    def figures(self) -> dict:
        d = asdict(self)
        d.pop("x")
        return d


def optimize_run(bm: BipedModel, layout: Layout, x0, spans, opts: BaselineOptions, run: int,
                 progress: Callable[[str], None] | None = print) -> RunRecord:
    """One optimization from ``x0`` with fixed knot spans; returns its best evaluated point."""
    from scipy.optimize import Bounds, minimize

    lo, hi = bounds(bm, layout)
    s = scales(layout)
    x0 = np.clip(np.asarray(x0, float), lo, hi)
    start = evaluate(bm, layout, x0, spans, opts)
    best = {"J": start.objective, "x": x0.copy(), "ev": start}
    count = [0]
    t0 = time.perf_counter()

    def f(z):
        if count[0] >= opts.evals_per_run or time.perf_counter() - t0 > opts.run_time:
            raise _Budget
        x = np.clip(z * s, lo, hi)
        ev = evaluate(bm, layout, x, spans, opts)
        count[0] += 1
        if ev.objective < best["J"]:
            best.update(J=ev.objective, x=x.copy(), ev=ev)
        if progress and count[0] % 50 == 0:
            b = best["ev"]
            progress(f"  run {run}  eval {count[0]:5d}  best J {best['J']:9.4f}  error {b.error:9.3e}  "
                     f"COT {b.cot:8.4f}  speed {b.speed:6.3f} m/s  {time.perf_counter() - t0:6.1f} s")
        return ev.objective

    z0 = x0 / s
    zb = Bounds(lo / s, hi / s)
    message = ""
    try:
        if opts.method == "Nelder-Mead":
            simplex = np.vstack([z0] + [z0 + np.eye(len(z0))[i] * (1.0 if z0[i] + 1.0 <= zb.ub[i] else -1.0)
                                        for i in range(len(z0))])
            r = minimize(f, z0, method="Nelder-Mead", bounds=zb,
                         options={"initial_simplex": simplex, "maxfev": opts.evals_per_run, "xatol": 1e-4,
                                  "fatol": 1e-7, "adaptive": True})
        elif opts.method == "Powell":
            r = minimize(f, z0, method="Powell", bounds=zb, options={"maxfev": opts.evals_per_run, "xtol": 1e-4})
        else:
            r = minimize(f, z0, method="SLSQP", bounds=zb,
                         options={"maxiter": opts.evals_per_run, "eps": 1e-4, "ftol": 1e-9})
        message = str(r.message)
    except _Budget:
        message = "budget reached"
    b = best["ev"]
    rec = RunRecord(run=run, objective_start=start.objective, objective=best["J"], completed=b.completed,
                    error=b.error, cot=b.cot, speed=b.speed, stride=b.stride, period=b.period,
                    durations=b.durations, spans=[float(x) for x in spans], evaluations=count[0],
                    wall_time=time.perf_counter() - t0, method=opts.method,
                    message=message + ("" if b.completed else f"; best point fails: {b.failure}"),
                    x=best["x"].tolist())
    if progress:
        progress(f"run {run}: {message}; {count[0]} evaluations, {rec.wall_time:.1f} s; J {rec.objective_start:.4f} -> "
                 f"{rec.objective:.4f}, error {rec.error:.3e}, COT {rec.cot:.4f}, speed {rec.speed:.3f} m/s")
    return rec


def retimed_spans(bm: BipedModel, layout: Layout, rec: RunRecord, opts: BaselineOptions) -> list[float]:
    """The next run's knot spans: the phase durations the optimum produced, unless that raises J."""
    if not rec.completed:
        return list(rec.spans)
    new = [rec.durations.get(p, s) for p, s in zip(layout.phases, rec.spans)]
    if np.allclose(new, rec.spans, atol=1e-9):
        return list(rec.spans)
    ev = evaluate(bm, layout, rec.x, new, opts)
    return new if ev.objective <= rec.objective else list(rec.spans)


# ------------------------------------------------------------------ successive runs, checkpoints
def _checkpoint_path(directory: Path, mechanism: str, run: int) -> Path:
    return Path(directory) / f"{mechanism}.run{run:02d}.json"


def _key(bm: BipedModel, layout: Layout, opts: BaselineOptions) -> dict:
    o = asdict(opts)
    o.pop("runs")  # more runs may be asked for on a resume
    return {"mechanism": bm.name, "size": layout.size, "options": o}


def save_run(directory: Path, bm: BipedModel, layout: Layout, opts: BaselineOptions, rec: RunRecord) -> Path:
    doc = {"key": _key(bm, layout, opts), "record": asdict(rec)}
    return write_json(_checkpoint_path(directory, bm.name, rec.run), doc)


def load_run(directory: Path, bm: BipedModel, layout: Layout, opts: BaselineOptions, run: int) -> RunRecord | None:
    """The completed run ``run`` from its checkpoint, or None (missing, or for another problem)."""
    path = _checkpoint_path(directory, bm.name, run)
    if not path.is_file():
        return None
    try:
        raw = json.loads(path.read_text())
    except json.JSONDecodeError:
        return None
    if raw.get("key") != json.loads(json.dumps(_key(bm, layout, opts))):
        return None
    rec = raw["record"]
    for name in ("objective_start", "objective", "error", "cot", "speed", "stride", "period"):
        rec[name] = math.nan if rec.get(name) is None else rec[name]  # null: strict JSON has no NaN
    return RunRecord(**rec)


@dataclass
class BaselineResult:
    layout: Layout
    records: list[RunRecord]  # run 0 (initial guess), then one per run

    @property
    def best(self) -> RunRecord:
        done = [r for r in self.records if r.completed] or self.records
        return min(done, key=lambda r: r.objective)


def run_baseline(bm: BipedModel, opts: BaselineOptions | None = None, checkpoint_dir: str | Path | None = None,
                 progress: Callable[[str], None] | None = print, guess=None) -> BaselineResult:
    """The paper's successive optimizations; completed runs are checkpointed and resumed."""
    opts = opts or BaselineOptions()
    layout = layout_for(bm, opts.knots)
    ck = Path(checkpoint_dir) if checkpoint_dir is not None else None
    rec0 = load_run(ck, bm, layout, opts, 0) if ck is not None else None
    if rec0 is None:
        t0 = time.perf_counter()
        x, spans = guess if guess is not None else demo_guess(bm, layout, opts)
        ev = evaluate(bm, layout, x, spans, opts)
        rec0 = RunRecord(0, ev.objective, ev.objective, ev.completed, ev.error, ev.cot, ev.speed, ev.stride,
                         ev.period, ev.durations, [float(s) for s in spans], 1, time.perf_counter() - t0,
                         "initial guess", ev.failure or "initial guess", np.asarray(x, float).tolist())
        if ck is not None:
            save_run(ck, bm, layout, opts, rec0)
    elif progress:
        progress(f"{bm.name}: resuming, run 0 (initial guess) from {ck}")
    records = [rec0]
    if progress:
        progress(f"{bm.name}: {layout.size} decision variables ({layout.n_state} state, "
                 f"{layout.size - layout.n_state} torque knots), method {opts.method}; initial guess "
                 f"J {rec0.objective:.4f}" + ("" if rec0.completed else f" ({rec0.message})"))
    for run in range(1, opts.runs + 1):
        rec = load_run(ck, bm, layout, opts, run) if ck is not None else None
        if rec is not None:
            if progress:
                progress(f"run {run}: restored from checkpoint (J {rec.objective:.4f})")
        else:
            prev = records[-1]
            spans = retimed_spans(bm, layout, prev, opts) if run > 1 else list(prev.spans)
            rec = optimize_run(bm, layout, prev.x, spans, opts, run, progress)
            if ck is not None:
                save_run(ck, bm, layout, opts, rec)
        records.append(rec)
    return BaselineResult(layout, records)


def progress_document(bm: BipedModel, result: BaselineResult, opts: BaselineOptions, final: dict | None) -> dict:
    """The JSON written as ``<mechanism>_progress.json``."""
    return {
        "schema": "biped-baseline-progress/1",
        "mechanism": bm.name,
        "method": "paper (Dadashzadeh et al. sec. 3): FOH torques, initial state, single shooting, successive runs",
        "options": asdict(opts),
        "variables": result.layout.names(),
        "runs": [r.figures() for r in result.records],
        "wall_time": float(sum(r.wall_time for r in result.records)),
        "best_run": result.best.run,
        "best_x": result.best.x,
        "final": final,
    }


def accurate_gait(bm: BipedModel, result: BaselineResult, opts: BaselineOptions):
    """The best point re-simulated at the simulator's default accuracy, as a gait (or None if it fails)."""
    from biped.control.formats.gait import gait_from_result

    best = result.best
    if not best.completed:
        return None, None
    ev, res = evaluate(bm, result.layout, best.x, best.spans, opts, sim=SimOptions(), keep=True)
    if not ev.completed:
        return None, ev
    gait = gait_from_result(bm, res, urdf_record(bm.name), extra={
        "solver": f"paper's method: single shooting, scipy {opts.method}, {opts.runs} successive runs",
        "baseline_run": best.run, "knot_spans": best.spans, "software": software_versions(),
    })
    return gait, ev


def with_options(opts: BaselineOptions, **changes) -> BaselineOptions:
    return replace(opts, **{k: v for k, v in changes.items() if v is not None})


def gait_guess(bm: BipedModel, layout: Layout, gait, opts: BaselineOptions) -> tuple[np.ndarray, list[float]]:
    """(x, spans) from a gait file: its first sample and its torques sampled at the knot times."""
    if gait.mechanism != bm.name or tuple(gait.joints) != tuple(bm.joint_names):
        raise BaselineError(f"the seed gait is for {gait.mechanism}, not {bm.name}")
    if [p.name for p in gait.phases] != list(layout.phases):
        raise BaselineError(f"the seed gait's phases {[p.name for p in gait.phases]} are not {list(layout.phases)}")
    q0, v0 = gait.phases[0].q[0], gait.phases[0].v[0]
    spans, torques = [], []
    for p, motors in zip(gait.phases, layout.motors):
        span = float(p.t[-1] - p.t[0])
        tk = p.t[0] + knot_times(span, layout.knots, opts.min_span)
        torques.append(np.array([np.interp(tk, p.t, p.tau[:, bm.idx(m)]) for m in motors]).reshape(len(motors), -1))
        spans.append(span)
    x = layout.pack({j: q0[bm.idx(j)] for j in layout.state_joints}, {j: v0[bm.idx(j)] for j in layout.state_joints},
                    torques)
    lo, hi = bounds(bm, layout)
    return np.clip(x, lo, hi), spans
