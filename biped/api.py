"""The package's entry points, also reachable as ``biped.<name>`` (imported when first used).

    import biped

    bm = biped.load_robot("kneed")                       # the Pinocchio model (BipedModel)
    gait = biped.read_gait("semi_compass")               # a mechanism's committed gait, or a file
    run = biped.simulate(gait, steps=1)                  # open-loop replay through the hybrid simulator
    walk = biped.track(gait, steps=20, mass_scale=1.1)   # closed loop, the ProxQP controller at 1 kHz
    new = biped.optimize("semi_compass", speed=0.6)      # the staged gait NLP (IPOPT): a Gait
    run.cot, run.stride, run.speed, run.steps, run.fell; run.to_json("run.json")

:func:`simulate` and :func:`track` return a :class:`Simulation` / :class:`TrackedWalk`: the run's
record (``biped-sim/1`` / ``biped-track/1``, written by ``to_json``) with the figures users ask
for. :func:`run_simulation` is ``biped simulate``'s replay-or-demo choice.
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path
from typing import Any, Callable

DEMO_DEFAULT = "default"  # demo=True / ``--demo`` without a file: the mechanism's robots/demo_steps/<name>.toml


# ---------------------------------------------------------------- results
@dataclasses.dataclass
class Simulation:
    """An open-loop run of the hybrid simulator (:func:`biped.dynamics.replay.simulate`)."""

    result: Any  # biped.dynamics.replay.SimResult
    model: Any  # the BipedModel simulated (a gait file's springs included)
    source: str = ""  # what it started from (a gait file's first sample, or the demo step)
    wall_time: float = 0.0  # s

    @property
    def steps(self) -> int:
        """Steps completed."""
        return int(self.result.steps_completed)

    @property
    def fell(self) -> bool:
        """A flag ended the run (a fall, a slip, a pulling toe, a joint limit: :attr:`flags`)."""
        return bool(self.result.fell)

    @property
    def flags(self) -> list:
        return list(self.result.flags)

    @property
    def work(self) -> float:
        """J, the motors' work (Eq. 11) over the run."""
        return self.result.total_work

    @property
    def distance(self) -> float:
        """m, the hip's advance over the run."""
        st = self.result.stacked()
        ix = self.model.idx("base_x")
        return float(st["q"][-1, ix] - st["q"][0, ix])

    @property
    def duration(self) -> float:
        """s, simulated."""
        t = self.result.stacked()["t"]
        return float(t[-1] - t[0])

    @property
    def stride(self) -> float:
        """m, the hip's advance per completed step (the whole advance when no step completed)."""
        return self.distance / max(self.steps, 1)

    @property
    def speed(self) -> float:
        """m/s, the mean forward speed."""
        return self.distance / self.duration if self.duration > 0 else 0.0

    @property
    def cot(self) -> float | None:
        """The cost of transport (Eq. 12) of the run: work / (m g distance); None if the hip did not advance."""
        from biped.dynamics.energy import cost_of_transport

        d = self.distance
        return cost_of_transport(self.work, self.model.total_mass, self.model.gravity, d) if d > 0 else None

    def to_dict(self) -> dict:
        """The run record (``biped-sim/1``) as a dict."""
        from biped.control.formats.sim_record import sim_record

        return sim_record(self.result)

    def to_json(self, path: str | Path) -> Path:
        """Write the run record (``biped-sim/1``, strict JSON, atomically)."""
        from biped.control.formats.sim_record import write_sim_record

        return write_sim_record(self.result, path)


@dataclasses.dataclass
class TrackedWalk:
    """A closed-loop walk (:func:`biped.control.track.loop.run_tracking`): its ``biped-track/1`` record."""

    record: dict
    wall_time: float = 0.0  # s

    @property
    def summary(self) -> dict:
        return self.record["summary"]

    @property
    def steps(self) -> int:
        """Whole steps walked."""
        return int(self.summary["steps_completed"])

    @property
    def fell(self) -> bool:
        return bool(self.summary["fell"])

    @property
    def failure(self) -> dict | None:
        return self.summary["failure"]

    @property
    def distance(self) -> float:
        """m, the hip's advance."""
        return float(self.summary["distance"])

    @property
    def stride(self) -> float:
        """m, the hip's advance per whole step (the whole advance when none was completed)."""
        return self.distance / max(self.steps, 1)

    @property
    def speed(self) -> float:
        """m/s."""
        return float(self.summary["speed"])

    @property
    def cot(self) -> float | None:
        """The walk's cost of transport (Eq. 12; None if the hip did not advance)."""
        return self.summary["cot"]

    def to_dict(self) -> dict:
        return self.record

    def to_json(self, path: str | Path) -> Path:
        """Write the run record (``biped-track/1``)."""
        from biped.control.track.loop import write_record

        return write_record(self.record, path)


