"""Meshcat viewer: live sessions, replays and standalone HTML animations of any URDF arm.

The scene holds the arm (drawn from the URDF's visual geometry: meshes, boxes, cylinders, spheres,
capsules, through Pinocchio's meshcat loader), the obstacles, the reference path, the end-effector
trace, the control points with their influence radius (translucent spheres) and, for every pair of
link segment and obstacle, the segment between the two witness points of their distance (grey, or
coloured when the pair is active: d < d_infl). Several trajectories share one scene: the first arm
keeps the URDF's colours, the others are drawn as coloured translucent ghosts.

Three ways to show it:

* :class:`LiveViewer`: a meshcat server on 127.0.0.1 only (its own subprocess); ``update`` is the
  simulation's callback, ``play`` loads a recorded run as an animation, ``wait_for_interrupt`` serves
  until Ctrl-C and closes the server.
* :func:`export_html`: meshcat's static export (the three.js viewer inlined, the scene and an
  animation built with :class:`meshcat.animation.Animation`); the file plays offline.
* :func:`load_replay`: the trajectories of ``qpik view`` and the scenario they were run on.

meshcat is imported here only, and this module only when a viewer is asked for: the core package
never imports it.

Conventions: world frame z-up, metres. Meshcat's camera lives in ``/Cameras/default/rotated``, a
frame turned by +90° about x (three.js is y-up): a world offset (x, y, z) is (x, z, −y) there.
"""

from __future__ import annotations

import contextlib
import io
import logging
import math
import re
import subprocess
import sys
import time
import weakref
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin

from qpik.exceptions import InputError, QpikError
from qpik.scenarios.base import Scenario
from qpik.simulation import Trajectory
from qpik.state import KinematicState

log = logging.getLogger(__name__)

#: RGB of the obstacles
OBSTACLE_RGB = (0.80, 0.12, 0.16)
#: RGB of the reference path
PATH_RGB = (0.10, 0.55, 0.20)
#: RGB of the first arm's end-effector trace
TRACE_RGB = (0.50, 0.15, 0.75)
#: RGB of the control points and their influence spheres
CONTROL_POINT_RGB = (0.05, 0.65, 0.70)
#: opacity of the influence spheres
INFLUENCE_OPACITY = 0.18
#: RGB of an active closest-point segment (d < influence radius)
ACTIVE_RGB = (0.95, 0.10, 0.85)
#: RGB of an inactive closest-point segment
INACTIVE_RGB = (0.55, 0.55, 0.58)
#: colours (RGBA) of the ghost arms, second trajectory onwards
GHOST_RGBA = (
    (0.20, 0.45, 0.90, 0.45),
    (0.15, 0.70, 0.30, 0.45),
    (0.90, 0.30, 0.65, 0.45),
    (0.55, 0.40, 0.15, 0.45),
    (0.10, 0.65, 0.75, 0.45),
    (0.45, 0.45, 0.45, 0.45),
)
#: controller parameters that give the influence radius [m], looked up in this order
INFLUENCE_PARAMS = ("d_infl", "rho0")

_TRACE_CHUNKS = 48  # the animated trace is shown in this many pieces, each appearing when reached
_FOV_DEG = 75.0  # meshcat's default vertical field of view

_SERVER_SOURCE = r"""
import os, sys
import tornado.web
from meshcat.servers import zmqserver as zs

class LoopbackApplication(tornado.web.Application):
    def listen(self, port, address=None, **kwargs):
        return super().listen(port, address="127.0.0.1", **kwargs)

class LoopbackBridge(zs.ZMQWebSocketBridge):
    def make_app(self):
        return LoopbackApplication([
            (r"/static/(.*)", zs.StaticFileHandlerNoCache,
             {"path": zs.VIEWER_ROOT, "default_filename": zs.VIEWER_HTML}),
            (r"/", zs.WebSocketHandler, {"bridge": self}),
        ])

bridge = LoopbackBridge(host="127.0.0.1")
# handshake with the parent process, which reads these two lines from this child's stdout
sys.stdout.write("zmq_url=" + bridge.zmq_url + "\nweb_url=" + bridge.web_url + "\n")
sys.stdout.flush()
devnull = open(os.devnull, "w")
sys.stdout = sys.stderr = devnull
bridge.run()
"""


