"""VelocityLimits: |Δq| ≤ q̇_max dt [rad] (linear in dt); never softened (the box always holds Δq = 0).

q̇_max comes from the URDF (``<limit velocity=...>``) or, joint by joint, from ``limits``: the way to bound a
mobile or floating base, whose root joint has no URDF limit (Pinocchio gives it an unbounded one). A joint
without a limit (none given, a non-positive one, or one of :data:`UNLIMITED` or more) is free.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, ClassVar

import numpy as np

from qpik.constraints.base import Bounds, Constraint, velocity_names
from qpik.exceptions import InputError

if TYPE_CHECKING:
    from qpik.robot import Robot
    from qpik.state import KinematicState

#: a velocity limit at least this large is no limit (Pinocchio fills a root joint's with the largest double)
UNLIMITED = 1e10


class VelocityLimits(Constraint):
    """|Δq| ≤ q̇_max dt [rad] (linear in dt); joints without a limit are free.

    Args:
        robot: the robot (q̇_max from its URDF).
        scale: fraction of q̇_max allowed (0 < scale).
        limits: q̇_max by joint name, overriding the URDF's: one number for every velocity coordinate of the
            joint, or one per coordinate [rad/s, m/s]; ``inf`` frees a coordinate. A planar root's coordinates
            are (v_x, v_y, ω_z), a free flyer's (v_x, v_y, v_z, ω_x, ω_y, ω_z), both in the base's own axes.

    Raises:
        InputError: a bad scale, or a limit that is not positive, or of the wrong count.
        UnknownNameError: a joint name that names no joint of the robot.
    """

    hard: ClassVar[bool] = True
    #: the box does not depend on the state (qpik.problem.horizon)
    state_gain: ClassVar[float] = 0.0

    def __init__(self, robot: Robot, scale: float = 1.0, limits: Mapping[str, float | Sequence[float]] | None = None):
        number = isinstance(scale, (int, float, np.floating)) and not isinstance(scale, bool)
        if not (number and math.isfinite(scale) and scale > 0):
            raise InputError(f"velocity limit scale must be a positive number, got {scale!r}")
        #: the robot the limits are read from (a problem refuses the limits of another robot)
        self.robot = robot
        self.names = velocity_names(robot, "velocity_limit")
        v = np.array(robot.v_max, dtype=float)
        for joint, value in (limits or {}).items():
            rows = _joint_rows(robot, joint)
            v[rows] = _check_limit(value, rows.stop - rows.start, joint)
        self._v = np.where(np.isfinite(v) & (v > 0) & (v < UNLIMITED), v * scale, np.inf)
        self._dt: float | None = None
        self._arrays: tuple[np.ndarray, np.ndarray] = (self._v, self._v)

    @property
    def v_max(self) -> np.ndarray:
        """q̇_max per velocity coordinate after the scale (inf: free) [rad/s or m/s]."""
        return self._v.copy()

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


def _joint_rows(robot: Robot, joint: str) -> slice:
    """The velocity coordinates of joint ``joint`` (UnknownNameError naming the joints when there is none)."""
    jm = robot.model.joints[robot.joint_id(joint)]
    return slice(jm.idx_v, jm.idx_v + jm.nv)


def _check_limit(value: object, count: int, joint: str) -> np.ndarray:
    """``count`` positive limits from a number or a sequence of ``count`` numbers (inf allowed)."""
    try:
        if isinstance(value, bool) or (isinstance(value, (list, tuple)) and any(isinstance(x, bool) for x in value)):
            raise TypeError
        arr = np.array(value, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise InputError(f"velocity limit of joint {joint!r} must be a positive number or {count} of them, "
                         f"got {value!r}") from None  # fmt: skip
    if arr.size == 1:
        arr = np.full(count, arr[0])
    if arr.size != count:
        raise InputError(f"velocity limit of joint {joint!r} needs 1 or {count} values (one per velocity "
                         f"coordinate), got {arr.size}")  # fmt: skip
    if not np.all(arr > 0):  # NaN fails too
        raise InputError(f"velocity limits of joint {joint!r} must be positive (inf: free), got {arr.tolist()}")
    return arr
