"""The bodies rigid with a frame, placed at given poses of that frame: their clearance to obstacles.

A pose task asks a frame to be at a pose; the collision bodies fixed to the frame's parent joint (a hand, its
fingers, the last link) are then at one place, whatever the rest of the arm does. Where those bodies, placed so,
come closer to an obstacle than the controllers' safety distance, no controller that keeps that distance can
track the pose exactly: its error there is at least the shortfall. :func:`frame_body_clearance` measures them
with coal on the robot's collision geometry (the convex hulls the dampers measure), for any arm and frame.
"""

from __future__ import annotations

from collections.abc import Sequence

import coal
import numpy as np
import pinocchio as pin

from qpik.collision import obstacle_shape
from qpik.exceptions import InputError
from qpik.geometry import Obstacle
from qpik.robot import Robot

__all__ = ["frame_body_clearance", "rigid_bodies"]


def rigid_bodies(robot: Robot, frame: str) -> list[tuple[str, coal.CollisionGeometry, pin.SE3]]:
    """The collision bodies rigid with ``frame`` (those on its parent joint): (name, shape, placement in the
    frame).

    Args:
        robot: the robot, with its collision geometry.
        frame: the frame's name.

    Raises:
        InputError: a robot loaded without collision geometry, or a frame with no body on its joint.
        FrameNotFound: an unknown frame.
    """
    geometry = robot.collision_model
    if geometry is None or not geometry.ngeoms:
        raise InputError(
            f"frame_body_clearance: robot {robot.name!r} has no collision bodies; load it with "
            "qpik.collision.load_arm(urdf, package_dirs)"
        )
    model = robot.model
    f = model.frames[robot.frame_id(frame)]
    frame_in_joint = f.placement
    out = [
        (obj.name, obj.geometry, frame_in_joint.actInv(obj.placement))
        for obj in geometry.geometryObjects
        if obj.parentJoint == f.parentJoint
    ]
    if not out:
        raise InputError(f"frame_body_clearance: no collision body moves rigidly with frame {frame!r}")
    return out


def frame_body_clearance(
    robot: Robot,
    frame: str,
    poses: Sequence[pin.SE3],
    obstacles: Sequence[Obstacle] | Sequence[Sequence[Obstacle]],
) -> np.ndarray:
    """The obstacles' distance to the bodies rigid with ``frame``, placed so that the frame is at each pose [m].

    Args:
        robot: the robot, with its collision geometry (:func:`qpik.collision.load_arm`).
        frame: the frame (a pose task's, e.g. the hand).
        poses: the frame's world poses (``pin.SE3``), one per sample.
        obstacles: the obstacles, the same for every pose, or one list of obstacles per pose (moving ones).

    Returns:
        (len(poses),) the smallest signed distance of those bodies to the obstacles at each pose [m] (coal's, on
        the robot's collision geometry; +inf without obstacles).

    Raises:
        InputError: see :func:`rigid_bodies`; per-pose obstacles of another count than the poses.
    """
    bodies = rigid_bodies(robot, frame)
    poses = list(poses)
    per_pose = bool(obstacles) and not isinstance(obstacles[0], Obstacle)
    if per_pose and len(obstacles) != len(poses):
        raise InputError(f"frame_body_clearance: {len(obstacles)} obstacle lists for {len(poses)} poses")
    shapes = None if per_pose else [obstacle_shape(o) for o in obstacles]  # type: ignore[arg-type]
    request = coal.DistanceRequest()
    out = np.full(len(poses), np.inf)
    for k, pose in enumerate(poses):
        here = [obstacle_shape(o) for o in obstacles[k]] if per_pose else shapes  # type: ignore[union-attr]
        for _, shape, offset in bodies:
            placed = pose * offset
            for other, placement in here or ():
                # a fresh result per call: coal 3 keeps a reused result's stale minimum after a penetrating call
                d = coal.distance(shape, placed, other, placement, request, coal.DistanceResult())
                out[k] = min(out[k], d)
    return out
