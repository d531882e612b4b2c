"""The viewer's scene: the arms (URDF visuals, control points, closest-point segments, traces), the
obstacles, the reference path and the camera; several trajectories share one scene as ghosts.

The first arm keeps the URDF's colours, the others are drawn as coloured translucent ghosts. For every
pair of link and obstacle the segment between the two witness points of their distance is drawn grey,
or coloured when the pair is active (d < the influence radius).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import pinocchio as pin

from qpik.exceptions import InputError, QpikError
from qpik.robot import BodyPoint, Robot
from qpik.scenarios.base import Scenario
from qpik.simulation import Trajectory
from qpik.state import KinematicState
from qpik.viewer.shapes import (
    ACTIVE_RGB,
    CONTROL_POINT_RGB,
    GHOST_RGBA,
    INACTIVE_RGB,
    INFLUENCE_OPACITY,
    OBSTACLE_RGB,
    PATH_RGB,
    TRACE_RGB,
    influence_radius,
    node_name,
    obstacle_extent,
    obstacle_parts,
    obstacle_pose,
    rgb_int,
    segment_transform,
    translation,
)

log = logging.getLogger(__name__)

FOV_DEG = 75.0  # meshcat's default vertical field of view


@dataclass(frozen=True)
class _Visual:
    """A visual geometry object of the URDF, fixed at ``local`` in frame ``frame`` (scale included)."""

    node: str
    frame: int
    local: np.ndarray


def _visual_model(robot: Robot) -> tuple[pin.Model, pin.GeometryModel]:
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


class ArmDrawing:
    """One arm in the scene, under ``arms/<label>``: URDF visuals, control points, distance segments, trace."""

    def __init__(
        self,
        vis: Any,
        scenario: Scenario,
        label: str,
        rgba: Sequence[float] | None,
        influence: float | None,
        size: float,
        trace_rgb: Sequence[float],
    ) -> None:
        self.scenario = scenario
        self.robot = scenario.robot
        self.label = label
        self.root = f"arms/{label}"
        self.influence = influence
        self.trace_rgb = trace_rgb
        self.visuals = self._load_visuals(vis, rgba)
        self.points = self._draw_control_points(vis, influence, size)
        #: the moving reference point of the run (the path's point at the run's progress)
        self.reference_node = f"{self.root}/reference"
        import meshcat.geometry as mg

        vis[self.reference_node].set_object(mg.Sphere(0.008 * size), mg.MeshPhongMaterial(color=rgb_int(PATH_RGB)))
        self.distances = scenario.link_distances()
        self.pairs, self.pair_to_obstacle = self._draw_distance_pairs(vis, size)
        self.trace_node = f"{self.root}/trace"
        self._ee = self.robot.frame_id(scenario.end_effector)

    def _load_visuals(self, vis: Any, rgba: Sequence[float] | None) -> list[_Visual]:
        """Send the URDF's visual geometry (ghost-coloured when ``rgba``); the frame and offset of each piece."""
        from pinocchio.visualize import MeshcatVisualizer

        full, geom = _visual_model(self.robot)
        if rgba is not None:
            for g in geom.geometryObjects:
                g.overrideMaterial = True  # a ghost: its colour replaces the meshes' own materials
        loader = MeshcatVisualizer(full, None, geom)
        loader.viewer = vis[self.root]
        loader.viewerRootNodeName = self.root
        loader.viewerVisualGroupName = "visuals"
        model = self.robot.model
        visuals: list[_Visual] = []
        for g in geom.geometryObjects:
            frame_name = full.frames[g.parentFrame].name
            if not model.existFrame(frame_name):
                log.warning("visual %s hangs on frame %s, which the model lacks: not drawn", g.name, frame_name)
                continue
            # g.placement is relative to the parent joint of the full model; re-anchor it on the frame
            local = full.frames[g.parentFrame].placement.inverse() * g.placement
            T = local.homogeneous @ np.diag([*np.asarray(g.meshScale, dtype=float).reshape(3), 1.0])
            loader.loadViewerGeometryObject(g, pin.GeometryType.VISUAL, None if rgba is None else list(rgba))
            visuals.append(_Visual(f"{self.root}/visuals/{g.name}", model.getFrameId(frame_name), T))
        if not visuals:
            log.warning(
                "robot %s has no visual geometry in %s: only its points are drawn", self.robot.name, self.robot.urdf
            )
        return visuals

    def _draw_control_points(self, vis: Any, influence: float | None, size: float) -> list[tuple[str, BodyPoint]]:
        """A marker per control point, with its influence sphere when the radius is known."""
        import meshcat.geometry as mg

        points = [(f"{self.root}/control_points/{node_name(p.name)}", p) for p in self.scenario.control_points]
        for node, _ in points:
            vis[f"{node}/marker"].set_object(
                mg.Sphere(0.012 * size), mg.MeshPhongMaterial(color=rgb_int(CONTROL_POINT_RGB))
            )
            if influence is not None:
                vis[f"{node}/influence"].set_object(
                    mg.Sphere(influence),
                    mg.MeshPhongMaterial(
                        color=rgb_int(CONTROL_POINT_RGB), transparent=True, opacity=INFLUENCE_OPACITY, depthWrite=False
                    ),
                )
        return points

    def _draw_distance_pairs(self, vis: Any, size: float) -> tuple[list[str], list[bool]]:
        """The closest-point segments: one node per distance pair, and whether each pair is to an obstacle.

        Pairs are "body/obstacle" (and, with a collision model, "body/body" self pairs): the inactive ones
        are drawn grey for obstacles only, self pairs only when they turn active.
        """
        import meshcat.geometry as mg

        scenario = self.scenario
        names = self.distances.evaluate(KinematicState(self.robot, scenario.q0), with_rows=False).names
        obstacle_names = {o.name for o in scenario.obstacles}
        pairs = [f"{self.root}/distances/{node_name(n)}" for n in names] if scenario.obstacles else []
        to_obstacle = [n.rsplit("/", 1)[-1] in obstacle_names for n in names] if pairs else []
        for node in pairs:
            vis[f"{node}/inactive"].set_object(
                mg.Cylinder(1.0, 0.0025 * size), mg.MeshLambertMaterial(color=rgb_int(INACTIVE_RGB))
            )
            vis[f"{node}/active"].set_object(
                mg.Cylinder(1.0, 0.006 * size), mg.MeshLambertMaterial(color=rgb_int(ACTIVE_RGB))
            )
        return pairs, to_obstacle

    def poses(self, state: KinematicState, obstacles: tuple) -> list[tuple[str, np.ndarray | None, bool | None]]:
        """(node, world transform or None, visible or None) of every moving node at ``state``."""
        out: list[tuple[str, np.ndarray | None, bool | None]] = []
        for v in self.visuals:
            out.append((v.node, state.data.oMf[v.frame].homogeneous @ v.local, None))
        for node, p in self.points:
            out.append((node, translation(state.point_position(p)), None))
        if self.pairs:
            if obstacles is not self.scenario.obstacles:
                self.distances.set_obstacles(obstacles)
            ds = self.distances.evaluate(state, with_rows=False)
            pairs = zip(self.pairs, self.pair_to_obstacle, ds.d, ds.p_robot, ds.p_obstacle, strict=True)
            for node, to_obstacle, d, a, b in pairs:
                active = self.influence is not None and d < self.influence
                T = segment_transform(np.asarray(a), np.asarray(b))
                out.append((node, T, None))
                out.append((f"{node}/active", None, bool(active)))
                out.append((f"{node}/inactive", None, bool(to_obstacle and not active)))
        return out

    def ee_position(self, state: KinematicState) -> np.ndarray:
        """The end-effector's world position [m]."""
        return state.frame_position(self._ee)