# ---------------------------------------------------------------- entry points
def load_robot(mechanism: str, params: str | Path | Any | None = None):
    """The robot model of ``mechanism`` (a :class:`biped.dynamics.model.BipedModel` on Pinocchio);
    ``params``: a parameter file or :class:`~biped.robots.params.RobotParams` (default TARMER)."""
    from biped.dynamics.model import load_model
    from biped.robots.params import RobotParams, load_params

    return load_model(mechanism, params if isinstance(params, RobotParams) else load_params(params))


def read_gait(path_or_mechanism: str | Path):
    """A gait file (:class:`biped.control.formats.gait.Gait`); a mechanism's name gives its committed gait."""
    from biped.control.formats.gait import read_gait as read

    return read(_gait_path(path_or_mechanism))


def _gait_path(gait: str | Path) -> Path:
    from biped.robots.paths import MECHANISMS, committed_gait

    return committed_gait(gait) if isinstance(gait, str) and gait in MECHANISMS else Path(gait)


def _as_gait(gait):
    from biped.control.formats.gait import Gait

    return gait if isinstance(gait, Gait) else read_gait(gait)


def _replay(bm, gait, label: str, steps: int, sample_dt: float, progress, plant: str = "rigid",
            observer=None) -> Simulation:
    """Replay ``gait`` open loop on ``bm`` (the robot with the file's springs) from its first sample."""
    from biped.control.formats.gait import model_for_gait
    from biped.control.open_loop.gait import GaitReplay

    robot = model_for_gait(bm, gait)  # a co-optimized spring stiffness: the robot with the file's k
    if robot is not bm and progress:
        progress(f"  the file's springs: k = {robot.springs[0].stiffness:.10g} N/m "
                 f"(the {bm.name} model's: {bm.springs[0].stiffness:.10g} N/m)")
    return _run(robot, GaitReplay(robot, gait), f"the first sample of {label}, replaying its torques open loop",
                steps, sample_dt, progress, plant, observer)


def _run(bm, controller, source: str, steps: int, sample_dt: float, progress, plant: str = "rigid",
         observer=None) -> Simulation:
    """The open-loop run on the rigid hybrid simulator (``plant`` "rigid") or on MuJoCo ("mujoco");
    ``observer`` gets each phase's segment as it is simulated."""
    from biped.dynamics.replay import SimOptions
    from biped.dynamics.replay import simulate as sim

    if plant not in ("rigid", "mujoco"):
        raise ValueError(f"plant: must be rigid or mujoco, got {plant!r}")
    q0, v0 = controller.initial_state()
    if progress:
        progress(f"simulating {steps} step(s) of {bm.name} from {source} on the {plant} plant ...")
    wall = time.perf_counter()
    inner = (lambda s: progress("  " + s)) if progress else None
    if plant == "mujoco":  # MuJoCo's soft contacts instead of the rigid hybrid simulator
        from biped.dynamics.mujoco_replay import simulate_mujoco

        res = simulate_mujoco(bm, q0, v0, controller, steps=steps, sample_dt=sample_dt, progress=inner,
                              observer=observer)
    else:
        res = sim(bm, q0, v0, controller, steps=steps, options=SimOptions(sample_dt=sample_dt), progress=inner,
                  observer=observer)
    return Simulation(res, bm, source, time.perf_counter() - wall)


def simulate(gait, steps: int = 1, params: str | Path | None = None, sample_dt: float = 1e-3,
             progress: Callable[[str], None] | None = None, plant: str = "rigid") -> Simulation:
    """Replay ``gait`` (a :class:`~biped.control.formats.gait.Gait`, a gait file, or a mechanism's
    name: its committed gait) open loop from its first sample for ``steps`` steps through the
    hybrid simulator (events detected, not taken from the file)."""
    from biped.robots.paths import gait_label

    label = gait_label(_gait_path(gait)) if not hasattr(gait, "phases") else "the gait"
    g = _as_gait(gait)
    return _replay(load_robot(g.mechanism, params), g, label, steps, sample_dt, progress, plant)


def run_simulation(mechanism: str, params: str | Path | None = None, gait: str | Path | None = None,
                   demo: str | Path | bool | None = None, steps: int = 1, sample_dt: float = 1e-3,
                   progress: Callable[[str], None] | None = None, plant: str = "rigid",
                   observer: Callable | None = None) -> Simulation:
    """``biped simulate``: ``steps`` steps of ``mechanism``, from the gait file ``gait`` replayed open
    loop; or with ``demo`` (True / :data:`DEMO_DEFAULT`: the mechanism's demo file, else a file) the
    keyframe PD demonstration step; with neither the committed gait (:func:`biped.robots.paths.committed_gait`),
    which is for the default robot only: with ``params`` a :class:`biped.robots.paths.MissingInput`."""
    from biped.robots.params import load_params
    from biped.robots.paths import MissingInput, committed_gait, gait_label

    if gait is not None and demo not in (None, False):
        raise ValueError("give a gait file or the demo step, not both")
    bm = load_robot(mechanism, load_params(params))
    if demo in (None, False):
        if gait is None:
            if params is not None:
                raise MissingInput(f"the committed gaits are for the default robot, not {params}: give --gait FILE "
                                   "(a gait of this robot) or --demo (its keyframe PD demonstration step)")
            gait = committed_gait(mechanism)
            label = f"{gait_label(gait)} (the committed gait)"
        else:
            label = str(gait)
        from biped.control.formats.gait import read_gait as read

        return _replay(bm, read(gait), label, steps, sample_dt, progress, plant, observer)
    from biped.control.open_loop.keyframe_pd import KeyframePD, load_demo_step

    demo_file = None if demo is True or demo == DEMO_DEFAULT else demo
    return _run(bm, KeyframePD(bm, load_demo_step(bm, demo_file)), "its documented initial state (demo step)",
                steps, sample_dt, progress, plant, observer)


