"""``biped optimize --mechanism NAME``: the staged gait NLP (IPOPT), exported as a gait file with
its re-simulation and path checks (:func:`biped.control.optimize.pipeline.optimize_to_gait`);
resumes from its checkpoints when run again. ``--optimize-stiffness LO:HI`` (springy mechanisms)
co-optimizes the spring stiffness (N/m); the gait goes to ``--out`` (default
``runs/<mechanism>_gait.json``), an existing file only with ``--force``; ``--stage-substeps NAME=N,...`` and ``--accept
NAME=VIOL:DUAL,...`` set single stages' RK4 substeps and acceptance points (see
:func:`biped.control.optimize.solve.select_stages`). Exit 3 when the solver fails.
"""

from __future__ import annotations

from biped.cli._common import FROM_START, add_gait, add_json, add_mechanism, add_params, add_progress, emit


def register(subparsers) -> None:
    from biped.control.optimize.nlp import TranscriptionOptions as T

    p = subparsers.add_parser("optimize", help="optimize a periodic minimum-COT gait and write its gait file")
    add_params(p)
    add_mechanism(p, default=None, help=FROM_START)
    a = p.add_argument
    a("--speed", type=float, default=0.6, help="average speed, m/s (default 0.6)")
    a("--segments", type=int, default=10, help="shooting segments per phase (default 10)")
    a("--out", default=None, metavar="FILE",
      help="gait file (default runs/<mechanism>_gait.json, in the working directory; never the committed "
           "gaits/<mechanism>.json unless given)")
    a("--force", action="store_true", help="overwrite --out if it exists (default: an existing file is an error)")
    a("--checkpoint-dir", default=".checkpoints", help="where stage iterates are saved for a resume")
    a("--friction-margin", type=float, default=T.friction_margin,
      help="the NLP holds forces and impulses inside mu (1 - margin) (default %(default)s)")
    a("--substeps", type=int, default=None,
      help="RK4 substeps per segment, at least this many in every stage (default: 3, then 8 to refine)")
    a("--impulse-floor", type=float, default=None,
      help="N s, a floor on the normal impulse of a toe held through a touch-down (default 0.01 N s "
           "for rigid shins, 0 N s for springy ones: their spring isolates the held toe from the touch-down)")
    a("--error-tol", type=float, default=1e-7,
      help="refine the integrator (more RK4 substeps) until the exported gait's periodicity error, "
           "recomputed by accurate re-integration, is below this (default %(default)s)")
    a("--clearance", type=float, default=T.swing_clearance,
      help="m, swing-toe clearance bump over a kneed swing (default %(default)s)")
    a("--straight-clearance", type=float, default=T.straight_clearance,
      help="m, the same bump over a straight swing (swing knee locked; default %(default)s: off)")
    a("--spring-margin", type=float, default=T.spring_margin,
      help="m, a grounded leg's spring stays this far from its stop inside a phase (default %(default)s: off)")
    a("--touchdown-steepness", type=float, default=T.touchdown_steepness,
      help="the swing toe touches down with -v_z >= this x |v_x| (default %(default)s: off); "
           "a steep approach survives a raised ground")
    a("--touchdown-approach", type=float, default=T.touchdown_approach, metavar="FRACTION",
      help="the touch-down steepness holds at every node of this last fraction of the touch-down "
           "phase too (default %(default)s: at the touch-down only); a toe that meets a raised "
           "ground early is then already coming down steeply")
    a("--approach-impulse", action="store_true",
      help="with --touchdown-approach: at each of its nodes the touch-down impulse the state would "
           "get, were the ground there, lies in the friction cone (an early touch-down on a raised "
           "ground stays in the cone; default: off)")
    a("--lock-limits", action="store_true",
      help="every locked joint's force within its declared lock at every node (a stop only pushes, a "
           "latch holds a pull up to its capacity; default: off, checked on the samples after the solve)")
    a("--push-ready", type=float, default=None, metavar="MARGIN",
      help="at every single-support node a horizontal hip impulse of any size is admissible: a "
           "forward one holds the stance toe inside mu (1 - MARGIN), a backward one lifts it "
           "(default: off; rigid stance legs only)")
    a("--tracking-gain", action="append", default=[], metavar="NAME=VALUE",
      help="a controller gain the gait is to be tracked with (a WBCGains field, as biped track "
           "--gain), written to the file's tracking_gains; repeatable")
    a("--knee-margin", type=float, default=T.knee_margin,
      help="rad, a free knee of a grounded leg stays this far above straight (default %(default)s)")
    a("--strike-pull-tol", type=float, default=T.strike_pull_tol,
      help="N s, a toe held through a knee or spring stop strike may be pulled down to -this (default %(default)s)")
    add_gait(p, old=("--warm-start",),
             help="start from this gait file (a warm start): this mechanism, or its rigid-shin relative for a "
                  "springy one (kneed for springy_shin, semi_compass for semi_telescopic); its clock is "
                  "rescaled to --speed")
    a("--stages", default=None,
      help="comma-separated subset of the solve stages, in order (default: all: feasible,min_cot,refine)")
    a("--stage-substeps", default=None, metavar="NAME=N,...",
      help="RK4 substeps of single stages, exactly (after --substeps), e.g. feasible=3,min_cot=6")
    a("--accept", default=None, metavar="NAME=VIOL:DUAL,...",
      help="stop these stages at the first iterate whose constraint violation and dual infeasibility "
           "(IPOPT's per-iteration figures) are within VIOL and DUAL, instead of at convergence: "
           "for a stage that only starts the next one, e.g. feasible=1e-8:1e-5")
    a("--mass-scales", default=None, metavar="S,S,...",
      help="one gait for plants of these link-mass scales too (e.g. 0.9,1.1; the nominal x1 is "
           "added and written): shared phase times and actuated joints, every plant's own dynamics "
           "and constraints (biped.control.optimize.multi_plant)")
    a("--mass-shared", default="motors", choices=("motors", "all", "swing"),
      help="with --mass-scales: what the plants share besides the phase times: every actuated "
           "joint in single support (default), in double support too (all), or the swing leg's only")
    a("--hold-nominal", action="store_true",
      help="with --mass-scales and --gait: hold the x1 gait at the file's phase durations and "
           "torques, solve only the other plants' members (the members of a gait already chosen)")
    a("--optimize-stiffness", default=None, metavar="LO:HI",
      help="springy mechanisms: optimize the spring stiffness too (one k for both legs, N/m, within "
           "LO:HI, e.g. 500:8000); the gait file records it in springs[*].stiffness")
    add_json(p)
    add_progress(p)
    p.set_defaults(func=run)


