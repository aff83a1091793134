"""Meshcat scene of a mechanism: the robot, the ground and the ground-force arrows; live or exported.

The robot is drawn by Pinocchio's :class:`pinocchio.visualize.MeshcatVisualizer` from the
mechanism's URDF (the string of :func:`biped.dynamics.model.load_model`, so a ``--params`` robot
is drawn with its own sizes; the visuals are URDF primitives: cylinders, spheres, boxes, coloured
by the URDF materials, left leg blue, right leg red). Added to it:

- the ground: a thin light box whose top face is the plane z = 0, with a tick every 0.1 m;
- one arrow per toe for the ground's force on it, drawn in front of the legs (the robot is
  planar: only its x and z mean anything): a shaft from the toe along (f_x, f_z) of
  length ``force_scale * |f|`` (m per N, default 0.004: the robot's weight, 40 N, is 0.16 m),
  and a cone head; hidden while the toe is off the ground;
- a camera looking at the x-z plane from the robot's right (-y), x to the right, z up.

A :class:`RobotScene` needs a meshcat server. By default it starts its own
(``meshcat.Visualizer()``: a zmq + web server subprocess on 127.0.0.1; offline is fine) and
:meth:`RobotScene.close` ends it; ``zmq_url`` connects to a running ``meshcat-server`` instead.

Exports: :meth:`RobotScene.write_html` writes the scene, with the motion as a meshcat animation
(``meshcat.animation.Animation`` + ``set_animation``, looping), as one self-contained HTML file
(``static_html()``: meshcat's viewer script is inlined and the scene is embedded as data: URLs;
the file loads nothing from the network). :meth:`RobotScene.play` plays a motion in the live
viewer at real speed, looping.
"""

from __future__ import annotations

import math
import time
import warnings
from pathlib import Path
from typing import Callable

with warnings.catch_warnings():  # meshcat 0.3's server module imports a deprecated pyzmq module
    warnings.simplefilter("ignore", DeprecationWarning)
    import meshcat
import meshcat.geometry as mg
import numpy as np
import pinocchio as pin
import zmq
from meshcat.animation import Animation
from pinocchio.visualize import MeshcatVisualizer

from biped.dynamics.model import BipedModel
from biped.viz.trajectory import DEFAULT_FPS, Motion, resample

ROOT = "biped"  # meshcat node of the robot
FORCE_SCALE = 0.004  # m per N, arrow length of a ground force
FORCE_COLOR = 0x2E9E3F  # green
GROUND_COLOR = 0xD8D8D0
TICK_COLOR = 0x8A8A80
_MIN_FORCE = 1e-3  # N, arrows of smaller forces are hidden
_HIDDEN = 1e-6  # scale of a hidden arrow
_SHAFT_RADIUS = 0.004  # m
_HEAD_LENGTH = 0.025  # m
_HEAD_RADIUS = 0.01  # m


def visual_model(bm: BipedModel) -> pin.GeometryModel:
    """The URDF's visual geometries (primitives) attached to ``bm.model``."""
    return pin.buildGeomFromUrdfString(bm.model, bm.urdf, pin.GeometryType.VISUAL)


def _y_to(direction: np.ndarray) -> np.ndarray:
    """Rotation (3x3) taking the local +y axis (meshcat's cylinder axis) to a unit direction."""
    d = direction / np.linalg.norm(direction)
    y = np.array([0.0, 1.0, 0.0])
    c = float(np.dot(y, d))
    if c < -1.0 + 1e-12:
        return np.diag([1.0, -1.0, -1.0])  # half turn about x
    axis = np.cross(y, d)
    s = np.linalg.norm(axis)
    if s < 1e-12:
        return np.eye(3)
    return pin.AngleAxis(math.atan2(s, c), axis / s).matrix()


