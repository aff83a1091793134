"""``biped baseline``: the paper's gait optimization (see :mod:`biped.control.optimize.baseline`).

    biped baseline [--mechanism M] [--runs N] [--out DIR] [--checkpoint-dir D]
                   [--evals E] [--run-time S] [--method Nelder-Mead|Powell|SLSQP] [--gait FILE]

writes ``DIR/<mechanism>_progress.json`` (the progression: per run error, COT, speed, objective,
wall time), ``DIR/<mechanism>_fig9.png`` (paper Fig. 9) and, if the best point completes a step,
``DIR/<mechanism>_baseline.json`` (a ``biped-gait/1`` file re-simulated at the simulator's default
accuracy). Completed runs are checkpointed in ``D``: an interrupted command run again resumes
from its last completed run. Exit 0 when the best point completes a step, 1 when none did.
"""

from __future__ import annotations

from biped.cli._common import FROM_START, add_gait, add_json, add_mechanism, add_params, add_progress, emit


def _positive(kind):
    def parse(text: str):
        try:
            val = kind(text)
        except ValueError:
            raise __import__("argparse").ArgumentTypeError(f"expected a number, got {text!r}") from None
        if not (val > 0 and val < float("inf")):  # NaN and inf too: a run of unbounded time never ends
            raise __import__("argparse").ArgumentTypeError(f"must be a finite number > 0, got {text}")
        return val
    return parse


def register(subparsers) -> None:
    """Add ``baseline`` to an ``argparse`` subparsers object."""
    from biped.control.optimize.baseline import METHODS, BaselineOptions

    d = BaselineOptions()
    p = subparsers.add_parser("baseline", help="the paper's method: FOH torques, single shooting, runs")
    add_params(p)
    add_mechanism(p, default=None, help=FROM_START)
    p.add_argument("--runs", type=_positive(int), default=d.runs, help=f"successive optimizations (default {d.runs})")
    p.add_argument("--out", default="bench/baseline", metavar="DIR", help="output folder (default bench/baseline)")
    p.add_argument("--checkpoint-dir", default=".checkpoints/baseline", metavar="D",
                   help="where completed runs are saved for a resume (default .checkpoints/baseline)")
    p.add_argument("--evals", type=_positive(int), default=d.evals_per_run,
                   help=f"objective evaluations per run (default {d.evals_per_run})")
    p.add_argument("--run-time", type=_positive(float), default=d.run_time,
                   help=f"wall-time budget per run, s (default {d.run_time:g})")
    p.add_argument("--method", default=d.method, choices=METHODS, help=f"scipy optimizer (default {d.method})")
    add_gait(p, old=("--seed",), help="initial guess: a biped-gait/1 file (default: the demonstration step)")
    add_json(p)
    add_progress(p)
    p.set_defaults(func=run)


def run(args) -> int:
    from biped.api import load_robot
    from biped.cli._common import reporter, resolve_mechanism, set_interrupt_note, writable
    from biped.control.optimize.baseline import BaselineOptions
    from biped.experiments.baseline import baseline_experiment

    seed = "demo" if args.gait in (None, "demo") else args.gait  # "demo": the old --seed's default spelled out
    resolve_mechanism(args, seed, strict=False)  # the library checks the seed maps onto this mechanism
    writable(args.out, "--out", folder=True)
    writable(args.checkpoint_dir, "--checkpoint-dir", folder=True)
    bm = load_robot(args.mechanism, args.params)
    set_interrupt_note(f"the completed runs are in {args.checkpoint_dir}: run the same command again to resume")
    opts = BaselineOptions(runs=args.runs, evals_per_run=args.evals, run_time=args.run_time, method=args.method)
    from biped.viz.progress_figure import write_progress_png

    res = baseline_experiment(bm, opts, args.out, args.checkpoint_dir, seed=seed,
                              progress=reporter(args, f"baseline {bm.name}", total=args.runs, unit="runs"))
    figure = write_progress_png(res.document["runs"], res.progress_file.with_name(f"{bm.name}_fig9.png"),
                                title=f"{bm.name}: paper's method, successive optimizations")
    final, b = res.final, res.result.best
    print(f"{bm.name}: best run {b.run}: " + (
        f"COT {final['cot']:.4f}, error {final['error']:.3e}, speed {final['speed']:.3f} m/s "
        f"(re-simulated at full accuracy; stride {final['stride']:.4f} m, period {final['period']:.4f} s)"
        if final else f"no completed step ({b.message})"))
    print(f"  {len(res.result.records) - 1} runs, {res.document['wall_time']:.1f} s of optimization")
    print(f"  wrote {res.progress_file}, {figure}" + (f", {final['gait_file']}" if final else ""))
    emit(args, {"mechanism": bm.name, "gait": None if seed == "demo" else seed, "out": str(args.out),
                "progress_file": str(res.progress_file), "figure": str(figure), "best_run": b.run,
                "final": final or None, "runs": len(res.result.records) - 1, "wall_time": res.document["wall_time"]})
    return 0 if final else 1
