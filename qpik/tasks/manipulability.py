"""ManipulabilityTask: climb the gradient of Yoshikawa's manipulability of a frame, the classic secondary objective
of redundancy resolution (Yoshikawa 1985; Liégeois 1977 for the gradient projection).

    m(q) = √det(J Jᵀ)   (J: the chosen rows of the frame's world-aligned Jacobian),   e = κ ∇m,   J_task = I

so that a level asks Δq = κ ∇m [rad] (a low priority in a cascade, or a weighted term beside the main tasks), and
:class:`qpik.controllers.GradientProjection` takes the same task as its null-space objective (``objective=``).
∇m = m (tr(A⁻¹ ∂A/∂q_j) / 2)_j with A = J Jᵀ, i.e. ∂m/∂q_j = m ⟨(J Jᵀ)⁻¹ J, ∂J/∂q_j⟩, and the kinematic Hessian
∂J/∂q_j of the world-aligned Jacobian's columns (v_i, ω_i) (Haviland & Corke 2022, for any joint):

    ∂ω_i/∂q_j = ω_j × ω_i,  ∂v_i/∂q_j = ω_j × v_i     when j's joint supports i's (or is the same joint)
    ∂ω_i/∂q_j = 0,          ∂v_i/∂q_j = ω_i × v_j     otherwise

m does not change when the whole robot turns or moves, so a floating or planar base gets no gradient. At a
singularity (m = 0) the gradient is taken as zero.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, ClassVar

import numpy as np
import pinocchio as pin

from qpik.exceptions import InputError
from qpik.tasks.base import Task, check_weight
from qpik.tasks.frame import frame_rows

if TYPE_CHECKING:
    from qpik.robot import Robot
    from qpik.state import KinematicState

_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


class ManipulabilityTask(Task):
    """Δq = κ ∇m, m = √det(J Jᵀ) of a frame (module doc); nv rows, J = I.

    Args:
        robot: the robot.
        frame: the frame whose manipulability is climbed (an end effector).
        rows: the rows of the frame's Jacobian m measures: "pose" (6), "position" (3), "orientation",
            "position2d" (a planar arm), "pose2d", or indices into [x y z ωx ωy ωz].
        step: κ, the step along ∇m per sample [rad² per unit of m], > 0.
        weight: a scalar or one per joint velocity coordinate [1/rad²] (0 disables a row).
        name: the task's name (default ``manipulability:FRAME``).

    Raises:
        FrameNotFound: ``frame`` is not a frame of the robot.
        InputError: bad rows, step or weight, or more rows than joints (m is then always 0).
    """

    constant_jacobian: ClassVar[bool] = True

    def __init__(
        self,
        robot: Robot,
        frame: str,
        rows: str | Sequence[int] = "pose",
        step: float = 0.01,
        weight: float | Sequence[float] = 1.0,
        name: str | None = None,
    ):
        self.robot, self.frame, self.frame_id = robot, frame, robot.frame_id(frame)
        self.rows = frame_rows(rows)
        self.name = name or f"manipulability:{frame}"
        if self.rows.size > robot.nv:
            raise InputError(f"task {self.name!r}: {self.rows.size} rows for {robot.nv} joints: m = √det(J Jᵀ) is 0")
        if isinstance(step, bool) or not isinstance(step, (int, float)) or not (np.isfinite(step) and step > 0):
            raise InputError(f"task {self.name!r}: step κ must be a positive number [rad² per unit of m], got {step!r}")
        self.step = float(step)
        self.dim = robot.nv
        self.weight = check_weight(weight, self.dim, self.name)
        model = robot.model
        joint_of = np.zeros(robot.nv, dtype=int)
        for j in range(1, model.njoints):
            jm = model.joints[j]
            joint_of[jm.idx_v : jm.idx_v + jm.nv] = j
        #: upstream[j, i]: the joint of velocity coordinate j supports (or is) the joint of coordinate i
        self._upstream = robot.support_mask[joint_of][:, :].T.astype(bool)
        self._eye = np.eye(robot.nv)
        self._eye.setflags(write=False)

    def _jacobian_rows(self, state: KinematicState) -> np.ndarray:
        return pin.getFrameJacobian(state.model, state.data, self.frame_id, _LWA)

    def manipulability(self, state: KinematicState) -> float:
        """m = √det(J Jᵀ) ≥ 0 of the frame's chosen rows at ``state``."""
        J = self._jacobian_rows(state)[self.rows]
        return float(np.sqrt(max(np.linalg.det(J @ J.T), 0.0)))

    def kinematic_hessian(self, state: KinematicState) -> np.ndarray:
        """∂J/∂q_j of the frame's world-aligned Jacobian, (nv, 6, nv): [j] is the derivative along coordinate j."""
        J = self._jacobian_rows(state)
        V, W = J[:3].T, J[3:].T  # (nv, 3): v_i, ω_i
        up = self._upstream[:, :, None]
        dv = np.where(up, np.cross(W[:, None, :], V[None, :, :]), np.cross(W[None, :, :], V[:, None, :]))
        dw = np.where(up, np.cross(W[:, None, :], W[None, :, :]), 0.0)
        return np.concatenate((dv, dw), axis=2).transpose(0, 2, 1)

    def gradient(self, state: KinematicState) -> np.ndarray:
        """∇m (nv,) [unit of m per rad] (zero at a singularity)."""
        J = self._jacobian_rows(state)[self.rows]
        A = J @ J.T
        det = float(np.linalg.det(A))
        if not det > 0:
            return np.zeros(self.robot.nv)
        B = np.linalg.solve(A, J)
        H = self.kinematic_hessian(state)[:, self.rows, :]
        return np.sqrt(det) * np.einsum("ai,jai->j", B, H)

    def error(self, state: KinematicState) -> np.ndarray:
        """κ ∇m [rad]."""
        return self.step * self.gradient(state)

    def jacobian(self, state: KinematicState) -> np.ndarray:
        """The identity (nv, nv)."""
        return self._eye
