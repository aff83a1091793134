"""``biped show``: the robot in meshcat (live, HTML or PNG).

- ``biped show [--mechanism NAME] [--run FILE] [--html OUT.html] [--png OUT.png] [--time T]
  [--params FILE]``: the robot in meshcat. ``--run`` plays a run record or gait file (its
  mechanism is the file's); without it the robot stands in its demonstration step's initial
  state. ``--html`` writes one self-contained HTML file (the motion loops in it); ``--png``
  writes a picture of the instant ``--time`` (s, default the first sample) rendered by headless
  Chromium. With neither, a live meshcat viewer opens (its URL is printed) and the motion plays
  at real speed, looping, until Ctrl-C.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import signal
import sys
import time

from biped.cli._common import add_mechanism, add_params


def _size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(x) for x in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected WIDTHxHEIGHT in pixels, e.g. 960x540, got {text!r}") from None
    if w < 16 or h < 16:
        raise argparse.ArgumentTypeError(f"image size {w}x{h} is too small")
    return w, h


def register(subparsers) -> None:
    """Add ``show`` to an ``argparse`` subparsers object (``ap.add_subparsers()``)."""
    p = subparsers.add_parser("show", help="view a mechanism or a run in meshcat (live, HTML or PNG)")
    add_params(p)
    add_mechanism(p, default=None, help="leg mechanism (default kneed; with --run, the run's)")
    p.add_argument("--run", "--gait", default=None, metavar="FILE", dest="run",
                   help="run record (biped-sim/1), gait file (biped-gait/1) or tracked walk (biped-track/1)")
    p.add_argument("--html", default=None, metavar="OUT", help="write a self-contained HTML file (animated)")
    p.add_argument("--png", default=None, metavar="OUT", help="write a PNG of one instant (headless Chromium)")
    p.add_argument("--time", type=float, default=None, metavar="T", help="instant of the PNG / live still, s")
    p.add_argument("--fps", type=float, default=60.0, help="frame rate of playback and animation (default 60)")
    p.add_argument("--size", type=_size, default=(960, 540), metavar="WxH", help="PNG size in px (default 960x540)")
    p.set_defaults(func=run)



def _motion_and_model(args):
    from biped.dynamics.model import load_model
    from biped.robots.params import load_params
    from biped.viz.figures import model_for
    from biped.viz.trajectory import load_motion, still

    params = load_params(args.params)
    if args.run is not None:
        motion = load_motion(args.run)
        if args.mechanism is not None and args.mechanism != motion.mechanism:
            raise ValueError(f"{args.run} is a {motion.mechanism} run, not {args.mechanism} (drop --mechanism)")
        bm = model_for(motion, load_model(motion.mechanism, params))
        from biped.viz.gait_forces import with_gait_forces

        return with_gait_forces(motion, bm, args.run), bm
    from biped.control.open_loop.keyframe_pd import KeyframePD, load_demo_step

    bm = load_model(args.mechanism or "kneed", params)
    q0, _v0 = KeyframePD(bm, load_demo_step(bm)).initial_state()
    return still(bm.name, bm.joint_names, q0, contacts=bm.mechanism.phases[0].contacts), bm


def _instant(motion, t: float | None) -> float:
    if t is None:
        return float(motion.t[0])
    t0, t1 = float(motion.t[0]), float(motion.t[-1])
    if not t0 - 1e-9 <= t <= t1 + 1e-9:
        raise ValueError(f"--time {t} s is outside the motion ({t0:.4f} s to {t1:.4f} s)")
    return t


def run(args) -> int:
    from biped.cli._common import writable
    from biped.viz.meshcat_view import RobotScene

    writable(args.html, "--html")
    writable(args.png, "--png")
    motion, bm = _motion_and_model(args)
    t = _instant(motion, args.time)
    live = args.html is None and args.png is None
    quiet = io.StringIO()
    with contextlib.redirect_stdout(quiet if not live else sys.stdout):
        scene = RobotScene(bm)  # starts a meshcat server on 127.0.0.1 (it prints its URL)
    previous = signal.signal(signal.SIGTERM, _interrupt) if live else None
    try:
        with scene:
            return _show(scene, args, motion, bm, t, live)
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


def _interrupt(signum, frame):
    raise KeyboardInterrupt  # a terminated live view ends like Ctrl-C: its meshcat server is closed


def _show(scene, args, motion, bm, t: float, live: bool) -> int:
    from biped.viz.snapshot import SnapshotError, snapshot

    if args.html is not None:
        print(f"wrote {scene.write_html(args.html, motion, fps=args.fps)}")
    if args.png is not None:
        try:
            out = snapshot(scene, args.png, motion, t=t, size=args.size)
        except SnapshotError as exc:
            print(f"biped: error: {exc}", file=sys.stderr)
            return 2
        print(f"wrote {out} (t = {t:.4f} s)")
    if live:
        print(f"meshcat viewer: {scene.url()}", flush=True)
        scene.frame(motion)
        if len(motion) > 1 and args.time is None:
            print(f"playing {motion.source} ({motion.duration:.3f} s, looping) - Ctrl-C to stop", flush=True)
            scene.play(motion, fps=args.fps)
        else:
            scene.show_instant(motion, t)
            print(f"showing {bm.name} at t = {t:.4f} s - Ctrl-C to stop", flush=True)
            try:
                while True:
                    time.sleep(0.5)
            except KeyboardInterrupt:
                pass
    return 0
