"""CenterOfMassTask: the robot's centre of mass towards a world target (a humanoid keeping its balance over its
feet, a mobile manipulator keeping its CoM over its base).

    e = c_target − c(q) [m] (rows of [x y z], world axes),    J = J_com = ∂c/∂q (3 × nv)

with c = Σ_i m_i c_i / Σ_i m_i over every body of the model. Both come from one Pinocchio call on the
state's kinematics (``jacobianCenterOfMass`` without q: the joint placements and Jacobians of the last
update are reused, nothing is recomputed from q).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np
import pinocchio as pin

from qpik.exceptions import InputError, UnknownNameError
from qpik.tasks.base import Task, check_gain, check_lm_damping, check_weight
from qpik.tasks.frame import check_position

if TYPE_CHECKING:
    from qpik.robot import Robot
    from qpik.state import KinematicState

#: named row sets of a centre-of-mass task (indices into [x, y, z])
COM_ROWS: dict[str, tuple[int, ...]] = {"position": (0, 1, 2), "xy": (0, 1), "z": (2,)}


class CenterOfMassTask(Task):
    """The centre of mass towards a world target: e = c_target − c(q) [m], J = J_com (module doc).

    Args:
        robot: the robot (its bodies' masses from the URDF's inertials).
        rows: "position" (x, y, z), "xy" (the ground projection, for balance) or "z", or indices into [x y z].
        weight: a scalar or one weight per row [1/m²] (0 disables a row).
        gain: fraction of the error corrected per sample [0, 1].
        lm_damping: μ of the error-scaled (Levenberg-Marquardt) damping μ‖W^{1/2} k e‖² this task adds [1].
        name: the task's name.

    The target is set with :meth:`set_target` (a world position [m]) or :meth:`set_target_from_state`.

    Raises:
        InputError: a robot without mass, bad rows, weight, gain or lm_damping.
    """

    def __init__(
        self,
        robot: Robot,
        rows: str | Sequence[int] = "position",
        weight: float | Sequence[float] = 1.0,
        gain: float = 1.0,
        lm_damping: float = 0.0,
        name: str = "com",
    ):
        if not sum(inertia.mass for inertia in robot.model.inertias) > 0:
            raise InputError(f"task {name!r}: robot {robot.name!r} has no mass (its URDF links have no <inertial>)")
        self.robot, self.model = robot, robot.model
        if isinstance(rows, str):
            if rows not in COM_ROWS:
                raise UnknownNameError("centre-of-mass rows", rows, COM_ROWS)
            idx = COM_ROWS[rows]
        else:
            try:
                idx = tuple(sorted(int(r) for r in rows))
            except (TypeError, ValueError):
                idx = ()
            if not idx or idx[0] < 0 or idx[-1] > 2 or len(set(idx)) != len(idx):
                raise InputError(f"task {name!r}: rows must be a name ({', '.join(COM_ROWS)}) or distinct indices in "
                                 f"0..2 of [x y z], got {rows!r}")  # fmt: skip
        self.rows = np.array(idx, dtype=int)
        self._all = self.rows.size == 3
        self.dim = int(self.rows.size)
        self.name = name
        self.weight = check_weight(weight, self.dim, name)
        self.gain = check_gain(gain, name)
        self.lm_damping = check_lm_damping(lm_damping, name)
        self.target: np.ndarray | None = None

    def com(self, state: KinematicState) -> np.ndarray:
        """The centre of mass c(q) in the world [m] (a copy)."""
        data = state.data
        pin.jacobianCenterOfMass(state.model, data, False)
        return np.array(data.com[0])

    def set_target(self, position: Sequence[float] | np.ndarray) -> None:
        """The target position of the centre of mass in the world [m] (3 numbers, copied; the rows the task does not
        track are not read).

        Args:
            position: the target (3,) [m].

        Raises:
            InputError: not 3 finite numbers.
        """
        self.target = check_position(position, f"target of task {self.name!r}")

    def set_target_from_state(self, state: KinematicState) -> None:
        """Hold the centre of mass where it is at ``state``."""
        self.target = self.com(state)

    def error(self, state: KinematicState) -> np.ndarray:
        """c_target − c(q) on the task's rows [m]."""
        if self.target is None:
            raise InputError(f"task {self.name!r} has no target: call set_target or set_target_from_state first")
        data = state.data
        pin.jacobianCenterOfMass(state.model, data, False)
        e = self.target - data.com[0]
        return e if self._all else e[self.rows]

    def jacobian(self, state: KinematicState) -> np.ndarray:
        """J_com on the task's rows (dim, nv) [m/rad]."""
        J = pin.jacobianCenterOfMass(state.model, state.data, False)
        return J if self._all else J[self.rows]
