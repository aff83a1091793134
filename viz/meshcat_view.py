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
- white balls at the hips and knees, and for a telescopic shin (springy_shin, semi_telescopic)
  a shorter, wider tube with the foot slider showing below it and a coil spring (a line) from the
  slider's top into the tube, so a springy shin no longer looks like a rigid one;
- a near-orthographic camera (:data:`ORTHO_FOV` degrees from far away) looking at the x-z plane
  from the robot's right (-y), x to the right, z up: the robot is planar, so there is no
  perspective to mislead (an arrow in front of the legs is drawn from its toe's own pixel, a
  swing toe 2.5 cm up is drawn 2.5 cm above the ground line). A motion longer than the view
  is followed: the exported animation moves the scene under the camera with the hip;
- a ground spanning the motion (:meth:`RobotScene.frame` lays it 2 m beyond either end).

The offline HTML (:meth:`RobotScene.write_html`) is titled by what it shows and has a play /
pause button, a time slider, the speed and the time with the phase's name always in view at the
bottom of the window (:mod:`biped.viz.html_controls`). For pictures that need no browser, and
for video, see :mod:`biped.viz.side_view`.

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
from biped.viz.trajectory import DEFAULT_FPS, Motion, resample, toe_force_columns

ROOT = "biped"  # meshcat node of the robot
FORCE_SCALE = 0.004  # m per N, arrow length of a ground force
FORCE_COLOR = 0x2E9E3F  # green
GROUND_COLOR = 0xD8D8D0
JOINT_COLOR = 0xF4F4F4
ORTHO_FOV = 1.5  # degrees: the near-orthographic side camera's field of view
TICK_COLOR = 0x8A8A80
_MIN_FORCE = 1e-3  # N, arrows of smaller forces are hidden
_HIDDEN = 1e-6  # scale of a hidden arrow
_SHAFT_RADIUS = 0.004  # m
_HEAD_LENGTH = 0.025  # m
_HEAD_RADIUS = 0.01  # m


