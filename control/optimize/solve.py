"""Driver of the gait NLP: IPOPT (cyipopt) with progress, checkpoints and a clear failure.

IPOPT is used because the NLP is large and sparse (hundreds of variables and constraints, a
banded Jacobian): an interior-point method with a sparse linear solver handles it where dense
SLSQP gets slow. ``cyipopt-wheels`` bundles IPOPT and installs with pip alone.

Progress: one line per iteration (iteration, COT, largest constraint violation, dual
infeasibility). Checkpoints: the current iterate is written every ``checkpoint_every``
iterations (and at the end) to an ``.npz`` file; :func:`optimize` resumes from it when the file
exists and was written for the same NLP size; a checkpoint of a solve that converged is
returned as is (a finished stage is never redone). Deterministic: IPOPT and the guess have no
randomness.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from biped.control.optimize.nlp import GaitNLP


class OptimizationFailed(RuntimeError):
    """IPOPT did not converge to a feasible point; ``result`` holds the last iterate."""

    def __init__(self, message: str, result: "OptimizationResult"):
        super().__init__(message)
        self.result = result


@dataclass
class OptimizationResult:
    z: np.ndarray
    status: int  # IPOPT status (0 = solved, 1 = solved to acceptable level)
    message: str
    iterations: int
    wall_time: float  # s
    cot: float  # objective on the node grid
    violation: float  # largest constraint or bound violation
    history: list[dict] = field(default_factory=list)

    @property
    def success(self) -> bool:
        return self.status in SOLVED


# A stage's acceptance point (``Stage.accept``): the solve was stopped at the first iterate whose
# violation and dual infeasibility were within the stage's thresholds. Not an IPOPT status; a
# finished solve like IPOPT's 0 (solved) and 1 (solved to an acceptable level).
ACCEPTED = 100
SOLVED = (0, 1, ACCEPTED)


class _Ipopt:
    def __init__(self, nlp: GaitNLP, progress, checkpoint: Path | None, every: int,
                 accept: tuple[float, float] | None = None):
        self.nlp, self.progress, self.checkpoint, self.every = nlp, progress, checkpoint, every
        self.accept = accept
        self.accepted = False
        self.history: list[dict] = []
        self.problem = None
        self.t0 = time.perf_counter()

    def objective(self, z):
        return self.nlp.objective(z)

    def gradient(self, z):
        return self.nlp.gradient(z)

    def constraints(self, z):
        return self.nlp.constraints(z)

    def jacobian(self, z):
        return self.nlp.jacobian(z)

    def jacobianstructure(self):
        return self.nlp.jacobianstructure()

    def intermediate(self, alg_mod, iter_count, obj_value, inf_pr, inf_du, mu, d_norm, reg, alpha_du, alpha_pr, ls):
        rec = {"iter": int(iter_count), "cot": float(obj_value), "inf_pr": float(inf_pr), "inf_du": float(inf_du),
               "time": time.perf_counter() - self.t0}
        self.history.append(rec)
        if self.progress:
            self.progress(f"  iter {iter_count:4d}  COT {obj_value:10.5f}  violation {inf_pr:9.2e}  "
                          f"dual {inf_du:9.2e}  {rec['time']:6.1f} s")
        if self.checkpoint is not None and iter_count % self.every == 0 and self.problem is not None:
            try:
                z = np.asarray(self.problem.get_current_iterate()["x"], dtype=float)
                save_checkpoint(self.checkpoint, z, self.nlp)
            except Exception:  # a checkpoint must never stop the solve
                pass
        if self.accept is not None and inf_pr <= self.accept[0] and inf_du <= self.accept[1]:
            self.accepted = True
            return False  # IPOPT stops here (user_requested_stop) and returns this iterate
        return True


def save_checkpoint(path: Path, z: np.ndarray, nlp: GaitNLP, result: "OptimizationResult | None" = None) -> None:
    """Write the iterate (atomically); with ``result``, the finished solve's status and figures too."""
    import io

    from biped.control.formats.jsonio import write_bytes_atomic

    extra = {}
    if result is not None:
        extra = {"status": result.status, "message": result.message, "iterations": result.iterations,
                 "wall_time": result.wall_time, "cot": result.cot}
    buf = io.BytesIO()
    np.savez(buf, z=z, n=nlp.n, m=nlp.m, mechanism=nlp.bm.name, segments=nlp.opts.segments,
             stiffness_bounds=_bounds_record(nlp), options=_options_record(nlp), problem=problem_key(nlp), **extra)
    write_bytes_atomic(path, buf.getvalue())


