"""Tasks: an error and a Jacobian, so that the same task works in GPM, EJM, QP and HQP.

A task's ``error(state, reference)`` is the closed-loop error e = x_ref − x(q) (the paper's δx of
eq. 2.1: imposed minus achieved), and ``jacobian(state)`` is J = ∂x/∂q, so that a joint displacement
Δq reduces the error to first order as e − J Δq. Rows of a frame task are taken from
[x, y, z, ωx, ωy, ωz] in world axes.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Sequence

import numpy as np
import pinocchio as pin

from qpik.exceptions import InputError, UnknownNameError
from qpik.paths import Reference
from qpik.robot import Robot
from qpik.state import KinematicState

TASK_TYPES = ("position", "position2d", "pose", "pose2d")


class Task(ABC):
    """Base class: ``dim`` rows of error and Jacobian, with a weight and a gain."""

    dim: int
    name: str

    @abstractmethod
    def error(self, state: KinematicState, reference: Reference) -> np.ndarray:
        """e = x_ref − x(q), shape (dim,) [m] or [rad]."""

    @abstractmethod
    def jacobian(self, state: KinematicState) -> np.ndarray:
        """J = ∂x/∂q, shape (dim, nv)."""


class FrameTask(Task):
    """Position and/or orientation of one frame, in world axes.

    Args:
        robot: the robot.
        frame: the tracked frame's name.
        rows: which of [x, y, z, ωx, ωy, ωz] are tracked, e.g. (0, 1) for a planar point,
            (0, 1, 2) for a 3D position, (0, 1, 5) for a planar pose, range(6) for a full pose.
        rotation0: the frame's start orientation in the world (3×3); the reference orientation is
            ``reference.rotation @ rotation0``. Needed when an orientation row is tracked.

    The orientation error is log₃(R_ref Rᵀ) in world axes, whose rate is −ω to first order, so the
    rows of J for it are the world angular Jacobian.
    """

    def __init__(
        self,
        robot: Robot,
        frame: str,
        rows: Sequence[int] = (0, 1, 2),
        rotation0: np.ndarray | None = None,
        name: str | None = None,
    ):
        self.frame = frame
        self.frame_id = robot.frame_id(frame)
        self.rows = np.array(sorted(set(int(r) for r in rows)), dtype=int)
        if self.rows.size == 0 or self.rows.min() < 0 or self.rows.max() > 5:
            raise InputError(f"task rows must be indices in 0..5, got {list(rows)}")
        self.position_rows = self.rows[self.rows < 3]
        self.rotation_rows = self.rows[self.rows >= 3] - 3
        self.dim = int(self.rows.size)
        self.rotation0 = np.eye(3) if rotation0 is None else np.asarray(rotation0, dtype=float)
        self.name = name or f"frame:{frame}"

    def error(self, state: KinematicState, reference: Reference) -> np.ndarray:
        """[p_ref − p ; log₃(R_ref Rᵀ)] restricted to the tracked rows."""
        M = state.data.oMf[self.frame_id]
        e_p = (reference.position - M.translation)[self.position_rows]
        if self.rotation_rows.size == 0:
            return e_p
        R_ref = reference.rotation @ self.rotation0
        e_r = pin.log3(R_ref @ M.rotation.T)[self.rotation_rows]
        return np.concatenate([e_p, e_r])

    def jacobian(self, state: KinematicState) -> np.ndarray:
        """World-aligned frame Jacobian rows (dim, nv)."""
        if self.rotation_rows.size == 0:
            return state.frame_position_jacobian(self.frame_id)[self.position_rows]
        return state.frame_jacobian(self.frame_id)[self.rows]


class PostureTask(Task):
    """Joint posture: e = q_ref ⊖ q (pin.difference), J = I (nv×nv)."""

    def __init__(self, robot: Robot, q_ref: np.ndarray, name: str = "posture"):
        self.model = robot.model
        self.q_ref = robot.check_configuration(q_ref, "posture reference")
        self.dim = robot.nv
        self.name = name
        self._eye = np.eye(robot.nv)

    def error(self, state: KinematicState, reference: Reference | None = None) -> np.ndarray:
        """q_ref ⊖ q [rad]."""
        return pin.difference(self.model, state.q, self.q_ref)

    def jacobian(self, state: KinematicState) -> np.ndarray:
        """The identity (nv, nv)."""
        return self._eye


def make_frame_task(robot: Robot, kind: str, frame: str, q0: np.ndarray) -> FrameTask:
    """The end-effector task of a scenario: ``kind`` in TASK_TYPES, on ``frame``, started at ``q0``."""
    rows = {"position": (0, 1, 2), "position2d": (0, 1), "pose": range(6), "pose2d": (0, 1, 5)}
    if kind not in rows:
        raise UnknownNameError("task type", kind, TASK_TYPES)
    state = KinematicState(robot, q0)
    rotation0 = np.array(state.frame_placement(robot.frame_id(frame)).rotation)
    return FrameTask(robot, frame, rows[kind], rotation0=rotation0, name=f"{kind}:{frame}")
