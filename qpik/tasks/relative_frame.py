"""RelativeFrameTask: the pose of one frame of the robot in another of its frames (two hands holding one box, a
tool held relative to a moving part, a hand relative to a mobile base).

With the world placements T_r = (R_r, p_r) of the root frame and T_f = (R_f, p_f) of the frame, the frame's pose
in the root is p_rf = R_rᵀ (p_f − p_r), R_rf = R_rᵀ R_f. The error is a :class:`qpik.tasks.FrameTask`'s, in
the root's axes,

    e = [p_target − p_rf ; log₃(R_target R_rfᵀ)]     [m, rad]; rows of [x y z ωx ωy ωz] in the root's axes,

and the rows of J are the rates of p_rf and of the relative rotation, from the two frames' world-aligned
Jacobians J_f, J_r (``LOCAL_WORLD_ALIGNED``):

    J_p = R_rᵀ (J_f,v − J_r,v + [p_f − p_r]× J_r,ω),       J_ω = R_rᵀ (J_f,ω − J_r,ω)

(ṗ_rf = R_rᵀ (v_f − v_r − ω_r × (p_f − p_r)) and ω_rf = R_rᵀ (ω_f − ω_r)). As for the frame task, the
orientation rows are J_ω by default (``jacobian="world"``: the rate of the log₃ error at the target) or
Jlog₃(R_target R_rfᵀ) J_ω (``"jlog"``: its exact derivative everywhere). With the world frame
(``"universe"``) as the root, the task is the frame task.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np
import pinocchio as pin

from qpik.exceptions import InputError
from qpik.tasks.base import Task, check_gain, check_lm_damping, check_weight
from qpik.tasks.frame import check_jacobian, frame_rows, parse_target

if TYPE_CHECKING:
    from qpik.robot import Robot
    from qpik.state import KinematicState

_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


class RelativeFrameTask(Task):
    """The pose of ``frame`` in ``root`` towards a target given in ``root`` (module doc).

    Args:
        robot: the robot.
        frame: the frame whose pose is regulated.
        root: the frame the pose is expressed in ("universe": the world, as a FrameTask).
        rows: "position", "orientation", "pose", "position2d", "pose2d" or indices into [x y z ωx ωy ωz]
            (in the root's axes).
        weight: a scalar or one positive weight per row [1/m², 1/rad²] (0 disables a row).
        gain: fraction of the error corrected per sample [0, 1].
        jacobian: "world" (J_ω for the orientation rows) or "jlog" (Jlog₃ J_ω, the exact derivative).
        lm_damping: μ of the error-scaled (Levenberg-Marquardt) damping μ‖W^{1/2} k e‖² this task adds [1].
        name: the task's name (default ``relative:FRAME/ROOT``).

    The target is set with :meth:`set_target` (the pose of the frame in the root: a ``pin.SE3``, or position
    [m] and rotation) or :meth:`set_target_from_state`; until then a problem refuses to solve the task.

    Raises:
        FrameNotFound: ``frame`` or ``root`` is not a frame of the robot.
        InputError: the same frame twice, bad rows, weight, gain, jacobian or lm_damping.
    """

    def __init__(
        self,
        robot: Robot,
        frame: str,
        root: str,
        rows: str | Sequence[int] = "pose",
        weight: float | Sequence[float] = 1.0,
        gain: float = 1.0,
        jacobian: str = "world",
        lm_damping: float = 0.0,
        name: str | None = None,
    ):
        self.robot, self.model = robot, robot.model
        self.frame, self.root = frame, root
        self.frame_id, self.root_id = robot.frame_id(frame), robot.frame_id(root)
        if self.frame_id == self.root_id:
            raise InputError(f"relative frame task: frame and root are both {frame!r}; its pose in itself is fixed")
        self.rows = frame_rows(rows)
        self.dim = int(self.rows.size)
        self.name = name or f"relative:{frame}/{root}"
        self.weight = check_weight(weight, self.dim, self.name)
        self.gain = check_gain(gain, self.name)
        self.jacobian_kind = check_jacobian(jacobian, self.name)
        self.lm_damping = check_lm_damping(lm_damping, self.name)
        self._rotation_rows = bool((self.rows >= 3).any())
        self._all = self.dim == 6
        self.target_position: np.ndarray | None = None
        self.target_rotation: np.ndarray | None = None
        self._what = (f"target position of task {self.name!r}", f"target rotation of task {self.name!r}")

    def set_target(
        self,
        target: pin.SE3 | None = None,
        *,
        position: Sequence[float] | np.ndarray | None = None,
        rotation: np.ndarray | None = None,
    ) -> None:
        """The target pose of the frame in the root: a ``pin.SE3``, or ``position`` [m] and/or ``rotation``
        (3×3), both in the root's axes (copied; a side left out keeps its value).

        Args:
            target: the target placement T_root_target (a `pin.SE3`), or None to give the sides by name.
            position: the target position in the root (3,) [m].
            rotation: the target rotation R_root_target (3×3), orthonormal with det +1.

        Raises:
            InputError: a non-finite position, a matrix that is not a rotation, or nothing given.
        """
        p, R = parse_target(target, position, rotation, self.name, self._what)
        if p is not None:
            self.target_position = p
        if R is not None:
            self.target_rotation = R

    def relative_pose(self, state: KinematicState) -> tuple[np.ndarray, np.ndarray]:
        """(R_rf, p_rf): the frame's rotation and position [m] in the root at ``state`` (new arrays)."""
        R_r, p_r = state.frame_views(self.root_id)
        R_f, p_f = state.frame_views(self.frame_id)
        return R_r.T @ R_f, R_r.T @ (p_f - p_r)

    def set_target_from_state(self, state: KinematicState) -> None:
        """Hold the frame where it is in the root at ``state``."""
        R, p = self.relative_pose(state)
        self.set_target(position=p, rotation=R)

    def _error6(self, state: KinematicState) -> tuple[np.ndarray, np.ndarray]:
        """(e over all six rows, E = R_target R_rfᵀ)."""
        p_t, R_t = self.target_position, self.target_rotation
        if p_t is None or R_t is None:
            raise InputError(f"task {self.name!r} has no target: call set_target or set_target_from_state first")
        R_rf, p_rf = self.relative_pose(state)
        E = R_t @ R_rf.T
        e = np.empty(6)
        np.subtract(p_t, p_rf, out=e[:3])
        e[3:] = pin.log3(E)
        return e, E

    def error(self, state: KinematicState) -> np.ndarray:
        """[p_target − p_rf ; log₃(R_target R_rfᵀ)] restricted to the task's rows [m, rad]."""
        e, _ = self._error6(state)
        return e if self._all else e[self.rows]

    def jacobian(self, state: KinematicState) -> np.ndarray:
        """The rows of [J_p ; J_ω] (or Jlog₃ J_ω) in the root's axes (dim, nv)."""
        model, data = state.model, state.data
        J_f = pin.getFrameJacobian(model, data, self.frame_id, _LWA)
        J_r = pin.getFrameJacobian(model, data, self.root_id, _LWA)
        R_r, p_r = state.frame_views(self.root_id)
        _, p_f = state.frame_views(self.frame_id)
        d = p_f - p_r
        J_f -= J_r  # J_f,v − J_r,v and J_f,ω − J_r,ω (a fresh array of Pinocchio's)
        J_f[:3] += np.cross(d, J_r[3:].T).T  # + [d]× J_r,ω
        J = np.empty((6, J_f.shape[1]))
        Rt = R_r.T
        np.matmul(Rt, J_f[:3], out=J[:3])
        np.matmul(Rt, J_f[3:], out=J[3:])
        if self.jacobian_kind == "jlog" and self._rotation_rows:
            _, E = self._error6(state)
            J[3:] = pin.Jlog3(E) @ J[3:]
        return J if self._all else J[self.rows]
