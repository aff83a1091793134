"""``biped study``: a design study, one gait optimization per (stiffness, speed) grid point, on Dask.

    biped study --mechanism springy_shin --stiffness 500:8000:12 --speed 0.3:1.2:10 --out DIR
                [--scheduler tcp://host:port | --workers N] [--gait FILE|cold] [--segments S]
                [--stages a,b] [--substeps N] [--stage-substeps NAME=N,...] [--accept NAME=VIOL:DUAL,...]
                [--nlp-option NAME=VALUE ...] [--retry-failed] [--no-plots]

Ranges are ``start:stop:count`` (ends included) or one value; stiffness in N/m (springy
mechanisms only), speed in m/s. Writes ``DIR/study.csv``, ``DIR/study.json``, ``DIR/gaits/<point>.json``
(every converged gait), ``DIR/points/<point>.json`` (each finished point, the resume record) and
the plots ``DIR/study_*.png``; prints one line per finished point. Exit 0 when every point
converged, 1 when some failed (they are in the table), 2 on bad input.
"""

from __future__ import annotations

import sys

from biped.cli._common import FROM_START, add_gait, add_json, add_mechanism, add_params, add_progress, emit


def run(args) -> int:
    from biped.cli._common import reporter, resolve_mechanism, writable
    from biped.cli.optimize import accept_point, per_stage_option
    from biped.experiments.study_setup import design_study

    resolve_mechanism(args, args.gait, strict=False)  # the library checks the seed maps onto this mechanism
    out = writable(args.out, "--out", folder=True)
    try:
        res = design_study(args.mechanism, out, params=args.params, stiffness=args.stiffness, speed=args.speed,
                           segments=args.segments, stages=args.stages.split(",") if args.stages else None,
                           substeps=args.substeps,
                           stage_substeps=per_stage_option(args.stage_substeps, "--stage-substeps", int),
                           accept=per_stage_option(args.accept, "--accept", accept_point),
                           seed_gait=args.gait, nlp_option=args.nlp_option, scheduler=args.scheduler,
                           workers=args.workers, retry_failed=args.retry_failed,
                           progress=reporter(args, f"study {args.mechanism}", unit="points"))
    except KeyboardInterrupt:
        print(f"biped study: interrupted; the finished points are in {out / 'study.csv'}, the running "
              "ones keep their checkpoints: run the same command again to resume", file=sys.stderr)
        return 130
    print(f"{args.mechanism}: {res.converged} of {len(res.rows)} points converged; wrote {out / 'study.csv'}")
    best = res.best
    if best is not None:
        k = "" if best["stiffness"] is None else f"k = {best['stiffness']:g} N/m, "
        print(f"  lowest COT {best['cot']:.4f} at {k}speed {best['speed']:g} m/s ({best['point']})")
    plots = []
    if not args.no_plots:
        from biped.viz.study_figures import write_study_figures

        for path in write_study_figures(out / "study.json", out):
            plots.append(str(path))
            print(f"  wrote {path}")
    emit(args, {"mechanism": args.mechanism, "out": str(out), "points": len(res.rows), "converged": res.converged,
                "best": best, "table": str(out / "study.csv"), "plots": plots})
    return 0 if res.converged == len(res.rows) else 1


def register(subparsers) -> None:
    """Add ``study`` to an ``argparse`` subparsers object (``ap.add_subparsers()``)."""
    p = subparsers.add_parser("study", help="COT over a stiffness x speed grid, one solve per point (Dask)")
    add_params(p)
    add_mechanism(p, default=None, help=FROM_START)
    p.add_argument("--stiffness", default=None, metavar="RANGE",
                   help="spring stiffness, N/m: start:stop:count or one value (springy mechanisms only; "
                        "default the parameter file's)")
    p.add_argument("--speed", default="0.6", metavar="RANGE", help="average speed, m/s: start:stop:count or one value")
    p.add_argument("--out", required=True, metavar="DIR", help="study folder (a rerun resumes it)")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="an existing Dask cluster (tcp://host:port); default: a local cluster")
    p.add_argument("--workers", type=int, default=None, help="local cluster worker processes (default: all cores)")
    add_gait(p, old=("--seed-gait",), metavar="FILE|cold",
             help="gait the first wave starts from (default the committed gaits/<mechanism>.json, else cold)")
    p.add_argument("--segments", type=int, default=10, help="shooting segments per phase (default 10)")
    p.add_argument("--stages", default=None, help="comma-separated solve stages (default feasible,min_cot,refine)")
    p.add_argument("--substeps", type=int, default=None,
                   help="RK4 substeps per segment for every stage, at least (as `biped optimize --substeps`)")
    p.add_argument("--stage-substeps", default=None, metavar="NAME=N,...",
                   help="single stages' RK4 substeps, exactly (as `biped optimize --stage-substeps`)")
    p.add_argument("--accept", default=None, metavar="NAME=VIOL:DUAL,...",
                   help="stop a stage at its first iterate within these (as `biped optimize --accept`)")
    p.add_argument("--nlp-option", action="append", metavar="NAME=VALUE",
                   help="another TranscriptionOptions field for every point, e.g. friction_margin=0.05")
    p.add_argument("--retry-failed", action="store_true", help="recompute the points that failed before")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    add_json(p)
    add_progress(p)
    p.set_defaults(func=run)
