"""KinematicState: one configuration of a robot and everything computed from it.

``update(q)`` runs forward kinematics, the joint Jacobians and the frame placements once per sample;
tasks, constraints and controllers only read from the state afterwards. With ``lazy = True`` (set by
controllers whose step reads only q, such as the planar paths of gpm and qp) ``update`` records q and
the same computation runs on the first read of ``data`` or of a placement, so every consumer still
sees the kinematics of the last update. Jacobians are expressed in
the world frame (``LOCAL_WORLD_ALIGNED``: linear rows are the velocity of the point in world axes,
angular rows the angular velocity in world axes), as matrices of shape (rows, nv) mapping a joint
displacement Δq [rad] to a displacement [m] or rotation [rad].
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from qpik.robot import BodyPoint, Robot

_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


def skew(v: np.ndarray) -> np.ndarray:
    """The cross-product matrix [v]× with [v]× w = v × w."""
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


class KinematicState:
    """Kinematics of ``robot`` at one configuration.

    Attributes:
        robot: the robot described.
        data: Pinocchio data, valid for the last ``update`` (computed on this read when ``lazy``).
        lazy: defer Pinocchio's computation from ``update`` to the first read (default False).
    """

    def __init__(self, robot: Robot, q: np.ndarray | None = None):
        self.robot = robot
        self.model = robot.model
        self._data = robot.model.createData()
        self._q = pin.neutral(robot.model)
        self._joint_jacobians: dict[int, np.ndarray] = {}
        self._placement_refs: dict[tuple[int, ...], list] = {}
        self._stale = False
        self.lazy = False
        self.update(self._q if q is None else q)

    @property
    def data(self) -> pin.Data:
        """Pinocchio data at the last update (joint placements, Jacobians ``data.J``, frame placements)."""
        if self._stale:
            self._compute()
        return self._data

    def _compute(self) -> None:
        model, data = self.model, self._data
        pin.computeJointJacobians(model, data, self._q)
        pin.updateFramePlacements(model, data)
        self._stale = False

    @property
    def q(self) -> np.ndarray:
        """The configuration of the last update (a read-only copy)."""
        return self._q

    def update(self, q: np.ndarray) -> None:
        """Compute forward kinematics, joint Jacobians and frame placements at ``q`` (nq)."""
        q = np.array(q, dtype=float)
        q.setflags(write=False)
        self._q = q
        if self._joint_jacobians:
            self._joint_jacobians.clear()
        if self.lazy:
            self._stale = True
            return
        model, data = self.model, self._data
        pin.computeJointJacobians(model, data, q)
        pin.updateFramePlacements(model, data)
        self._stale = False

    # ----------------------------------------------------------------- placements
    def frame_placement(self, frame_id: int) -> pin.SE3:
        """World placement T_world_frame of frame ``frame_id``."""
        return self.data.oMf[frame_id]

    def frame_position(self, frame_id: int) -> np.ndarray:
        """World position of frame ``frame_id`` [m] (a copy)."""
        return np.array(self.data.oMf[frame_id].translation)

    def joint_placement(self, joint: int) -> pin.SE3:
        """World placement T_world_joint."""
        return self.data.oMi[joint]

    def point_position(self, point: BodyPoint) -> np.ndarray:
        """World position of a point fixed to a joint frame [m]."""
        return self.data.oMi[point.joint].act(point.local)

    # ----------------------------------------------------------------- Jacobians
    def joint_jacobian(self, joint: int) -> np.ndarray:
        """6×nv Jacobian of joint ``joint``'s origin, LOCAL_WORLD_ALIGNED (cached per update)."""
        J = self._joint_jacobians.get(joint)
        if J is None:
            J = pin.getJointJacobian(self.model, self.data, joint, _LWA)
            self._joint_jacobians[joint] = J
        return J

    @property
    def world_jacobian(self) -> np.ndarray:
        """The 6×nv spatial Jacobian in the world frame (``data.J``: column i is joint i's motion, linear
        part at the world origin). Not a copy: valid until the next update."""
        return self.data.J

    def point_jacobian(self, joint: int, p_world: np.ndarray) -> np.ndarray:
        """3×nv Jacobian of the world point ``p_world`` [m] moving rigidly with joint ``joint``.

        With the world-frame Jacobian J = [J_v; J_ω] (linear part at the origin), the velocity of a point
        p is v + ω × p, so J_p = (J_v − [p]× J_ω) restricted to the joints that support ``joint``.
        """
        J = self.data.J
        return (J[:3] - skew(p_world) @ J[3:]) * self.robot.support_mask[joint]

    def joint_transforms(self, joints: np.ndarray | tuple[int, ...]) -> np.ndarray:
        """World placements of ``joints`` as homogeneous matrices (K, 4, 4) (a new array)."""
        key = tuple(int(j) for j in joints) if not isinstance(joints, tuple) else joints
        if self._stale:
            self._compute()
        refs = self._placement_refs.get(key)
        if refs is None:
            # data.oMi[j] is a live reference into the data: keep it, read it after each update
            oMi = self.data.oMi
            refs = self._placement_refs[key] = [oMi[j] for j in key]
        out = np.empty((len(refs), 4, 4))
        for i, M in enumerate(refs):
            out[i] = M.homogeneous
        return out

    def frame_jacobian(self, frame_id: int, reference: pin.ReferenceFrame = _LWA) -> np.ndarray:
        """6×nv Jacobian of frame ``frame_id`` (linear rows first), LOCAL_WORLD_ALIGNED by default."""
        return pin.getFrameJacobian(self.model, self.data, frame_id, reference)

    def frame_position_jacobian(self, frame_id: int) -> np.ndarray:
        """3×nv Jacobian of the origin of frame ``frame_id`` in world axes."""
        return pin.getFrameJacobian(self.model, self.data, frame_id, _LWA)[:3]