def _options_record(nlp: GaitNLP) -> str:
    """The NLP's transcription options (and tag, for an NLP of several plants) as one string: a
    checkpoint of other options (another friction margin, clearance, steepness: the same size) is
    not this NLP's."""
    import dataclasses
    import json

    return json.dumps({"tag": getattr(nlp, "tag", nlp.bm.name), **dataclasses.asdict(nlp.opts)},
                      sort_keys=True, default=str)


def problem_key(nlp: GaitNLP) -> str:
    """A content hash of everything that defines the problem: every member robot's parameters (the
    loaded values, not the file's name), its phase schedule, the transcription options and the
    NLP's tag (an NLP of several plants). A checkpoint of another problem is never resumed."""
    import dataclasses
    import hashlib
    import json

    members = getattr(nlp, "members", None) or [nlp]
    doc = {"tag": getattr(nlp, "tag", nlp.bm.name), "options": dataclasses.asdict(nlp.opts),
           "robots": [{"params": m.bm.params.as_dict(), "schedule": repr(m.bm.mechanism.phases)} for m in members]}
    return hashlib.sha256(json.dumps(doc, sort_keys=True, default=str).encode()).hexdigest()


def _bounds_record(nlp: GaitNLP) -> np.ndarray:
    """N/m, the optimized stiffness's bounds, or [model k, model k] when k is fixed (empty without springs)."""
    if nlp.stiffness_bounds is not None:
        return np.asarray(nlp.stiffness_bounds, dtype=float)
    return np.array([nlp.model_stiffness] * 2 if nlp.bm.springs else [], dtype=float)


def load_checkpoint(path: Path, nlp: GaitNLP) -> np.ndarray | None:
    """The saved iterate, or None if there is none for this NLP (other mechanism, size, spring
    stiffness: a fixed k or the bounds of an optimized one, other transcription options, or another
    robot or schedule: :func:`problem_key`)."""
    found = _load(path, nlp)
    return None if found is None else found[0]


def _load(path: Path, nlp: GaitNLP):
    if not path.is_file():
        return None
    with np.load(path) as d:
        if int(d["n"]) != nlp.n or str(d["mechanism"]) != nlp.bm.name or int(d["m"]) != nlp.m:
            return None
        if "stiffness_bounds" in d.files and not np.array_equal(d["stiffness_bounds"], _bounds_record(nlp)):
            return None
        if "options" in d.files and str(d["options"]) != _options_record(nlp):
            return None
        if "problem" not in d.files or str(d["problem"]) != problem_key(nlp):  # another robot or schedule
            return None
        done = None
        if "status" in d.files and int(d["status"]) in SOLVED:
            done = OptimizationResult(z=np.asarray(d["z"], dtype=float), status=int(d["status"]),
                                      message=str(d["message"]), iterations=int(d["iterations"]),
                                      wall_time=float(d["wall_time"]), cot=float(d["cot"]),
                                      violation=nlp.violation(d["z"]))
        return np.asarray(d["z"], dtype=float), done


