"""``biped show``: the robot in meshcat (live, HTML) or in the side view (PNG, video, filmstrip).

- ``biped show [--mechanism NAME] [--run FILE] [--html OUT.html] [--png OUT.png] [--time T]
  [--params FILE]``: the robot in meshcat. ``--run`` plays a run record or gait file (its
  mechanism is the file's); without it the robot stands in its demonstration step's initial
  state. ``--html`` writes one self-contained HTML file (the motion loops in it); ``--png``
  writes a picture of the instant ``--time`` (s, default the first sample) rendered by headless
  Chromium. With neither, a live meshcat viewer opens (its URL is printed) and the motion plays
  at real speed, looping, until Ctrl-C.
- ``--png`` is drawn by the orthographic side view (:mod:`biped.viz.side_view`, matplotlib, no
  browser) unless ``--renderer meshcat`` asks for the Chromium snapshot of the meshcat scene;
  ``--video OUT.mp4|OUT.gif`` the whole motion in the side view following the hip (``--speed-factor
  0.25``: four times slower, ``--video-fps``), ``--filmstrip OUT.png|svg|pdf`` one step
  (``--step``) as overlaid instants.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import signal
import sys
import time
from pathlib import Path

from biped.cli._common import add_alias, add_json, add_mechanism, add_params, emit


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
    p = subparsers.add_parser("show", help="view a run: side-view PNG, video, filmstrip; meshcat, HTML")
    add_params(p)
    add_mechanism(p, default=None, help="leg mechanism (default kneed; with --run, the run's)")
    p.add_argument("--run", default=None, metavar="FILE",
                   help="run record (biped-sim/1), gait file (biped-gait/1) or tracked walk (biped-track/1)")
    add_alias(p, "--gait", "--run (it takes any run record or gait file)", "run", metavar="FILE")
    p.add_argument("--html", default=None, metavar="OUT", help="write a self-contained HTML file (animated)")
    p.add_argument("--png", default=None, metavar="OUT", help="write a PNG of one instant (headless Chromium)")
    p.add_argument("--time", type=float, default=None, metavar="T", help="instant of the PNG / live still, s")
    p.add_argument("--fps", type=float, default=60.0, help="frame rate of playback and animation (default 60)")
    p.add_argument("--size", type=_size, default=(960, 540), metavar="WxH",
                   help="PNG / video size in px (default 960x540)")
    p.add_argument("--renderer", choices=("side", "meshcat"), default="side",
                   help="PNG renderer: side (orthographic side view, matplotlib; default) "
                        "or meshcat (headless Chromium)")
    p.add_argument("--video", default=None, metavar="OUT", help="write the motion as a video: .mp4 (H.264) or .gif")
    p.add_argument("--speed-factor", type=float, default=1.0, metavar="S",
                   help="video playback speed, x real time (default 1; 0.25: four times slower)")
    p.add_argument("--video-fps", type=float, default=30.0, metavar="F", help="video frame rate (default 30)")
    p.add_argument("--filmstrip", default=None, metavar="OUT",
                   help="write one step as overlaid instants (.png, .svg or .pdf)")
    p.add_argument("--step", type=int, default=0, metavar="K", help="the step of the filmstrip (default 0, the first)")
    p.add_argument("--instants", type=int, default=7, metavar="N", help="instants of the filmstrip (default 7)")
    p.add_argument("--whole", action="store_true",
                   help="frame the whole motion instead of following the hip (side-view PNG and video)")
    p.add_argument("--no-com", action="store_true", help="no CoM path or marker in the side view")
    p.add_argument("--no-footsteps", action="store_true", help="no footstep marks in the side view")
    add_json(p)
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


def _side(args, motion, bm, t: float) -> None:
    """The outputs of the side view: PNG, video, filmstrip."""
    from biped.viz import side_view

    kw = dict(follow=not args.whole, com_path=not args.no_com, footsteps_on=not args.no_footsteps)
    if args.png is not None and args.renderer == "side":
        print(f"wrote {side_view.side_png(bm, motion, args.png, t=t, size=args.size, **kw)} (t = {t:.4f} s)")
    if args.video is not None:
        if not args.speed_factor > 0:
            raise ValueError(f"--speed-factor must be positive, got {args.speed_factor}")
        if not args.video_fps > 0:
            raise ValueError(f"--video-fps must be positive, got {args.video_fps}")
        if len(motion) < 2:
            raise ValueError("--video needs a motion (give --run FILE)")
        out, n = side_view.video(bm, motion, args.video, fps=args.video_fps, speed=args.speed_factor,
                                 size=args.size, **kw)
        print(f"wrote {out} ({n} frames at {args.video_fps:g} fps, x{args.speed_factor:g} speed, "
              f"{n / args.video_fps:.2f} s)")
    if args.filmstrip is not None:
        if len(motion) < 2:
            raise ValueError("--filmstrip needs a motion (give --run FILE)")
        t_range = side_view.step_window(motion, args.step)
        out = side_view.filmstrip(bm, motion, args.filmstrip, n=args.instants, t_range=t_range)
        print(f"wrote {out} (step {args.step}: {t_range[0]:.4f} s to {t_range[1]:.4f} s, {args.instants} instants)")


def run(args) -> int:
    from biped.cli._common import writable
    from biped.viz.meshcat_view import RobotScene

    writable(args.html, "--html")
    writable(args.png, "--png")
    motion, bm = _motion_and_model(args)
    t = _instant(motion, args.time)
    emit(args, {"mechanism": bm.name, "run": args.run, "time": t,
                "wrote": [v for v in (args.html, args.png, args.video, args.filmstrip) if v is not None]})
    for option in ("video", "filmstrip"):
        value = getattr(args, option)
        if value is not None and len(motion) > 1 and Path(value).suffix.lower() not in (
                (".mp4", ".gif") if option == "video" else (".png", ".svg", ".pdf")):
            raise ValueError(f"--{option} {value}: expected " + (".mp4 or .gif" if option == "video"
                                                                  else ".png, .svg or .pdf"))
    _side(args, motion, bm, t)
    meshcat_png = args.png is not None and args.renderer == "meshcat"
    if args.html is None and not meshcat_png and (args.png is not None or args.video is not None
                                                  or args.filmstrip is not None):
        return 0  # side-view outputs only: no meshcat server
    live = args.html is None and not meshcat_png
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
        out = scene.write_html(args.html, motion, fps=args.fps, aspect=args.size[0] / args.size[1],
                               com_path=not args.no_com, footsteps=not args.no_footsteps)
        print(f"wrote {out}")
    if args.png is not None and args.renderer == "meshcat":
        try:
            out = snapshot(scene, args.png, motion, t=t, size=args.size, com_path=not args.no_com,
                           footsteps=not args.no_footsteps)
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
