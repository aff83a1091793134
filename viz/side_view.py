"""The robot seen from its right side, drawn by matplotlib: PNG, video frames and filmstrips.

The robot is planar, so an orthographic side view (x to the right, z up, one metre the same
number of pixels both ways) shows everything there is and nothing that misleads: a toe 2.5 cm up
is drawn 2.5 cm above the ground line, the ground-force arrow starts at the toe's own pixel.
No browser is needed (matplotlib, Agg backend), which makes video fast.

What is drawn, from Pinocchio's forward kinematics of the mechanism's own model (so a
``--params`` robot has its own sizes):

- the torso (a grey disc at the hip), the thighs and lower legs (left leg blue, drawn behind;
  right leg red, in front), the hip joint (white ring) and each knee: a white ring when it is
  free, a black square when the phase locks it (semi_compass, semi_telescopic);
- a telescopic shin (springy_shin, semi_telescopic) as two parts: the lower-leg tube (wide,
  pale) and the foot slider (narrow, grey) sliding in it, with a coil spring drawn between the
  slider's top and the tube; its length follows the shin joint, so compression is visible;
- the toes (dark discs) and, for each toe on the ground, a green arrow of the ground's force on
  it, rooted at the toe (:data:`FORCE_SCALE` m per N);
- the ground line z = 0 spanning the whole motion, with a tick every 0.1 m and a label every
  0.5 m; the footsteps (a triangle where each toe touched down); the CoM path (dashed) and
  the CoM now (a ringed dot);
- a time stamp (and the phase, the mechanism, the playback speed) in the top left corner.

The camera follows the hip (:class:`SideView` with ``follow=True``: a window of fixed width
centred on the hip) or frames the whole motion.

- :meth:`SideView.render` one instant to a PNG (or an RGB array), :meth:`SideView.frames` the
  frames of a video, :func:`write_video` encodes them (MP4 by ``imageio-ffmpeg``'s own ffmpeg,
  GIF by Pillow);
- :func:`filmstrip` one step as overlaid instants (older lighter), the picture a paper prints.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator, Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pinocchio as pin  # noqa: E402
from matplotlib.patches import Circle, Polygon, Rectangle  # noqa: E402

from biped.dynamics.model import BipedModel  # noqa: E402
from biped.viz.trajectory import Motion, frame_times, resample_at  # noqa: E402

FORCE_SCALE = 0.004  # m per N (the robot's weight, ~40 N, is 0.16 m), as the meshcat scene
FORCE_COLOR = "#2e9e3f"
LEG_COLORS = {"left": "#3366cc", "right": "#cc4d33"}
TOE_COLORS = {"left": "#14285c", "right": "#5c1a10"}  # dark, one per side (tests find them by colour)
TORSO_COLOR = "#8c8c8c"
GROUND_COLOR = "#dcdcd2"
GROUND_LINE = "#505050"
COM_COLOR = "black"
SIDES = ("left", "right")  # drawing order: the far (left, +y) leg first
_MIN_FORCE = 1e-3  # N


# ---------------------------------------------------------------- geometry of one pose
@dataclass
class LegPose:
    hip: np.ndarray  # (x, z) m
    knee: np.ndarray
    toe: np.ndarray
    tube_end: np.ndarray | None = None  # telescopic shin: the tube's lower end (the slider's rest point)
    rod_top: np.ndarray | None = None  # the slider's upper end
    spring_top: np.ndarray | None = None  # the spring's fixed end in the tube
    knee_locked: bool = False
    shin_locked: bool = False


@dataclass
class Pose:
    legs: dict[str, LegPose]
    com: np.ndarray
    hip: np.ndarray


class Geometry:
    """Forward kinematics of a mechanism's model into the points :class:`SideView` draws."""

    def __init__(self, bm: BipedModel):
        self.bm = bm
        self.model = bm.model
        self.data = bm.model.createData()
        m = self.model
        self.jid = {n: m.getJointId(n) for n in bm.joint_names if m.existJointName(n)}
        self.telescopic = all(f"shin_{s}" in self.jid for s in SIDES)
        self.slider_length = 0.1  # m, the foot slider's visual length (robots/generate.py)
        # the joints the schedule ever locks (a track record has no phase names: a locked joint is at its stop)
        self.lockable = {j for p in bm.mechanism.phases for j in p.locked}
        self.phase_locks = {p.name: tuple(p.locked) for p in bm.mechanism.phases}

    def pose(self, q: np.ndarray, locked: Sequence[str] = ()) -> Pose:
        m, d = self.model, self.data
        q = np.asarray(q, dtype=float)
        com = pin.centerOfMass(m, d, q)  # runs the forward kinematics too
        pin.updateFramePlacements(m, d)
        xz = lambda p: np.array([p[0], p[2]])  # noqa: E731
        legs = {}
        for s in SIDES:
            hip = xz(d.oMi[self.jid[f"hip_{s}"]].translation)
            knee = xz(d.oMi[self.jid[f"knee_{s}"]].translation)
            toe = xz(d.oMf[self.bm.toe_frame[f"toe_{s}"]].translation)
            leg = LegPose(hip, knee, toe, knee_locked=f"knee_{s}" in locked, shin_locked=f"shin_{s}" in locked)
            if self.telescopic:
                jid = self.jid[f"shin_{s}"]
                rest = xz((d.oMi[self.jid[f"knee_{s}"]] * m.jointPlacements[jid]).translation)
                down = rest - knee
                u = down / max(float(np.linalg.norm(down)), 1e-12)
                # the tube ends where the slider's end stands at full compression: it never pierces the toe
                leg.tube_end = rest - float(m.upperPositionLimit[m.joints[jid].idx_q]) * u
                leg.rod_top = toe - self.slider_length * u
                leg.spring_top = knee + 0.03 * u
            legs[s] = leg
        return Pose(legs, xz(com), xz(d.oMi[self.jid["hip_left"]].translation))

    def locks_at(self, motion: Motion, t: float, q: np.ndarray) -> tuple[str, ...]:
        """The joints locked at time t: by the phase's name (gait files, run records), else a lockable
        joint at its stop (a tracked walk's record names no phases)."""
        if not self.lockable:
            return ()
        span = next((s for s in reversed(motion.phases) if s.t0 - 1e-12 <= t <= s.t1 + 1e-12), None)
        if span is not None and span.name in self.phase_locks:
            locked = self.phase_locks[span.name]
            if span.contacts and span.contacts[0] == "toe_right":  # the schedule is written for the left stance
                locked = tuple(_swap(j) for j in locked)
            return locked
        lo = self.model.lowerPositionLimit
        return tuple(j for j in sorted(self.lockable) if j in self.jid
                     and abs(q[self.model.joints[self.jid[j]].idx_q] - lo[self.model.joints[self.jid[j]].idx_q]) < 2e-3)