def optimize(
    nlp: GaitNLP,
    z0: np.ndarray,
    max_iter: int = 1000,
    tol: float = 1e-8,
    constr_tol: float = 1e-10,
    checkpoint: str | Path | None = None,
    checkpoint_every: int = 10,
    progress: Callable[[str], None] | None = print,
    warm: bool = False,
    lbfgs_memory: int = 20,
    objective_scale: float = 1.0,
    accept: tuple[float, float] | None = None,
    central_multipliers: bool = False,
) -> OptimizationResult:
    """Solve the NLP from ``z0`` (or from the checkpoint if it exists). Raises OptimizationFailed.

    ``warm``: z0 is a converged point of a neighbouring problem (the previous stage), so IPOPT
    starts from it nearly as is (small bound push, small initial barrier) instead of moving it
    well inside its bounds. ``objective_scale``: IPOPT's obj_scaling_factor (see :class:`Stage`).
    ``accept = (violation, dual)``: stop at the first iterate whose (scaled) constraint violation
    and dual infeasibility, as IPOPT reports them per iteration, are both within these; the
    result has status ACCEPTED (see :class:`Stage`). Until then IPOPT's iterates are those of the
    solve without it.

    ``central_multipliers``: each bound multiplier starts at mu / slack (IPOPT's
    ``bound_mult_init_method mu-based``), on the central path of the initial barrier, instead of
    at 1. For a start at a converged point of this same problem (a gait file, a neighbouring
    speed or stiffness): with multipliers of 1 the dual infeasibility of such a start jumps to
    1e4 and the solve leaves the optimum (semi_telescopic's min_cot from its own gait file: COT
    0.0456 -> 12 in 40 iterations; on the central path: back at 0.0456 in 11 iterations,
    the README at 5a8fcbd, "Gait optimization"). Not for a start at another objective's optimum (the stage
    before): kneed's min_cot from its feasible stage then creeps (still at 0.0834 after 330
    iterations, where it converges in 79 from multipliers of 1)."""
    import cyipopt

    ck = Path(checkpoint) if checkpoint is not None else None
    if ck is not None:
        found = _load(ck, nlp)
        if found is not None and found[1] is not None:  # this solve finished before: not redone
            if progress:
                progress(f"  finished before: {ck} ({found[1].message})")
            return found[1]
        resumed = found[0] if found is not None else None
        if resumed is not None:
            if progress:
                progress(f"  resuming from checkpoint {ck}")
            z0 = resumed
            warm = True  # an iterate of this very problem: start from it as is
    z0 = np.clip(np.asarray(z0, dtype=float), nlp.lower, nlp.upper)
    cb = _Ipopt(nlp, progress, ck, checkpoint_every, accept)
    prob = cyipopt.Problem(n=nlp.n, m=nlp.m, problem_obj=cb, lb=nlp.lower, ub=nlp.upper, cl=nlp.cl, cu=nlp.cu)
    cb.problem = prob
    for key, val in {
        "hessian_approximation": "limited-memory",
        "limited_memory_max_history": lbfgs_memory,
        "tol": tol,
        "constr_viol_tol": constr_tol,
        "acceptable_tol": 1e-6,
        "acceptable_constr_viol_tol": 1e-9,
        "max_iter": max_iter,
        "print_level": 0,
        "mu_strategy": "adaptive",
        "nlp_scaling_method": "gradient-based",
        "obj_scaling_factor": float(objective_scale),
    }.items():
        prob.add_option(key, val)
    if warm:
        for key, val in {"bound_push": 1e-6, "bound_frac": 1e-6, "mu_init": 1e-4}.items():
            prob.add_option(key, val)
    if central_multipliers:
        prob.add_option("bound_mult_init_method", "mu-based")
    t0 = time.perf_counter()
    z, info = prob.solve(z0)
    wall = time.perf_counter() - t0
    status = int(info["status"])
    message = info["status_msg"].decode() if isinstance(info["status_msg"], bytes) else str(info["status_msg"])
    if cb.accepted:
        status = ACCEPTED
        message = (f"Stopped at the stage's acceptance point (violation <= {accept[0]:g}, "
                   f"dual infeasibility <= {accept[1]:g}).")
    res = OptimizationResult(
        z=np.asarray(z), status=status, message=message,
        iterations=len(cb.history), wall_time=wall, cot=float(info["obj_val"]), violation=nlp.violation(np.asarray(z)),
        history=cb.history,
    )
    if ck is not None:
        save_checkpoint(ck, res.z, nlp, res)
    if not res.success:
        worst = ", ".join(f"{n} {v:.2e}" for n, v in nlp.worst_rows(res.z, 3))
        raise OptimizationFailed(f"{nlp.bm.name}: IPOPT did not converge ({res.message}); worst rows: {worst}", res)
    return res


@dataclass(frozen=True)
class Stage:
    """One solve of the pipeline: its objective weights and its shooting accuracy."""

    name: str
    cot_weight: float
    torque_weight: float
    substeps: int
    max_iter: int  # per IPOPT run
    restarts: int = 2  # runs that hit max_iter are restarted from their last iterate this often
    project: bool = False  # objective: distance to the previous stage's gait (a projection), not COT
    # IPOPT's obj_scaling_factor. The COT's gradient on a power slack is h w / (m g stride), about
    # 6e-4 per W: unscaled, IPOPT's adaptive barrier inflates every slack pair to ~17 W and then
    # creeps back by 3e-4 of COT per iteration (springy_shin from its feasible gait: 1500
    # iterations, nodes' COT 0.06 -> 6.2 -> 5.8); scaled by 100, the same start converges in
    # 350 iterations, 34 s (the README at 5a8fcbd, "Gait optimization").
    objective_scale: float = 1.0
    # (violation, dual infeasibility), or None: stop the solve at the first iterate within both
    # (see :func:`optimize`) instead of at IPOPT's convergence tolerances. For a continuation
    # stage whose optimum only starts the next one (feasible): IPOPT's L-BFGS tail polishes the
    # torque regularization of a gait that is already feasible (springy_shin at 6 substeps: 140
    # of its 500 iterations, 40 s; the README at 5a8fcbd, "Gait optimization").
    accept: tuple[float, float] | None = None


