"""``biped stability``: the Floquet multipliers of a gait, open loop and closed loop, at the touch-down section.

    biped stability [-m kneed] [--gait FILE] [--plant rigid] [--out FILE] [--loops open,closed,step_to_step]

Prints the multipliers and the spectral radius of the open-loop replay's return map, of the
closed loop (plant + whole-body QP) and of the closed loop with the step-to-step controller
(whose gain it designs and writes), and writes a ``biped-stability/1`` file
(:mod:`biped.experiments.stability`). Exit 0 when computed, 1 when a loop's map could not be
differentiated (a perturbed step failed), 2 on bad input.
"""

from __future__ import annotations

import json
from pathlib import Path

from biped.cli._common import FROM_GAIT, add_gait, add_json, add_mechanism, add_params, add_progress, emit

LOOPS = ("open", "closed", "step_to_step")


def register(subparsers) -> None:
    """Add ``stability`` to an ``argparse`` subparsers object."""
    p = subparsers.add_parser("stability", help="Floquet multipliers of a gait's return map (open, closed loop)")
    add_params(p)
    add_mechanism(p, default=None, help=FROM_GAIT)
    add_gait(p, help="gait file (default gaits/<mechanism>.json)")
    p.add_argument("--plant", default="rigid", choices=("rigid",),
                   help="the closed loop's plant: the rigid-contact plant (the only one today)")
    p.add_argument("--out", default="runs/{mechanism}_stability.json", metavar="FILE",
                   help="biped-stability/1 file (default runs/<mechanism>_stability.json)")
    p.add_argument("--loops", default=",".join(LOOPS), metavar="LIST",
                   help="which maps: a comma list of open, closed, step_to_step (default all)")
    p.add_argument("--h-q", type=float, default=None, metavar="H", help="difference step of positions, m and rad")
    p.add_argument("--h-v", type=float, default=None, metavar="H", help="difference step of rates, m/s and rad/s")
    p.add_argument("--gain", action="append", default=[], metavar="NAME=VALUE",
                   help="a controller gain (any WBCGains field) over the gait file's own, as biped track --gain; "
                        "repeatable")
    p.add_argument("--reuse", action="store_true",
                   help="keep the open- and closed-loop results of an existing --out file of the same gait")
    add_json(p)
    add_progress(p)
    p.set_defaults(func=run)


def _fmt(m: list[float]) -> str:
    re, im = m
    return f"{re:+.4f}{im:+.4f}j" if abs(im) > 1e-12 else f"{re:+.4f}"


def run(args) -> int:
    from biped.cli._common import reporter, resolve_mechanism
    from biped.control.formats.gait import read_gait
    from biped.control.track.return_map import ClosedLoop
    from biped.experiments.stability import H_Q, H_V, stability_report, write_stability
    from biped.robots.params import load_params

    resolve_mechanism(args, args.gait)
    loops = tuple(x.strip() for x in args.loops.split(",") if x.strip())
    bad = [x for x in loops if x not in LOOPS]
    if bad or not loops:
        raise ValueError(f"--loops: expected a comma list of {', '.join(LOOPS)}, got {args.loops!r}")
    path = args.gait or f"gaits/{args.mechanism}.json"
    gait = read_gait(path)
    if gait.mechanism != args.mechanism:
        raise ValueError(f"{path}: a {gait.mechanism} gait, not {args.mechanism} (use --mechanism {gait.mechanism})")
    from biped.control.formats.gait import tracking_gains
    from biped.control.track.wbc import parse_gains

    cl = ClosedLoop.build(gait, load_params(args.params), gains=parse_gains(args.gain, tracking_gains(gait)))
    sec = cl.section
    print(f"{gait.mechanism}: section after the touch-down, at the start of {cl.bm.mechanism.phases[sec.k].name} "
          f"({sec.Bq.shape[1]} positions + {sec.Bv.shape[1]} rates)", flush=True)
    log = reporter(args, f"stability {gait.mechanism}")
    out_path = Path(args.out.format(mechanism=gait.mechanism))
    previous = json.loads(out_path.read_text()) if args.reuse and out_path.exists() else None
    doc = stability_report(gait, path, loops, h_q=args.h_q or H_Q, h_v=args.h_v or H_V, cl=cl,
                           progress=lambda s: log("  " + s), previous=previous)
    doc["gain_options"] = list(args.gain)
    out = write_stability(doc, out_path)
    failed = False
    for key, name in (("open_loop", "open loop"), ("closed_loop", "closed loop"), ("step_to_step", "step-to-step")):
        r = doc.get(key)
        if r is None:
            continue
        if r.get("spectral_radius") is None:
            failed = True
            why = r.get("error") or "; ".join(f"column {c['column']}: {c['error']}"
                                              for c in r.get("failed_columns", []))
            print(f"  {name:<13} not differentiable here: {why}")
            continue
        mults = ", ".join(_fmt(m) for m in sorted(r["multipliers"], key=lambda m: -abs(complex(*m))))
        extra = f" (predicted {r['predicted_radius']:.3f})" if "predicted_radius" in r else ""
        print(f"  {name:<13} radius {r['spectral_radius']:.4f}{extra}; multipliers {mults}; "
              f"step {r['step_time']:.4f} s; {r['wall_s']:.0f} s CPU")
    print(f"  wrote {out}")
    emit(args, {"mechanism": gait.mechanism, "gait": str(path), "out": str(out),
                **{key: {k: doc[key].get(k) for k in ("spectral_radius", "multipliers", "step_time", "error")}
                   for key in ("open_loop", "closed_loop", "step_to_step") if doc.get(key) is not None}})
    return 1 if failed else 0
