"""PostureTask: the joints towards a reference configuration, e = q_ref ⊖ q, J = I.

On a robot with a floating or planar root (a humanoid, a mobile base) the root's velocity coordinates are
left out by default (``base=False``): a posture then shapes the joints and never drives the base, whose
place the other tasks decide; the rows are the joints' only (J = I with the base's rows removed).
"""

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
    """Joint posture: e = q_ref ⊖ q (``pin.difference``) [rad], J = I (nv×nv; without a floating or planar
    root's rows unless ``base``).

    Args:
        robot: the robot.
        q_ref: the reference configuration (nq); default the neutral configuration.
        weight: a scalar or one positive weight per row (per joint velocity coordinate) [1/rad²].
        gain: fraction of the posture error corrected per sample [0, 1].
        name: the task's name.
        base: also pull a floating or planar root towards q_ref's (default False: the base is left out, the
            rows are the other joints', ``dim = nv − 6`` for a free flyer, ``nv − 3`` for a planar root).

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
        base: bool = False,
    ):
        self.robot = robot
        self.model = robot.model
        self.base = bool(base)
        rows = np.arange(robot.nv)
        if not self.base:
            rows = np.setdiff1d(rows, robot.base_velocity_indices)
        #: the velocity coordinates the task's rows are (every one but a floating or planar root's by default)
        self.rows = rows
        self._all_rows = rows.size == robot.nv
        self.dim = int(rows.size)
        self.name = name
        self.weight = check_weight(weight, self.dim, name)
        self.gain = check_gain(gain, name)
        self._vector = robot.vector_joints
        self._eye = np.eye(robot.nv)[rows]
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
        """q_ref ⊖ q [rad] (q_ref − q for vector-space joints), the task's rows."""
        if self._vector:
            return self.q_ref - state.q
        e = pin.difference(self.model, state.q, self.q_ref)
        return e if self._all_rows else e[self.rows]

    def jacobian(self, state: KinematicState) -> np.ndarray:
        """The identity (nv, nv), or its rows of the task (read-only)."""
        return self._eye