DEFAULT_STAGES = (
    Stage("feasible", cot_weight=0.0, torque_weight=1e-2, substeps=3, max_iter=400),
    Stage("min_cot", cot_weight=1.0, torque_weight=1e-5, substeps=3, max_iter=1000, restarts=1, objective_scale=100.0),
    Stage("refine", cot_weight=0.0, torque_weight=0.0, substeps=8, max_iter=300, project=True),
)


def select_stages(names=None, substeps: int | None = None, stage_substeps: dict[str, int] | None = None,
                  accept: dict[str, tuple[float, float]] | None = None) -> tuple[Stage, ...]:
    """The solve stages ``names`` (of DEFAULT_STAGES, in the given order; default all) with
    ``substeps``: every stage's RK4 substeps raised to at least this; then ``stage_substeps``
    ({name: substeps}): those stages' substeps set to exactly this (a coarse feasible stage, a finer
    min_cot); ``accept`` ({name: (violation, dual)}): those stages stop at that acceptance point
    (``Stage.accept``). Raises ValueError for an unknown stage or one not selected, or
    substeps below 1."""
    import dataclasses

    by_name = {st.name: st for st in DEFAULT_STAGES}
    names = list(names) if names else list(by_name)
    unknown = [n for n in names if n not in by_name]
    if unknown:
        raise ValueError(f"--stages: unknown stage {unknown[0]!r}; stages are {', '.join(by_name)}")
    stages = [by_name[n] for n in names]
    if substeps is not None:
        if substeps < 1:
            raise ValueError(f"--substeps: must be at least 1, got {substeps}")
        stages = [dataclasses.replace(st, substeps=max(st.substeps, substeps)) for st in stages]
    for what, table in (("substeps", stage_substeps), ("acceptance point", accept)):
        for name in table or {}:
            if name not in names:
                raise ValueError(f"{what} of stage {name!r}, which is not among the stages run ({', '.join(names)})")
    for name, n in (stage_substeps or {}).items():
        if int(n) < 1:
            raise ValueError(f"substeps of stage {name!r} must be at least 1, got {n}")
        stages = [dataclasses.replace(st, substeps=int(n)) if st.name == name else st for st in stages]
    for name, (viol, dual) in (accept or {}).items():
        if not (viol > 0 and dual > 0):
            raise ValueError(f"acceptance point of stage {name!r} must be positive, got {viol:g}:{dual:g}")
        stages = [dataclasses.replace(st, accept=(float(viol), float(dual))) if st.name == name else st
                  for st in stages]
    return tuple(stages)


