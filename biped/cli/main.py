"""The ``biped`` command.

Subcommands:

- ``biped info --mechanism NAME``: the model (joints, masses) and its phase schedule with the
  degrees of freedom each phase leaves.
- ``biped urdf [--out DIR]``: regenerate the four URDF files from a parameter file.
- ``biped simulate --mechanism NAME``: simulate step(s) of the mechanism and write the trajectory
  (JSON): by default its committed optimal gait (``gaits/NAME.json``) replayed open loop from the
  gait's first sample; ``--gait FILE`` replays another gait file; ``--demo [FILE]`` (and any robot
  given by ``--params``, which has no committed gait) runs the keyframe PD demonstration step.
- ``biped optimize --mechanism NAME``: the staged gait NLP (IPOPT), exported as a gait file
  with its re-simulation and path checks; resumes from its checkpoints when run again.
  ``--optimize-stiffness LO:HI`` (springy mechanisms) co-optimizes the spring stiffness (N/m);
  ``--stage-substeps NAME=N,...`` and ``--accept NAME=VIOL:DUAL,...`` set single stages' RK4
  substeps and acceptance points (see :func:`biped.control.optimize.solve.select_stages`).

Every subcommand takes ``--params FILE`` (a robot parameter file; default: TARMER). Bad input
(unknown mechanism, malformed file, inconsistent state) ends with a one-line error and exit 2.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from biped.robots.generate import MECHANISMS, URDF_DIR, write_all
from biped.robots.mechanisms import ScheduleError
from biped.robots.params import ParamsError, load_params


def _add_common(p: argparse.ArgumentParser, mechanism: bool = True) -> None:
    p.add_argument("--params", default=None, metavar="FILE", help="robot parameter file (TOML; default TARMER)")
    if mechanism:
        p.add_argument("--mechanism", "-m", default="kneed", choices=MECHANISMS, help="leg mechanism (default kneed)")


def _cmd_info(args) -> int:
    from biped.dynamics.constraints import dof
    from biped.dynamics.model import load_model

    bm = load_model(args.mechanism, load_params(args.params))
    data = bm.create_data()
    q = np.zeros(bm.nv)
    q[bm.idx("base_z")] = 0.4
    for j in bm.joint_names:
        if j.startswith(("hip_", "knee_")):
            q[bm.idx(j)] = 0.2
    print(f"mechanism {bm.name}: {bm.mechanism.description}")
    print(f"  urdf      {bm.mechanism.urdf}")
    print(f"  joints    {', '.join(bm.joint_names)}  (nq = nv = {bm.nv})")
    print(f"  motors    {', '.join(bm.motors)}  |tau| <= {bm.torque_limit} N m, |rate| <= {bm.velocity_limit} rad/s")
    print(f"  mass      {bm.total_mass:.6f} kg, g = {bm.gravity} m/s^2, friction {bm.friction}")
    for s in bm.springs:
        print(f"  spring    {s.joint}: k = {s.stiffness} N/m, rest {s.rest} m, damping {s.damping} N s/m")
    print("  phases (one step, left leg in stance):")
    for ph in bm.mechanism.phases:
        n = dof(bm, data, q, ph.constraints)
        print(
            f"    {ph.name:<24} n = {n}, m = {len(ph.motors)}  contacts [{', '.join(ph.contacts)}]"
            f"  locked [{', '.join(ph.locked)}]  ends at {ph.end.kind}({ph.end.target})"
        )
    return 0


def _cmd_urdf(args) -> int:
    for path in write_all(load_params(args.params), Path(args.out)):
        print(path)
    return 0


DEMO_DEFAULT = "default"  # ``--demo`` without a file: the mechanism's robots/demo_steps/<name>.toml


def committed_gait(mechanism: str, params: str | None) -> str | None:
    """``gaits/<mechanism>.json`` (relative to the working directory, the repository root) when it
    exists and the robot is the default parameter set (a gait is optimal for its own robot only);
    else None: the keyframe PD demonstration step runs instead."""
    path = Path("gaits") / f"{mechanism}.json"
    return str(path) if params is None and path.is_file() else None


def _cmd_simulate(args) -> int:
    from biped.control.open_loop.keyframe_pd import KeyframePD, load_demo_step
    from biped.dynamics.energy import cost_of_transport
    from biped.dynamics.model import load_model
    from biped.dynamics.replay import SimOptions, simulate

    bm = load_model(args.mechanism, load_params(args.params))
    gait = args.gait if args.gait or args.demo is not None else committed_gait(args.mechanism, args.params)
    if gait:
        from biped.control.open_loop.gait import GaitReplay
        from biped.control.formats.gait import model_for_gait, read_gait

        g = read_gait(gait)
        robot = model_for_gait(bm, g)  # a co-optimized spring stiffness: the robot with the file's k
        if robot is not bm:
            print(f"  the file's springs: k = {robot.springs[0].stiffness:.10g} N/m "
                  f"(the {bm.name} model's: {bm.springs[0].stiffness:.10g} N/m)")
        bm = robot
        controller = GaitReplay(bm, g)
        source = f"the first sample of {gait}, replaying its torques open loop"
    else:
        demo = None if args.demo in (None, DEMO_DEFAULT) else args.demo
        controller = KeyframePD(bm, load_demo_step(bm, demo))
        source = "its documented initial state (demo step)"
    q0, v0 = controller.initial_state()
    opts = SimOptions(sample_dt=args.sample_dt)
    print(f"simulating {args.steps} step(s) of {bm.name} from {source} ...", flush=True)
    t_wall = time.perf_counter()
    res = simulate(bm, q0, v0, controller, steps=args.steps, options=opts, progress=lambda s: print("  " + s, flush=True))
    t_wall = time.perf_counter() - t_wall
    from biped.control.formats.sim_record import write_sim_record

    out = write_sim_record(res, args.out)
    st = res.stacked()
    ix = bm.idx("base_x")
    stride = float(st["q"][-1, ix] - st["q"][0, ix])
    duration = float(st["t"][-1] - st["t"][0])
    print(f"  simulated {duration:.3f} s in {t_wall:.2f} s wall; {res.steps_completed} step(s) completed")
    print(f"  hip advance {stride:.4f} m, mean speed {stride / duration if duration > 0 else 0.0:.3f} m/s")
    print(f"  motor work (Eq. 11) {res.total_work:.4f} J" + (
        f", COT (Eq. 12) {cost_of_transport(res.total_work, bm.total_mass, bm.gravity, stride):.4f}" if stride > 0 else ""))
    for f in res.flags:
        print(f"  FLAG {f.name} at t = {f.t:.4f} s in {f.phase}: {f.message}")
    print(f"  wrote {out}")
    return 1 if res.fell else 0


def _stiffness_bounds(text: str | None, bm) -> tuple[float, float] | None:
    """``--optimize-stiffness LO:HI`` (N/m) -> (lo, hi), or None; a clear error for a mechanism
    without springs or malformed bounds."""
    if text is None:
        return None
    if not bm.springs:
        raise ValueError(f"--optimize-stiffness: {bm.name} has no springs (the springy mechanisms are "
                         "springy_shin and semi_telescopic)")
    lo, sep, hi = text.partition(":")
    try:
        bounds = (float(lo), float(hi)) if sep else None
    except ValueError:
        bounds = None
    if bounds is None or not 0.0 < bounds[0] <= bounds[1] < float("inf"):
        raise ValueError(f"--optimize-stiffness: expected LO:HI in N/m with 0 < LO <= HI, got {text!r}")
    return bounds


def per_stage_option(text: str | None, option: str, parse) -> dict:
    """``NAME=VALUE,NAME=VALUE`` (a stage's setting, e.g. ``--stage-substeps feasible=3,min_cot=6``)
    -> {name: parse(value)}; a clear error for a malformed item."""
    out: dict = {}
    for item in (text or "").split(","):
        if not item.strip():
            continue
        name, sep, value = item.partition("=")
        try:
            if not sep or not name.strip():
                raise ValueError
            out[name.strip()] = parse(value.strip())
        except ValueError:
            raise ValueError(f"{option}: expected NAME=VALUE[,NAME=VALUE], got {item!r}") from None
    return out


def accept_point(text: str) -> tuple[float, float]:
    """``VIOLATION:DUAL`` -> (violation, dual) (see ``--accept``)."""
    viol, sep, dual = text.partition(":")
    if not sep:
        raise ValueError
    return float(viol), float(dual)


def _cmd_optimize(args) -> int:
    import dataclasses

    from biped.control.optimize.export import export_gait
    from biped.control.formats.gait_check import path_violations, resimulation_error
    from biped.control.formats.gait import write_gait
    from biped.control.optimize.solve import OptimizationFailed, optimize_gait
    from biped.control.formats.provenance import software_versions
    from biped.control.optimize.nlp import TranscriptionOptions
    from biped.dynamics.model import load_model

    from biped.control.optimize.solve import select_stages

    bm = load_model(args.mechanism, load_params(args.params))
    tracking = _tracking_gains(args.tracking_gain)
    opts = TranscriptionOptions(speed=args.speed, segments=args.segments, friction_margin=args.friction_margin,
                                swing_clearance=args.clearance, impulse_floor=args.impulse_floor,
                                straight_clearance=args.straight_clearance,
                                spring_margin=args.spring_margin, strike_pull_tol=args.strike_pull_tol,
                                knee_margin=args.knee_margin, touchdown_steepness=args.touchdown_steepness,
                                touchdown_approach=args.touchdown_approach, approach_impulse=args.approach_impulse,
                                push_ready=args.push_ready,
                                stiffness_bounds=_stiffness_bounds(args.optimize_stiffness, bm))
    # stiff models (the springy shins) need a finer shooting integrator (--substeps, --stage-substeps)
    stages = select_stages(args.stages.split(",") if args.stages else None, substeps=args.substeps,
                           stage_substeps=per_stage_option(args.stage_substeps, "--stage-substeps", int),
                           accept=per_stage_option(args.accept, "--accept", accept_point))
    names = [st.name for st in stages]
    make_nlp = None
    if args.mass_scales:
        from biped.control.optimize.multi_plant import multi_plant_factory, parse_mass_scales

        scales = parse_mass_scales(args.mass_scales)
        make_nlp = multi_plant_factory(bm, scales, shared=args.mass_shared)
        print(f"{bm.name}: one gait for the link-mass scales {', '.join(f'x{s:g}' for s in scales)} "
              "(shared phase times and actuated joints; the x1 member is the gait written)")
    z0 = None
    if args.hold_nominal and not (args.mass_scales and args.warm_start):
        print("biped: error: --hold-nominal needs --mass-scales and --warm-start (the gait it holds)", file=sys.stderr)
        return 2
    if args.warm_start:
        from biped.control.formats.gait import file_stiffness, read_gait
        from biped.control.optimize.initial_guess import guess_from_gait
        from biped.control.optimize.nlp import GaitNLP

        start = read_gait(args.warm_start)
        first = GaitNLP(bm, dataclasses.replace(opts, cot_weight=stages[0].cot_weight,
                                                torque_weight=stages[0].torque_weight, substeps=stages[0].substeps))
        z0 = first.with_slacks(guess_from_gait(first, start, time_scale=start.velocity / args.speed))
        if make_nlp is not None:  # every member starts from the file
            if args.hold_nominal:  # the file's durations and torques are the nominal's in every stage
                make_nlp = multi_plant_factory(bm, scales, shared=args.mass_shared,
                                               hold=[(T, U) for T, _, U in first.unpack(z0)])
                print("  the x1 member is held at the file's phase durations and torques: only the other "
                      "members are solved")
            z0 = make_nlp(first.opts).with_slacks(z0, first)
        print(f"{bm.name}: warm start from {args.warm_start} ({start.velocity:.3f} m/s, COT {start.cot:.4f})")
        k_file = file_stiffness(start) if start.mechanism == bm.name else None
        if first.k_idx is not None:
            print(f"  the stiffness starts at {first.stiffness(z0):.1f} N/m, free in "
                  f"{opts.stiffness_bounds[0]:g}:{opts.stiffness_bounds[1]:g} N/m")
        elif k_file is not None and k_file != first.model_stiffness:
            print(f"  note: the file's springs are {k_file:g} N/m, the model's {first.model_stiffness:g} N/m: "
                  "its states are only a guess, the gait is optimized for the model's")
    t0 = time.perf_counter()
    try:
        nlp, z, results = optimize_gait(bm, opts, stages=stages, z0=z0,
                                        checkpoint_dir=args.checkpoint_dir, progress=print, make_nlp=make_nlp)
    except OptimizationFailed as exc:
        print(f"biped: optimization failed: {exc}", file=sys.stderr)
        print(f"  the last iterate is in {args.checkpoint_dir}; run the same command again to resume", file=sys.stderr)
        return 3
    except NotImplementedError as exc:
        print(f"biped: error: {exc}", file=sys.stderr)
        return 2
    from biped.control.optimize.solve import refine_until

    urdf = f"robots/urdf/{bm.name}.urdf"
    try:
        nlp, z, _, more = refine_until(bm, nlp, z, lambda n, zz: export_gait(*_exported(n, zz), urdf)[0].error,
                                       tol=args.error_tol, checkpoint_dir=args.checkpoint_dir, progress=print,
                                       make_nlp=make_nlp)
    except OptimizationFailed as exc:
        print(f"biped: refinement failed: {exc}", file=sys.stderr)
        return 3
    results += more
    names += [r for r in (f"refine{2 ** k * stages[-1].substeps}" for k in range(1, len(more) + 1))]
    wall = time.perf_counter() - t0
    urdf = f"robots/urdf/{bm.name}.urdf"
    members = {}
    if make_nlp is not None:  # the other members: their COTs on the nodes, reported
        cots = nlp.member_cots(z)
        members = {"mass_scales": list(nlp.scales), "member_cots": {f"{s:g}": c for s, c in cots.items()}}
        print(f"{bm.name}: COT on the nodes per mass scale: " + ", ".join(f"x{s:g} {c:.4f}" for s, c in cots.items()))
        from biped.control.optimize.export import export_members

        members["members"], member_defect = export_members(nlp, z, urdf)
        members["member_integration_defect"] = member_defect
    gait, defect = export_gait(*_exported(nlp, z), urdf, extra={**members,
        "solver": "ipopt (cyipopt), staged", "software": software_versions(), "stages": names,
        "iterations": sum(r.iterations for r in results),
        "wall_time": wall, "segments": nlp.opts.segments, "substeps": nlp.opts.substeps,
        "stage_settings": [{"name": st.name, "substeps": st.substeps, "accept": list(st.accept) if st.accept else None}
                           for st in stages],
        "options": {k: v for k, v in dataclasses.asdict(nlp.opts).items() if k not in ("cot_weight", "torque_weight")},
    })
    if tracking:
        gait.extra["tracking_gains"] = tracking
    resim = resimulation_error(bm, gait)
    viol = path_violations(bm, gait)
    gait.extra["resimulation_error"] = {"position": resim.position, "velocity": resim.velocity}
    gait.extra["path_violations"] = viol
    out = write_gait(gait, args.out)
    durations = ", ".join(f"{p.name} {p.t[-1] - p.t[0]:.4f} s" for p in gait.phases)
    print(f"{bm.name}: COT {gait.cot:.4f} (exact, from the samples), error {gait.error:.2e}, "
          f"speed {gait.velocity:.4f} m/s, stride {gait.stride:.4f} m, period {gait.period:.4f} s ({durations})")
    if nlp.k_idx is not None:
        print(f"  optimal spring stiffness {nlp.stiffness(z):.2f} N/m (bounds {opts.stiffness_bounds[0]:g}:"
              f"{opts.stiffness_bounds[1]:g} N/m; the model's {nlp.model_stiffness:g} N/m), in springs[*].stiffness")
    print(f"  wall time {wall:.1f} s; shooting defect vs accurate integration {defect:.1e}; "
          f"20 ms re-simulation error {resim.position:.1e} m/rad, {resim.velocity:.1e} m/s, rad/s")
    print("  path constraints on the samples: " + ", ".join(f"{k} {v:.1e}" for k, v in viol.items()))
    print(f"  wrote {out}")
    return 0


def _exported(nlp, z):
    """(the GaitNLP, its z) a gait file is written from: a MultiPlantNLP's nominal member."""
    if hasattr(nlp, "member_z"):
        return nlp.nominal, nlp.member_z(z)
    return nlp, z


def _tracking_gains(items: list[str]) -> dict:
    """``--tracking-gain NAME=VALUE`` items as the gait file's ``tracking_gains`` (checked now,
    before the solve: a bad name or value is an error naming it)."""
    from biped.control.track.wbc import parse_gains

    chosen = parse_gains(items)
    return {name: getattr(chosen, name) for name in (item.partition("=")[0] for item in items)}


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="biped", description=__doc__.split("\n\n")[0])
    sub = ap.add_subparsers(dest="command", required=True)

    p = sub.add_parser("info", help="show a mechanism's model and phase schedule")
    _add_common(p)
    p.set_defaults(func=_cmd_info)

    p = sub.add_parser("urdf", help="regenerate the URDF files from a parameter file")
    _add_common(p, mechanism=False)
    p.add_argument("--out", default=str(URDF_DIR), help="output folder (default: robots/urdf)")
    p.set_defaults(func=_cmd_urdf)

    p = sub.add_parser("simulate", help="simulate steps of a mechanism: its optimal gait, or the PD demo step")
    _add_common(p)
    p.add_argument("--steps", type=int, default=1, help="number of steps (default 1)")
    p.add_argument("--out", default=None, help="trajectory JSON (default runs/<mechanism>_step.json)")
    src = p.add_mutually_exclusive_group()
    src.add_argument("--gait", default=None, metavar="FILE",
                     help="replay this gait file open loop (its first sample, its torques); default "
                          "gaits/<mechanism>.json when it exists and --params is not given")
    src.add_argument("--demo", nargs="?", const=DEMO_DEFAULT, default=None, metavar="FILE",
                     help="run the keyframe PD demonstration step instead (initial state + PD keyframes; "
                          "default file robots/demo_steps/<mechanism>.toml)")
    p.add_argument("--sample-dt", type=float, default=1e-3, help="recorded sample spacing, s (default 1e-3)")
    p.set_defaults(func=_cmd_simulate)

    from biped.control.optimize.nlp import TranscriptionOptions

    p = sub.add_parser("optimize", help="optimize a periodic minimum-COT gait and write its gait file")
    _add_common(p)
    p.add_argument("--speed", type=float, default=0.6, help="average speed, m/s (default 0.6)")
    p.add_argument("--segments", type=int, default=10, help="shooting segments per phase (default 10)")
    p.add_argument("--out", default=None, help="gait file (default gaits/<mechanism>.json)")
    p.add_argument("--checkpoint-dir", default=".checkpoints", help="where stage iterates are saved for a resume")
    p.add_argument("--friction-margin", type=float, default=TranscriptionOptions.friction_margin,
                   help="the NLP holds forces and impulses inside mu (1 - margin) (default %(default)s)")
    p.add_argument("--substeps", type=int, default=None,
                   help="RK4 substeps per segment, at least this many in every stage (default: 3, then 8 to refine)")
    p.add_argument("--impulse-floor", type=float, default=None,
                   help="N s, a floor on the normal impulse of a toe held through a touch-down (default 0.01 N s "
                        "for rigid shins, 0 N s for springy ones: their spring isolates the held toe from the "
                        "touch-down)")
    p.add_argument("--error-tol", type=float, default=1e-7,
                   help="refine the integrator (more RK4 substeps) until the exported gait's periodicity error, "
                        "recomputed by accurate re-integration, is below this (default %(default)s)")
    p.add_argument("--clearance", type=float, default=TranscriptionOptions.swing_clearance,
                   help="m, swing-toe clearance bump over a kneed swing (default %(default)s)")
    p.add_argument("--straight-clearance", type=float, default=TranscriptionOptions.straight_clearance,
                   help="m, the same bump over a straight swing (swing knee locked; default %(default)s: off)")
    p.add_argument("--spring-margin", type=float, default=TranscriptionOptions.spring_margin,
                   help="m, a grounded leg's spring stays this far from its stop inside a phase "
                        "(default %(default)s: off)")
    p.add_argument("--touchdown-steepness", type=float, default=TranscriptionOptions.touchdown_steepness,
                   help="the swing toe touches down with -v_z >= this x |v_x| (default %(default)s: off); "
                        "a steep approach survives a raised ground")
    p.add_argument("--touchdown-approach", type=float, default=TranscriptionOptions.touchdown_approach,
                   metavar="FRACTION",
                   help="the touch-down steepness holds at every node of this last fraction of the touch-down "
                        "phase too (default %(default)s: at the touch-down only); a toe that meets a raised "
                        "ground early is then already coming down steeply")
    p.add_argument("--approach-impulse", action="store_true",
                   help="with --touchdown-approach: at each of its nodes the touch-down impulse the state would "
                        "get, were the ground there, lies in the friction cone (an early touch-down on a raised "
                        "ground stays in the cone; default: off)")
    p.add_argument("--push-ready", type=float, default=None, metavar="MARGIN",
                   help="at every single-support node a horizontal hip impulse of any size is admissible: a "
                        "forward one holds the stance toe inside mu (1 - MARGIN), a backward one lifts it "
                        "(default: off; rigid stance legs only)")
    p.add_argument("--tracking-gain", action="append", default=[], metavar="NAME=VALUE",
                   help="a controller gain the gait is to be tracked with (a WBCGains field, as biped track "
                        "--gain), written to the file's tracking_gains; repeatable")
    p.add_argument("--knee-margin", type=float, default=TranscriptionOptions.knee_margin,
                   help="rad, a free knee of a grounded leg stays this far above straight (default %(default)s)")
    p.add_argument("--strike-pull-tol", type=float, default=TranscriptionOptions.strike_pull_tol,
                   help="N s, a toe held through a knee or spring stop strike may be pulled down to -this "
                        "(default %(default)s)")
    p.add_argument("--warm-start", default=None, metavar="GAIT",
                   help="start from this gait file: this mechanism, or its rigid-shin relative for a springy one "
                        "(kneed for springy_shin, semi_compass for semi_telescopic); its clock is rescaled to --speed")
    p.add_argument("--stages", default=None,
                   help="comma-separated subset of the solve stages, in order (default: all: "
                        "feasible,min_cot,refine)")
    p.add_argument("--stage-substeps", default=None, metavar="NAME=N,...",
                   help="RK4 substeps of single stages, exactly (after --substeps), e.g. feasible=3,min_cot=6")
    p.add_argument("--accept", default=None, metavar="NAME=VIOL:DUAL,...",
                   help="stop these stages at the first iterate whose constraint violation and dual infeasibility "
                        "(IPOPT's per-iteration figures) are within VIOL and DUAL, instead of at convergence: "
                        "for a stage that only starts the next one, e.g. feasible=1e-8:1e-5")
    p.add_argument("--mass-scales", default=None, metavar="S,S,...",
                   help="one gait for plants of these link-mass scales too (e.g. 0.9,1.1; the nominal x1 is "
                        "added and written): shared phase times and actuated joints, every plant's own dynamics "
                        "and constraints (biped.control.optimize.multi_plant)")
    p.add_argument("--mass-shared", default="motors", choices=("motors", "all", "swing"),
                   help="with --mass-scales: what the plants share besides the phase times: every actuated "
                        "joint in single support (default), in double support too (all), or the swing leg's only")
    p.add_argument("--hold-nominal", action="store_true",
                   help="with --mass-scales and --warm-start: hold the x1 gait at the file's phase durations and "
                        "torques, solve only the other plants' members (the members of a gait already chosen)")
    p.add_argument("--optimize-stiffness", default=None, metavar="LO:HI",
                   help="springy mechanisms: optimize the spring stiffness too (one k for both legs, N/m, within "
                        "LO:HI, e.g. 500:8000); the gait file records it in springs[*].stiffness")
    p.set_defaults(func=_cmd_optimize)

    from biped.cli.show import register

    register(sub)
    from biped.cli.baseline import register as register_baseline
    register_baseline(sub)
    from biped.cli.track import register as register_track
    register_track(sub)
    from biped.cli.study import register as register_study
    register_study(sub)
    from biped.cli.stability import register as register_stability; register_stability(sub)  # noqa: E702
    return ap


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if getattr(args, "out", "x") is None:
        args.out = (f"gaits/{args.mechanism}.json" if args.command == "optimize"
                    else f"runs/{args.mechanism}_step.json")
    try:
        return args.func(args)
    except (ParamsError, ScheduleError, ValueError, KeyError) as exc:
        print(f"biped: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
