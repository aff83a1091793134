"""Closed-loop walking: the whole-body controller at 1 kHz on the stepping plant, with disturbances.

:func:`run_tracking` builds the plant (:mod:`biped.dynamics.plant`, possibly with scaled link
masses the controller does not know about) from the gait file's first sample, the controller
(:mod:`biped.control.track.wbc`) on the nominal model, and runs the loop

    measure (+ noise) -> controller.compute (timed: the per-tick compute) -> plant.advance(tau, 1 ms)

until the plant has completed the asked number of steps, fails, or runs out of time. It returns a
run record (schema ``biped-track/1``): per-tick times and tracking errors, torques and ground
forces, the plant's events, the controller's phase switches and a ``summary``.

Real-time mode paces the loop on the wall clock: tick i is released at t0 + i dt and its torque is
due one period later; a later torque is a *deadline miss*. The simulated plant runs in the same
thread and is slower than real time (RK4 at 0.1 ms), so when it overruns a slot the schedule is
re-based to the present (counted as ``plant_overruns``, not as controller misses).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, replace

import numpy as np

from biped.control.formats.gait import Gait, model_for_gait, tracking_gains
from biped.control.formats.track_record import SCHEMA, event_record, write_record  # noqa: F401 (write_record: re-exported)
from biped.control.track.controller_process import ControllerProcess
from biped.control.track.mass_schedule import tracking_references
from biped.control.track.speed_schedule import SpeedCommand, SpeedSchedule, library_gaits
from biped.control.track.step_to_step import StepToStep, StepToStepGain
from biped.control.track.terrain import MAX_SLOPE_DEG, random_terrain, sloped_model
from biped.control.track.wbc import SLOW_SOLVE, SOLVE_TIME_CAP, WBCGains, WholeBodyController, parse_gains
from biped.dynamics.energy import cost_of_transport
from biped.dynamics.hybrid import Tolerances
from biped.dynamics.model import load_model
from biped.dynamics.plant import Ground, Plant, PlantOptions, plant_model
from biped.robots import validate
from biped.robots.mjcf import ContactOptions
from biped.robots.params import RobotParams, load_params

PLANTS = ("rigid", "mujoco")
#: a walk ends (flagged "controller:too_slow") after this many QP solves in a row over SOLVE_TIME_CAP
SLOW_TICKS_MAX = 3


@dataclass(frozen=True)
class Disturbances:
    mass_scale: float = 1.0  # plant link masses (and inertias) x this; the controller keeps the nominal model
    push_time: float | None = None  # s
    push_impulse: float = 0.0  # N s on the hip, + forward
    push_duration: float = 0.0  # s: 0 = an impulse (velocity jump); else a force P / duration on the ticks in it
    ground_step_x: float = math.inf  # m
    ground_step_height: float = 0.0  # m, + up
    noise: float = 0.0  # std of the q measurement noise (m, rad)
    noise_rate: float | None = None  # std of the v noise (m/s, rad/s); default 10 x noise / (1 s)
    seed: int = 0
    # uneven ground (biped.control.track.terrain): random ground steps of this seed (None: none),
    # each and every level within +-terrain_height m, about one per stride; a slope (degrees, + uphill)
    terrain_seed: int | None = None
    terrain_height: float = 0.01
    slope: float = 0.0

    def __post_init__(self) -> None:
        """Every field checked when the disturbances are made (:mod:`biped.robots.validate`)."""
        validate.in_range("mass_scale", self.mass_scale, 0.1, 10.0)  # a plant 10 x lighter or heavier is another robot
        if self.push_time is not None:
            validate.nonnegative("push_time", self.push_time, "s")
        validate.number("push_impulse", self.push_impulse, "N s")
        if self.push_impulse != 0.0 and self.push_time is None:
            raise validate.SettingError("push_impulse: needs push_time (s), when the push happens")
        validate.nonnegative("push_duration", self.push_duration, "s")
        if not (self.ground_step_x == math.inf or math.isfinite(self.ground_step_x)):
            raise validate.SettingError(f"ground_step_x: must be a finite position (m) or inf (no step), "
                                        f"got {self.ground_step_x!r}")
        validate.in_range("ground_step_height", self.ground_step_height, -0.1, 0.1, "m")
        if self.ground_step_height != 0.0 and self.ground_step_x == math.inf:
            raise validate.SettingError("ground_step_height: needs ground_step_x (m), where the ground changes height")
        validate.nonnegative("noise", self.noise, "m, rad")
        if self.noise_rate is not None:
            validate.nonnegative("noise_rate", self.noise_rate, "m/s, rad/s")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int):
            raise validate.SettingError(f"seed: must be an integer, got {self.seed!r}")
        if self.terrain_seed is not None and (isinstance(self.terrain_seed, bool)
                                              or not isinstance(self.terrain_seed, int)):
            raise validate.SettingError(f"terrain_seed: must be an integer or None, got {self.terrain_seed!r}")
        validate.in_range("terrain_height", self.terrain_height, 0.0, 0.1, "m")
        validate.in_range("slope", self.slope, -MAX_SLOPE_DEG, MAX_SLOPE_DEG, "degrees")

    @property
    def uneven(self) -> bool:
        """Random ground steps or a slope (the fields a default walk's record leaves out)."""
        return self.terrain_seed is not None or self.slope != 0.0


@dataclass(frozen=True)
class TrackOptions:
    steps: int = 20
    control_dt: float = 1e-3  # s
    plant_dt: float = 1e-4  # s
    realtime: bool = False
    max_time: float | None = None  # s of simulated time; default 1.5 x steps x period + 0.5
    release_pulling_toe: bool = True  # see PlantOptions
    hop_tol: float = 1e-6  # m, see PlantOptions
    controller_process: bool = False  # run the controller in its own process (biped.control.track.controller_process)
    controller_cpu: int | None = None  # ... pinned to this core (None: the scheduler's choice)
    # start at the first sample of this phase of the file (None: its first phase). A phase that
    # begins at a touch-down starts with every toe held: a state consistent for any plant mass,
    # where the file's first phase may begin at a take-off whose zero force only the nominal
    # masses keep (the swing toe would start into the ground). The first step is then partial.
    start_phase: str | None = None
    # None: the gait file's tracking_gains over the WBCGains defaults (gaitfile.tracking_gains)
    gains: WBCGains | None = None
    # the plant walked: "rigid" (biped.dynamics.plant, the project's rigid contacts) or "mujoco"
    # (biped.dynamics.mujoco_plant, MuJoCo on robots/mjcf with these contact options; plant_dt,
    # release_pulling_toe and hop_tol are the rigid plant's and unused there)
    plant: str = "rigid"
    contact: ContactOptions = ContactOptions()

    # the step-to-step controller (biped.control.track.step_to_step): its gain (a biped-stability/1
    # file's, biped.experiments.stability.read_gain), None: off. With it and no start_phase the
    # walk starts at the gait's touch-down sample (every toe held), the section it acts at.
    step_to_step: StepToStepGain | None = None
    # speed on command (biped.control.track.speed_schedule): the commanded speed over time, walked
    # through the mechanism's gait library (speed_library: its folder, None: gaits/library/<mechanism>);
    # the walk starts on the library gait of the first speed, None: off (the gait given is walked)
    speed_command: SpeedCommand | None = None
    speed_library: str | None = None
    speed_hold: int = 1  # steps each rung of the speed ladder is walked at least before the next switch
    speed_rungs: int = 2  # rungs from a library gait to its neighbour (rungs - 1 blends between them)

    def __post_init__(self) -> None:
        """Every field checked when the options are made (:mod:`biped.robots.validate`)."""
        validate.count("steps", self.steps)
        validate.positive("control_dt", self.control_dt, "s")
        validate.positive("plant_dt", self.plant_dt, "s")
        if self.plant_dt > self.control_dt:
            raise validate.SettingError(f"plant_dt: must not exceed control_dt ({self.control_dt} s), "
                                        f"got {self.plant_dt} s")
        if self.max_time is not None:
            validate.positive("max_time", self.max_time, "s")
        validate.nonnegative("hop_tol", self.hop_tol, "m")


def push_force(dist: Disturbances, t: float, dt: float) -> float:
    """N on the hip during the tick starting at t (s): P / duration on the ticks that start inside
    [push_time, push_time + duration), so a duration of whole ticks delivers exactly P (N s)."""
    inside = dist.push_time - 1e-12 <= t < dist.push_time + dist.push_duration - 1e-12
    return dist.push_impulse / (round(dist.push_duration / dt) * dt) if inside else 0.0


def _params_for_gait(gait: Gait, params: RobotParams) -> RobotParams:
    """The robot the gait was optimized for: ``params`` with the file's spring stiffness (N/m; a
    co-optimized k is a robot with that spring, for the controller's model and the plant alike).
    :class:`GaitFileError`, naming the field, when the file's springs differ in anything else
    (:func:`biped.control.formats.gait.model_for_gait`)."""
    if not gait.springs:
        return params
    return model_for_gait(load_model(gait.mechanism, params), gait).params


def run_tracking(gait: Gait, options: TrackOptions | None = None, disturbances: Disturbances | None = None,
                 params: RobotParams | None = None, progress: Callable[[str], None] | None = None,
                 observer: Callable[[float, np.ndarray, dict], None] | None = None) -> dict:
    """Walk ``gait`` in closed loop; returns the run record (a JSON-ready dict). ``observer``, if
    given, is called after every control tick with (t s, the plant's q in model joint order, its
    ground forces {toe: (f_x, f_z) N}): e.g. a live view (``biped track --viz``)."""
    opts = options or TrackOptions()
    dist = disturbances or Disturbances()
    speeds = None
    if opts.speed_command is not None:  # the library gait of the first commanded speed is walked first
        if opts.step_to_step is not None or opts.controller_process:
            raise ValueError("a speed command runs in the loop's process without the step-to-step controller "
                             "(not with --step-to-step or --controller-process)")
        library = library_gaits(gait.mechanism, opts.speed_library)
        speeds = SpeedSchedule(load_model(gait.mechanism, _params_for_gait(library[0], params or load_params())),
                               library, opts.speed_command, opts.speed_hold, opts.speed_rungs)
        gait = speeds.gait
        if opts.max_time is None:
            opts = replace(opts, max_time=1.5 * opts.steps * speeds.max_period + 0.5)
    if dist.push_duration > 0 and round(dist.push_duration / opts.control_dt) < 1:
        raise ValueError(f"push_duration: must be 0 (an impulse) or at least one tick ({opts.control_dt} s), "
                         f"got {dist.push_duration} s")
    if not gait.period > 0:
        raise ValueError(f"{gait.mechanism} gait: period: must be > 0 s, got {gait.period}")
    horizon = opts.max_time if opts.max_time is not None else 1.5 * opts.steps * gait.period + 0.5
    if dist.push_time is not None and dist.push_time >= horizon:
        raise ValueError(f"push_time: {dist.push_time} s is after the run ends ({horizon:.3f} s of walking at most)")
    if opts.plant not in PLANTS:
        raise ValueError(f"plant must be one of {', '.join(PLANTS)}, got {opts.plant!r}")
    params = _params_for_gait(gait, params if params is not None else load_params())
    if opts.gains is None:
        opts = replace(opts, gains=parse_gains([], tracking_gains(gait)))
    bm = load_model(gait.mechanism, params)
    # a multi-mass file's members, with the estimate
    ref, schedule = tracking_references(bm, gait, opts.gains.mass_rate)
    if speeds is not None:
        if schedule is not None:
            raise ValueError("a speed command walks single-mass library gaits (no mass schedule)")
        ref = speeds.reference
    s2s = None
    if opts.step_to_step is not None:
        gain = opts.step_to_step
        if opts.controller_process or schedule is not None:
            raise ValueError("the step-to-step controller runs in the loop's process on a single-gait reference "
                             "(not with --controller-process or a multi-mass file)")
        if gain.mechanism != gait.mechanism or len(gain.q_star) != bm.nv:
            raise ValueError(f"a step-to-step gain for {gain.mechanism}, not this {gait.mechanism} gait")
        if opts.start_phase is None:
            opts = replace(opts, start_phase=gait.phases[gain.section_phase].name)
        s2s = StepToStep(bm, ref, gain, control_dt=opts.control_dt)
        ref = s2s.reference
    k0 = ref.phase_index(opts.start_phase) if opts.start_phase is not None else 0
    t_file, q0, v0 = ref.phase_start(k0)
    t0 = t_file if k0 else 0.0  # s: the plant's clock at the start (the file's own, for a later phase)
    if opts.controller_process:
        ctrl = ControllerProcess(gait, params, opts.gains, control_dt=opts.control_dt, start_phase=k0, t0=t0,
                                 cpu=opts.controller_cpu)
    else:
        ctrl = WholeBodyController(bm, ref, opts.gains, t0=t0, control_dt=opts.control_dt, start_phase=k0,
                                   schedule=schedule)
    try:
        walked = _walk(gait, opts, dist, params, bm, ctrl, progress, k0, t0, q0, v0, s2s, speeds, observer)
    except BaseException:  # an interrupt or an error: the child is killed, its shared block freed
        if opts.controller_process:
            ctrl.abort()
        raise
    if opts.controller_process:
        ctrl.close()  # also fetches its failure counts and phase switches
    rec = _record(gait, bm, ref, ctrl, opts, dist, k0, t0, q0, *walked[:-1])
    rec["options"]["step_to_step"] = s2s is not None
    if s2s is not None:
        us = walked[-1]
        rec["step_to_step"] = {"updates": s2s.updates, "gain": opts.step_to_step.to_dict(),
                               "update_us_p50": float(np.percentile(us, 50)) if us else None,
                               "update_us_max": float(np.max(us)) if us else None}
        rec["summary"]["step_to_step_updates"] = len(s2s.updates)
        rec["summary"]["step_to_step_max_offset"] = max([max(abs(p) for p in u["p"]) for u in s2s.updates] + [0.0])
    if dist.uneven:
        g = walked[1].opts.ground
        rec["terrain"] = {"slope_deg": dist.slope, **(g.to_dict() if hasattr(g, "to_dict") else {})}
    if speeds is not None:
        rec["options"]["speed_command"] = opts.speed_command.to_text()
        rec["options"]["speed_hold"] = opts.speed_hold
        rec["options"]["speed_rungs"] = opts.speed_rungs
        rec["speed_command"] = speeds.record()
        rec["summary"]["speed_per_step"] = [[s["commanded"], s["gait_speed"], s["achieved"]] for s in speeds.steps]
    return rec


def _ground(gait: Gait, dist: Disturbances, x0: float) -> Ground:
    """The plant's ground: the single step, and the random steps of ``dist.terrain_seed`` (one
    stride of flat ground ahead of the start hip, then about one change per stride)."""
    if dist.terrain_seed is None:
        return Ground(dist.ground_step_x, dist.ground_step_height)
    terrain = random_terrain(dist.terrain_seed, x0, float(gait.stride), height=dist.terrain_height)
    return replace(terrain, step_x=dist.ground_step_x, step_height=dist.ground_step_height)


def _walk(gait, opts, dist, params, bm, ctrl, progress, k0: int, t0: float, q0: np.ndarray,
          v0: np.ndarray, s2s: StepToStep | None = None, speeds: SpeedSchedule | None = None,
          observer: Callable[[float, np.ndarray, dict], None] | None = None) -> tuple:
    """The loop of :func:`run_tracking` (``ctrl``: a controller in this process or in its own),
    from the first sample (q0, v0) of phase k0 at time t0 (s)."""
    pbm = plant_model(gait.mechanism, params, dist.mass_scale)
    partial = 1 if k0 else 0  # a start after the first phase walks a partial first step, not counted
    ground = _ground(gait, dist, float(q0[pbm.idx("base_x")]))
    if dist.slope:
        pbm = sloped_model(pbm, dist.slope)
    if opts.plant == "mujoco":
        if dist.uneven:
            raise ValueError("random ground steps and slopes are the rigid plant's (not --plant mujoco)")
        from biped.dynamics.mujoco_plant import MujocoOptions, MujocoPlant  # imports mujoco only when asked

        durations = tuple(float(ph.t[-1] - ph.t[0]) for ph in gait.phases)
        plant = MujocoPlant(pbm, q0, v0, MujocoOptions(contact=opts.contact, ground=ground, phase_durations=durations),
                            start_phase=k0, t0=t0)
    else:
        plant = Plant(pbm, q0, v0, PlantOptions(dt=opts.plant_dt, ground=ground,
                                                release_pulling_toe=opts.release_pulling_toe,
                                                tol=Tolerances(hop_tol=opts.hop_tol)),
                      start_phase=k0, t0=t0)
    rng = np.random.default_rng(dist.seed)
    sig_q = dist.noise
    sig_v = 10.0 * dist.noise if dist.noise_rate is None else dist.noise_rate
    dt = opts.control_dt
    max_time = opts.max_time if opts.max_time is not None else 1.5 * opts.steps * gait.period + 0.5
    n_ticks = math.ceil(max_time / dt)
    motors = [bm.idx(m) for m in bm.motors]
    toes = list(bm.toe_frame)
    remote = isinstance(ctrl, ControllerProcess)
    ticks: dict[str, list] = {k: [] for k in ("t", "tick_us", "tick_roundtrip_us", "qp_update_us", "qp_solve_us",
                                              "qp_iter", "mass_scale", "qp_ok", "phase", "step", "err_joint",
                                              "err_hip_x", "err_hip_z", "tau", "forces",
                                              "q", "q_ref")}
    pushed = dist.push_time is None
    misses = overruns = 0
    slow = 0  # consecutive ticks whose QP solve took longer than SOLVE_TIME_CAP
    s2s_us: list[float] = []  # the step-to-step controller's work per tick, us (once per step: the update)
    wall0 = time.perf_counter()
    for i in range(n_ticks):
        if plant.failed is not None or plant.step >= opts.steps + partial:
            break
        if not pushed and plant.t >= dist.push_time - 1e-12:
            if dist.push_duration > 0.0:
                plant.set_hip_force(push_force(dist, plant.t, dt))
                pushed = plant.t >= dist.push_time + dist.push_duration - 1e-12
            else:
                plant.push(dist.push_impulse)
                pushed = True
            if plant.failed is not None:
                break
        meas = plant.measure()
        if sig_q > 0 or sig_v > 0:
            meas.q = meas.q + rng.normal(0.0, sig_q, bm.nv) if sig_q > 0 else meas.q
            meas.v = meas.v + rng.normal(0.0, sig_v, bm.nv) if sig_v > 0 else meas.v
        if opts.realtime:
            release = wall0 + i * dt
            while time.perf_counter() < release:
                pass
        t_in = time.perf_counter()
        tau = ctrl.compute(meas.t, meas.q, meas.v, meas.contacts, meas.latched)
        t_out = time.perf_counter()
        ctrl.after_tick()  # the torque is out: the estimator's work (not in the tick's time)
        if s2s is not None:  # the torque is out: the step-to-step update at a section (not in the tick's time)
            n_up = len(s2s.updates)
            t_s = time.perf_counter()
            s2s.after_tick(meas.t, meas.q, meas.v, ctrl)
            if len(s2s.updates) > n_up:
                s2s_us.append((time.perf_counter() - t_s) * 1e6)
        if speeds is not None:  # the torque is out: at a section, the gait of the commanded speed
            speeds.after_tick(meas.t, meas.q, ctrl)
        if opts.realtime and t_out > release + dt:
            misses += 1
        info = ctrl.info
        q_true = plant.q
        q_ref = info.q_ref[bm.swap_permutation] if info.step % 2 else info.q_ref
        err = q_true - q_ref
        forces = plant.toe_forces()
        ticks["t"].append(meas.t)
        # the compute alone: timed here, or in the controller's process (its round trip timed here)
        ticks["tick_us"].append(ctrl.last_tick_us if remote else (t_out - t_in) * 1e6)
        ticks["tick_roundtrip_us"].append((t_out - t_in) * 1e6)
        ticks["qp_update_us"].append(info.update_us)
        ticks["qp_solve_us"].append(info.solve_us)
        ticks["qp_iter"].append(info.iterations)
        ticks["mass_scale"].append(info.mass_scale)
        ticks["qp_ok"].append(info.ok)
        ticks["phase"].append(info.k)
        ticks["step"].append(info.step)
        ticks["err_joint"].append(float(np.max(np.abs(err[motors]))))
        ticks["err_hip_x"].append(float(err[bm.idx("base_x")]))
        ticks["err_hip_z"].append(float(err[bm.idx("base_z")]))
        ticks["tau"].append([float(tau[j]) for j in motors])
        ticks["forces"].append([[float(x) for x in forces.get(t, (0.0, 0.0))] for t in toes])
        ticks["q"].append([float(x) for x in q_true])  # m, rad, physical names
        ticks["q_ref"].append([float(x) for x in q_ref])
        if observer is not None:
            observer(meas.t, q_true, forces)
        slow = slow + 1 if info.status == SLOW_SOLVE else 0
        if slow >= SLOW_TICKS_MAX:  # bounded work: a controller this slow ends the walk, flagged
            plant.core.fail(plant.t, "controller:too_slow",
                            f"{slow} QP solves in a row took longer than {SOLVE_TIME_CAP} s", canonical=False)
            break
        steps_before = plant.step
        plant.advance(tau, dt)
        if progress and plant.step > steps_before:
            progress(f"step {plant.step - partial} done at t = {plant.t:.4f} s" if plant.step > partial
                     else f"partial first step done at t = {plant.t:.4f} s")
        if opts.realtime and time.perf_counter() > wall0 + (i + 1) * dt:
            overruns += 1
            wall0 = time.perf_counter() - (i + 1) * dt  # re-base: the next tick is released now
    return pbm, plant, ticks, toes, misses, overruns, s2s_us


def _record(gait, bm, ref, ctrl, opts, dist, k0, t0, q0, pbm, plant, ticks, toes, misses, overruns) -> dict:
    tick_us = np.asarray(ticks["tick_us"])
    solve_ok = np.asarray([s for s, ok in zip(ticks["qp_solve_us"], ticks["qp_ok"]) if ok])
    ix = pbm.idx("base_x")
    distance = float(plant.q[ix] - q0[ix])
    duration = float(plant.t - t0)  # s, the partial first step included (as is its distance)
    work = float(np.sum(plant.work))
    cot = cost_of_transport(work, pbm.total_mass, pbm.gravity, distance) if distance > 0 else None
    mean_power = work / duration if duration > 0 else 0.0
    gait_power = ref.mean_abs_power
    ev_t = {}
    for e in plant.events:
        ev_t.setdefault(e.t, []).append(e.kind)
    transfers = sum(1 for kinds in ev_t.values() if "touch_down" in kinds and "take_off" in kinds)
    # N s: the most a toe held through an impact was pulled (within the plant's impulse_tol, or a
    # negligible hop, PlantOptions.hop_tol); 0 if none was
    held_pull = max([-x for e in plant.events if e.kind != "push"
                     for r, x in zip(e.rows, e.impulse) if r.endswith(".z")] + [0.0])

    def pct(a, p):
        return float(np.percentile(a, p)) if len(a) else None

    tau = np.asarray(ticks["tau"], dtype=float).reshape(-1, len(pbm.motors))
    saturated = np.any(np.abs(tau) >= pbm.torque_limit * (1.0 - 1e-9), axis=1) if len(tau) else np.zeros(0, bool)
    summary = {
        "plant": opts.plant,
        "steps_completed": int(max(plant.step - (1 if k0 else 0), 0)),  # whole steps (after a partial first one)
        "steps_asked": int(opts.steps),
        "fell": plant.failed is not None,
        "failure": asdict(plant.failed) if plant.failed is not None else None,
        "ticks": len(tick_us),
        "tick_us_p50": pct(tick_us, 50),
        "tick_us_p99": pct(tick_us, 99),
        "tick_us_max": float(tick_us.max()) if len(tick_us) else None,
        # "process": the tick is timed in the controller's own process, and the round trip (the
        # exchange through shared memory included) here; "in-loop": both are the same timing
        "controller": "process" if opts.controller_process else "in-loop",
        "tick_roundtrip_us_p50": pct(np.asarray(ticks["tick_roundtrip_us"]), 50),
        "qp_solve_us_p50": pct(solve_ok, 50),
        "qp_solve_us_p99": pct(solve_ok, 99),
        "qp_failures": int(ctrl.failures),
        "qp_failure_reasons": dict(ctrl.statuses),
        "max_friction_ratio": float(plant.max_friction_ratio),
        # m: the largest horizontal travel of a loaded toe (the MuJoCo plant; 0 on the rigid plant: held toes
        # do not move)
        "max_toe_slip": float(getattr(plant, "max_slip", 0.0)),
        # fraction of ticks with a motor torque at its limit
        "torque_saturation": float(np.mean(saturated)) if len(saturated) else 0.0,
        # N m: the most negative and most positive torque each latch held (the MuJoCo plant's latches)
        "latch_torque": {j: [float(a), float(b)] for j, (a, b) in getattr(plant, "latch_torque_range", {}).items()},
        "friction": float(pbm.friction),
        "cot": cot,
        "gait_cot": float(gait.cot),
        "work": work,
        "mean_abs_power": mean_power,
        "gait_mean_abs_power": float(gait_power),
        "power_ratio": mean_power / gait_power if gait_power > 0 else None,
        "distance": distance,
        "duration": duration,
        "speed": distance / duration if duration > 0 else 0.0,
        "gait_speed": float(gait.velocity),
        "instant_support_transfers": int(transfers),
        "hops": sum(1 for e in plant.events if e.kind == "hop"),  # held toes let go (impact or zero force)
        "max_held_pull": float(held_pull),
        "max_err_joint": float(np.max(ticks["err_joint"])) if ticks["err_joint"] else None,
        "deadline_misses": int(misses) if opts.realtime else None,
        "plant_overruns": int(overruns) if opts.realtime else None,
        "plant_mass": float(pbm.total_mass),
        # N/m, the springs the walk had (the file's: a co-optimized k is the robot's); None: no springs
        "spring_stiffness": float(bm.springs[0].stiffness) if bm.springs else None,
        # the plant's mass scale the controller estimated by the end (WBCGains.mass_rate; None: off)
        "mass_scale_estimate": float(ctrl.mass_scale) if opts.gains.mass_rate else None,
    }
    return {
        "schema": SCHEMA,
        "mechanism": gait.mechanism,
        "joints": list(bm.joint_names),
        "motors": list(bm.motors),
        "toes": toes,
        "options": {"plant": opts.plant, "contact": asdict(opts.contact) if opts.plant == "mujoco" else None,
                    "steps": opts.steps, "control_dt": opts.control_dt, "plant_dt": opts.plant_dt,
                    "realtime": opts.realtime, "release_pulling_toe": opts.release_pulling_toe, "hop_tol": opts.hop_tol,
                    "controller_process": opts.controller_process, "controller_cpu": opts.controller_cpu,
                    "start_phase": opts.start_phase,
                    "gains": asdict(opts.gains), "gait_tracking_gains": tracking_gains(gait)},
        "disturbances": {k: (None if isinstance(v, float) and math.isinf(v) else v) for k, v in asdict(dist).items()
                         if dist.uneven or k not in ("terrain_seed", "terrain_height", "slope")},
        "summary": summary,
        "events": [event_record(e) for e in plant.events],
        "phase_switches": [{"t": t, "step": s, "left": name, "cause": c} for t, s, name, c in ctrl.transitions],
        "ticks": ticks,
    }
