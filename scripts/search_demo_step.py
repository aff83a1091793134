"""Random search for a demonstration step: the initial state and PD targets of robots/demo_steps.

The demo controller (control/keyframe_pd.py) is parametrised by 18 numbers: the initial stance
and swing leg angles and the stance hip rate, the swing toe path (duration, mid-swing point and
clearance, landing point, how far below the ground it aims, retraction), the PD gains, the
double-support push of the rear knee and, for the semi mechanisms, the knee overextension that
drives the swing knee into its lock and the time the straight swing takes to reach its landing
point. Candidates are drawn uniformly from fixed ranges with a
seeded generator; each is simulated for up to two steps, and the search stops at the first that
completes a step without a flag (with more than 20 ms of double support where the schedule has
one, and a forward hip advance of at least 5 cm). The winner is written as a demo-step TOML file.

    python scripts/search_demo_step.py --mechanism springy_shin --seed 1 --out robots/demo_steps/springy_shin.toml

Deterministic for a given seed and budget. Progress: one line per improvement.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from biped.control.open_loop.keyframe_pd import DemoStep, KeyframePD, ToeTrack, Track
from biped.dynamics.model import BipedModel, load_model
from biped.dynamics.replay import SimOptions, simulate
from biped.robots.generate import MECHANISMS

NAMES = ("a0", "kst", "ar", "kr", "w0", "Tsw", "fm", "xm", "clr", "xe", "drop", "rr", "kp", "kd", "dsk", "dst", "over",
         "tl")
LOW = np.array([0.10, 0.05, 0.10, 0.1, -2.5, 0.22, 0.3, -0.08, 0.03, 0.06, 0.0, 0.0, 30, 0.5, 0.2, 0.05, 0.02, 0.03])
HIGH = np.array([0.35, 0.35, 0.40, 0.7, -0.6, 0.50, 0.7, 0.08, 0.12, 0.22, 0.04, 0.12, 120, 4.0, 1.2, 0.30, 0.3, 0.30])


MIN_STRIDE = 0.05  # m: an accepted step walks forward at least this far


def _track(joint, keys, kp, kd, relative=False) -> Track:
    k = np.asarray(keys, dtype=float)
    return Track(joint, k[:, 0], k[:, 1], kp, kd, relative)


def make_demo(bm: BipedModel, p: np.ndarray) -> DemoStep:
    """The demo step of parameter vector ``p`` (see NAMES)."""
    P = dict(zip(NAMES, map(float, p)))
    springy = "shin_left" in bm.index
    semi = bm.name.startswith("semi")
    L = bm.params.thigh.length + bm.params.shin.length
    joints = {"hip_left": P["a0"], "hip_right": -P["ar"], "knee_right": P["kr"]}
    rates = {"hip_left": P["w0"], "hip_right": 0.5}
    if not semi:
        joints["knee_left"] = P["kst"]
    if springy:  # the stance spring starts near its static compression, m g / k
        joints["shin_left"] = round(bm.total_mass * bm.gravity / bm.springs[0].stiffness, 4)
    T = P["Tsw"]
    land = (P["xe"], -(L + P["drop"]))
    retract = (P["xe"] - P["rr"], -(L + P["drop"]))
    path = [(0, 0, 0), (P["fm"] * T, P["xm"], -(L - P["clr"])), (T, *land), (T + 0.15, *retract)]
    straight = [(0, 0, 0), (P["tl"], *land), (P["tl"] + 0.15, *retract)]
    tracks, toes = {}, {}
    for ph in bm.mechanism.phases:
        tr = []
        if ph.name.startswith("double"):
            if "knee_left" in ph.motors:
                tr.append(_track("knee_left", [(0, 0), (P["dst"], P["dsk"])], P["kp"] / 2, 1.0, True))
                if not springy:
                    tr.append(_track("knee_right", [(0, 0), (0.2, 0)], P["kp"] / 2, 1.0, True))
            else:
                tr.append(_track("hip_left", [(0, 0), (P["dst"], -0.3 * P["dsk"])], 30, 1.0, True))
        else:
            if "knee_left" in ph.motors:
                tr.append(_track("knee_left", [(0, P["kst"]), (1, P["kst"])], 80, 2.0))
            k = np.asarray(straight if ph.name == "single_support_straight" else path, dtype=float)
            toes[ph.name] = ToeTrack(k[:, 0], k[:, 1:], P["kp"], P["kd"], P["over"] if semi else 0.0)
        tracks[ph.name] = tuple(tr)
    return DemoStep(joints, rates, tracks, toes)


def _r(x) -> str:
    return repr(round(float(x), 4))


def demo_toml(bm: BipedModel, d: DemoStep, seed: int) -> str:
    L = [
        f"# Demonstration step of `{bm.name}`: documented initial state + PD targets, canonical names",
        "# (left = stance leg). Used by `biped simulate`; see control/keyframe_pd.py. Not an optimal gait:",
        f"# written by `python scripts/search_demo_step.py --mechanism {bm.name} --seed {seed}`, a random",
        "# search for a step that completes without a flag. Units: rad, rad/s, s, m; kp N m/rad, kd N m s/rad.",
        "",
        "[initial]  # stance toe (left) at the origin and still; the base is solved from it",
        "joints = { " + ", ".join(f"{k} = {_r(v)}" for k, v in d.joints.items()) + " }",
        "rates = { " + ", ".join(f"{k} = {_r(v)}" for k, v in d.rates.items()) + " }",
        "",
    ]
    for ph in bm.mechanism.phases:
        for t in d.tracks.get(ph.name, ()):
            L.append(f"[phase.{ph.name}.{t.joint}]")
            L.append("keys = [" + ", ".join(f"[{_r(a)}, {_r(b)}]" for a, b in zip(t.times, t.targets)) + "]")
            L.append(f"kp = {_r(t.kp)}\nkd = {_r(t.kd)}" + ("\nrelative = true" if t.relative else "") + "\n")
        tt = d.toe_tracks.get(ph.name)
        if tt is not None:
            L.append(f"[phase.{ph.name}.swing_toe]  # toe (x, z) from the hip; the first point is the toe at the phase start")
            L.append("keys = [" + ", ".join(f"[{_r(a)}, {_r(b)}, {_r(c)}]" for a, (b, c) in zip(tt.times, tt.points)) + "]")
            L.append(f"kp = {_r(tt.kp)}\nkd = {_r(tt.kd)}" + (f"\noverextend = {_r(tt.overextend)}" if tt.overextend else "") + "\n")
    return "\n".join(L)


def _round_trip(bm: BipedModel, p: np.ndarray, seed: int, tmp: Path) -> DemoStep:
    """The demo as it will be read back from its (rounded) TOML file."""
    from biped.control.open_loop.keyframe_pd import load_demo_step

    tmp.write_text(demo_toml(bm, make_demo(bm, p), seed))
    return load_demo_step(bm, tmp)


def score(bm: BipedModel, demo: DemoStep, opts: SimOptions) -> tuple[int, object]:
    ctl = KeyframePD(bm, demo)
    q, v = ctl.initial_state()
    res = simulate(bm, q, v, ctl, steps=2, options=opts)
    ds = [len(s.t) for s in res.segments if s.phase.startswith("double") and s.step == 0]
    events = [e for e in res.events if not e.kind.startswith("stop_")]
    long_ds = (sum(ds) > 20) if any(p.name.startswith("double") for p in bm.mechanism.phases) else True
    ix = bm.idx("base_x")
    step0 = [s for s in res.segments if s.step == 0]
    forward = step0[-1].q[-1, ix] - step0[0].q[0, ix] >= MIN_STRIDE
    ok = long_ds and forward
    return len(events) + 5 * res.steps_completed + (3 if ds and long_ds else 0) + (2 if forward else 0), (res, ok)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--mechanism", "-m", required=True, choices=MECHANISMS)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--budget", type=int, default=20000, help="candidates to try at most")
    ap.add_argument("--out", default=None, help="demo-step TOML to write (default: print only)")
    args = ap.parse_args(argv)
    bm = load_model(args.mechanism)
    rng = np.random.default_rng(args.seed)
    opts = SimOptions(sample_dt=1e-3)
    tmp = Path(args.out or "demo_candidate.toml").with_suffix(".candidate.toml")
    best = -1
    try:
        for it in range(args.budget):
            p = LOW + (HIGH - LOW) * rng.random(len(LOW))
            try:
                s, (res, long_ds) = score(bm, _round_trip(bm, p, args.seed, tmp), opts)
            except Exception as exc:  # a candidate the model rejects (e.g. an infeasible start)
                print(f"  candidate {it}: rejected ({exc.__class__.__name__})", file=sys.stderr)
                continue
            if s > best:
                best = s
                print(f"candidate {it}: score {s}, events {[e.kind for e in res.events]}, "
                      f"flag {res.flags[0].message if res.flags else '-'}", flush=True)
            if res.steps_completed >= 1 and long_ds:
                text = demo_toml(bm, make_demo(bm, p), args.seed)
                if args.out:
                    Path(args.out).write_text(text)
                    print(f"wrote {args.out} (candidate {it})")
                else:
                    print(text)
                return 0
    finally:
        tmp.unlink(missing_ok=True)
    print(f"no complete step in {args.budget} candidates", file=sys.stderr)
    return 1


if __name__ == "__main__":
    sys.exit(main())
