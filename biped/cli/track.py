"""``biped track``: walk a gait file in closed loop with the ProxQP whole-body controller.

    biped track --mechanism kneed --steps 20 --out run.json
    biped track -m kneed --mass-scale 1.1 --push-time 0.5 --push-impulse 0.5 \
        --ground-step-x 1.0 --ground-step-height 0.01

Prints the run's summary; exit 0 when the asked steps were walked, 1 when the robot fell or no QP
solve succeeded (the record is written either way), 2 on bad input. The default gait is the mechanism's committed one
(installed with the package); the record goes to ``--out`` (relative: the working directory's).
"""

from __future__ import annotations

import math
import time

from biped.cli._common import FROM_GAIT, add_gait, add_json, add_mechanism, add_params, add_progress, add_viz, emit


def register(subparsers) -> None:
    """Add ``track`` to an ``argparse`` subparsers object."""
    p = subparsers.add_parser("track", help="walk a gait file in closed loop with the QP controller (1 kHz)")
    add_params(p)
    add_mechanism(p, default=None, help=FROM_GAIT)
    add_gait(p, help="gait file (default the mechanism's committed gait, gaits/<mechanism>.json)")
    p.add_argument("--steps", type=int, default=20, help="steps to walk (default 20)")
    p.add_argument("--out", default="runs/{mechanism}_track.json", metavar="FILE",
                   help="run record (default runs/<mechanism>_track.json)")
    p.add_argument("--mass-scale", type=float, default=1.0, metavar="S",
                   help="plant link masses x S (controller unaware)")
    p.add_argument("--push-time", type=float, default=None, metavar="T", help="time of a hip push, s")
    p.add_argument("--push-impulse", type=float, default=0.0, metavar="P",
                   help="horizontal hip impulse, N s (+ forward)")
    p.add_argument("--push-duration", type=float, default=0.0, metavar="D",
                   help="s: 0 = an impulse (velocity jump, default); else the force P / D held on the hip for D")
    p.add_argument("--ground-step-x", type=float, default=math.inf, metavar="X",
                   help="the ground changes height beyond x = X, m")
    p.add_argument("--ground-step-height", type=float, default=0.0, metavar="H", help="... by H, m (+ up)")
    p.add_argument("--terrain", type=int, default=None, metavar="SEED",
                   help="uneven ground: random ground steps of this seed, about one per stride, each step and level "
                        "within +-H (--terrain-height) after one flat stride (the rigid plant)")
    p.add_argument("--terrain-height", type=float, default=0.01, metavar="H", help="m, with --terrain (default 0.01)")
    p.add_argument("--slope", type=float, default=0.0, metavar="DEG",
                   help="walk up (+) or down (-) a slope of DEG degrees (the plant's gravity turned; the controller "
                        "unaware)")
    p.add_argument("--noise", type=float, default=0.0, metavar="SIGMA", help="std of q measurement noise, m and rad")
    p.add_argument("--noise-rate", type=float, default=None, metavar="SIGMA_V",
                   help="std of v measurement noise, m/s and rad/s (default 10 x SIGMA per s)")
    p.add_argument("--seed", type=int, default=0, metavar="N", help="seed of the noise's random generator (default 0)")
    p.add_argument("--realtime", action="store_true",
                   help="pace the loop at 1 kHz on the wall clock, count deadline misses")
    p.add_argument("--start-phase", default=None, metavar="PHASE",
                   help="start at the first sample of this phase of the gait file (default: its first phase); "
                        "a phase that begins at a touch-down holds every toe, a state consistent for any --mass-scale")
    p.add_argument("--controller-process", action="store_true",
                   help="run the controller in its own process (own core, state and torque through shared memory), "
                        "as on a robot; the tick is timed there")
    p.add_argument("--controller-cpu", type=int, default=None, metavar="N",
                   help="with --controller-process: pin the controller's process to core N")
    p.add_argument("--plant-dt", type=float, default=1e-4, help="plant RK4 step, s (default 1e-4)")
    p.add_argument("--gain", action="append", default=[], metavar="NAME=VALUE",
                   help="a controller gain or weight (any WBCGains field, e.g. impulse_horizon=0.02); repeatable")
    p.add_argument("--strict-impacts", action="store_true",
                   help="an impact that would pull a held toe, or a held toe's force reaching zero inside a phase, "
                        "is a "
                        "failure (the simulator's rule) instead of releasing it (a hop)")
    p.add_argument("--hop-tol", type=float, default=1e-6, metavar="M",
                   help="m: a toe an impact releases that would rise and slide less than this before landing "
                        "again is held instead, with its small pull (default 1e-6; 0: every such toe hops)")
    p.add_argument("--plant", default="rigid", choices=("rigid", "mujoco"),
                   help="the plant walked: the project's rigid-contact plant (default) or MuJoCo (robots/mjcf, "
                        "soft contacts)")
    p.add_argument("--step-to-step", nargs="?", const="auto", default=None, metavar="FILE",
                   help="the step-to-step controller (event-based updates of the reference at each touch-down): its "
                        "gain from a biped-stability/1 file (biped stability --out), default "
                        "bench/stability/<mechanism>.json if it is this gait's, else designed now (~1 min); the walk "
                        "starts at the touch-down sample unless --start-phase says otherwise")
    p.add_argument("--speed", default=None, metavar="V[,V@T...]",
                   help="speed on command: a speed (m/s), then changes speed@time (s), e.g. 0.4,0.8@5,0.5@10 walks "
                        "0.4 m/s, 0.8 m/s from t = 5 s, 0.5 m/s from t = 10 s, through the gait library "
                        "(gaits/library/<mechanism>/ and the committed gait), switched at touch-downs")
    add_viz(p)
    p.add_argument("--library", default=None, metavar="DIR",
                   help="with --speed: the gait library's folder (default gaits/library/<mechanism>/)")
    add_json(p)
    add_progress(p)
    p.set_defaults(func=run)


