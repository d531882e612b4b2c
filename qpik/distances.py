"""Robot↔obstacle distances with their gradients, for every pair of robot primitive and obstacle.

A :class:`DistanceModel` pairs robot primitives (link segments or points, fixed to joint frames) with
obstacles. ``evaluate(state)`` returns a :class:`DistanceSet`: for each pair the signed distance d
[m], the witness points, the unit normal n (obstacle → robot) and the distance row

    ∂d/∂q = nᵀ J_p(q)        (1×nv, [m]/[rad])

where J_p is the Jacobian of the robot's witness point taken as fixed to its link (the envelope
theorem: the witness point's motion along the link does not change d to first order).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from qpik.geometry import Obstacle
from qpik.robot import BodyPoint, Robot, Segment
from qpik.state import KinematicState
from qpik.support import RowLayout
from qpik.vecmath import cross_rows


@dataclass(frozen=True)
class DistanceSet:
    """Distances of P robot-primitive × obstacle pairs at one configuration.

    Attributes:
        names: pair names "body/obstacle" (P).
        d: signed distances (P,) [m].
        p_robot: witness points on the robot (P, 3) [m].
        p_obstacle: witness points on the obstacles (P, 3) [m].
        normal: unit normals from obstacle to robot (P, 3).
        rows: distance gradients nᵀJ_p (P, nv) [m/rad]; empty (P, 0) when not asked for.
        obstacle_velocity: velocity of each pair's obstacle (P, 3) [m/s].
        body_index: index of each pair's robot body in the model's ``body_names`` (P,).
    """

    names: tuple[str, ...]
    d: np.ndarray
    p_robot: np.ndarray
    p_obstacle: np.ndarray
    normal: np.ndarray
    rows: np.ndarray
    obstacle_velocity: np.ndarray
    body_index: np.ndarray

    def __len__(self) -> int:
        return len(self.names)

    def min(self) -> float:
        """Smallest distance [m] (+inf when there is no pair)."""
        return float(self.d.min()) if len(self.d) else float("inf")

    def per_body_min(self, bodies: int) -> np.ndarray:
        """Smallest distance of each of ``bodies`` robot bodies (+inf for a body without pair) [m]."""
        out = np.full(bodies, np.inf)
        np.minimum.at(out, self.body_index, self.d)
        return out


def _as_segments(primitives: Sequence[Segment | BodyPoint]) -> list[Segment]:
    out = []
    for p in primitives:
        if isinstance(p, BodyPoint):
            out.append(Segment(p.name, p.joint, p.local, p.local))
        else:
            out.append(p)
    return out


class DistanceModel:
    """All pairs of robot primitives (segments or points) and obstacles, evaluated analytically.

    Any distance model (this one, or one built on coal for URDF collision geometry) offers the same
    interface: ``body_names``, ``obstacles``, ``set_obstacles(obstacles)`` and
    ``evaluate(state, with_rows) -> DistanceSet``.

    Args:
        primitives: robot link segments or body points.
        obstacles: the obstacles (their shape gives the distance function).
    """

    def __init__(self, primitives: Sequence[Segment | BodyPoint], obstacles: Sequence[Obstacle]):
        self.segments = _as_segments(primitives)
        self._joints = np.array([s.joint for s in self.segments], dtype=int)
        self._unique_joints, self._joint_slot = np.unique(self._joints, return_inverse=True)
        # end points in homogeneous coordinates, (K, 4)
        self._a = np.array([[*s.a, 1.0] for s in self.segments]).reshape(-1, 4)
        self._b = np.array([[*s.b, 1.0] for s in self.segments]).reshape(-1, 4)
        self.body_names = tuple(s.name for s in self.segments)
        self._obstacle_names: list[tuple[str, bool]] | None = None
        self.set_obstacles(obstacles)

    def set_obstacles(self, obstacles: Sequence[Obstacle]) -> None:
        """Replace the obstacles. The pairs depend only on the obstacles' names and whether they are flat-faced
        (each evaluation reads their shapes and positions): the same in the same order keep the pairs and rows."""
        self.obstacles = list(obstacles)
        names = [(o.name, o.flat) for o in self.obstacles]
        if names != self._obstacle_names:
            self._obstacle_names = names
            self._build_pairs()
        self._velocity_cache: np.ndarray | None = None

    def _build_pairs(self) -> None:
        """Pair names "segment/obstacle" (obstacle-major), each pair's joint and segment index."""
        parts = [(s.name, o.name) for o in self.obstacles for s in self.segments]
        self.names = tuple(f"{a}/{b}" for a, b in parts)
        self._pair_joints = np.tile(self._joints, len(self.obstacles))
        self._pair_bodies = np.tile(np.arange(len(self.segments)), len(self.obstacles))
        S = len(self.segments)
        long = np.flatnonzero(np.linalg.norm(self._b[:, :3] - self._a[:, :3], axis=1) > 1e-12).tolist() if S else []
        multi = [k * S + i for k, o in enumerate(self.obstacles) if o.flat for i in long]
        #: the damper rows: both end points of a segment paired with a flat-faced obstacle (qpik.support)
        self._layout = RowLayout(parts, np.array(multi, dtype=int), 2)
        self.row_names = self._layout.names

    def _velocities(self) -> np.ndarray:
        if self._velocity_cache is None:
            self._velocity_cache = np.array([obstacle_velocity3(o) for o in self.obstacles]).reshape(-1, 3)
        return self._velocity_cache

    def world_segments(self, state: KinematicState) -> tuple[np.ndarray, np.ndarray]:
        """Segment end points in the world frame, (K, 3) each [m]."""
        T = state.joint_transforms(self._unique_joints)[self._joint_slot, :3]  # (K, 3, 4)
        return np.einsum("kij,kj->ki", T, self._a), np.einsum("kij,kj->ki", T, self._b)

    def evaluate(self, state: KinematicState, with_rows: bool = True) -> DistanceSet:
        """Distances (and, with ``with_rows``, their gradients) for every pair at ``state``."""
        nv = state.model.nv
        if not self.segments or not self.obstacles:
            empty = np.zeros((0, 3))
            return DistanceSet((), np.zeros(0), empty, empty, empty, np.zeros((0, nv)), empty, np.zeros(0, int))
        a, b = self.world_segments(state)
        parts = [o.segment_distance(a, b) for o in self.obstacles]
        d = np.concatenate([p.d for p in parts])
        p_robot = np.concatenate([p.p_robot for p in parts])
        normal = np.concatenate([p.normal for p in parts])
        p_obstacle = np.concatenate([p.p_obstacle for p in parts])
        velocity = np.repeat(self._velocities(), len(self.segments), axis=0)
        rows = np.zeros((len(d), nv if with_rows else 0))
        if with_rows:
            rows = distance_rows(state, self._pair_joints, p_robot, normal)
        body_index = self._pair_bodies
        return DistanceSet(self.names, d, p_robot, p_obstacle, normal, rows, velocity, body_index)

    def damper_terms(self, state: KinematicState, cutoff: float = np.inf) -> tuple:
        """(d [m], rows nᵀJ [m/rad], normals, obstacle velocities [m/s] or None at rest) of every damper row
        (:attr:`row_names`): a pair's distance row, or, for a segment paired with a flat-faced obstacle closer
        than ``cutoff`` [m], the heights of its two end points above the contact plane (the plane through the
        obstacle's witness point, normal n), the lower first, and their rows (:mod:`qpik.support`)."""
        ds = self.evaluate(state)
        v = ds.obstacle_velocity if np.any(ds.obstacle_velocity) else None
        layout = self._layout
        if not len(layout.multi):
            return ds.d, ds.rows, ds.normal, v
        d, rows, normal = layout.expand(ds.d, ds.rows, ds.normal)
        near = layout.multi[ds.d[layout.multi] < cutoff]
        if len(near):
            a, b = self.world_segments(state)
            seg, n = self._pair_bodies[near], ds.normal[near]
            ends = np.stack([a[seg], b[seg]], axis=1)  # (A, 2, 3)
            heights = np.einsum("akj,aj->ak", ends - ds.p_obstacle[near][:, None, :], n)
            order = np.argsort(heights, axis=1, kind="stable")
            heights = np.take_along_axis(heights, order, axis=1)
            ends = np.take_along_axis(ends, order[:, :, None], axis=1)
            at = layout.rows_of(near)
            rows[at] = distance_rows(state, self._pair_joints[near].repeat(2), ends.reshape(-1, 3), normal[at])
            d[at] = np.where(heights < cutoff, heights, np.inf).reshape(-1)
        return d, rows, normal, (None if v is None else v[layout.pair])