def visual_model(bm: BipedModel) -> pin.GeometryModel:
    """The URDF's visual geometries (primitives) attached to ``bm.model``.

    A telescopic shin's lower leg is redrawn as a wider tube that ends where the foot slider's top
    stands at full compression, so the slider (thinner, grey) shows below it and slides in and
    out with the shin joint (in the URDF both have the lower leg's length and the slider hides
    inside)."""
    gm = pin.buildGeomFromUrdfString(bm.model, bm.urdf, pin.GeometryType.VISUAL)
    m = bm.model
    for side in ("left", "right"):
        if not m.existJointName(f"shin_{side}"):
            continue
        jid = m.getJointId(f"shin_{side}")
        length = float(np.linalg.norm(m.jointPlacements[jid].translation))
        tube = length - float(m.upperPositionLimit[m.joints[jid].idx_q])
        for obj in gm.geometryObjects:
            if obj.name.startswith(f"lower_leg_{side}") and hasattr(obj.geometry, "halfLength"):
                import coal

                obj.geometry = coal.Cylinder(1.4 * float(obj.geometry.radius), tube)
                obj.placement = pin.SE3(obj.placement.rotation, np.array([0.0, 0.0, -tube / 2]))
                obj.meshColor = np.array([*obj.meshColor[:3], 0.55])
    return gm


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
        from biped.viz.side_view import Geometry

        self.geometry = Geometry(bm)
        self.ground_range = (-2.0, 4.0)
        self.camera_half_height = 0.4  # m, half the orthographic view's height
        self.title = f"{bm.name}"
        self.phase_spans: list[tuple[float, float, str]] = []
        self._ground()
        self._arrows()
        self._joints()
        self.display(pin.neutral(bm.model))

    # ---- scene elements ------------------------------------------------------------------
    def _joints(self) -> None:
        """White balls at the hips and knees (in front of each leg) and a coil spring per telescopic shin."""
        r = 1.5 * self.bm.params.visual.link_radius
        mat = mg.MeshLambertMaterial(color=JOINT_COLOR)
        for side in ("left", "right"):
            for j in ("hip", "knee"):
                self.vis[f"joints/{j}_{side}"].set_object(mg.Sphere(r), mat)
            if self.geometry.telescopic:
                self.vis[f"springs/{side}"].set_object(mg.Line(mg.PointsGeometry(_unit_coil()),
                                                               mg.LineBasicMaterial(color=0x111111, linewidth=2)))

    def _ground(self, x_range: tuple[float, float] | None = None, depth: float = 0.24, thickness: float = 0.05) -> None:
        """The ground: a box whose top face is z = 0 over ``x_range`` (m; default the scene's
        ``ground_range``, which :meth:`frame` sets to span the motion), a tick every 0.1 m."""
        x_range = self.ground_range if x_range is None else x_range
        self.ground_range = x_range
        self.vis["ground"].delete()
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
            T[:3, 3] = [k / 10, -depth / 2 - 0.001, -0.006 if k % 10 else -0.01]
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
        q = np.asarray(q, dtype=float)
        toes = self._toe_positions(q)
        forces = forces or {}
        hw = self.bm.params.visual.hip_half_width
        # the arrows in front of both legs: in the orthographic side view a depth offset moves no
        # pixel, so each arrow is drawn from its toe's own pixel and nothing hides it
        y_front = -(hw + 0.04)

        def put(name: str, T: np.ndarray) -> None:
            node = target[name]
            if target is self.vis:
                node.set_transform(T)
            else:  # an animation track holds position + quaternion of a rigid transform: scale apart
                rigid, scale = _split_scale(T)
                node.set_transform(rigid)
                node.set_property("scale", "vector3", scale)

        for toe in self.toes:
            at = np.array([toes[toe][0], y_front, toes[toe][2]])
            shaft, head = arrow_transforms(at, np.asarray(forces.get(toe, (0.0, 0.0))), self.force_scale)
            put(f"forces/{toe}/shaft", shaft)
            put(f"forces/{toe}/head", head)
        pose = self.geometry.pose(q)
        for side, y in (("left", hw), ("right", -hw)):
            leg = pose.legs[side]
            for j, p in (("hip", leg.hip), ("knee", leg.knee)):
                T = np.eye(4)
                T[:3, 3] = [p[0], y - 0.015, p[1]]
                put(f"joints/{j}_{side}", T)
            if self.geometry.telescopic:
                a, b = leg.rod_top, leg.spring_top
                d = np.array([b[0] - a[0], 0.0, b[1] - a[1]])
                T = np.eye(4)
                T[:3, :3] = _y_to(d) @ np.diag([1.0, max(float(np.linalg.norm(d)), 1e-6), 1.0])
                T[:3, 3] = [a[0], y - 0.02, a[1]]
                put(f"springs/{side}", T)

    def display(self, q: np.ndarray, forces: dict[str, np.ndarray] | None = None) -> None:
        """Show the robot at q (model joint order) with the ground forces {toe: (f_x, f_z) N}."""
        q, _ = self.bm.check_state(q)
        self._pose(self.vis, q, forces)

    def show_instant(self, motion: Motion, t: float) -> None:
        """Show the motion's pose and forces at time t (s)."""
        q, forces = motion.at(t)
        self.display(q, forces)

    # ---- camera --------------------------------------------------------------------------
    def set_camera(self, target: tuple[float, float, float], distance: float | None = None, fov: float = 30.0,
                   orthographic: bool = True, half_height: float | None = None, aspect: float = 16 / 9) -> None:
        """Look at ``target`` (world, m) from the -y side: x right, z up.

        ``orthographic`` (default): a side view without visible perspective showing
        ``half_height`` m above and below the target: a camera of :data:`ORTHO_FOV` degrees
        from far away (at 15 m a depth offset of 0.1 m, the arrows' in front of the legs, moves a
        point by less than 1 % of its distance from the view's centre; one metre is the same on
        both axes whatever the window's shape); else a perspective camera of ``fov`` degrees at
        ``distance`` m. meshcat 0.3's orbit controls always aim at the viewer's origin, so the
        scene (everything under the ``/meshcat`` node) is shifted by -target instead of moving the
        camera's aim.
        """
        if orthographic:
            h = float(half_height if half_height is not None else self.camera_half_height)
            self.camera_half_height = h
            fov = ORTHO_FOV
            distance = h / math.tan(math.radians(fov) / 2)
        T = np.eye(4)
        T[:3, 3] = -np.asarray(target, dtype=float)
        self.vis.set_transform(T)
        # the camera's parent is rotated +90 deg about x (three.js is y-up): local (0, 0, d) = world (0, -d, 0)
        cam = self.vis["/Cameras/default/rotated/<object>"]
        cam.set_property("position", [0.0, 0.0, float(distance)])
        cam.set_property("fov", float(fov))
        cam.set_property("far", float(4 * distance + 100))

    def frame(self, motion: Motion, aspect: float = 16 / 9, fov: float = 30.0, margin: float = 0.12,
              follow: bool | None = None) -> None:
        """Point the orthographic camera at the motion and lay the ground under all of it.

        ``follow`` (default: for a motion longer than about one robot height): the view is as
        tall as the robot's height plus margins and follows the hip (the animation moves the
        scene); else the whole motion (hip path, toes, a ground strip) is framed."""
        ix, iz = self.bm.idx("base_x"), self.bm.idx("base_z")
        xs = np.concatenate([motion.q[:, ix], [motion.q[0, ix]]])
        self._ground((float(xs.min()) - 2.0, float(xs.max()) + 2.0))
        height = float(motion.q[:, iz].max()) + self.bm.params.visual.torso_radius + 0.1
        if follow is None:
            follow = float(xs.max() - xs.min()) > 0.6 * height * aspect
        self.follow = bool(follow)
        if self.follow:
            half = (height + 0.1) / 2
            self.set_camera((float(motion.q[0, ix]), 0.0, half - 0.1), 2.0, orthographic=True, half_height=half,
                            aspect=aspect)
            return
        ix, iz = self.bm.idx("base_x"), self.bm.idx("base_z")
        pts = []
        for q in motion.q[:: max(1, len(motion) // 50)].tolist() + [motion.q[-1].tolist()]:
            toes = self._toe_positions(np.asarray(q))
            pts += [(q[ix], q[iz] + 0.05)] + [(p[0], p[2]) for p in toes.values()]
        pts = np.asarray(pts)
        x0, x1 = float(pts[:, 0].min()) - margin, float(pts[:, 0].max()) + margin
        z0, z1 = min(0.0, float(pts[:, 1].min())) - margin / 2, float(pts[:, 1].max()) + margin / 2
        half_h = max((z1 - z0) / 2, (x1 - x0) / (2 * aspect))
        self.set_camera(((x0 + x1) / 2, 0.0, (z0 + z1) / 2), 2.0, orthographic=True, half_height=half_h, aspect=aspect)

    def aim_at(self, motion: Motion, t: float) -> None:
        """A following camera: aim at the hip of time t (s) (nothing for a framed whole motion)."""
        if getattr(self, "follow", False):
            self.aim_at_hip(motion.at(t)[0])

    def aim_at_hip(self, q: np.ndarray) -> None:
        """Move the following camera to the hip of q (model joint order)."""
        T = np.eye(4)
        T[:3, 3] = [-float(q[self.bm.idx("base_x")]), 0.0, -(self.camera_half_height - 0.1)]
        self.vis.set_transform(T)

    def follow_run(self, q0: np.ndarray, x_range: tuple[float, float]) -> None:
        """Set up the view of a run in progress (:class:`LiveRun`): the ground over ``x_range`` (m),
        the orthographic camera as tall as the robot plus margins, following the hip from q0."""
        self._ground((float(x_range[0]), float(x_range[1])))
        height = float(q0[self.bm.idx("base_z")]) + self.bm.params.visual.torso_radius + 0.1
        half = (height + 0.1) / 2
        self.follow = True
        self.set_camera((float(q0[self.bm.idx("base_x")]), 0.0, half - 0.1), 2.0, orthographic=True, half_height=half)

    # ---- animation and export ------------------------------------------------------------
    def animation(self, motion: Motion, fps: float = DEFAULT_FPS) -> Animation:
        """A meshcat animation of the motion resampled at ``fps`` frames/s (real speed)."""
        frames = resample(motion, fps) if len(motion) > 1 else motion
        anim = Animation(default_framerate=fps)
        ix = self.bm.idx("base_x")
        z_aim = self.camera_half_height - 0.1
        for k in range(len(frames)):
            with anim.at_frame(self.vis, k) as frame:
                self._pose(frame, frames.q[k], {toe: f[k] for toe, f in frames.forces.items()})
                if getattr(self, "follow", False):  # the camera follows the hip: the scene moves under it
                    T = np.eye(4)
                    T[:3, 3] = [-float(frames.q[k, ix]), 0.0, -z_aim]
                    frame.set_transform(T)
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

    def static_html(self, controls: bool = False, duration: float = 0.0) -> str:
        """The whole scene as one self-contained HTML page (meshcat's viewer script inlined), titled
        by what it shows; ``controls``: with a play button, a time slider and the time (and phase)
        always visible at the bottom of the window."""
        from biped.viz.html_controls import controls_html, with_title

        html = with_title(self.vis.static_html(), self.title)
        extra = controls_html(duration, self.phase_spans, self.camera_half_height, controls)
        return html.replace("</body>", extra + "</body>", 1) if "</body>" in html else html + extra

    def write_html(self, path: str | Path, motion: Motion | None = None, fps: float = DEFAULT_FPS,
                   aspect: float = 16 / 9, com_path: bool = True, footsteps: bool = True) -> Path:
        """Write the scene (framed on the motion, which plays in a loop if given) as one HTML file."""
        from biped.control.formats.jsonio import write_text_atomic

        path = Path(path)
        duration = 0.0
        if motion is not None:
            self.describe(motion)
            self.frame(motion, aspect=aspect)
            self.markers(motion, com_path, footsteps)
            self.display(motion.q[0], {toe: f[0] for toe, f in motion.forces.items()})
            if len(motion) > 1:
                self.set_animation(motion, fps)
                duration = motion.duration
        path.parent.mkdir(parents=True, exist_ok=True)
        write_text_atomic(path, self.static_html(controls=motion is not None and len(motion) > 1, duration=duration))
        return path

    def markers(self, motion: Motion, com_path: bool = True, footsteps: bool = True) -> None:
        """The CoM path (a black line in front of the robot) and the footsteps (a small flat marker
        in the leg's colour where each toe touched down) of the motion; either may be left out."""
        from biped.viz.side_view import _touchdowns

        self.vis["markers"].delete()
        if len(motion) < 2:
            return
        y = -(self.bm.params.visual.hip_half_width + 0.05)
        if com_path:
            sub = motion.q[:: max(1, len(motion) // 400)]
            pts = np.array([[p.com[0], y, p.com[1]] for p in (self.geometry.pose(q) for q in sub)]).T
            self.vis["markers/com"].set_object(mg.Line(mg.PointsGeometry(pts.astype(np.float32)),
                                                       mg.LineBasicMaterial(color=0x222222, linewidth=2)))
        if footsteps:
            colours = {"left": 0x3366CC, "right": 0xCC4D33}
            for k, (side, toe) in enumerate(_touchdowns(motion, self.geometry)):
                node = self.vis[f"markers/footsteps/{k}"]
                node.set_object(mg.Box([0.03, 0.004, 0.008]), mg.MeshLambertMaterial(color=colours[side]))
                T = np.eye(4)
                T[:3, 3] = [toe[0], -self.bm.params.visual.hip_half_width - 0.13, -0.004]
                node.set_transform(T)

    def describe(self, motion: Motion) -> None:
        """The page's title and the phase names of the time overlay, from the motion."""
        kind = {"biped-sim/1": "simulated step", "biped-gait/1": "gait", "biped-track/1": "tracked walk"}.get(
            motion.schema, "motion")
        if len(motion) <= 1:
            kind = "standing"
        name = Path(motion.source).name if not motion.source.startswith("<") else ""
        self.title = f"{self.bm.name} {kind}" + (f", {motion.duration:.3f} s" if len(motion) > 1 else "") + (
            f" ({name})" if name else "") + " - biped show"
        t0 = float(motion.t[0]) if len(motion) else 0.0
        self.phase_spans = [(s.t0 - t0, s.t1 - t0, s.name.replace("_", " ")) for s in motion.phases]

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
                    self.aim_at(frames, float(frames.t[k]))  # a following camera moves with the hip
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


def _unit_coil(turns: int = 7, width: float = 0.02) -> np.ndarray:
    """Points (3, n) of a zig-zag coil along local y from 0 to 1, ``width`` m across (in x)."""
    k = 2 * turns + 1
    y = np.linspace(0.0, 1.0, k + 2)
    x = np.zeros(k + 2)
    x[1:-1] = width / 2 * np.where(np.arange(k) % 2 == 0, 1.0, -1.0)
    x[1] = x[-2] = 0.0
    return np.vstack([x, y, np.zeros_like(y)]).astype(np.float32)


def _split_scale(T: np.ndarray) -> tuple[np.ndarray, list[float]]:
    """A transform R diag(s) + p -> (the rigid transform R + p, s)."""
    scale = [float(np.linalg.norm(T[:3, k])) for k in range(3)]
    rigid = T.copy()
    rigid[:3, :3] = T[:3, :3] / np.asarray(scale)
    return rigid, scale


class LiveRun:
    """A run in progress streamed to a :class:`RobotScene` (``biped track --viz``): called with
    (t s, q, {toe: (f_x, f_z) N}) after every control tick, it shows the robot and its ground forces
    every 1/``fps`` s of simulated time, the camera following the hip; ``realtime``: never faster
    than real time (a replay that computes its segments ahead waits for the wall clock).
    ``frames``: how many it showed. :meth:`segment` feeds it a replay's phase
    (:class:`biped.dynamics.replay.Segment`, ``biped simulate --viz``)."""

    def __init__(self, scene: RobotScene, distance: float, fps: float = 30.0, realtime: bool = True):
        if not fps > 0:
            raise ValueError(f"--viz frame rate: must be positive, got {fps}")
        self.scene, self.period, self.distance = scene, 1.0 / fps, max(float(distance), 0.0)
        self.realtime = realtime
        self.next_t: float | None = None
        self.start: tuple[float, float] | None = None  # (simulated t, wall clock) of the first frame
        self.frames = 0

    def segment(self, seg) -> None:
        """Show a replay's phase: its samples (physical joint order, the model's) and the ground
        forces of its contact rows (``toe.x``, ``toe.z``)."""
        per_toe = toe_force_columns(list(seg.rows), seg.forces)
        for i in range(len(seg.t)):
            self(float(seg.t[i]), seg.q[i], {toe: f[i] for toe, f in per_toe.items()})

    def __call__(self, t: float, q: np.ndarray, forces: dict) -> None:
        if self.next_t is None:  # the first tick: the ground over the walk ahead, the camera at the hip
            x0 = float(q[self.scene.bm.idx("base_x")])
            self.scene.follow_run(q, (x0 - 1.0, x0 + self.distance + 1.0))
        elif t < self.next_t - 1e-12:
            return
        if self.realtime:
            if self.start is None:
                self.start = (t, time.perf_counter())
            wait = self.start[1] + (t - self.start[0]) - time.perf_counter()
            if wait > 0:
                time.sleep(wait)
        self.scene.display(q, {toe: np.asarray(f, dtype=float) for toe, f in forces.items()})
        self.scene.aim_at_hip(q)
        self.frames += 1
        self.next_t = t + self.period