def parse_gains(items: list[str], base: dict | None = None):
    """:func:`biped.control.track.wbc.parse_gains`, imported when used (the CLI starts without proxsuite)."""
    from biped.control.track.wbc import parse_gains as parse

    return parse(items, base)


def _fmt(x, spec: str) -> str:
    """A summary figure formatted, or "n/a" when the run gives none (None, NaN: e.g. the QP solve
    time of a walk in which no QP solve succeeded)."""
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "n/a"
    return format(x, spec)


def _step_to_step_gain(args, gait):
    """The gain --step-to-step asks for (a file, the committed one if it fits, or designed now)."""
    from biped.experiments.stability import gain_for
    from biped.robots.paths import bench_dir

    path = args.step_to_step
    if path == "auto":  # the committed gain of this mechanism's default gait, in a source checkout
        bench = bench_dir()
        default = bench / "stability" / f"{gait.mechanism}.json" if bench is not None else None
        path = default if default is not None and default.exists() and not args.gait else None
    def say(s: str) -> None:
        print("  " + s, flush=True)

    try:
        gain = gain_for(gait, path, progress=say)
    except ValueError:
        if args.step_to_step != "auto":
            raise
        gain = gain_for(gait, None, progress=say)  # the committed file is for another gait: design one
    print(f"  step-to-step controller: offsets of {', '.join(gain.joints)} (|p| <= {gain.p_max} rad), "
          f"{'from ' + str(path) if path else 'designed now'}", flush=True)
    return gain


def _print_speeds(sc: dict) -> None:
    """The speed command's steps: commanded, tracked gait's and achieved speed (m/s)."""
    lib = ", ".join(f"{v:.2f}" for v in sc["library_speeds"])
    print(f"  speed command {sc['command']} m/s over the library's {lib} m/s; {len(sc['switches'])} gait "
          "switches; per step (t s: commanded / gait / achieved m/s):")
    rows = [f"{s['t']:.2f}: {s['commanded']:.2f}/{s['gait_speed']:.2f}/{_fmt(s['achieved'], '.3f')}"
            for s in sc["steps"]]
    for i in range(0, len(rows), 4):
        print("    " + "   ".join(rows[i:i + 4]))