# --------------------------------------------------------------------------------------------- server
class _MeshcatServer:
    """meshcat's zmq ↔ websocket bridge in a subprocess, every socket bound to 127.0.0.1.

    meshcat's own ``Visualizer()`` serves HTTP on all interfaces; this one listens on loopback only.
    The subprocess has its own session, so Ctrl-C in a terminal reaches the caller, which closes it.
    """

    def __init__(self, timeout: float = 20.0):
        self.proc = subprocess.Popen(
            [sys.executable, "-u", "-c", _SERVER_SOURCE],
            stdin=subprocess.DEVNULL,
            stdout=subprocess.PIPE,
            stderr=subprocess.DEVNULL,
            start_new_session=True,
            text=True,
        )
        self._finalizer = weakref.finalize(self, _stop_process, self.proc)
        urls: dict[str, str] = {}
        deadline = time.monotonic() + timeout
        while len(urls) < 2:
            line = self.proc.stdout.readline()
            if not line:
                self.close()
                raise QpikError("the meshcat server exited before it printed its address")
            key, sep, value = line.strip().partition("=")
            if sep and key in ("zmq_url", "web_url"):
                urls[key] = value
            if time.monotonic() > deadline:
                self.close()
                raise QpikError(f"the meshcat server did not start within {timeout:.0f} s")
        self.zmq_url = urls["zmq_url"]
        self.web_url = urls["web_url"]

    @property
    def pid(self) -> int:
        """Process id of the server."""
        return self.proc.pid

    def alive(self) -> bool:
        """True while the server process runs."""
        return self.proc.poll() is None

    def close(self) -> None:
        """Stop the server (SIGTERM, then SIGKILL after 5 s)."""
        self._finalizer()