def optimize_gait(bm, opts=None, stages=DEFAULT_STAGES, z0=None, checkpoint_dir: str | Path | None = None,
                  progress: Callable[[str], None] | None = print, intermediate_violation: float = 1e-3,
                  z0_nlp: GaitNLP | None = None, make_nlp: Callable | None = None):
    """The staged solve: a feasible periodic gait, then minimum COT, then a finer integrator.

    ``make_nlp(opts)`` builds each stage's NLP (default ``GaitNLP(bm, opts)``; e.g.
    :func:`biped.control.optimize.multi_plant.multi_plant_factory` for one gait of several plants). An NLP
    with a ``tag`` names its checkpoint files by it (default the mechanism's name).

    ``z0`` is a variable vector of the first stage's NLP layout, or of ``z0_nlp``'s: a converged
    gait, so the first stage starts its multipliers on the central path (``central_multipliers``
    of :func:`optimize`); the later stages start from the stage before. Returns (nlp of the last stage, z,
    list of per-stage OptimizationResult). Raises
    OptimizationFailed if the last stage fails, or an earlier one ends with a violation above
    ``intermediate_violation`` (its checkpoint keeps the last iterate for a resume).
    """
    import dataclasses

    from biped.control.optimize.initial_guess import kinematic_guess
    from biped.control.optimize.nlp import TranscriptionOptions

    base = opts or TranscriptionOptions()
    results = []
    z = z0
    nlp, prev = None, z0_nlp
    for k, st in enumerate(stages):
        stage_opts = dataclasses.replace(base, cot_weight=st.cot_weight, torque_weight=st.torque_weight,
                                         substeps=st.substeps)
        nlp = make_nlp(stage_opts) if make_nlp is not None else GaitNLP(bm, stage_opts)
        if z is None:
            single = getattr(nlp, "nominal", nlp)  # a MultiPlantNLP starts every member from one guess
            z = nlp.with_slacks(kinematic_guess(single), single)
        else:
            z = nlp.with_slacks(z, prev or nlp)
        if st.project:
            nlp.set_anchor(z)
        prev = nlp
        tag = getattr(nlp, "tag", bm.name)
        ck = Path(checkpoint_dir) / f"{tag}.{k}-{st.name}.npz" if checkpoint_dir is not None else None
        if progress:
            progress(f"{bm.name}: stage {k + 1}/{len(stages)} '{st.name}' ({nlp.n} variables, {nlp.m} constraints)")
        final = k == len(stages) - 1
        iters = 0
        for attempt in range(st.restarts + 1):
            try:
                res = optimize(nlp, z, max_iter=st.max_iter, checkpoint=ck, progress=progress,
                               warm=k > 0 or z0 is not None or attempt > 0,
                               objective_scale=st.objective_scale * getattr(nlp, "objective_scale", 1.0),
                               accept=st.accept, central_multipliers=k == 0 and z0 is not None)
                break
            except OptimizationFailed as exc:
                res = exc.result
                # L-BFGS IPOPT on this NLP sometimes wanders near the optimum; a fresh run from
                # the last iterate (new quasi-Newton memory, small barrier) usually finishes it.
                if res.status == -1 and attempt < st.restarts:
                    iters += res.iterations
                    z = res.z
                    if progress:
                        progress(f"  stage '{st.name}': {res.iterations} iterations without convergence; "
                                 f"restart {attempt + 1}/{st.restarts} from the last iterate")
                    continue
                # An intermediate stage is a continuation step: an unfinished but nearly feasible
                # iterate is a fine start for the next one. The last stage must converge.
                if final or res.violation > intermediate_violation:
                    raise
                if progress:
                    progress(f"  stage '{st.name}' stopped unconverged ({res.message}); continuing from its iterate")
                break
        res.iterations += iters
        if progress:
            k = f", stiffness {nlp.stiffness(res.z):.1f} N/m" if nlp.k_idx is not None else ""
            progress(f"  {res.message} after {res.iterations} iterations, {res.wall_time:.1f} s; "
                     f"COT on nodes {nlp.cot_on_nodes(res.z):.5f}, violation {res.violation:.1e}{k}")
        results.append(res)
        z = res.z
    return nlp, z, results


def refine_until(bm, nlp: GaitNLP, z: np.ndarray, measure: Callable[[GaitNLP, np.ndarray], float],
                 tol: float = 1e-7, max_substeps: int = 32, checkpoint_dir: str | Path | None = None,
                 progress: Callable[[str], None] | None = print, make_nlp: Callable | None = None):
    """Double the RK4 substeps (a projection stage each time) while ``measure(nlp, z)`` (e.g. the
    exported gait's periodicity error, which an accurate re-integration recomputes) exceeds
    ``tol`` and the substeps stay within ``max_substeps``. Stiff phases (the springy shins) need
    this; a gait whose error is already below ``tol`` is returned as is.

    Returns (nlp, z, last measure, results of the extra stages)."""
    import dataclasses

    value = measure(nlp, z)
    results = []
    while value > tol and nlp.opts.substeps * 2 <= max_substeps:
        sub = nlp.opts.substeps * 2
        if progress:
            progress(f"{bm.name}: error {value:.1e} > {tol:.0e}: refining with {sub} substeps")
        st = Stage(f"refine{sub}", cot_weight=0.0, torque_weight=0.0, substeps=sub, max_iter=300, project=True)
        nlp, z, res = optimize_gait(bm, dataclasses.replace(nlp.opts), stages=(st,), z0=z, z0_nlp=nlp,
                                    checkpoint_dir=checkpoint_dir, progress=progress, make_nlp=make_nlp)
        results += res
        value = measure(nlp, z)
    return nlp, z, value, results