def _swap(name: str) -> str:
    return name.replace("_left", "_@").replace("_right", "_left").replace("_@", "_right")


# ---------------------------------------------------------------- footsteps and paths
def _touchdowns(motion: Motion, geo: Geometry) -> list[tuple[str, np.ndarray]]:
    out = []
    for s in SIDES:
        c = motion.contact.get(f"toe_{s}")
        if c is None or not len(c):
            continue
        starts = np.flatnonzero(c & ~np.concatenate([[False], c[:-1]]))
        for k in starts:
            out.append((s, geo.pose(motion.q[k]).legs[s].toe))
    return out


def _coil(a: np.ndarray, b: np.ndarray, turns: int = 6, width: float = 0.012) -> np.ndarray:
    """Zig-zag points of a coil spring from a to b (m), ``width`` m across."""
    d = b - a
    n = np.array([-d[1], d[0]]) / max(float(np.linalg.norm(d)), 1e-12)
    k = 2 * turns + 1
    s = np.linspace(0.0, 1.0, k + 2)
    off = np.zeros(k + 2)
    off[1:-1] = width / 2 * np.where(np.arange(k) % 2 == 0, 1.0, -1.0)
    off[1] = off[-2] = 0.0
    return a + s[:, None] * d + off[:, None] * n


# ---------------------------------------------------------------- the view
class SideView:
    """An orthographic side view of a motion on one matplotlib figure of ``size`` px.

    ``follow``: the camera follows the hip with a window ``window`` m wide (None: the height's
    metres times the aspect); else it frames the whole motion. ``com_path`` and
    ``footsteps_on`` add the CoM path and the footsteps; ``speed`` is written in the overlay.
    """

    def __init__(self, bm: BipedModel, motion: Motion, size: tuple[int, int] = (960, 540), dpi: float = 100.0,
                 follow: bool = True, window: float | None = None, com_path: bool = True, footsteps_on: bool = True,
                 force_scale: float = FORCE_SCALE, overlay: bool = True, speed: float = 1.0, title: str | None = None):
        self.bm, self.motion = bm, motion
        self.geo = Geometry(bm)
        self.size, self.dpi = (int(size[0]), int(size[1])), float(dpi)
        self.follow, self.force_scale, self.overlay, self.speed = follow, float(force_scale), overlay, float(speed)
        self.title = title if title is not None else bm.name.replace("_", " ")
        sub = motion.q[:: max(1, len(motion) // 400)]
        self.poses_path = [self.geo.pose(q) for q in list(sub) + [motion.q[-1]]]
        hips = np.array([p.hip for p in self.poses_path])
        toes = np.array([leg.toe for p in self.poses_path for leg in p.legs.values()])
        self.x_span = (float(min(hips[:, 0].min(), toes[:, 0].min())), float(max(hips[:, 0].max(), toes[:, 0].max())))
        top = float(hips[:, 1].max()) + bm.params.visual.torso_radius + (0.16 if not overlay else 0.08)
        self.z_range = (-0.09, max(top, 0.3))
        w, h = self.size
        height_m = self.z_range[1] - self.z_range[0]
        self.width_m = height_m * w / h
        if window is not None and follow:  # a narrower window: shrink z about the ground's side
            self.width_m = float(window)
            self.z_range = (self.z_range[0], self.z_range[0] + self.width_m * h / w)
        if not follow:
            need = self.x_span[1] - self.x_span[0] + 0.3
            if need > self.width_m:
                self.width_m = need
                self.z_range = (self.z_range[0], self.z_range[0] + need * h / w)
        self.px_per_m = w / self.width_m
        self.fig = plt.figure(figsize=(w / self.dpi, h / self.dpi), dpi=self.dpi)
        self.ax = self.fig.add_axes((0.0, 0.0, 1.0, 1.0))
        self.ax.set_axis_off()
        self.ax.set_xlim(0, self.width_m)
        self.ax.set_ylim(*self.z_range)
        self._dynamic: list = []
        self._static(com_path, footsteps_on)

    # ---- points to pixels
    def pt(self, metres: float) -> float:
        """A length in m as points (line widths)."""
        return metres * self.px_per_m * 72.0 / self.dpi

    def to_pixel(self, x: float, z: float) -> tuple[float, float]:
        """World (x, z) m -> image (column, row) px of the current camera (row 0 at the top)."""
        X, Y = self.ax.transData.transform((x, z))
        return float(X), float(self.size[1] - Y)

    def camera_x(self, t: float) -> float:
        """The left edge of the view at time t (s), m."""
        if self.follow:
            q, _ = self.motion.at(t)
            return float(q[self.bm.idx("base_x")]) - 0.45 * self.width_m
        return (self.x_span[0] + self.x_span[1]) / 2 - self.width_m / 2

    # ---- the static part: ground, footsteps, CoM path
    def _static(self, com_path: bool, footsteps_on: bool) -> None:
        ax = self.ax
        x0, x1 = self.x_span[0] - self.width_m, self.x_span[1] + self.width_m
        ax.add_patch(Rectangle((x0, self.z_range[0] - 1), x1 - x0, 1.0 - self.z_range[0], color=GROUND_COLOR,
                               zorder=0, lw=0))
        ax.plot([x0, x1], [0.0, 0.0], "-", color=GROUND_LINE, lw=1.2, zorder=1)
        for k in range(int(math.floor(x0 * 10)), int(math.ceil(x1 * 10)) + 1):
            major = k % 5 == 0
            ax.plot([k / 10] * 2, [0.0, -(0.018 if major else 0.009)], "-", color=GROUND_LINE, lw=1.0 if major else 0.6,
                    zorder=1)
            if major:
                ax.text(k / 10, -0.028, f"{k / 10:g} m", ha="center", va="top", fontsize=8, color="0.3", zorder=1)
        if footsteps_on:
            for s, toe in _touchdowns(self.motion, self.geo):
                ax.plot([toe[0]], [-0.004], marker="^", ms=7, color=LEG_COLORS[s], mec="white", mew=0.6, zorder=2,
                        alpha=0.8)
        if com_path:
            com = np.array([p.com for p in self.poses_path])
            ax.plot(com[:, 0], com[:, 1], "--", color=COM_COLOR, lw=0.9, alpha=0.55, zorder=3)

    # ---- one pose
    def draw_pose(self, q: np.ndarray, forces: dict[str, np.ndarray] | None, locked: Sequence[str] = (),
                  alpha: float = 1.0, arrows: bool = True, com: bool = True, z0: float = 10.0) -> list:
        """Draw the robot at q with its force arrows; returns the artists."""
        ax, geo, vis = self.ax, self.geo, self.bm.params.visual
        pose = geo.pose(q, locked)
        arts: list = []
        r_link = vis.link_radius
        for rank, s in enumerate(SIDES):
            leg, c, z = pose.legs[s], LEG_COLORS[s], z0 + 4 * rank
            lw = self.pt(2 * r_link)
            arts += ax.plot(*np.array([leg.hip, leg.knee]).T, "-", color=c, lw=lw, solid_capstyle="round",
                            alpha=alpha, zorder=z)
            if leg.tube_end is not None:  # telescopic shin: tube, slider, spring
                arts += ax.plot(*np.array([leg.knee, leg.tube_end]).T, "-", color=c, lw=self.pt(2.6 * r_link),
                                solid_capstyle="butt", alpha=0.45 * alpha, zorder=z)
                arts += ax.plot(*np.array([leg.rod_top, leg.toe]).T, "-", color="0.35", lw=self.pt(1.2 * r_link),
                                solid_capstyle="butt", alpha=alpha, zorder=z + 0.5)
                coil = _coil(leg.spring_top, leg.rod_top, width=2.0 * r_link)
                arts += ax.plot(coil[:, 0], coil[:, 1], "-", color="0.1" if not leg.shin_locked else "0.6",
                                lw=max(0.6, self.pt(0.0025)), alpha=alpha, zorder=z + 0.6)
            else:
                arts += ax.plot(*np.array([leg.knee, leg.toe]).T, "-", color=c, lw=lw, solid_capstyle="round",
                                alpha=alpha, zorder=z)
            if leg.knee_locked:
                arts += ax.plot(*leg.knee, marker="s", ms=self.pt(2.4 * r_link), color="black", alpha=alpha,
                                zorder=z + 1)
            else:
                arts += ax.plot(*leg.knee, marker="o", ms=self.pt(2.2 * r_link), mfc="white", mec=c,
                                mew=max(0.8, self.pt(0.004)), alpha=alpha, zorder=z + 1)
            arts.append(ax.add_patch(Circle(tuple(leg.toe), vis.toe_radius, color=TOE_COLORS[s], alpha=alpha,
                                            zorder=z + 1, lw=0)))
        arts.append(ax.add_patch(Circle(tuple(pose.hip), vis.torso_radius, color=TORSO_COLOR, alpha=alpha,
                                        zorder=z0 + 9, lw=0)))
        arts += ax.plot(*pose.hip, marker="o", ms=self.pt(2.4 * r_link), mfc="white", mec="0.25",
                        mew=max(0.8, self.pt(0.004)), alpha=alpha, zorder=z0 + 10)
        if com:
            arts += ax.plot(*pose.com, marker="o", ms=self.pt(0.022), mfc="white", mec=COM_COLOR, mew=1.0,
                            alpha=alpha, zorder=z0 + 11)
            arts += ax.plot(*pose.com, marker=".", ms=self.pt(0.01), color=COM_COLOR, alpha=alpha, zorder=z0 + 11)
        if arrows:
            for s in SIDES:
                f = np.asarray((forces or {}).get(f"toe_{s}", (0.0, 0.0)), dtype=float)
                arts += self._arrow(pose.legs[s].toe, f, alpha, z0 + 12)
        return arts

    def _arrow(self, toe: np.ndarray, f: np.ndarray, alpha: float, zorder: float) -> list:
        mag = float(np.hypot(*f))
        if mag < _MIN_FORCE:
            return []
        u = f / mag
        length = self.force_scale * mag
        head = min(0.025, 0.5 * length)
        tip = toe + length * u
        base = tip - head * u
        n = np.array([-u[1], u[0]])
        shaft = self.ax.plot([toe[0], base[0]], [toe[1], base[1]], "-", color=FORCE_COLOR, lw=self.pt(0.007),
                             solid_capstyle="butt", alpha=alpha, zorder=zorder)
        tri = self.ax.add_patch(Polygon([tip, base + 0.009 * n, base - 0.009 * n], closed=True, color=FORCE_COLOR,
                                        alpha=alpha, zorder=zorder, lw=0))
        return shaft + [tri]

    # ---- instants
    def phase_at(self, t: float) -> str:
        span = next((s for s in reversed(self.motion.phases) if s.t0 - 1e-12 <= t <= s.t1 + 1e-12), None)
        return span.name.replace("_", " ") if span is not None else ""

    def draw_instant(self, t: float) -> None:
        """Pose the view at time t (s): the robot, its arrows, the camera and the overlay."""
        for a in self._dynamic:
            a.remove()
        self._dynamic = []
        frame = resample_at(self.motion, np.array([float(t)]))
        q = frame.q[0]
        forces = {k: f[0] for k, f in frame.forces.items()}
        contact = {k: bool(c[0]) for k, c in frame.contact.items()}
        forces = {k: f for k, f in forces.items() if contact.get(k, True)}
        self._dynamic += self.draw_pose(q, forces, self.geo.locks_at(self.motion, t, q))
        x0 = self.camera_x(t)
        self.ax.set_xlim(x0, x0 + self.width_m)
        if self.overlay:
            speed = "" if abs(self.speed - 1.0) < 1e-9 else f"   (x{self.speed:g} speed)"
            phase = self.phase_at(t)
            self._dynamic.append(self.ax.text(
                0.012, 0.975, f"t = {t - float(self.motion.t[0]):6.3f} s{speed}\n{self.title}"
                + (f": {phase}" if phase else ""), transform=self.ax.transAxes, ha="left", va="top", fontsize=11,
                family="monospace", color="0.1", zorder=50,
                bbox=dict(boxstyle="round,pad=0.3", fc="white", ec="0.7", alpha=0.85)))

    def rgb(self) -> np.ndarray:
        """The figure as it stands, (H, W, 3) uint8."""
        self.fig.canvas.draw()
        return np.asarray(self.fig.canvas.buffer_rgba())[:, :, :3].copy()

    def render(self, t: float, path: str | Path | None = None) -> np.ndarray | Path:
        """The instant t (s) as a PNG at ``path`` (returned), or as an RGB array without a path."""
        self.draw_instant(t)
        if path is None:
            return self.rgb()
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        self.fig.savefig(path, dpi=self.dpi)
        return path

    def frames(self, fps: float = 30.0, speed: float | None = None) -> Iterator[np.ndarray]:
        """RGB frames of the whole motion at ``fps`` frames per video second; ``speed`` x real time
        (0.25: four times slower)."""
        speed = self.speed if speed is None else float(speed)
        t0, t1 = float(self.motion.t[0]), float(self.motion.t[-1])
        for t in frame_times(t0, t1, fps / speed):
            yield self.render(float(t))

    def n_frames(self, fps: float = 30.0, speed: float | None = None) -> int:
        speed = self.speed if speed is None else float(speed)
        return len(frame_times(float(self.motion.t[0]), float(self.motion.t[-1]), fps / speed))

    def close(self) -> None:
        plt.close(self.fig)

    def __enter__(self) -> "SideView":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


# ---------------------------------------------------------------- outputs
def side_png(bm: BipedModel, motion: Motion, path: str | Path, t: float | None = None,
             size: tuple[int, int] = (960, 540), **kw) -> Path:
    """PNG of the instant t (s; default the first sample) of the side view."""
    with SideView(bm, motion, size=size, **kw) as view:
        out = view.render(float(motion.t[0]) if t is None else float(t), path)
        assert isinstance(out, Path)
        return out


def write_video(frames: Iterator[np.ndarray], path: str | Path, fps: float = 30.0) -> Path:
    """Encode RGB frames: ``.mp4`` (H.264, yuv420p, by imageio-ffmpeg's own ffmpeg) or ``.gif``
    (Pillow, looping). Returns the path."""
    import imageio.v2 as imageio

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    suffix = path.suffix.lower()
    if suffix == ".gif":
        from PIL import Image

        images = [Image.fromarray(f) for f in frames]
        if not images:
            raise ValueError("no frames to write")
        # one shared palette keeps the GIF small and its colours steady
        pal = images[0].quantize(colors=128, method=Image.Quantize.MEDIANCUT)
        q = [im.quantize(palette=pal, dither=Image.Dither.NONE) for im in images]
        q[0].save(path, save_all=True, append_images=q[1:], duration=int(round(1000.0 / fps)), loop=0,
                  optimize=False, disposal=1)
        return path
    if suffix not in (".mp4", ".m4v", ".mov", ".mkv", ".webm"):
        raise ValueError(f"{path}: the video must be .mp4 or .gif")
    tmp = path.with_name(path.name + ".part" + suffix)
    writer = imageio.get_writer(tmp, format="FFMPEG", mode="I", fps=fps, codec="libx264" if suffix != ".webm"
                                else "libvpx-vp9", pixelformat="yuv420p", macro_block_size=2, quality=8,
                                ffmpeg_log_level="error")
    try:
        for f in frames:
            writer.append_data(f)
    finally:
        writer.close()
    tmp.replace(path)
    return path


def video(bm: BipedModel, motion: Motion, path: str | Path, fps: float = 30.0, speed: float = 1.0,
          size: tuple[int, int] = (960, 540), **kw) -> tuple[Path, int]:
    """The motion as a video (MP4 or GIF) of the following side view; returns (path, frames)."""
    with SideView(bm, motion, size=size, speed=speed, **kw) as view:
        n = view.n_frames(fps)
        return write_video(view.frames(fps), path, fps), n


def step_window(motion: Motion, step: int | None = 0) -> tuple[float, float]:
    """[t0, t1] (s) of one step of the motion (None: the whole motion). A run record or gait file
    numbers its steps; a tracked walk's steps run from one touch-down to the next."""
    t_first, t_last = float(motion.t[0]), float(motion.t[-1])
    if step is None:
        return t_first, t_last
    steps = sorted({s.step for s in motion.phases})
    if len(steps) > 1 or (motion.phases and motion.phases[0].name != "tracked walk"):
        spans = [s for s in motion.phases if s.step == step]
        if not spans:
            raise ValueError(f"{motion.source}: no step {step} (steps {', '.join(map(str, steps))})")
        return min(s.t0 for s in spans), max(s.t1 for s in spans)
    downs = []
    for c in motion.contact.values():
        on = np.asarray(c, bool)
        downs += [float(motion.t[k]) for k in np.flatnonzero(on[1:] & ~on[:-1]) + 1]
    bounds = [t_first] + sorted(t for t in downs if t_first + 0.02 < t < t_last - 0.02) + [t_last]
    if step >= len(bounds) - 1:
        raise ValueError(f"{motion.source}: no step {step} (the walk has {len(bounds) - 1} steps, from 0)")
    return bounds[step], bounds[step + 1]


def filmstrip(bm: BipedModel, motion: Motion, path: str | Path, n: int = 7, step: int | None = 0,
              t_range: tuple[float, float] | None = None, size: tuple[int, int] | None = None, dpi: float = 100.0,
              arrows: bool = True) -> Path:
    """One step as ``n`` overlaid instants, older ones lighter, each labelled with its time; the
    CoM path, footsteps and (for each instant) the ground-force arrows. PNG, SVG or PDF by suffix."""
    t0, t1 = t_range if t_range is not None else step_window(motion, step)
    sub = resample_at(motion, np.linspace(t0, t1, 200))
    if size is None:  # the height fixed, the width that of the step's span (plus a margin)
        geo = Geometry(bm)
        xs = [p for q in sub.q[::10] for p in (geo.pose(q).hip[0], *(leg.toe[0] for leg in geo.pose(q).legs.values()))]
        top = float(np.max(sub.q[:, bm.idx("base_z")])) + bm.params.visual.torso_radius + 0.16
        height_px = 520
        width_px = int(round(height_px * (max(xs) - min(xs) + 0.35) / (max(top, 0.3) + 0.09)))
        size = (max(width_px, 640), height_px)
    with SideView(bm, sub, size=size, dpi=dpi, follow=False, overlay=False) as view:
        ax = view.ax
        x_mid = (view.x_span[0] + view.x_span[1]) / 2
        ax.set_xlim(x_mid - view.width_m / 2, x_mid + view.width_m / 2)
        times = np.linspace(t0, t1, max(2, n))
        last_label = -math.inf
        for rank, t in enumerate(times):
            frame = resample_at(motion, np.array([t]))
            q = frame.q[0]
            forces = {k: f[0] for k, f in frame.forces.items() if bool(frame.contact.get(k, np.ones(1, bool))[0])}
            alpha = 0.3 + 0.7 * rank / (len(times) - 1)
            view.draw_pose(q, forces, view.geo.locks_at(motion, t, q), alpha=alpha, arrows=arrows,
                           com=rank == len(times) - 1, z0=10.0 + 20 * rank)
            hip = view.geo.pose(q).hip
            if hip[0] - last_label < 0.045 and rank != len(times) - 1:
                continue  # labels that would overlap: the next one says it
            last_label = hip[0]
            ax.text(hip[0], hip[1] + bm.params.visual.torso_radius + 0.012, f"{(t - t0) * 1000:.0f} ms", ha="center",
                    va="bottom", fontsize=8, color="0.2", alpha=max(alpha, 0.6))
        ax.text(0.01, 0.985, f"{bm.name.replace('_', ' ')}: one step, {t1 - t0:.3f} s, {len(times)} instants (older "
                "lighter)\ndashed: CoM path; triangles: footsteps\n"
                f"green: ground force ({view.force_scale * 1000:g} mm/N)"
                + ("; black square: locked knee" if view.geo.lockable & {"knee_left", "knee_right"} else "")
                + ("; coil: springy shin" if view.geo.telescopic else ""),
                transform=ax.transAxes, ha="left", va="top", fontsize=9, linespacing=1.4)
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        view.fig.savefig(path, dpi=dpi)
        return path
