"""VelocityLimits: |Δq| ≤ q̇_max dt [rad] (linear in dt); never softened (the box always holds Δq = 0)."""

from __future__ import annotations

from typing import TYPE_CHECKING, ClassVar

import numpy as np

from qpik.constraints.base import Bounds, Constraint, velocity_names
from qpik.exceptions import InputError

if TYPE_CHECKING:
    from qpik.robot import Robot
    from qpik.state import KinematicState


class VelocityLimits(Constraint):
    """|Δq| ≤ q̇_max dt [rad] (linear in dt); joints with q̇_max ≤ 0 or non-finite are free.

    Args:
        robot: the robot (q̇_max from its URDF).
        scale: fraction of q̇_max allowed (0 < scale).
    """

    hard: ClassVar[bool] = True

    def __init__(self, robot: Robot, scale: float = 1.0):
        if not (np.isfinite(scale) and scale > 0):
            raise InputError(f"velocity limit scale must be a positive number, got {scale}")
        #: the robot the limits are read from (a problem refuses the limits of another robot)
        self.robot = robot
        self.names = velocity_names(robot, "velocity_limit")
        v = np.array(robot.v_max, dtype=float)
        self._v = np.where(np.isfinite(v) & (v > 0), v * scale, np.inf)
        self._dt: float | None = None
        self._arrays: tuple[np.ndarray, np.ndarray] = (self._v, self._v)

    def arrays(self, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """(−q̇_max dt, q̇_max dt) [rad], computed once per dt (read-only arrays, the hot path)."""
        if dt != self._dt:
            upper = self._v * dt
            lower = -upper
            upper.setflags(write=False)
            lower.setflags(write=False)
            self._dt, self._arrays = dt, (lower, upper)
        return self._arrays

    def evaluate(self, state: KinematicState, dt: float) -> Bounds:
        """(−q̇_max dt, q̇_max dt) [rad]."""
        upper = self._v * dt
        return Bounds(-upper, upper, self.names)
