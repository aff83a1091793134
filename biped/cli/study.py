"""``biped study``: a design study, one gait optimization per (stiffness, speed) grid point, on Dask.

    biped study --mechanism springy_shin --stiffness 500:8000:12 --speed 0.3:1.2:10 --out DIR
                [--scheduler tcp://host:port | --workers N] [--seed-gait GAIT|cold] [--segments S]
                [--stages a,b] [--substeps N] [--stage-substeps NAME=N,...] [--accept NAME=VIOL:DUAL,...]
                [--nlp-option NAME=VALUE ...] [--retry-failed] [--no-plots]

Ranges are ``start:stop:count`` (ends included) or one value; stiffness in N/m (springy
mechanisms only), speed in m/s. Writes ``DIR/study.csv``, ``DIR/study.json``, ``DIR/gaits/<point>.json``
(every converged gait), ``DIR/points/<point>.json`` (each finished point, the resume record) and
the plots ``DIR/study_*.png``; prints one line per finished point. Exit 0 when every point
converged, 1 when some failed (they are in the table), 2 on bad input.
"""

from __future__ import annotations

import dataclasses
import json
import sys
from pathlib import Path

from biped.cli._common import add_mechanism, add_params


# set by the study and its stages (a study's stiffness is its grid axis: a seed that co-optimized
# its stiffness, ``stiffness_bounds``, does not make every point co-optimize it)
_PER_POINT = ("speed", "segments", "substeps", "cot_weight", "torque_weight", "stiffness_bounds")


def seed_options(seed: dict | None) -> dict:
    """The transcription options a seed gait file records (``options``), less the per-point ones:
    by default a study solves the seed's own NLP, so its first wave continues the seed."""
    from biped.control.optimize.nlp import TranscriptionOptions

    known = {f.name for f in dataclasses.fields(TranscriptionOptions)}
    rec = (seed or {}).get("options") or {}
    return {k: v for k, v in rec.items() if k in known and k not in _PER_POINT}


def _nlp_options(items: list[str], base: dict | None = None) -> dict:
    """``NAME=VALUE`` pairs -> TranscriptionOptions fields (numbers), checked against its fields,
    over ``base``."""
    from biped.control.optimize.nlp import TranscriptionOptions

    known = {f.name: f for f in dataclasses.fields(TranscriptionOptions)}
    out = dict(base or {})
    for item in items:
        name, sep, value = item.partition("=")
        if not sep or name not in known or name in _PER_POINT:
            allowed = sorted(set(known) - set(_PER_POINT))
            raise ValueError(f"--nlp-option: expected NAME=VALUE with NAME one of {', '.join(allowed)}, got {item!r}")
        default = getattr(TranscriptionOptions, name)
        try:
            out[name] = (value.lower() in ("1", "true", "yes")) if isinstance(default, bool) else type(default)(value)
        except ValueError:
            raise ValueError(f"--nlp-option {name}: expected a {type(default).__name__}, got {value!r}") from None
    return out


def _check_seed(bm, gait, path) -> None:
    """The seed gait must map onto this mechanism's NLP (checked once here, on a 1-segment NLP,
    rather than failing every first-wave point)."""
    from biped.control.optimize.initial_guess import guess_from_gait
    from biped.control.optimize.nlp import GaitNLP, TranscriptionOptions

    try:
        guess_from_gait(GaitNLP(bm, TranscriptionOptions(segments=1, substeps=1, cot_weight=0.0)), gait)
    except ValueError as exc:
        raise ValueError(f"--seed-gait {path}: not a start for {bm.name}: {exc}") from None