def _stop_process(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(timeout=5)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    if proc.stdout is not None:
        proc.stdout.close()


def _connect(server: _MeshcatServer):
    """A meshcat.Visualizer talking to ``server`` (meshcat prints the URL on stdout: kept quiet)."""
    import meshcat

    with contextlib.redirect_stdout(io.StringIO()):
        return meshcat.Visualizer(zmq_url=server.zmq_url)


def _disconnect(vis) -> None:
    with contextlib.suppress(Exception):
        vis.window.zmq_socket.close(linger=0)


# --------------------------------------------------------------------------------------------- maths
def _rgb_int(rgb: Sequence[float]) -> int:
    r, g, b = (round(255 * float(np.clip(c, 0.0, 1.0))) for c in rgb[:3])
    return (r << 16) + (g << 8) + b


def _translation(p: Sequence[float]) -> np.ndarray:
    T = np.eye(4)
    T[:3, 3] = np.asarray(p, dtype=float)[:3]
    return T


def _rotation_to(axis_from: np.ndarray, axis_to: np.ndarray) -> np.ndarray:
    """A rotation taking the unit vector ``axis_from`` onto ``axis_to`` (3×3)."""
    n = np.linalg.norm(axis_to)
    if n < 1e-12:
        return np.eye(3)
    return pin.Quaternion.FromTwoVectors(axis_from, axis_to / n).toRotationMatrix()


_Y = np.array([0.0, 1.0, 0.0])
_Z = np.array([0.0, 0.0, 1.0])
_X_TO_Z_UP = np.array([[1.0, 0, 0, 0], [0, 0, -1.0, 0], [0, 1.0, 0, 0], [0, 0, 0, 1.0]])  # three.js y → z


def _segment_transform(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Transform of a unit-height y-cylinder stretched from a to b (scale in the matrix)."""
    d = b - a
    length = float(np.linalg.norm(d))
    T = np.eye(4)
    T[:3, :3] = _rotation_to(_Y, d) @ np.diag([1.0, max(length, 1e-6), 1.0])
    T[:3, 3] = 0.5 * (a + b)
    return T


def _decompose(T: np.ndarray) -> tuple[list[float], list[float], list[float]]:
    """(position, quaternion [x, y, z, w], scale) of a 4×4 transform whose scale is along its columns."""
    scale = np.linalg.norm(T[:3, :3], axis=0)
    R = T[:3, :3] / np.where(scale > 0, scale, 1.0)
    u, _, vt = np.linalg.svd(R)  # re-orthonormalise (scales of 1e-6 lose precision)
    R = u @ vt
    q = pin.Quaternion(R).coeffs()  # x, y, z, w
    return [float(v) for v in T[:3, 3]], [float(v) for v in q], [float(v) for v in scale]


def influence_radius(params: Mapping[str, Any] | None) -> float | None:
    """The influence radius [m] from a controller's parameters (``d_infl`` of qp, ``rho0`` of gpm), or None."""
    for name in INFLUENCE_PARAMS:
        value = (params or {}).get(name)
        if value is None:
            continue
        try:
            radius = float(value)
        except (TypeError, ValueError):
            continue
        if math.isfinite(radius) and radius > 0:
            return radius
    return None


def _node_name(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.+-]+", "_", str(text)) or "_"


# --------------------------------------------------------------------------------------------- obstacles
def _vec(obstacle, names: Sequence[str], size: int | None = None) -> np.ndarray | None:
    for name in names:
        value = getattr(obstacle, name, None)
        if value is not None:
            arr = np.asarray(value, dtype=float).reshape(-1)
            if size is None or arr.size >= size:
                return arr
    return None


def _center3(obstacle) -> np.ndarray | None:
    c = getattr(obstacle, "center3", None)
    if c is None:
        c = _vec(obstacle, ("center", "position", "origin"))
    if c is None:
        return None
    c = np.asarray(c, dtype=float).reshape(-1)
    return np.concatenate([c, np.zeros(3 - c.size)]) if c.size < 3 else c[:3]


def _rotation_of(obstacle) -> np.ndarray:
    R = getattr(obstacle, "rotation", None)
    if R is None:
        return np.eye(3)
    R = np.asarray(R, dtype=float)
    return R if R.shape == (3, 3) else np.eye(3)


@dataclass(frozen=True)
class _Part:
    """One drawable piece of an obstacle: meshcat geometry, its transform in the obstacle's frame."""

    name: str
    geometry: Any
    local: np.ndarray


def _obstacle_parts(obstacle, scene_size: float) -> list[_Part] | None:
    """The pieces that draw ``obstacle`` in its frame (see :func:`_obstacle_pose`), None when unknown.

    Circle (the planar infinite z-cylinder): a flat-topped cylinder of height 0.4 r about z = 0.
    Sphere, Box (size or half extents, optional rotation), Cylinder (axis, length), Capsule (two end
    points and a radius), HalfSpace (unit normal and offset: a thin slab on its boundary).
    """
    import meshcat.geometry as mg

    kind = type(obstacle).__name__.lower()
    radius = getattr(obstacle, "radius", None)
    if kind == "circle" and radius is not None:
        return [_Part("shape", mg.Cylinder(0.4 * radius, radius), _X_TO_Z_UP)]
    if kind == "sphere" and radius is not None:
        return [_Part("shape", mg.Sphere(radius), np.eye(4))]
    if kind in ("box", "cuboid"):
        half = _vec(obstacle, ("half_extents", "half_sizes", "half_size", "halfside"), 3)
        size = 2.0 * half if half is not None else _vec(obstacle, ("size", "sizes", "lengths", "extents"), 3)
        if size is not None:
            return [_Part("shape", mg.Box([float(v) for v in size[:3]]), np.eye(4))]
    if kind == "cylinder" and radius is not None:
        length = getattr(obstacle, "length", None) or getattr(obstacle, "height", None)
        if length is None and getattr(obstacle, "half_length", None) is not None:
            length = 2.0 * obstacle.half_length
        if length is not None:
            axis = _vec(obstacle, ("axis",), 3)
            local = np.eye(4)
            local[:3, :3] = _rotation_to(_Y, _Z if axis is None else axis[:3])
            return [_Part("shape", mg.Cylinder(float(length), radius), local)]
    if kind == "capsule" and radius is not None:
        ends = [_vec(obstacle, names, 3) for names in (("a", "p0", "start", "point_a"), ("b", "p1", "end", "point_b"))]
        if ends[0] is not None and ends[1] is not None:
            c = _center3(obstacle)
            c = 0.5 * (ends[0][:3] + ends[1][:3]) if c is None else c
            a, b = ends[0][:3] - c, ends[1][:3] - c
            body = _segment_transform(a, b)
            length = float(np.linalg.norm(b - a))
            body[:3, :3] = body[:3, :3] @ np.diag([1.0, 1.0 / max(length, 1e-6), 1.0])
            parts = [_Part("body", mg.Cylinder(length, radius), body)] if length > 1e-9 else []
            return [
                *parts,
                _Part("cap_a", mg.Sphere(radius), _translation(a)),
                _Part("cap_b", mg.Sphere(radius), _translation(b)),
            ]
    if kind in ("halfspace", "plane"):
        normal = _vec(obstacle, ("normal", "n"), 2)
        if normal is not None:
            n = np.concatenate([normal, np.zeros(3 - normal.size)])[:3] if normal.size < 3 else normal[:3]
            n = n / max(np.linalg.norm(n), 1e-12)
            thickness = 0.02 * scene_size
            local = np.eye(4)
            local[:3, :3] = _rotation_to(_Z, n)
            local[:3, 3] = -0.5 * thickness * n  # the slab lies on the obstacle's side of the boundary
            return [_Part("shape", mg.Box([2.0 * scene_size, 2.0 * scene_size, thickness]), local)]
    return None


def _obstacle_pose(obstacle) -> np.ndarray:
    """World transform of an obstacle's frame: its centre (or, for a half-space, its boundary point)."""
    kind = type(obstacle).__name__.lower()
    T = np.eye(4)
    if kind in ("halfspace", "plane"):
        normal = _vec(obstacle, ("normal", "n"), 2)
        point = _vec(obstacle, ("point",), 2)
        n = np.zeros(3)
        n[: min(3, normal.size)] = normal[:3]
        n = n / max(np.linalg.norm(n), 1e-12)
        if point is not None:
            T[: min(3, point.size), 3] = point[:3]
        else:
            offset = float(getattr(obstacle, "offset", getattr(obstacle, "d", 0.0)) or 0.0)
            T[:3, 3] = offset * n
        return T
    if kind == "capsule" and _center3(obstacle) is None:
        a = _vec(obstacle, ("a", "p0", "start", "point_a"), 3)
        b = _vec(obstacle, ("b", "p1", "end", "point_b"), 3)
        T[:3, 3] = 0.5 * (a[:3] + b[:3])
        return T
    T[:3, :3] = _rotation_of(obstacle)
    c = _center3(obstacle)
    if c is not None:
        T[:3, 3] = c
    return T


def _obstacle_extent(obstacle) -> list[np.ndarray]:
    """A few points that bound the obstacle (for the camera), empty when unknown."""
    c = _center3(obstacle)
    if c is None:
        return []
    r = getattr(obstacle, "radius", None)
    if r is None:
        half = _vec(obstacle, ("half_extents", "half_sizes", "half_size"), 3)
        size = _vec(obstacle, ("size", "sizes", "lengths", "extents"), 3)
        r = (
            float(np.linalg.norm(half))
            if half is not None
            else (0.5 * float(np.linalg.norm(size)) if size is not None else 0.0)
        )
    return [c - r, c + r]


def _obstacles_at(scenario: Scenario, k: int) -> tuple:
    """The obstacles at sample k (moved by velocity · dt · k, as the simulation moves them)."""
    out = []
    for o in scenario.obstacles:
        v = getattr(o, "velocity", None)
        if v is not None and np.any(np.asarray(v)):
            out.append(o.moved(np.asarray(v, dtype=float) * scenario.dt * k))
        else:
            out.append(o)
    return tuple(out)


# --------------------------------------------------------------------------------------------- arm
@dataclass(frozen=True)
class _Visual:
    """A visual geometry object of the URDF, fixed at ``local`` in frame ``frame`` (scale included)."""

    node: str
    frame: int
    local: np.ndarray


def _visual_model(robot) -> tuple[pin.Model, pin.GeometryModel]:
    """The full model of the robot's URDF and its visual geometry (built against that full model).

    Raises:
        QpikError: the robot has no URDF, or its visual meshes cannot be found.
    """
    if robot.urdf is None:
        raise QpikError(f"robot {robot.name!r} was not loaded from a URDF: it has no visual geometry to draw")
    full = pin.buildModelFromUrdf(str(robot.urdf))
    try:
        geom = pin.buildGeomFromUrdf(
            full, str(robot.urdf), pin.GeometryType.VISUAL, package_dirs=list(robot.package_dirs)
        )
    except (RuntimeError, ValueError) as err:
        first = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
        raise QpikError(
            f"cannot load the visual geometry of {robot.urdf}: {first} (package dirs: {list(robot.package_dirs)})"
        ) from None
    return full, geom


class _ArmDrawing:
    """One arm in the scene, under ``arms/<label>``: URDF visuals, control points, distance segments, trace."""

    def __init__(
        self,
        vis,
        scenario: Scenario,
        label: str,
        rgba: Sequence[float] | None,
        influence: float | None,
        size: float,
        trace_rgb: Sequence[float],
    ):
        import meshcat.geometry as mg
        from pinocchio.visualize import MeshcatVisualizer

        self.scenario = scenario
        self.robot = scenario.robot
        self.label = label
        self.root = f"arms/{label}"
        self.influence = influence
        self.trace_rgb = trace_rgb
        full, geom = _visual_model(self.robot)
        if rgba is not None:
            for g in geom.geometryObjects:
                g.overrideMaterial = True  # a ghost: its colour replaces the meshes' own materials
        loader = MeshcatVisualizer(full, None, geom)
        loader.viewer = vis[self.root]
        loader.viewerRootNodeName = self.root
        loader.viewerVisualGroupName = "visuals"
        model = self.robot.model
        self.visuals: list[_Visual] = []
        for g in geom.geometryObjects:
            frame_name = full.frames[g.parentFrame].name
            if not model.existFrame(frame_name):
                log.warning("visual %s hangs on frame %s, which the model lacks: not drawn", g.name, frame_name)
                continue
            # g.placement is relative to the parent joint of the full model; re-anchor it on the frame
            local = full.frames[g.parentFrame].placement.inverse() * g.placement
            T = local.homogeneous @ np.diag([*np.asarray(g.meshScale, dtype=float).reshape(3), 1.0])
            loader.loadViewerGeometryObject(g, pin.GeometryType.VISUAL, None if rgba is None else list(rgba))
            self.visuals.append(_Visual(f"{self.root}/visuals/{g.name}", model.getFrameId(frame_name), T))
        if not self.visuals:
            log.warning(
                "robot %s has no visual geometry in %s: only its points are drawn", self.robot.name, self.robot.urdf
            )

        marker = 0.012 * size
        self.points = [(f"{self.root}/control_points/{_node_name(p.name)}", p) for p in scenario.control_points]
        for node, _ in self.points:
            vis[f"{node}/marker"].set_object(mg.Sphere(marker), mg.MeshPhongMaterial(color=_rgb_int(CONTROL_POINT_RGB)))
            if influence is not None:
                vis[f"{node}/influence"].set_object(
                    mg.Sphere(influence),
                    mg.MeshPhongMaterial(
                        color=_rgb_int(CONTROL_POINT_RGB), transparent=True, opacity=INFLUENCE_OPACITY, depthWrite=False
                    ),
                )
        self.distances = scenario.link_distances()
        # pairs "body/obstacle" (and, with a collision model, "body/body" self-collision pairs): the
        # inactive ones are drawn grey for obstacles only, self pairs only when they turn active
        names = self.distances.evaluate(KinematicState(self.robot, scenario.q0), with_rows=False).names
        obstacle_names = {o.name for o in scenario.obstacles}
        self.pairs = [f"{self.root}/distances/{_node_name(n)}" for n in names] if scenario.obstacles else []
        self.pair_to_obstacle = [n.rsplit("/", 1)[-1] in obstacle_names for n in names] if self.pairs else []
        for node in self.pairs:
            vis[f"{node}/inactive"].set_object(
                mg.Cylinder(1.0, 0.0025 * size), mg.MeshLambertMaterial(color=_rgb_int(INACTIVE_RGB))
            )
            vis[f"{node}/active"].set_object(
                mg.Cylinder(1.0, 0.006 * size), mg.MeshLambertMaterial(color=_rgb_int(ACTIVE_RGB))
            )
        self.trace_node = f"{self.root}/trace"
        self._ee = self.robot.frame_id(scenario.end_effector)

    def poses(self, state: KinematicState, obstacles: tuple) -> list[tuple[str, np.ndarray | None, bool | None]]:
        """(node, world transform or None, visible or None) of every moving node at ``state``."""
        out: list[tuple[str, np.ndarray | None, bool | None]] = []
        for v in self.visuals:
            out.append((v.node, state.data.oMf[v.frame].homogeneous @ v.local, None))
        for node, p in self.points:
            out.append((node, _translation(state.point_position(p)), None))
        if self.pairs:
            if obstacles is not self.scenario.obstacles:
                self.distances.set_obstacles(obstacles)
            ds = self.distances.evaluate(state, with_rows=False)
            pairs = zip(self.pairs, self.pair_to_obstacle, ds.d, ds.p_robot, ds.p_obstacle, strict=True)
            for node, to_obstacle, d, a, b in pairs:
                active = self.influence is not None and d < self.influence
                T = _segment_transform(np.asarray(a), np.asarray(b))
                out.append((node, T, None))
                out.append((f"{node}/active", None, bool(active)))
                out.append((f"{node}/inactive", None, bool(to_obstacle and not active)))
        return out

    def ee_position(self, state: KinematicState) -> np.ndarray:
        """The end-effector's world position [m]."""
        return state.frame_position(self._ee)


# --------------------------------------------------------------------------------------------- scene
def _line(points: np.ndarray, rgb: Sequence[float]):
    import meshcat.geometry as mg

    pts = np.asarray(points, dtype=np.float32).T
    return mg.Line(mg.PointsGeometry(pts), mg.LineBasicMaterial(color=_rgb_int(rgb)))


def _path_points(scenario: Scenario) -> np.ndarray:
    return np.array([scenario.path.reference(k).position for k in range(scenario.samples + 1)])


class _Scene:
    """The whole drawing: obstacles, reference path, camera, and one :class:`_ArmDrawing` per arm."""

    def __init__(self, vis, scenario: Scenario, arms: Sequence[tuple[str, Mapping[str, Any] | None]], extra_points=()):
        import meshcat.geometry as mg

        self.vis = vis
        self.scenario = scenario
        path = _path_points(scenario)
        state = KinematicState(scenario.robot, scenario.q0)
        joints = np.array([state.data.oMi[j].translation for j in range(1, scenario.robot.model.njoints)])
        frame_points = np.array([f.translation for f in state.data.oMf])
        points = [path, joints, frame_points, *[p for o in scenario.obstacles for p in _obstacle_extent(o)]]
        points.extend(np.asarray(p).reshape(-1, 3) for p in extra_points)
        cloud = np.vstack([np.asarray(p, dtype=float).reshape(-1, 3) for p in points if len(p)])
        lo, hi = cloud.min(axis=0), cloud.max(axis=0)
        self.size = float(max(np.linalg.norm(hi - lo), 1e-3))
        self.center = 0.5 * (lo + hi)
        self.extent = hi - lo

        vis["scene/path"].set_object(_line(path, PATH_RGB))
        self.obstacles: list[tuple[str, Any]] = []
        for o in scenario.obstacles:
            parts = _obstacle_parts(o, self.size)
            if parts is None:
                log.warning("obstacle %s of type %s: the viewer cannot draw it, left out", o.name, type(o).__name__)
                continue
            node = f"scene/obstacles/{_node_name(o.name)}"
            for part in parts:
                vis[f"{node}/{part.name}"].set_object(part.geometry, mg.MeshPhongMaterial(color=_rgb_int(OBSTACLE_RGB)))
                vis[f"{node}/{part.name}"].set_transform(part.local)
            vis[node].set_transform(_obstacle_pose(o))
            self.obstacles.append((node, o))
        self.arms: list[_ArmDrawing] = []
        used: set[str] = set()
        for i, (label, params) in enumerate(arms):
            name = _node_name(label)
            while name in used:
                name += "_"
            used.add(name)
            rgba = None if i == 0 else GHOST_RGBA[(i - 1) % len(GHOST_RGBA)]
            trace = TRACE_RGB if rgba is None else rgba[:3]
            self.arms.append(_ArmDrawing(vis, scenario, name, rgba, influence_radius(params), self.size, trace))
        self._set_camera()

    def _set_camera(self) -> None:
        half_fov = math.radians(_FOV_DEG / 2)
        if self.scenario.planar:
            span = 0.5 * max(self.extent[0] / 1.25, self.extent[1]) * 1.3  # a landscape window, 30 % margin
            h = max(span / math.tan(half_fov), 1e-2)
            offset = np.array([0.0, -0.02 * h, h])  # from above, the world's +y up on the screen
        else:
            d = max(0.6 * self.size / math.tan(half_fov), 1e-2)
            offset = d * np.array([1.0, -1.25, 0.75]) / np.linalg.norm([1.0, -1.25, 0.75])
        # the orbit controls look at the world origin: the drawing, the grid and the axes are shifted by
        # −centre so that the scene's centre sits there
        shift = _translation(-self.center)
        for node in ("/meshcat", "/Grid", "/Axes"):
            self.vis[node].set_transform(shift)
        local = [float(offset[0]), float(offset[2]), float(-offset[1])]  # world (x, y, z) → camera frame (x, z, −y)
        self.vis["/Cameras/default/rotated/<object>"].set_property("position", local)

    def obstacle_poses(self, obstacles: tuple) -> list[tuple[str, np.ndarray]]:
        """(node, transform) of the drawn obstacles, from their current (moved) copies."""
        by_name = {o.name: o for o in obstacles}
        return [(node, _obstacle_pose(by_name.get(o.name, o))) for node, o in self.obstacles]


# --------------------------------------------------------------------------------------------- animation
def _animation(scene: _Scene, trajectories: Sequence[Trajectory], fps: float, max_frames: int):
    """A meshcat Animation of every trajectory (one arm each), padded to the longest run.

    Frame f shows sample k = f · stride (the last sample always included); the clip runs at ``fps``
    frames per second.
    """
    scenario = scene.scenario
    samples = max(len(t.q) for t in trajectories)
    stride = max(1, math.ceil(samples / max(1, max_frames)))
    ks = list(range(0, samples, stride))
    if ks[-1] != samples - 1:
        ks.append(samples - 1)
    moving = any(np.any(np.asarray(getattr(o, "velocity", 0.0))) for o in scenario.obstacles)
    states = [KinematicState(scenario.robot, t.q[0]) for t in trajectories]
    chunks = [_trace_chunks(scene, arm, t) for arm, t in zip(scene.arms, trajectories, strict=True)]
    tracks: dict[str, dict[str, list]] = {}

    def key(node: str, T: np.ndarray | None, visible: bool | None) -> None:
        values = tracks.setdefault(node, {})
        if T is not None:
            position, quaternion, scale = _decompose(T)
            values.setdefault("position", []).append(position)
            values.setdefault("quaternion", []).append(quaternion)
            values.setdefault("scale", []).append(scale)
        if visible is not None:
            values.setdefault("visible", []).append(bool(visible))

    for k in ks:
        obstacles = _obstacles_at(scenario, k) if moving else scenario.obstacles
        if moving:
            for node, T in scene.obstacle_poses(obstacles):
                key(node, T, None)
        for arm, traj, state, pieces in zip(scene.arms, trajectories, states, chunks, strict=True):
            state.update(traj.q[min(k, len(traj.q) - 1)])
            for node, T, visible in arm.poses(state, obstacles):
                key(node, T, visible)
            for node, first in pieces:
                key(node, None, k >= first)
    return _compact_animation(scene.vis, tracks, fps)


_JSTYPE = {"position": "vector3", "quaternion": "quaternion", "scale": "vector3", "visible": "boolean"}


def _compact_animation(vis, tracks: Mapping[str, Mapping[str, list]], fps: float):
    """An Animation from per-frame values, without the tracks that never change (the static scene
    already holds the first frame) and with boolean tracks keyed at their changes only."""
    from meshcat.animation import Animation, AnimationClip, AnimationTrack

    anim = Animation(default_framerate=fps)
    for node, props in tracks.items():
        clip = AnimationClip(fps=fps)
        for prop, values in props.items():
            if all(v == values[0] for v in values):
                continue
            if prop == "visible":
                frames = [f for f, v in enumerate(values) if f == 0 or v != values[f - 1]]
                if frames[-1] != len(values) - 1:
                    frames.append(len(values) - 1)
            else:
                frames = list(range(len(values)))
            clip.tracks[prop] = AnimationTrack(prop, _JSTYPE[prop], frames, [values[f] for f in frames])
        if clip.tracks:
            anim.clips[vis[node].path] = clip
    return anim


def _trace_chunks(scene: _Scene, arm: _ArmDrawing, traj: Trajectory) -> list[tuple[str, int]]:
    """Draw the trace of ``traj`` in pieces; returns (node, sample at which it appears)."""
    x = np.asarray(traj.x, dtype=float)
    n = len(x)
    if n < 2:
        return []
    per = max(1, math.ceil((n - 1) / _TRACE_CHUNKS))
    pieces = []
    for c, start in enumerate(range(0, n - 1, per)):
        end = min(start + per, n - 1)
        node = f"{arm.trace_node}/{c:03d}"
        scene.vis[node].set_object(_line(x[start : end + 1], arm.trace_rgb))
        pieces.append((node, end))
    return pieces


# --------------------------------------------------------------------------------------------- public API
def export_html(
    scenario: Scenario,
    trajectories: Sequence[Trajectory],
    path: str | Path,
    fps: float = 30.0,
    max_frames: int = 1500,
    labels: Sequence[str] | None = None,
) -> Path:
    """Write a standalone HTML file that plays the trajectories on ``scenario`` offline.

    One arm per trajectory: the first in its URDF colours, the others as coloured ghosts (named by
    controller in meshcat's scene panel). The page is meshcat's static export: the three.js viewer,
    the scene and a :class:`meshcat.animation.Animation` (one key per sample, ``fps`` samples per
    second, at most ``max_frames`` keys per track by striding).

    Args:
        scenario: the scene the trajectories were run on.
        trajectories: one or several recorded runs (same robot).
        path: the HTML file to write.
        fps: samples shown per second of animation.
        max_frames: largest number of animation keys.
        labels: names of the arms (default: the controllers' names).

    Returns:
        The path written.

    Raises:
        InputError: no trajectory, or one whose configurations do not fit the scenario's robot.
    """
    trajectories = _check_trajectories(scenario, trajectories)
    if not (math.isfinite(fps) and fps > 0):
        raise InputError(f"fps must be a positive number of frames per second, got {fps!r}")
    labels = list(labels) if labels is not None else [t.controller or f"run{i}" for i, t in enumerate(trajectories)]
    out = Path(path)
    server = _MeshcatServer()
    vis = _connect(server)
    try:
        t0 = time.perf_counter()
        extra = [_arm_points(scenario.robot, t.q) for t in trajectories]
        scene = _Scene(vis, scenario, [(lab, t.params) for lab, t in zip(labels, trajectories, strict=True)], extra)
        _show_initial(scene, trajectories)
        vis.set_animation(_animation(scene, trajectories, fps, max_frames), play=True, repetitions=1)
        html = vis.static_html()
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(html)
        log.info("HTML animation written to %s (%.1f MB, %.1f s)", out, len(html) / 1e6, time.perf_counter() - t0)
    finally:
        _disconnect(vis)
        server.close()
    return out


def _show_initial(scene: _Scene, trajectories: Sequence[Trajectory]) -> None:
    """Place every arm at its first sample (what a page shows before the animation starts)."""
    for arm, traj in zip(scene.arms, trajectories, strict=True):
        state = KinematicState(scene.scenario.robot, traj.q[0])
        for node, T, visible in arm.poses(state, scene.scenario.obstacles):
            if T is not None:
                scene.vis[node].set_transform(T)
            if visible is not None:
                scene.vis[node].set_property("visible", visible)


def _arm_points(robot, qs: np.ndarray, samples: int = 60) -> np.ndarray:
    """World positions of every frame of ``robot`` at up to ``samples`` configurations of ``qs`` [m]."""
    state = KinematicState(robot, qs[0])
    out = []
    for q in qs[:: max(1, math.ceil(len(qs) / samples))]:
        state.update(q)
        out.extend(f.translation for f in state.data.oMf)
    return np.array(out)


def _check_trajectories(scenario: Scenario, trajectories: Sequence[Trajectory]) -> list[Trajectory]:
    if isinstance(trajectories, Trajectory):
        trajectories = [trajectories]
    trajectories = list(trajectories)
    if not trajectories:
        raise InputError("no trajectory to show")
    nq = scenario.robot.nq
    for t in trajectories:
        q = np.asarray(t.q)
        if q.ndim != 2 or q.shape[1] != nq or len(q) < 1:
            raise InputError(
                f"trajectory of {t.controller!r} has configurations of shape {q.shape}, "
                f"but robot {scenario.robot.name!r} needs (samples, {nq})"
            )
    return trajectories


class LiveViewer:
    """A live meshcat session on 127.0.0.1: the simulation's callback draws every step.

    Args:
        scenario: the scene to show (arm at q0, obstacles, path).
        params: the controller's parameters (for the influence radius: ``d_infl`` or ``rho0``).
        pace: playback speed of ``update`` relative to real time (sample time dt); 0 draws as fast as
            the simulation runs.
        trace_every: re-send the end-effector trace every this many samples.

    Raises:
        QpikError: the meshcat server did not start.
    """

    def __init__(
        self,
        scenario: Scenario,
        params: Mapping[str, Any] | None = None,
        pace: float = 1.0,
        trace_every: int = 5,
    ):
        if not (math.isfinite(pace) and pace >= 0):
            raise InputError(f"pace must be a non-negative speed factor, got {pace!r}")
        self.scenario = scenario
        self.pace = float(pace)
        self.trace_every = max(1, int(trace_every))
        self._server = _MeshcatServer()
        self._vis = _connect(self._server)
        self._closed = False
        try:
            self._scene = _Scene(self._vis, scenario, [("robot", params)])
            self._trace: list[np.ndarray] = []
            self._visible: dict[str, bool] = {}
            self._last = 0.0
            state = KinematicState(scenario.robot, scenario.q0)
            self._draw(state, scenario.obstacles)
            self._trace.append(self._arm.ee_position(state))
        except BaseException:
            self.close()
            raise
        log.info("meshcat viewer at %s (server pid %d)", self.url, self._server.pid)

    @property
    def url(self) -> str:
        """The page to open (loopback)."""
        return self._server.web_url

    @property
    def server_pid(self) -> int:
        """Process id of the meshcat server."""
        return self._server.pid

    @property
    def _arm(self) -> _ArmDrawing:
        return self._scene.arms[0]

    def _draw(self, state: KinematicState, obstacles: tuple) -> None:
        vis = self._vis
        for node, T, visible in self._arm.poses(state, obstacles):
            if T is not None:
                vis[node].set_transform(T)
            if visible is not None and self._visible.get(node) is not visible:
                vis[node].set_property("visible", visible)
                self._visible[node] = visible
        if obstacles is not self.scenario.obstacles:
            for node, T in self._scene.obstacle_poses(obstacles):
                vis[node].set_transform(T)

    def update(self, state: KinematicState, k: int, obstacles: tuple) -> None:
        """Draw sample ``k``: the arm at ``state``, the (moved) obstacles, the distances and the trace.

        Meant as ``simulate(..., callback=viewer.update)``; with ``pace`` > 0 it waits so that
        samples are drawn dt / pace seconds apart.
        """
        if self._closed:
            return
        if self.pace > 0:
            wait = self._last + self.scenario.dt / self.pace - time.monotonic()
            if wait > 0:
                time.sleep(wait)
        self._draw(state, tuple(obstacles))
        self._trace.append(self._arm.ee_position(state))
        if k % self.trace_every == 0 or k >= self.scenario.samples:
            self._vis[self._arm.trace_node].set_object(_line(np.array(self._trace), self._arm.trace_rgb))
        self._last = time.monotonic()

    def play(self, trajectories: Sequence[Trajectory], fps: float = 30.0, max_frames: int = 1500) -> None:
        """Replace the live arm by the recorded ``trajectories`` (one arm each) playing as an animation."""
        trajectories = _check_trajectories(self.scenario, trajectories)
        self._vis["arms"].delete()
        self._scene.arms.clear()
        scene = _Scene(
            self._vis,
            self.scenario,
            [(t.controller or f"run{i}", t.params) for i, t in enumerate(trajectories)],
            [_arm_points(self.scenario.robot, t.q) for t in trajectories],
        )
        self._scene = scene
        _show_initial(scene, trajectories)
        self._vis.set_animation(_animation(scene, trajectories, fps, max_frames), play=True, repetitions=1)

    def wait_for_interrupt(self, timeout: float | None = None) -> None:
        """Serve the page until Ctrl-C (or ``timeout`` seconds), then close the server."""
        log.info("serving %s until Ctrl-C", self.url)
        deadline = None if timeout is None else time.monotonic() + timeout
        try:
            while self._server.alive() and (deadline is None or time.monotonic() < deadline):
                time.sleep(0.2)
            if not self._server.alive():
                log.warning("the meshcat server stopped")
        except KeyboardInterrupt:
            log.info("interrupted: closing the viewer")
        finally:
            self.close()

    def close(self) -> None:
        """Disconnect and stop the server (idempotent)."""
        self._closed = True
        _disconnect(self._vis)
        self._server.close()

    def __enter__(self) -> LiveViewer:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def load_replay(paths: Sequence[str | Path]) -> tuple[Scenario, list[Trajectory]]:
    """The trajectories saved at ``paths`` and the scenario they ran on (rebuilt from ``scenario_ref``).

    Raises:
        InputError: unreadable files, trajectories of different scenarios, or one that does not fit.
    """
    from qpik.scenarios import load_scenario

    if isinstance(paths, (str, Path)):
        paths = [paths]
    trajectories = [Trajectory.load(p) for p in paths]
    if not trajectories:
        raise InputError("no trajectory file given")
    refs = {t.scenario_ref or t.scenario for t in trajectories}
    if len(refs) > 1:
        raise InputError(f"the trajectories come from different scenarios: {sorted(refs)}")
    scenario = load_scenario(refs.pop())
    return scenario, _check_trajectories(scenario, trajectories)


__all__: list[str] = ["LiveViewer", "export_html", "influence_radius", "load_replay"]
