"""Design studies: one minimum-COT gait optimization per (spring stiffness, speed) grid point.

A study is a grid of spring stiffness k (N/m) x average speed c (m/s); a mechanism without
springs has a single stiffness "value" ``None``. Each point is an independent gait optimization
(:func:`solve_point`, a pure function of the mechanism, the robot parameters, the speed and a
warm-start gait, returning a plain dict), so the grid runs in parallel on a Dask cluster
(:func:`run_study`). Warm starts need a converged neighbour, so the grid is solved in *waves*
from a seed (the committed gait's (k, c), or the grid point nearest to the robot's own stiffness
and 0.6 m/s for a cold study):

- wave 0: the grid points that bracket the seed on every axis (1, 2 or 4 points), started from
  the seed gait itself (or cold when there is none);
- a point of wave w > 0 (Manhattan distance w, in grid steps, from the wave-0 box) has a
  *parent*: its neighbour one step towards the box, along the axis where it is farthest from it.
  It is submitted as soon as its parent has finished and warm-starts from the parent's gait; if
  the parent failed, from the nearest converged point (the seed gait counts, at its own (k, c)),
  else cold (the kinematic guess).

Every finished point is written atomically to the :class:`ResultStore` the moment it returns, so
an interrupted study loses nothing and a rerun skips finished points; the optimizer's own stage
checkpoints go under ``DIR/.checkpoints/<point>/`` so an interrupted point resumes its stage.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import json
import logging
import math
import os
import socket
import time
from concurrent.futures import FIRST_COMPLETED, Executor, wait
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import numpy as np

from biped.control.formats.jsonio import write_json, write_text_atomic
from biped.experiments.progress import clock
from biped.robots.variants import variant

DEFAULT_SPEED = 0.6  # m/s, the seed speed of a study without a seed gait
ROW_FIELDS = ("point", "stiffness", "speed", "status", "reason", "cot", "error", "stride", "period",
              "peak_torque", "wall_time", "worker", "start", "iterations", "resim_position", "resim_velocity")


# ---- grid -----------------------------------------------------------------------------------

def parse_range(text: str, name: str) -> tuple[float, ...]:
    """``start:stop:count`` (count values, evenly spaced, ends included) or one value; all > 0.

    Raises ValueError naming the option (``--speed``) on a malformed or empty range."""
    parts = str(text).split(":")
    if len(parts) not in (1, 3):
        raise ValueError(f"--{name}: expected start:stop:count or one number, got {text!r}")
    try:
        nums = [float(p) for p in parts[:2]]
        count = int(parts[2]) if len(parts) == 3 else 1
    except ValueError:
        raise ValueError(f"--{name}: expected start:stop:count or one number, got {text!r}") from None
    if not all(math.isfinite(x) and x > 0 for x in nums):
        raise ValueError(f"--{name}: values must be finite and positive, got {text!r}")
    if len(parts) == 1:
        return (round(nums[0], 9),)
    start, stop = nums
    if count < 1:
        raise ValueError(f"--{name}: count must be at least 1, got {count}")
    if count == 1 and start != stop:
        raise ValueError(f"--{name}: a count of 1 needs start == stop, got {text!r} (give one number instead)")
    if count > 1 and not start < stop:
        raise ValueError(f"--{name}: start must be below stop, got {text!r}")
    return tuple(round(float(x), 9) for x in np.linspace(start, stop, count))


@dataclass(frozen=True)
class Point:
    index: tuple[int, int]  # (stiffness index, speed index) in the grid
    stiffness: float | None  # N/m; None for a mechanism without springs
    speed: float  # m/s

    @property
    def id(self) -> str:
        """File-name-safe name of the point, from its values (so a rerun with another grid reuses it)."""
        c = f"c{self.speed:.6g}"
        return c if self.stiffness is None else f"k{self.stiffness:.6g}_{c}"


@dataclass(frozen=True)
class Grid:
    stiffness: tuple[float | None, ...]  # N/m
    speed: tuple[float, ...]  # m/s

    @property
    def shape(self) -> tuple[int, int]:
        return len(self.stiffness), len(self.speed)

    def point(self, index: tuple[int, int]) -> Point:
        return Point(index, self.stiffness[index[0]], self.speed[index[1]])

    def points(self) -> list[Point]:
        return [self.point((a, b)) for a in range(len(self.stiffness)) for b in range(len(self.speed))]


def make_grid(mechanism: str, has_springs: bool, stiffness: str | None, speed: str, default_stiffness: float) -> Grid:
    """The grid of a study; ``--stiffness`` is refused for a mechanism without springs."""
    if stiffness is not None and not has_springs:
        raise ValueError(f"--stiffness: {mechanism} has no springs (the springy mechanisms are "
                         "springy_shin and semi_telescopic)")
    ks: tuple[float | None, ...]
    if has_springs:
        ks = parse_range(stiffness, "stiffness") if stiffness is not None else (float(default_stiffness),)
    else:
        ks = (None,)
    return Grid(ks, parse_range(speed, "speed"))


# ---- ordering and warm-start choice ---------------------------------------------------------

def _fractional_index(values: tuple, x: float | None) -> float:
    if len(values) == 1 or x is None or values[0] is None:
        return 0.0
    return float(np.interp(x, values, np.arange(len(values))))  # clamped at the ends


def seed_location(grid: Grid, stiffness: float | None, speed: float) -> tuple[float, float]:
    """The seed (k N/m, c m/s) in fractional grid indices, clamped to the grid."""
    return _fractional_index(grid.stiffness, stiffness), _fractional_index(grid.speed, speed)


def seed_box(loc: tuple[float, float]) -> tuple[tuple[int, int], tuple[int, int]]:
    """Per axis, the grid indices (lo, hi) that bracket the seed (lo == hi on a grid line)."""
    return tuple((math.floor(x + 1e-9), math.ceil(x - 1e-9)) for x in loc)  # type: ignore[return-value]


def _box_offsets(index: tuple[int, int], box) -> list[int]:
    """Signed steps from each axis of ``index`` to the box (0 inside it)."""
    out = []
    for i, (lo, hi) in zip(index, box):
        out.append(i - hi if i > hi else i - lo if i < lo else 0)
    return out


def wave(index: tuple[int, int], box) -> int:
    """Manhattan distance, in grid steps, from the wave-0 box."""
    return sum(abs(d) for d in _box_offsets(index, box))


def parent(index: tuple[int, int], box) -> tuple[int, int] | None:
    """The neighbour one step towards the box along the axis farthest from it (ties: the
    stiffness axis first, so a speed line is walked at the seed's stiffness); None in wave 0."""
    off = _box_offsets(index, box)
    if not any(off):
        return None
    axis = 0 if abs(off[0]) >= abs(off[1]) else 1
    step = list(index)
    step[axis] -= int(math.copysign(1, off[axis]))
    return step[0], step[1]


def ordered(grid: Grid, loc: tuple[float, float]) -> list[Point]:
    """Grid points in the order they are started: by wave, then by distance to the seed."""
    box = seed_box(loc)
    return sorted(grid.points(), key=lambda p: (wave(p.index, box), math.dist(p.index, loc), p.index))


def choose_start(point: Point, box, loc: tuple[float, float], finished: dict[tuple[int, int], dict],
                 seed_available: bool) -> tuple[str, tuple[int, int] | None]:
    """Where ``point`` starts: ("point", index) of a converged point, ("seed", None) or ("cold", None).

    The parent's gait when it converged; else the nearest converged finished point or the seed
    gait (at ``loc``), whichever is nearer in grid steps (a grid point on a tie); else cold."""
    par = parent(point.index, box)
    if par is not None and finished.get(par, {}).get("status") == "converged":
        return "point", par
    # (distance, a grid point before the seed on a tie: it solves this very NLP, index)
    cands = [(round(math.dist(point.index, idx), 9), 0, idx) for idx, row in finished.items()
             if row.get("status") == "converged"]
    if seed_available:
        cands.append((round(math.dist(point.index, loc), 9), 1, (-1, -1)))
    if not cands:
        return "cold", None
    _d, is_seed, idx = min(cands)
    return ("seed", None) if is_seed else ("point", idx)


# ---- the task -------------------------------------------------------------------------------

def _worker_name() -> str:
    try:
        from distributed import get_worker

        return str(get_worker().address)
    except (ImportError, ValueError):
        return f"{socket.gethostname()}:{os.getpid()}"


def solve_point(mechanism: str, params: dict, speed: float, warm_gait: dict | None,
                options: dict | None = None, checkpoint_dir: str | None = None) -> dict:
    """One gait optimization; a pure function of its arguments, returning a plain dict.

    ``params``: a robot parameter mapping (``RobotParams.as_dict()``, the stiffness already set);
    ``speed`` m/s; ``warm_gait``: a ``biped-gait/1`` mapping to start from (its clock rescaled to
    ``speed``) or None for the kinematic guess; ``options``: ``segments`` (shooting segments per
    phase), ``stages`` (names of the solve stages, default all), ``substeps`` (RK4 substeps per
    segment of every stage, at least; default the stages'), ``stage_substeps`` ({stage: substeps},
    exactly), ``accept`` ({stage: [violation, dual]}, the stage's acceptance point; see
    :func:`biped.control.optimize.solve.select_stages`), ``transcription`` (other
    ``TranscriptionOptions`` fields), ``check`` (re-simulation check of the exported gait, default
    True), ``warm_stages`` (``stages`` / ``substeps`` / ``stage_substeps`` / ``accept`` in their
    place when the point starts from ``warm_gait``: a converged gait's continuation, e.g. min_cot
    alone at the seed's own substeps, which at the seed's own speed and stiffness is the seed's own
    NLP and returns its optimum in a few iterations). Never raises for a failed optimization: the dict has
    ``status`` "converged" or "failed", ``reason``, the figures (COT, error, stride m, period s,
    peak |torque| N m, wall_time s), ``worker``, ``iterations``, ``log`` (stage lines) and
    ``gait`` (the exported gait mapping, or None).
    """
    from biped.control.formats.gait import gait_from_dict
    from biped.control.formats.gait_check import path_violations, resimulation_error
    from biped.control.formats.provenance import software_versions
    from biped.control.optimize.export import export_gait
    from biped.control.optimize.initial_guess import guess_from_gait
    from biped.control.optimize.nlp import GaitNLP, TranscriptionOptions
    from biped.control.optimize.options import upgrade_option_names
    from biped.control.optimize.solve import DEFAULT_STAGES, OptimizationFailed, optimize_gait, select_stages
    from biped.dynamics.model import load_model
    from biped.robots.params import params_from_dict

    options = dict(options or {})
    t0 = time.perf_counter()
    log: list[str] = []

    def keep(line: str) -> None:
        if not line.lstrip().startswith("iter "):
            log.append(line)

    out: dict[str, Any] = {"status": "failed", "reason": "", "cot": None, "error": None, "stride": None,
                           "period": None, "peak_torque": None, "iterations": None, "resim_position": None,
                           "resim_velocity": None, "gait": None}
    try:
        bm = load_model(mechanism, params_from_dict(params, source="<study>"))
        staged = {**options, **options["warm_stages"]} if warm_gait is not None and options.get("warm_stages") \
            else options
        names = list(staged.get("stages") or (st.name for st in DEFAULT_STAGES))
        # a stiff model's finer integrator in every stage, single stages' own, acceptance points
        stages = select_stages(names, substeps=staged.get("substeps"), stage_substeps=staged.get("stage_substeps"),
                               accept={k: tuple(v) for k, v in (staged.get("accept") or {}).items()})
        # (an older seed's or study's options may name a renamed option by its old name)
        opts = TranscriptionOptions(speed=float(speed), segments=int(options.get("segments", 10)),
                                    **upgrade_option_names(dict(options.get("transcription") or {})))
        z0 = None
        if warm_gait is not None:
            start = gait_from_dict(warm_gait, source="<warm start>")
            first = GaitNLP(bm, dataclasses.replace(opts, cot_weight=stages[0].cot_weight,
                                                    torque_weight=stages[0].torque_weight,
                                                    substeps=stages[0].substeps))
            z0 = first.with_slacks(guess_from_gait(first, start, time_scale=start.velocity / float(speed)))
        nlp, z, results = optimize_gait(bm, opts, stages=stages, z0=z0, checkpoint_dir=checkpoint_dir, progress=keep)
        wall = time.perf_counter() - t0
        from biped.robots.paths import urdf_record

        gait, _defect = export_gait(nlp, z, urdf_record(bm.name), extra={
            "solver": "ipopt (cyipopt), staged", "software": software_versions(), "stages": names,
            "iterations": sum(r.iterations for r in results),
            "wall_time": wall, "segments": nlp.opts.segments, "substeps": nlp.opts.substeps,
            "stage_settings": [{"name": st.name, "substeps": st.substeps,
                                "accept": list(st.accept) if st.accept else None}
                               for st in stages],
            "options": {k: v for k, v in dataclasses.asdict(nlp.opts).items()
                        if k not in ("cot_weight", "torque_weight")}})
        if options.get("check", True):
            resim = resimulation_error(bm, gait)
            gait.extra["resimulation_error"] = {"position": resim.position, "velocity": resim.velocity}
            gait.extra["path_violations"] = path_violations(bm, gait)
            out["resim_position"], out["resim_velocity"] = resim.position, resim.velocity
        motors = [gait.joints.index(m) for m in gait.actuated]
        out.update(status="converged", cot=gait.cot, error=gait.error, stride=gait.stride, period=gait.period,
                   peak_torque=max(float(np.max(np.abs(p.tau[:, motors]))) for p in gait.phases),
                   iterations=gait.extra["iterations"], gait=gait.to_dict())
    except OptimizationFailed as exc:
        out["reason"] = str(exc)
        out["iterations"] = exc.result.iterations
    except Exception as exc:  # a point's failure is a row of the table, never the end of the study
        out["reason"] = f"{type(exc).__name__}: {exc}"
    out["wall_time"] = time.perf_counter() - t0
    out["worker"] = _worker_name()
    out["log"] = log
    return out


# ---- the result store -----------------------------------------------------------------------

def _upgrade_config(config: dict) -> dict:
    """A recorded study configuration with renamed transcription options under their new names
    (an older ``study_config.json`` records ``impulse_margin``, now ``impulse_floor``)."""
    from biped.control.optimize.options import upgrade_option_names

    tr = (config.get("options") or {}).get("transcription")
    if not isinstance(tr, dict):
        return config
    return {**config, "options": {**config["options"], "transcription": upgrade_option_names(tr)}}


class ResultStore:
    """A study folder: one JSON record per finished point (``points/<id>.json``), the converged
    gaits (``gaits/<id>.json``), the tables ``study.csv`` / ``study.json`` and ``study_config.json``.

    Every file is written atomically and as strict JSON (:mod:`biped.control.formats.jsonio`); a point's gait is written
    before its record, so a record always has its gait."""

    def __init__(self, out_dir: str | Path):
        self.dir = Path(out_dir)
        self.points_dir = self.dir / "points"
        self.gaits_dir = self.dir / "gaits"

    def checkpoint_dir(self, point: Point) -> Path:
        return self.dir / ".checkpoints" / point.id

    def gait_path(self, point_id: str) -> Path:
        return self.gaits_dir / f"{point_id}.json"

    def check_config(self, config: dict) -> None:
        """Record the study's configuration; a folder of another study (other mechanism, robot
        or transcription) is refused rather than mixed."""
        path = self.dir / "study_config.json"
        if path.is_file():
            old = _upgrade_config(json.loads(path.read_text()))
            diff = sorted(k for k in set(old) | set(config) if old.get(k) != config.get(k))
            if diff:
                raise ValueError(f"{self.dir}: holds a study with another {', '.join(diff)}; "
                                 "use another --out folder")
        write_json(path, config, indent=1, sort_keys=True)

    def load(self) -> dict[str, dict]:
        """The finished points' records by point id."""
        rows = {}
        if self.points_dir.is_dir():
            for f in sorted(self.points_dir.glob("*.json")):
                rec = json.loads(f.read_text())
                rows[rec["point"]] = rec
        return rows

    def save(self, row: dict, gait: dict | None) -> None:
        if gait is not None:
            write_json(self.gait_path(row["point"]), gait)
        write_json(self.points_dir / f"{row['point']}.json", row, indent=1)

    def write_tables(self, grid: Grid, rows: dict[str, dict], meta: dict) -> None:
        """``study.csv`` (one row per grid point, unfinished ones ``pending``) and ``study.json``."""
        pending = {"status": "pending"}
        table = [{k: v for k, v in rows[p.id].items() if k != "log"} if p.id in rows
                 else {"point": p.id, "stiffness": p.stiffness, "speed": p.speed, **pending}
                 for p in grid.points()]
        buf = io.StringIO()
        w = csv.DictWriter(buf, fieldnames=ROW_FIELDS, extrasaction="ignore")
        w.writeheader()
        for r in table:
            w.writerow({k: ("" if r.get(k) is None else r.get(k)) for k in ROW_FIELDS})
        write_text_atomic(self.dir / "study.csv", buf.getvalue())
        write_json(self.dir / "study.json", {**meta, "points": table}, indent=1)


# ---- the driver -----------------------------------------------------------------------------

@dataclass(frozen=True)
class StudySpec:
    mechanism: str
    params: Any  # RobotParams of the robot (its own stiffness is the default axis value)
    grid: Grid
    seed_gait: dict | None = None  # a biped-gait/1 mapping, or None for a cold seed
    seed_source: str = "cold"  # where the seed gait came from (for the table's ``start`` column)
    options: dict = dataclasses.field(default_factory=dict)  # see solve_point


def _seed_values(spec: StudySpec) -> tuple[float | None, float]:
    own = spec.params.springy_shin.stiffness if spec.grid.stiffness[0] is not None else None
    if spec.seed_gait is None:
        return own, DEFAULT_SPEED
    springs = spec.seed_gait.get("springs") or []
    k = float(springs[0]["stiffness"]) if springs and own is not None else own
    return k, float(spec.seed_gait["velocity"])


def _row(point: Point, res: dict, start: str) -> dict:
    row = {k: res.get(k) for k in ROW_FIELDS if k in res}
    row.update(point=point.id, stiffness=point.stiffness, speed=point.speed, start=start, log=res.get("log", []))
    return row


def run_study(spec: StudySpec, out_dir: str | Path, executor: Executor, task: Callable[..., dict] = solve_point,
              progress: Callable[[str], None] | None = print, retry_failed: bool = False) -> dict[str, dict]:
    """Run every unfinished grid point of ``spec`` on ``executor`` (a ``concurrent.futures``
    executor: a Dask client's ``get_executor()`` in :func:`run_on_dask`), warm-started in waves;
    write each result as it arrives. Returns the records of all finished points by id."""
    store = ResultStore(out_dir)
    store.dir.mkdir(parents=True, exist_ok=True)
    store.check_config({"mechanism": spec.mechanism, "params": _params_without_stiffness(spec.params),
                        "options": {k: v for k, v in spec.options.items() if k != "check"}})
    grid = spec.grid
    loc = seed_location(grid, *_seed_values(spec))
    if spec.seed_gait is None:  # a cold study grows from one point, the grid point nearest the seed
        loc = (float(round(loc[0])), float(round(loc[1])))
    box = seed_box(loc)
    plan = ordered(grid, loc)
    by_id = {p.id: p for p in plan}
    rows = {k: v for k, v in store.load().items() if k in by_id}
    if retry_failed:
        rows = {k: v for k, v in rows.items() if v.get("status") == "converged"}
    meta = {"schema": "biped-study/1", "mechanism": spec.mechanism, "stiffness": list(grid.stiffness),
            "speed": list(grid.speed), "seed": {"source": spec.seed_source, "location": list(loc)}}
    finished = {by_id[k].index: v for k, v in rows.items()}
    total = len(plan)
    todo = [p for p in plan if p.id not in rows]
    if progress:
        progress(f"{spec.mechanism}: {total} grid points, {total - len(todo)} already finished, "
                 f"seed {spec.seed_source} at grid index ({loc[0]:.2f}, {loc[1]:.2f})")
    store.write_tables(grid, rows, meta)
    running: dict = {}

    def submit_ready() -> None:
        for p in list(todo):
            par = parent(p.index, box)
            if par is not None and par not in finished:
                continue
            kind, idx = choose_start(p, box, loc, finished, spec.seed_gait is not None)
            if kind == "point":
                src = grid.point(idx).id
                warm = json.loads(store.gait_path(src).read_text())
            elif kind == "seed":
                src, warm = spec.seed_source, spec.seed_gait
            else:
                src, warm = "cold", None
            params = variant(spec.params, stiffness=p.stiffness).as_dict()
            fut = executor.submit(task, spec.mechanism, params, p.speed, warm, dict(spec.options),
                                  str(store.checkpoint_dir(p)))
            running[fut] = (p, src)
            todo.remove(p)

    submit_ready()
    t_start = time.monotonic()
    while running:
        done, _ = wait(list(running), timeout=HEARTBEAT, return_when=FIRST_COMPLETED)
        if not done:  # a point takes minutes: say what is running meanwhile
            if progress:
                ids = ", ".join(sorted(p.id for p, _src in running.values()))
                progress(f"  running: {ids}; {len(rows)}/{total} finished, {clock(time.monotonic() - t_start)} elapsed")
            continue
        for fut in done:
            p, src = running.pop(fut)
            try:
                res = fut.result()
            except Exception as exc:  # the worker itself died or the task could not run
                res = {"status": "failed", "reason": f"{type(exc).__name__}: {exc}", "wall_time": None,
                       "worker": None, "gait": None}
            row = _row(p, res, src)
            store.save(row, res.get("gait") if row["status"] == "converged" else None)
            rows[p.id] = row
            finished[p.index] = row
            store.write_tables(grid, rows, meta)
            if progress:
                progress(_progress_line(row, len(rows), total))
        submit_ready()
    return rows


#: seconds between the study's "running: ..." lines while no point finishes
HEARTBEAT = 30.0


def _progress_line(row: dict, done: int, total: int) -> str:
    def f(x, fmt):
        return "-" if x is None else format(x, fmt)

    text = (f"[{done}/{total}] {row['point']}: {row['status']}, COT {f(row.get('cot'), '.4f')}, "
            f"wall {f(row.get('wall_time'), '.1f')} s, from {row['start']}, on {row.get('worker')}")
    if row["status"] != "converged":
        text += f" ({(row.get('reason') or '')[:160]})"
    return text


def _params_without_stiffness(params) -> dict:
    d = params.as_dict()
    d["springy_shin"] = {k: v for k, v in d["springy_shin"].items() if k != "stiffness"}
    return d


def run_on_dask(spec: StudySpec, out_dir: str | Path, scheduler: str | None = None, workers: int | None = None,
                progress: Callable[[str], None] | None = print, retry_failed: bool = False,
                task: Callable[..., dict] = solve_point) -> dict[str, dict]:
    """:func:`run_study` on Dask distributed: a ``LocalCluster`` of ``workers`` single-threaded
    processes (default: all cores) when ``scheduler`` is None, else the existing cluster at that
    address (``tcp://host:port``), whose workers must have ``biped`` installed."""
    from distributed import Client, LocalCluster

    if scheduler is not None:
        if workers is not None:
            raise ValueError("--workers sizes the local cluster; an existing cluster (--scheduler) keeps its own")
        with Client(scheduler, timeout="20s") as client:
            if progress:
                progress(f"dask cluster {scheduler}: {len(client.scheduler_info()['workers'])} workers")
            return run_study(spec, out_dir, client.get_executor(pure=False), task, progress, retry_failed)
    n = workers if workers is not None else (os.cpu_count() or 1)
    if n < 1:
        raise ValueError(f"--workers: must be at least 1, got {n}")
    # the workers log errors only: an interrupted study cancels its running tasks and stops its
    # workers (busy in IPOPT, the nanny kills them), which Dask reports as warnings, not news
    with LocalCluster(n_workers=n, threads_per_worker=1, processes=True, dashboard_address=":0",
                      silence_logs=logging.ERROR) as cluster, Client(cluster) as client:
        if progress:
            progress(f"dask local cluster: {n} worker process(es), 1 thread each; dashboard {cluster.dashboard_link}")
        try:
            return run_study(spec, out_dir, client.get_executor(pure=False), task, progress, retry_failed)
        except BaseException:  # Ctrl-C, SIGTERM: a quiet shutdown (the finished points are saved)
            logging.getLogger("distributed").setLevel(logging.CRITICAL)
            raise


__all__ = ["Grid", "Point", "ResultStore", "StudySpec", "choose_start", "make_grid", "ordered", "parent",
           "parse_range", "run_on_dask", "run_study", "seed_box", "seed_location", "solve_point", "wave",
           ]