def obstacle_velocity3(obstacle: Obstacle) -> np.ndarray:
    """The obstacle's velocity as a 3-vector [m/s] (zero for a static shape; z = 0 for a circle)."""
    v = np.asarray(getattr(obstacle, "velocity", np.zeros(3)), dtype=float).reshape(-1)
    return np.concatenate([v, np.zeros(3 - v.size)]) if v.size < 3 else v[:3]


def distance_rows(state: KinematicState, joints: np.ndarray, points: np.ndarray, normals: np.ndarray) -> np.ndarray:
    """Rows nᵀJ_p (P, nv) for points (P, 3) fixed to ``joints`` with normals (P, 3).

    With the world-frame Jacobian J = [J_v; J_ω] (linear part at the origin), J_p = J_v − [p]× J_ω on the
    joints supporting the point, so nᵀJ_p = nᵀJ_v + (p × n)ᵀ J_ω, masked by the support of each joint.
    """
    J = state.data.J
    rows = normals @ J[:3] + cross_rows(points, normals) @ J[3:]
    return rows * state.robot.support_mask[joints]


def link_segments(robot: Robot) -> list[Segment]:
    """The robot's moving links as segments: from each joint's origin to the origin of every joint hanging
    directly off its link (movable child joints, and fixed joints such as a tool flange or an end-effector
    frame); a joint with neither gets segments to the leaf frames fixed to it.

    Parts hanging further off through fixed joints (a tool body beyond its flange) are not modelled:
    load the robot's collision geometry (:func:`qpik.collision.load_arm`) to include them. Segments of
    zero length (coincident origins, as in a spherical wrist) are left out; each is named after the
    link its joint moves (with the end frame's name where a joint has several segments).
    """
    model = robot.model
    frames = model.frames
    link_of: dict[int, int] = {}  # joint → the index of its link's BODY frame
    for i, f in enumerate(frames):
        if f.type == pin.FrameType.BODY and f.parentJoint > 0 and frames[f.parentFrame].type == pin.FrameType.JOINT:
            link_of.setdefault(int(f.parentJoint), i)
    parents_of_frames = {int(f.parentFrame) for f in frames}
    segments: list[Segment] = []
    for j in range(1, model.njoints):
        ends = [(model.names[c], np.array(model.jointPlacements[c].translation)) for c in range(1, model.njoints)
                if model.parents[c] == j]  # fmt: skip
        link = link_of.get(j)
        ends += [
            (f.name, np.array(f.placement.translation))
            for f in frames
            if f.type == pin.FrameType.FIXED_JOINT
            and int(f.parentJoint) == j
            and link is not None
            and f.parentFrame == link
        ]
        if not ends:
            ends = [
                (f.name, np.array(f.placement.translation))
                for i, f in enumerate(frames)
                if int(f.parentJoint) == j and i not in parents_of_frames and f.type != pin.FrameType.JOINT
            ]
        ends = [(name, b) for name, b in ends if float(np.linalg.norm(b)) > 1e-9]
        body = robot.body_name(j)
        for name, b in ends:
            label = body if len(ends) == 1 else f"{body}-{name}"
            segments.append(Segment(label, j, np.zeros(3), b))
    return segments