def track(gait, steps: int = 20, *, params: str | Path | None = None, options: dict | None = None,
          progress: Callable[[str], None] | None = None, **disturbances) -> TrackedWalk:
    """Walk ``gait`` (a Gait, a gait file or a mechanism's name) for ``steps`` steps in closed loop
    with the ProxQP whole-body controller (:func:`biped.control.track.loop.run_tracking`).

    ``disturbances`` are :class:`~biped.control.track.loop.Disturbances` fields (``mass_scale``,
    ``push_time``, ``push_impulse``, ``push_duration``, ``ground_step_x``, ``ground_step_height``,
    ``noise``, ``noise_rate``, ``seed``); ``options`` more :class:`~biped.control.track.loop.TrackOptions`
    fields (e.g. ``{"plant_dt": 1e-4, "start_phase": "double_support"}``)."""
    from biped.control.track.loop import Disturbances, TrackOptions, run_tracking
    from biped.robots.params import load_params

    known = {f.name for f in dataclasses.fields(Disturbances)}
    unknown = sorted(set(disturbances) - known)
    if unknown:
        raise TypeError(f"track(): unknown disturbance {unknown[0]!r}; disturbances are {', '.join(sorted(known))}")
    g = _as_gait(gait)
    opts = TrackOptions(**{**(options or {}), "steps": steps})
    wall = time.perf_counter()
    rec = run_tracking(g, opts, Disturbances(**disturbances), load_params(params), progress=progress)
    return TrackedWalk(rec, time.perf_counter() - wall)


# the defaults of ``biped optimize`` (where they differ from TranscriptionOptions')
OPTIMIZE_DEFAULTS = {"speed": 0.6, "segments": 10}


def optimize(mechanism: str, *, params: str | Path | None = None, stages=None, substeps: int | None = None,
             stage_substeps: dict | None = None, accept: dict | None = None, warm_start: str | Path | None = None,
             mass_scales=None, mass_shared: str = "motors", hold_nominal: bool = False,
             tracking_gains: dict | None = None, error_tol: float = 1e-7,
             checkpoint_dir: str | Path | None = ".checkpoints", progress: Callable[[str], None] | None = None,
             **options):
    """Optimize a periodic minimum-COT gait of ``mechanism``, as ``biped optimize`` does
    (:func:`biped.control.optimize.pipeline.optimize_to_gait`); returns the Gait (write it with
    :func:`biped.control.formats.gait.write_gait`).

    ``options`` are :class:`~biped.control.optimize.nlp.TranscriptionOptions` fields (default
    speed 0.6 m/s, 10 segments, as the command); ``stages`` names of the solve stages (default all),
    ``substeps`` / ``stage_substeps`` / ``accept`` as :func:`~biped.control.optimize.solve.select_stages`;
    ``warm_start`` a gait file (or a mechanism's name: its committed gait)."""
    from biped.control.optimize.nlp import TranscriptionOptions
    from biped.control.optimize.pipeline import optimize_to_gait
    from biped.control.optimize.solve import select_stages

    known = {f.name for f in dataclasses.fields(TranscriptionOptions)}
    unknown = sorted(set(options) - known)
    if unknown:
        raise TypeError(f"optimize(): unknown option {unknown[0]!r}; options are {', '.join(sorted(known))}")
    bm = load_robot(mechanism, params)
    opts = TranscriptionOptions(**{**OPTIMIZE_DEFAULTS, **options})
    chosen = select_stages(stages, substeps=substeps, stage_substeps=stage_substeps, accept=accept)
    if mass_scales is not None:
        from biped.control.optimize.multi_plant import check_mass_scales

        mass_scales = check_mass_scales(mass_scales)
    return optimize_to_gait(bm, opts, chosen, warm_start=_gait_path(warm_start) if warm_start else None,
                            mass_scales=mass_scales, mass_shared=mass_shared, hold_nominal=hold_nominal,
                            tracking_gains=tracking_gains, error_tol=error_tol, checkpoint_dir=checkpoint_dir,
                            progress=progress)