def stiffness_bounds(text: str | None, bm) -> tuple[float, float] | None:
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


def tracking_gains(items: list[str]) -> dict:
    """``--tracking-gain NAME=VALUE`` items as the gait file's ``tracking_gains`` (checked now,
    before the solve: a bad name or value is an error naming it). The friction margins are
    fractions of mu, as ``WBCGains`` takes them: the file is marked ``"cone_margins": "relative"``."""
    from biped.control.track.wbc import parse_gains

    chosen = parse_gains(items)
    return {name: getattr(chosen, name) for name in (item.partition("=")[0] for item in items)}


def run(args) -> int:
    from biped.api import load_robot
    from biped.cli._common import reporter, resolve_mechanism, set_interrupt_note, writable
    from biped.control.formats.gait import write_gait
    from biped.control.optimize.nlp import TranscriptionOptions
    from biped.control.optimize.pipeline import OptimizationFailed, RefinementFailed, optimize_to_gait
    from biped.control.optimize.solve import select_stages

    resolve_mechanism(args, args.gait, strict=False)  # a springy mechanism may start from its relative's gait
    if args.hold_nominal and not (args.mass_scales and args.gait):
        raise ValueError("--hold-nominal needs --mass-scales and --gait (the gait it holds)")
    out = args.out or f"runs/{args.mechanism}_gait.json"
    writable(out, "--out", overwrite=args.force)  # before the solve: a bad or taken --out costs nothing
    writable(args.checkpoint_dir, "--checkpoint-dir", folder=True)
    from biped.robots import validate

    validate.positive("--error-tol", args.error_tol)
    bm = load_robot(args.mechanism, args.params)
    tracking = tracking_gains(args.tracking_gain)
    opts = TranscriptionOptions(speed=args.speed, segments=args.segments, friction_margin=args.friction_margin,
                                swing_clearance=args.clearance, impulse_floor=args.impulse_floor,
                                straight_clearance=args.straight_clearance,
                                spring_margin=args.spring_margin, strike_pull_tol=args.strike_pull_tol,
                                knee_margin=args.knee_margin, touchdown_steepness=args.touchdown_steepness,
                                touchdown_approach=args.touchdown_approach, approach_impulse=args.approach_impulse,
                                push_ready=args.push_ready, lock_limits=args.lock_limits,
                                stiffness_bounds=stiffness_bounds(args.optimize_stiffness, bm))
    # stiff models (the springy shins) need a finer shooting integrator (--substeps, --stage-substeps)
    stages = select_stages(args.stages.split(",") if args.stages else None, substeps=args.substeps,
                           stage_substeps=per_stage_option(args.stage_substeps, "--stage-substeps", int),
                           accept=per_stage_option(args.accept, "--accept", accept_point))
    scales = None
    if args.mass_scales:
        from biped.control.optimize.multi_plant import parse_mass_scales

        scales = parse_mass_scales(args.mass_scales)
    set_interrupt_note(f"nothing written to {out}; each stage's iterate is saved every 10 iterations in "
                       f"{args.checkpoint_dir}: run the same command again to resume")
    try:
        gait = optimize_to_gait(bm, opts, stages, warm_start=args.gait, mass_scales=scales,
                                mass_shared=args.mass_shared, hold_nominal=args.hold_nominal, tracking_gains=tracking,
                                error_tol=args.error_tol, checkpoint_dir=args.checkpoint_dir,
                                progress=reporter(args, f"optimize {bm.name}", unit="iteration"))
    except OptimizationFailed as exc:
        if not isinstance(exc, RefinementFailed):
            exc.add_note(f"the last iterate is in {args.checkpoint_dir}; run the same command again to resume")
        raise
    set_interrupt_note(f"the solve is finished (its checkpoints are in {args.checkpoint_dir}): run the same "
                       "command again to write the gait")
    from biped.control.formats.jsonio import OutputError

    try:
        written = write_gait(gait, out)
    except OutputError as exc:  # e.g. the disk filled during the solve: the solve itself is kept
        exc.add_note(f"the solve is finished and kept in {args.checkpoint_dir}: run the same command again "
                     "(or with another --out) to write the gait without solving again")
        raise
    print(f"  wrote {written}", flush=True)
    emit(args, {"mechanism": gait.mechanism, "out": str(written), "gait": args.gait, "cot": gait.cot,
                "velocity": gait.velocity, "stride": gait.stride, "period": gait.period, "error": gait.error,
                "energy": gait.energy, "iterations": gait.extra.get("iterations"),
                "wall_time": gait.extra.get("wall_time"), "resimulation_error": gait.extra.get("resimulation_error")})
    return 0