def run(args) -> int:
    from biped.control.formats.gait import read_gait
    from biped.cli.optimize import accept_point, per_stage_option
    from biped.control.optimize.solve import DEFAULT_STAGES, select_stages
    from biped.data import gait_label, gaits_dir
    from biped.experiments.study import StudySpec, make_grid, run_on_dask
    from biped.dynamics.model import load_model
    from biped.robots.params import load_params
    from biped.viz.study_figures import write_study_figures

    params = load_params(args.params)
    bm = load_model(args.mechanism, params)
    grid = make_grid(args.mechanism, bool(bm.springs), args.stiffness, args.speed, params.springy_shin.stiffness)
    if args.segments < 1:
        raise ValueError(f"--segments: must be at least 1, got {args.segments}")
    stages = args.stages.split(",") if args.stages else [st.name for st in DEFAULT_STAGES]
    stage_substeps = per_stage_option(args.stage_substeps, "--stage-substeps", int)
    accept = per_stage_option(args.accept, "--accept", accept_point)
    select_stages(stages, substeps=args.substeps, stage_substeps=stage_substeps, accept=accept)  # checks them
    seed_path = args.seed_gait if args.seed_gait is not None else gaits_dir() / f"{args.mechanism}.json"
    seed, source = None, "cold"
    if seed_path != "cold" and (args.seed_gait is not None or Path(seed_path).is_file()):
        _check_seed(bm, read_gait(seed_path), seed_path)
        seed, source = json.loads(Path(seed_path).read_text()), gait_label(seed_path)
    inherited = seed_options(seed)
    nlp = _nlp_options(args.nlp_option or [], inherited)
    if inherited:
        from biped.control.optimize.nlp import TranscriptionOptions

        own = {k: v for k, v in inherited.items() if v != getattr(TranscriptionOptions, k)}
        print("transcription options of the seed gait: " + (", ".join(f"{k}={v}" for k, v in own.items())
              or "the defaults") + " (--nlp-option NAME=VALUE overrides)")
    options = {"segments": args.segments, "stages": stages, "transcription": nlp}
    if args.substeps is not None:
        options["substeps"] = args.substeps
    if stage_substeps:
        options["stage_substeps"] = stage_substeps
    if accept:
        options["accept"] = {k: list(v) for k, v in accept.items()}
    spec = StudySpec(args.mechanism, params, grid, seed_gait=seed, seed_source=source, options=options)
    try:
        rows = run_on_dask(spec, args.out, scheduler=args.scheduler, workers=args.workers,
                           retry_failed=args.retry_failed)
    except KeyboardInterrupt:
        print(f"biped study: interrupted; the finished points are in {Path(args.out) / 'study.csv'}, the running "
              "ones keep their checkpoints: run the same command again to resume", file=sys.stderr)
        return 130
    ok = sum(r["status"] == "converged" for r in rows.values())
    print(f"{args.mechanism}: {ok} of {len(rows)} points converged; wrote {Path(args.out) / 'study.csv'}")
    best = min((r for r in rows.values() if r["status"] == "converged"), key=lambda r: r["cot"], default=None)
    if best is not None:
        k = "" if best["stiffness"] is None else f"k = {best['stiffness']:g} N/m, "
        print(f"  lowest COT {best['cot']:.4f} at {k}speed {best['speed']:g} m/s ({best['point']})")
    if not args.no_plots:
        for path in write_study_figures(Path(args.out) / "study.json", Path(args.out)):
            print(f"  wrote {path}")
    return 0 if ok == len(rows) else 1


def register(subparsers) -> None:
    """Add ``study`` to an ``argparse`` subparsers object (``ap.add_subparsers()``)."""
    p = subparsers.add_parser("study", help="COT over a stiffness x speed grid, one optimization per point (Dask)")
    add_params(p)
    add_mechanism(p)
    p.add_argument("--stiffness", default=None, metavar="RANGE",
                   help="spring stiffness, N/m: start:stop:count or one value (springy mechanisms only; "
                        "default the parameter file's)")
    p.add_argument("--speed", default="0.6", metavar="RANGE", help="average speed, m/s: start:stop:count or one value")
    p.add_argument("--out", required=True, metavar="DIR", help="study folder (a rerun resumes it)")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="an existing Dask cluster (tcp://host:port); default: a local cluster")
    p.add_argument("--workers", type=int, default=None, help="local cluster worker processes (default: all cores)")
    p.add_argument("--seed-gait", default=None, metavar="GAIT|cold",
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
    p.set_defaults(func=run)
