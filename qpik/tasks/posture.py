"""PostureTask: the joints towards a reference configuration, e = q_ref ⊖ q, J = I."""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, ClassVar

import numpy as np
import pinocchio as pin

from qpik.exceptions import InputError
from qpik.tasks.base import Task, check_gain, check_weight

if TYPE_CHECKING:
    from qpik.robot import Robot
    from qpik.state import KinematicState


class PostureTask(Task):
    """Joint posture: e = q_ref ⊖ q (``pin.difference``) [rad], J = I (nv×nv).

    Args:
        robot: the robot.
        q_ref: the reference configuration (nq); default the neutral configuration.
        weight: a scalar or one positive weight per joint velocity coordinate (nv) [1/rad²].
        gain: fraction of the posture error corrected per sample [0, 1].
        name: the task's name.

    Raises:
        InputError: a configuration of the wrong size or outside the robot's limits, a bad weight or gain.
    """

    constant_jacobian: ClassVar[bool] = True

    def __init__(
        self,
        robot: Robot,
        q_ref: Sequence[float] | np.ndarray | None = None,
        weight: float | Sequence[float] = 1.0,
        gain: float = 1.0,
        name: str = "posture",
    ):
        self.robot = robot
        self.model = robot.model
        self.dim = robot.nv
        self.name = name
        self.weight = check_weight(weight, self.dim, name)
        self.gain = check_gain(gain, name)
        self._vector = robot.vector_joints
        self._eye = np.eye(robot.nv)
        self._eye.setflags(write=False)
        self.q_ref = pin.neutral(robot.model)
        if q_ref is not None:
            self.set_target(q_ref)

    def set_target(self, q_ref: Sequence[float] | np.ndarray) -> None:
        """The reference configuration (nq) [rad], copied and validated (:meth:`Robot.check_configuration`:
        size, real finite values, unit (cos, sin) pairs and quaternions, within the joint limits; about
        1–2 µs on a 7-joint arm).

        Args:
            q_ref: the reference configuration (nq) [rad or m].

        Raises:
            InputError: one line naming what is wrong.
        """
        try:
            self.q_ref = self.robot.check_configuration(q_ref, "target")
        except InputError as error:
            raise InputError(f"task {self.name!r}: {error}") from None

    def error(self, state: KinematicState) -> np.ndarray:
        """q_ref ⊖ q [rad] (q_ref − q for vector-space joints)."""
        if self._vector:
            return self.q_ref - state.q
        return pin.difference(self.model, state.q, self.q_ref)

    def jacobian(self, state: KinematicState) -> np.ndarray:
        """The identity (nv, nv) (read-only)."""
        return self._eye