def arrow_transforms(toe: np.ndarray, force: np.ndarray, scale: float = FORCE_SCALE) -> tuple[np.ndarray, np.ndarray]:
    """4x4 transforms of an arrow's shaft and head for a force (f_x, f_z) N at a toe (x, y, z) m.

    The shaft is a unit cylinder along local y from 0 to 1, scaled to the arrow's length; the
    head sits at the shaft's tip. A force below 1 mN gives (near-)zero scales: a hidden arrow.
    """
    f = np.array([force[0], 0.0, force[1]], dtype=float)
    mag = float(np.linalg.norm(f))
    shaft, head = np.eye(4), np.eye(4)
    if mag < _MIN_FORCE:
        shaft[:3, :3] = head[:3, :3] = _HIDDEN * np.eye(3)
        shaft[:3, 3] = head[:3, 3] = toe
        return shaft, head
    R = _y_to(f)
    length = scale * mag
    shaft[:3, :3] = R @ np.diag([1.0, length, 1.0])
    shaft[:3, 3] = toe
    head[:3, :3] = R
    head[:3, 3] = toe + length * f / mag
    return shaft, head


class RobotScene:
    """A meshcat scene with one mechanism, the ground, ground-force arrows and a side camera.

    Use as a context manager (or call :meth:`close`) so a server started here is ended.
    ``force_scale`` is the arrow length per newton (m/N); ``timeout`` (s) bounds the wait for
    each answer of the server; ``background`` is the (top, bottom) RGB gradient, 0..1.
    """

    def __init__(self, bm: BipedModel, vis: meshcat.Visualizer | None = None, zmq_url: str | None = None,
                 force_scale: float = FORCE_SCALE, timeout: float = 60.0,
                 background: tuple = ((1.0, 1.0, 1.0), (0.86, 0.89, 0.93))):
        self.bm = bm
        self.force_scale = float(force_scale)
        self._own_server = vis is None and zmq_url is None
        self.vis = vis if vis is not None else meshcat.Visualizer(zmq_url=zmq_url)
        # a server that stops answering raises zmq.Again instead of blocking forever
        self.vis.window.zmq_socket.setsockopt(zmq.RCVTIMEO, int(1000 * timeout))
        self.viz = MeshcatVisualizer(bm.model, None, visual_model(bm))
        self.viz.initViewer(viewer=self.vis)
        self.viz.loadViewerModel(rootNodeName=ROOT)
        self.data = self.viz.data
        self.toes = tuple(bm.toe_frame)
        self.animated = False  # an animation is loaded (exports of one instant drop it)
        self.vis["/Grid"].set_property("visible", False)
        self.vis["/Axes"].set_property("visible", False)
        self.vis["/Background"].set_property("top_color", list(background[0]))
        self.vis["/Background"].set_property("bottom_color", list(background[1]))
        self._ground()
        self._arrows()
        self.display(pin.neutral(bm.model))

    # ---- scene elements ------------------------------------------------------------------
    def _ground(self, x_range: tuple[float, float] = (-2.0, 4.0), depth: float = 0.24, thickness: float = 0.01) -> None:
        g = self.vis["ground"]
        length = x_range[1] - x_range[0]
        g["plane"].set_object(mg.Box([length, depth, thickness]), mg.MeshLambertMaterial(color=GROUND_COLOR))
        T = np.eye(4)
        T[:3, 3] = [(x_range[0] + x_range[1]) / 2, 0.0, -thickness / 2]
        g["plane"].set_transform(T)
        # ticks every 0.1 m on the side facing the camera, so the advance can be read
        mat = mg.MeshLambertMaterial(color=TICK_COLOR)
        for k in range(int(round(x_range[0] * 10)), int(round(x_range[1] * 10)) + 1):
            node = g[f"ticks/{k}"]
            node.set_object(mg.Box([0.006 if k % 10 == 0 else 0.003, 0.002, 0.02 if k % 10 == 0 else 0.012]), mat)
            T = np.eye(4)
            T[:3, 3] = [k / 10, -depth / 2 - 0.001, -0.006]
            node.set_transform(T)

    def _arrows(self) -> None:
        mat = mg.MeshLambertMaterial(color=FORCE_COLOR)
        for toe in self.toes:
            shaft = self.vis[f"forces/{toe}/shaft"]
            shaft["geom"].set_object(mg.Cylinder(1.0, _SHAFT_RADIUS), mat)
            T = np.eye(4)
            T[1, 3] = 0.5  # the unit cylinder spans local y in [0, 1]
            shaft["geom"].set_transform(T)
            head = self.vis[f"forces/{toe}/head"]
            head["geom"].set_object(mg.Cylinder(_HEAD_LENGTH, radiusTop=0.0, radiusBottom=_HEAD_RADIUS), mat)
            T = np.eye(4)
            T[1, 3] = _HEAD_LENGTH / 2
            head["geom"].set_transform(T)

    # ---- poses ---------------------------------------------------------------------------
    def _toe_positions(self, q: np.ndarray) -> dict[str, np.ndarray]:
        pin.forwardKinematics(self.bm.model, self.data, q)
        pin.updateFramePlacements(self.bm.model, self.data)
        return {toe: self.data.oMf[fid].translation.copy() for toe, fid in self.bm.toe_frame.items()}

    def _pose(self, target, q: np.ndarray, forces: dict[str, np.ndarray] | None) -> None:
        """Place the robot and the arrows at q on ``target`` (the live viewer or an animation frame)."""
        self.viz.viewer = target
        try:
            self.viz.display(np.asarray(q, dtype=float))
        finally:
            self.viz.viewer = self.vis
        toes = self._toe_positions(np.asarray(q, dtype=float))
        forces = forces or {}
        y_front = -(self.bm.params.visual.hip_half_width + 0.04)  # arrows in front of both legs
        for toe in self.toes:
            at = np.array([toes[toe][0], y_front, toes[toe][2]])
            shaft, head = arrow_transforms(at, np.asarray(forces.get(toe, (0.0, 0.0))), self.force_scale)
            for part, T in (("shaft", shaft), ("head", head)):
                node = target[f"forces/{toe}/{part}"]
                if target is self.vis:
                    node.set_transform(T)
                else:  # an animation track holds position + quaternion of a rigid transform: scale apart
                    rigid, scale = _split_scale(T)
                    node.set_transform(rigid)
                    node.set_property("scale", "vector3", scale)

    def display(self, q: np.ndarray, forces: dict[str, np.ndarray] | None = None) -> None:
        """Show the robot at q (model joint order) with the ground forces {toe: (f_x, f_z) N}."""
        q, _ = self.bm.check_state(q)
        self._pose(self.vis, q, forces)

    def show_instant(self, motion: Motion, t: float) -> None:
        """Show the motion's pose and forces at time t (s)."""
        q, forces = motion.at(t)
        self.display(q, forces)

    # ---- camera --------------------------------------------------------------------------
    def set_camera(self, target: tuple[float, float, float], distance: float, fov: float = 30.0) -> None:
        """Look at ``target`` (world, m) from ``distance`` m on the -y side: x right, z up. fov in degrees.

        meshcat 0.3's orbit controls always aim at the viewer's origin, so the scene (everything
        under the ``/meshcat`` node) is shifted by -target instead of moving the camera's aim.
        """
        T = np.eye(4)
        T[:3, 3] = -np.asarray(target, dtype=float)
        self.vis.set_transform(T)
        # the camera's parent is rotated +90 deg about x (three.js is y-up): local (0, 0, d) = world (0, -d, 0)
        cam = self.vis["/Cameras/default/rotated/<object>"]
        cam.set_property("position", [0.0, 0.0, float(distance)])
        cam.set_property("fov", float(fov))

    def frame(self, motion: Motion, aspect: float = 16 / 9, fov: float = 30.0, margin: float = 0.12) -> None:
        """Point the camera so the whole motion (hip path, toes, a ground strip) is in view."""
        ix, iz = self.bm.idx("base_x"), self.bm.idx("base_z")
        pts = []
        for q in motion.q[:: max(1, len(motion) // 50)].tolist() + [motion.q[-1].tolist()]:
            toes = self._toe_positions(np.asarray(q))
            pts += [(q[ix], q[iz] + 0.05)] + [(p[0], p[2]) for p in toes.values()]
        pts = np.asarray(pts)
        x0, x1 = float(pts[:, 0].min()) - margin, float(pts[:, 0].max()) + margin
        z0, z1 = min(0.0, float(pts[:, 1].min())) - margin / 2, float(pts[:, 1].max()) + margin / 2
        half = math.tan(math.radians(fov) / 2)
        distance = max((z1 - z0) / (2 * half), (x1 - x0) / (2 * half * aspect))
        self.set_camera(((x0 + x1) / 2, 0.0, (z0 + z1) / 2), distance + self.bm.params.visual.hip_half_width, fov)

    # ---- animation and export ------------------------------------------------------------
    def animation(self, motion: Motion, fps: float = DEFAULT_FPS) -> Animation:
        """A meshcat animation of the motion resampled at ``fps`` frames/s (real speed)."""
        frames = resample(motion, fps) if len(motion) > 1 else motion
        anim = Animation(default_framerate=fps)
        for k in range(len(frames)):
            with anim.at_frame(self.vis, k) as frame:
                self._pose(frame, frames.q[k], {toe: f[k] for toe, f in frames.forces.items()})
        return anim

    def set_animation(self, motion: Motion, fps: float = DEFAULT_FPS, loop: bool = True, play: bool = True) -> None:
        """Load the motion into the viewer as its animation (looping forever unless ``loop`` is False)."""
        self.animated = True
        self.vis.set_animation(self.animation(motion, fps), play=play, repetitions=math.inf if loop else 1)

    def clear_animation(self) -> None:
        """Drop the viewer's animation (the scene then stands at its last displayed pose)."""
        if self.animated:
            self.vis.set_animation(Animation(), play=False)
            self.animated = False

    def static_html(self) -> str:
        """The whole scene as one self-contained HTML page (meshcat's viewer script inlined)."""
        return self.vis.static_html()

    def write_html(self, path: str | Path, motion: Motion | None = None, fps: float = DEFAULT_FPS) -> Path:
        """Write the scene (framed on the motion, which plays in a loop if given) as one HTML file."""
        path = Path(path)
        if motion is not None:
            self.frame(motion)
            self.display(motion.q[0], {toe: f[0] for toe, f in motion.forces.items()})
            if len(motion) > 1:
                self.set_animation(motion, fps)
        from biped.control.formats.jsonio import write_text_atomic

        write_text_atomic(path, self.static_html())
        return path

    # ---- live playback -------------------------------------------------------------------
    def url(self) -> str:
        return self.vis.url()

    def play(self, motion: Motion, fps: float = DEFAULT_FPS, loop: bool = True, speed: float = 1.0,
             pause: float = 0.5, on_frame: Callable[[int, float], None] | None = None,
             max_loops: int | None = None) -> int:
        """Play the motion in the live viewer at ``speed`` x real time; loop until Ctrl-C (or max_loops).

        Returns the number of frames shown. ``pause`` s of stillness separate the loops.
        """
        frames = resample(motion, fps)
        shown, loops = 0, 0
        try:
            while True:
                start = time.perf_counter()
                for k in range(len(frames)):
                    self.display(frames.q[k], {toe: f[k] for toe, f in frames.forces.items()})
                    shown += 1
                    if on_frame:
                        on_frame(k, float(frames.t[k]))
                    wait = start + (frames.t[k] - frames.t[0]) / speed + 1.0 / fps - time.perf_counter()
                    if wait > 0:
                        time.sleep(wait)
                loops += 1
                if not loop or (max_loops is not None and loops >= max_loops):
                    return shown
                time.sleep(pause)
        except KeyboardInterrupt:
            return shown

    def close(self) -> None:
        """End the meshcat server this scene started (nothing for a server given by zmq_url / vis)."""
        proc = getattr(self.vis.window, "server_proc", None) if self._own_server else None
        if proc is not None and proc.poll() is None:
            proc.kill()
            proc.wait()
        if self._own_server:
            self.vis.window.zmq_socket.close(linger=0)

    def __enter__(self) -> "RobotScene":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _split_scale(T: np.ndarray) -> tuple[np.ndarray, list[float]]:
    """A transform R diag(s) + p -> (the rigid transform R + p, s)."""
    scale = [float(np.linalg.norm(T[:3, k])) for k in range(3)]
    rigid = T.copy()
    rigid[:3, :3] = T[:3, :3] / np.asarray(scale)
    return rigid, scale
