"""DistancePotentialTask: descend the EJM objective g = Σ 1/d_j over control points, as a task.

e = −κ ∇g (a joint displacement [rad] along the steepest descent of g, step κ [rad² per unit of g]),
J = I, so that a level asks Δq = −κ ∇g (a strict priority in a cascade, or a weighted term in one level).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, ClassVar

import numpy as np

from qpik.distances import DistanceModel
from qpik.exceptions import InputError
from qpik.potentials import inverse_distance
from qpik.tasks.base import Task, check_weight

if TYPE_CHECKING:
    from qpik.geometry import Obstacle
    from qpik.robot import BodyPoint, Robot
    from qpik.state import KinematicState

#: distances below this are taken as it in ∇g (a point on or inside an obstacle) [m]
DISTANCE_FLOOR = 1e-6


class DistancePotentialTask(Task):
    """Δq = −κ ∇g with g = Σ_j 1/d_j over control point × obstacle pairs (Baillieul's EJM objective).

    Args:
        robot: the robot.
        points: the control points (e.g. ``robot.body_point("J3")``).
        obstacles: the obstacles.
        step: κ [rad² per unit of g], > 0.
        weight: scalar or per joint (nv) weight.
        name: the task's name.

    Raises:
        InputError: no control point, no obstacle or a bad step.
    """

    constant_jacobian: ClassVar[bool] = True

    def __init__(
        self,
        robot: Robot,
        points: Sequence[BodyPoint],
        obstacles: Sequence[Obstacle],
        step: float = 0.01,
        weight: float | Sequence[float] = 1.0,
        name: str = "potential",
    ):
        if not points or not obstacles:
            raise InputError(f"task {name!r} needs control points and obstacles (g = Σ 1/d is empty without them)")
        if not (np.isfinite(step) and step > 0):
            raise InputError(f"task {name!r}: step κ must be a positive number, got {step!r}")
        self.robot = robot
        self.dim = robot.nv
        self.name = name
        self.step = float(step)
        self.weight = check_weight(weight, self.dim, name)
        self.distances = DistanceModel(points, obstacles)
        self._eye = np.eye(robot.nv)
        self._eye.setflags(write=False)

    def set_obstacles(self, obstacles: Sequence[Obstacle]) -> None:
        """Obstacles moved.

        Args:
            obstacles: the obstacles, moved or replaced (a list of `qpik.geometry` obstacles with distinct
                names).
        """
        self.distances.set_obstacles(obstacles)

    def gradient(self, state: KinematicState) -> np.ndarray:
        """∇g (nv,) [m⁻¹/rad]."""
        ds = self.distances.evaluate(state)
        return inverse_distance(np.maximum(ds.d, DISTANCE_FLOOR), ds.rows).grad

    def error(self, state: KinematicState) -> np.ndarray:
        """−κ ∇g [rad]."""
        return -self.step * self.gradient(state)

    def jacobian(self, state: KinematicState) -> np.ndarray:
        """The identity (nv, nv)."""
        return self._eye
