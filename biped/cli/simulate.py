"""``biped simulate --mechanism NAME``: simulate step(s) and write the trajectory (``biped-sim/1`` JSON).

The mechanism is the ``--gait`` file's when one is given (``-m`` then must agree). By default
the mechanism's committed optimal gait (``gaits/NAME.json``, installed with the package) is
replayed open loop from its first sample; ``--gait FILE`` replays another gait file; ``--demo
[FILE]`` runs the keyframe PD demonstration step. The committed gaits are for the
default robot: with ``--params`` give ``--gait FILE`` or ``--demo``. Exit 1 when the run is
flagged (a fall, a slip, ...; the record is written either way).
"""

from __future__ import annotations

from biped.cli._common import FROM_GAIT, add_gait, add_json, add_mechanism, add_params, add_progress, add_viz, emit


def register(subparsers) -> None:
    from biped.api import DEMO_DEFAULT

    p = subparsers.add_parser("simulate", help="replay a gait open loop (or the PD demo step) in the simulator")
    add_params(p)
    add_mechanism(p, default=None, help=FROM_GAIT)
    p.add_argument("--steps", type=int, default=1, help="number of steps (default 1)")
    p.add_argument("--out", default=None, metavar="FILE", help="trajectory JSON (default runs/<mechanism>_step.json)")
    src = p.add_mutually_exclusive_group()
    add_gait(p, group=src, help="replay this gait file open loop (its first sample, its torques); default the "
                                "mechanism's committed gait (gaits/<mechanism>.json, for the default robot only)")
    src.add_argument("--demo", nargs="?", const=DEMO_DEFAULT, default=None, metavar="FILE",
                     help="run the keyframe PD demonstration step instead (initial state + PD keyframes; "
                          "default file robots/demo_steps/<mechanism>.toml)")
    p.add_argument("--sample-dt", type=float, default=1e-3, help="recorded sample spacing, s (default 1e-3)")
    p.add_argument("--plant", default="rigid", choices=("rigid", "mujoco"),
                   help="the rigid hybrid simulator (default) or MuJoCo (soft contacts, the plant's own events)")
    add_viz(p)
    add_json(p)
    add_progress(p)
    p.set_defaults(func=run)


def run(args) -> int:
    from biped.api import run_simulation
    from biped.cli._common import live_view, reporter, resolve_mechanism, set_interrupt_note, writable

    resolve_mechanism(args, args.gait)
    out = writable(args.out or f"runs/{args.mechanism}_step.json")
    set_interrupt_note(f"nothing written to {out}")

    say = reporter(args, f"simulate {args.mechanism}", total=args.steps, unit="steps")
    with live_view(args.viz, args.mechanism, args.steps * 0.3) as live:  # ~0.3 m a step: the ground ahead
        sim = run_simulation(args.mechanism, args.params, gait=args.gait, demo=args.demo, steps=args.steps,
                             sample_dt=args.sample_dt, progress=say, plant=args.plant,
                             observer=live.segment if live is not None else None)
    out = sim.to_json(out)
    stride, duration = sim.distance, sim.duration
    print(f"  simulated {duration:.3f} s in {sim.wall_time:.2f} s wall; {sim.steps} step(s) completed")
    print(f"  hip advance {stride:.4f} m, mean speed {sim.speed:.3f} m/s")
    print(f"  motor work (Eq. 11) {sim.work:.4f} J" + (f", COT (Eq. 12) {sim.cot:.4f}" if stride > 0 else ""))
    for f in sim.flags:
        print(f"  FLAG {f.name} at t = {f.t:.4f} s in {f.phase}: {f.message}")
    print(f"  wrote {out}")
    emit(args, {"mechanism": args.mechanism, "out": str(out), "steps_asked": args.steps, "steps_completed": sim.steps,
                "fell": bool(sim.fell), "duration": duration, "wall_time": sim.wall_time, "distance": stride,
                "speed": sim.speed, "work": sim.work, "cot": sim.cot if stride > 0 else None,
                "flags": [{"name": f.name, "t": f.t, "phase": f.phase, "message": f.message} for f in sim.flags]})
    return 1 if sim.fell else 0