def run(args) -> int:
    from biped.cli._common import live_view, reporter, resolve_mechanism, set_interrupt_note, writable
    from biped.control.formats.gait import file_stiffness, read_gait, tracking_gains
    from biped.control.track.loop import Disturbances, TrackOptions, run_tracking, write_record
    from biped.robots.params import load_params
    from biped.robots.paths import committed_gait

    resolve_mechanism(args, args.gait)
    params = load_params(args.params)
    gait = read_gait(args.gait or committed_gait(args.mechanism))
    out = writable(args.out.format(mechanism=gait.mechanism))  # before the walk: a bad --out costs nothing
    if gait.mechanism != args.mechanism:
        raise ValueError(f"{args.gait}: a {gait.mechanism} gait, not {args.mechanism} "
                         f"(use --mechanism {gait.mechanism})")
    if args.push_time is None and args.push_impulse != 0.0:
        raise ValueError("--push-impulse needs --push-time")
    dist = Disturbances(mass_scale=args.mass_scale, push_time=args.push_time, push_impulse=args.push_impulse,
                        push_duration=args.push_duration,
                        ground_step_x=args.ground_step_x, ground_step_height=args.ground_step_height,
                        noise=args.noise, noise_rate=args.noise_rate, seed=args.seed,
                        **({"terrain_seed": args.terrain, "terrain_height": args.terrain_height, "slope": args.slope}
                           if args.terrain is not None or args.slope else {}))
    file_gains = tracking_gains(gait)
    speed = None
    if args.speed is not None or args.library is not None:
        from biped.control.track.speed_schedule import parse_speed_command

        if args.speed is None:
            raise ValueError("--library needs --speed")
        if args.gait or args.step_to_step:
            raise ValueError("--speed walks the gait library: not with --gait or --step-to-step")
        speed = parse_speed_command(args.speed)
    s2s = _step_to_step_gain(args, gait) if args.step_to_step else None
    opts = TrackOptions(step_to_step=s2s, steps=args.steps, plant_dt=args.plant_dt, realtime=args.realtime,
                        controller_process=args.controller_process or args.controller_cpu is not None,
                        controller_cpu=args.controller_cpu, start_phase=args.start_phase,
                        release_pulling_toe=not args.strict_impacts, hop_tol=args.hop_tol,
                        gains=parse_gains(args.gain, file_gains), plant=args.plant,
                        **({"speed_command": speed, "speed_library": args.library} if speed else {}))
    print(f"tracking {gait.mechanism} for {args.steps} steps at 1 kHz on the {args.plant} plant ...", flush=True)
    if file_gains:
        print("  gains the gait file asks for: " + ", ".join(f"{k}={v}" for k, v in file_gains.items())
              + (f" (--gain: {', '.join(args.gain)})" if args.gain else ""), flush=True)
    k_file = file_stiffness(gait)
    if k_file is not None and k_file != params.springy_shin.stiffness:
        print(f"  the file's springs: k = {k_file:g} N/m (the parameters' "
              f"{params.springy_shin.stiffness:g} N/m): the robot walked is the file's", flush=True)
    set_interrupt_note(f"nothing written to {out} (a record is written at the end of a walk)")
    wall = time.perf_counter()
    log = reporter(args, f"track {gait.mechanism}", total=args.steps, unit="steps")
    with live_view(args.viz, gait.mechanism, args.steps * gait.stride) as observer:
        rec = run_tracking(gait, opts, dist, params, progress=lambda s: log("  " + s), observer=observer)
    wall = time.perf_counter() - wall
    out = write_record(rec, out)
    s = rec["summary"]
    f = _fmt
    print(f"  {s['steps_completed']} / {s['steps_asked']} steps in {f(s['duration'], '.3f')} s simulated "
          f"({wall:.1f} s wall), "
          f"{f(s['distance'], '.3f')} m at {f(s['speed'], '.3f')} m/s; fell: {s['fell']}")
    if s["failure"]:
        fl = s["failure"]
        print(f"  FAILURE {fl['name']} at t = {f(fl['t'], '.4f')} s in {fl['phase']}: {fl['message']}")
    print(f"  tick (state in -> torque out) p50 {f(s['tick_us_p50'], '.1f')} us, p99 {f(s['tick_us_p99'], '.1f')} us; "
          f"QP solve p50 {f(s['qp_solve_us_p50'], '.1f')} us; QP failures {s['qp_failures']}")
    if s["controller"] == "process":
        print(f"  (timed in the controller's process; round trip through shared memory p50 "
              f"{f(s.get('tick_roundtrip_us_p50'), '.1f')} us)")
    print(f"  plant {s['plant']}: max toe slip {f(s['max_toe_slip'] * 1e3, '.2f')} mm; torque at its limit in "
          f"{f(100 * s['torque_saturation'], '.1f')} % of the ticks"
          + "".join(f"; {j} latch {a:.2f}..{b:.2f} N m" for j, (a, b) in s["latch_torque"].items()))
    print(f"  COT {f(s['cot'], '.4f')} (gait {f(s['gait_cot'], '.4f')}); "
          f"mean |power| {f(s['mean_abs_power'], '.3f')} W "
          f"(gait {f(s['gait_mean_abs_power'], '.3f')} W); max |f_x|/f_z {f(s['max_friction_ratio'], '.3f')} "
          f"(mu {s['friction']})")
    if s["instant_support_transfers"]:
        print(f"  {s['instant_support_transfers']} touch-downs released the old toe at once (no double support)")
    if s["hops"] or (s["max_held_pull"] or 0) > 0:
        print(f"  {s['hops']} hops (held toes let go: by an impact or a zero ground force); held toes pulled up to "
              f"{f(s['max_held_pull'], '.2g')} N s at impacts")
    if s["mass_scale_estimate"] is not None:
        print(f"  the controller's mass-scale estimate at the end {f(s['mass_scale_estimate'], '.4f')} "
              f"(the plant's masses x{args.mass_scale:g})")
    if "step_to_step" in rec:
        u = rec["step_to_step"]
        print(f"  step-to-step: {s['step_to_step_updates']} updates, "
              f"largest offset {s['step_to_step_max_offset']:.4f} rad, "
              f"update {u['update_us_p50'] or 0:.0f} us (p50, after the tick's torque)")
    if "speed_command" in rec:
        _print_speeds(rec["speed_command"])
    if args.realtime:
        print(f"  real time: {s['deadline_misses']} deadline misses; {s['plant_overruns']} plant overruns")
    no_qp = bool(s["ticks"]) and s["qp_failures"] >= s["ticks"]
    if no_qp:
        reasons = ", ".join(f"{k} {v}" for k, v in (s.get("qp_failure_reasons") or {}).items())
        print(f"  FLAG no QP solve succeeded: every one of the {s['ticks']} ticks fell back to the PD torque"
              + (f" ({reasons})" if reasons else ""))
    print(f"  wrote {out}")
    emit(args, {"mechanism": gait.mechanism, "gait": str(args.gait or committed_gait(args.mechanism)), "out": str(out),
                "wall_time": wall, "summary": s})
    return 1 if s["fell"] or s["steps_completed"] < s["steps_asked"] or no_qp else 0