def line(points: np.ndarray, rgb: Sequence[float]) -> Any:
    """A meshcat polyline through ``points`` (n × 3) [m] in colour ``rgb``."""
    import meshcat.geometry as mg

    pts = np.asarray(points, dtype=np.float32).T
    return mg.Line(mg.PointsGeometry(pts), mg.LineBasicMaterial(color=rgb_int(rgb)))


def path_points(scenario: Scenario) -> np.ndarray:
    """The reference path's positions, k = 0..samples ((samples + 1) × 3) [m]."""
    return np.array([scenario.path.reference(k).position for k in range(scenario.samples + 1)])


class Scene:
    """The whole drawing: obstacles, reference path, camera, and one :class:`ArmDrawing` per arm."""

    def __init__(
        self,
        vis: Any,
        scenario: Scenario,
        arms: Sequence[tuple[str, Mapping[str, Any] | None]],
        extra_points: Sequence[np.ndarray] = (),
    ) -> None:
        import meshcat.geometry as mg

        self.vis = vis
        self.scenario = scenario
        path = path_points(scenario)
        state = KinematicState(scenario.robot, scenario.q0)
        joints = np.array([state.data.oMi[j].translation for j in range(1, scenario.robot.model.njoints)])
        frame_points = np.array([f.translation for f in state.data.oMf])
        points = [path, joints, frame_points, *[p for o in scenario.obstacles for p in obstacle_extent(o)]]
        points.extend(np.asarray(p).reshape(-1, 3) for p in extra_points)
        cloud = np.vstack([np.asarray(p, dtype=float).reshape(-1, 3) for p in points if len(p)])
        lo, hi = cloud.min(axis=0), cloud.max(axis=0)
        self.size = max(float(np.linalg.norm(hi - lo)), 1e-3)
        self.center = 0.5 * (lo + hi)
        self.extent = hi - lo

        vis["scene/path"].set_object(line(path, PATH_RGB))
        self.obstacles: list[tuple[str, Any]] = []
        for o in scenario.obstacles:
            parts = obstacle_parts(o, self.size)
            if parts is None:
                log.warning("obstacle %s of type %s: the viewer cannot draw it, left out", o.name, type(o).__name__)
                continue
            node = f"scene/obstacles/{node_name(o.name)}"
            for part in parts:
                vis[f"{node}/{part.name}"].set_object(part.geometry, mg.MeshPhongMaterial(color=rgb_int(OBSTACLE_RGB)))
                vis[f"{node}/{part.name}"].set_transform(part.local)
            vis[node].set_transform(obstacle_pose(o))
            self.obstacles.append((node, o))
        self.arms: list[ArmDrawing] = []
        used: set[str] = set()
        for i, (label, params) in enumerate(arms):
            name = node_name(label)
            while name in used:
                name += "_"
            used.add(name)
            rgba = None if i == 0 else GHOST_RGBA[(i - 1) % len(GHOST_RGBA)]
            trace = TRACE_RGB if rgba is None else rgba[:3]
            self.arms.append(ArmDrawing(vis, scenario, name, rgba, influence_radius(params), self.size, trace))
        self._set_camera()

    def _set_camera(self) -> None:
        half_fov = math.radians(FOV_DEG / 2)
        if self.scenario.planar:
            span = 0.5 * max(self.extent[0] / 1.25, self.extent[1]) * 1.3  # a landscape window, 30 % margin
            h = max(span / math.tan(half_fov), 1e-2)
            offset = np.array([0.0, -0.02 * h, h])  # from above, the world's +y up on the screen
        else:
            d = max(0.6 * self.size / math.tan(half_fov), 1e-2)
            offset = d * np.array([1.0, -1.25, 0.75]) / np.linalg.norm([1.0, -1.25, 0.75])
        # the orbit controls look at the world origin: the drawing, the grid and the axes are shifted by
        # −centre so that the scene's centre sits there
        shift = translation(-self.center)
        for node in ("/meshcat", "/Grid", "/Axes"):
            self.vis[node].set_transform(shift)
        local = [float(offset[0]), float(offset[2]), float(-offset[1])]  # world (x, y, z) → camera frame (x, z, −y)
        self.vis["/Cameras/default/rotated/<object>"].set_property("position", local)

    def obstacle_poses(self, obstacles: tuple) -> list[tuple[str, np.ndarray]]:
        """(node, transform) of the drawn obstacles, from their current (moved) copies."""
        by_name = {o.name: o for o in obstacles}
        return [(node, obstacle_pose(by_name.get(o.name, o))) for node, o in self.obstacles]


def show_initial(scene: Scene, trajectories: Sequence[Trajectory]) -> None:
    """Place every arm at its first sample (what a page shows before the animation starts)."""
    for arm, traj in zip(scene.arms, trajectories, strict=True):
        state = KinematicState(scene.scenario.robot, traj.q[0])
        for node, T, visible in arm.poses(state, scene.scenario.obstacles):
            if T is not None:
                scene.vis[node].set_transform(T)
            if visible is not None:
                scene.vis[node].set_property("visible", visible)


def arm_points(robot: Robot, qs: np.ndarray, samples: int = 60) -> np.ndarray:
    """World positions of every frame of ``robot`` at up to ``samples`` configurations of ``qs`` [m]."""
    state = KinematicState(robot, qs[0])
    out: list[np.ndarray] = []
    for q in qs[:: max(1, math.ceil(len(qs) / samples))]:
        state.update(q)
        out.extend(f.translation for f in state.data.oMf)
    return np.array(out)


def check_trajectories(scenario: Scenario, trajectories: Sequence[Trajectory]) -> list[Trajectory]:
    """The trajectories as a list, each checked to fit the scenario's robot (InputError otherwise)."""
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
