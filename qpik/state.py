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

import ctypes

import numpy as np
import pinocchio as pin

from qpik.exceptions import InputError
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
        """The kinematics of ``robot`` at ``q`` (nq; default the neutral configuration), checked as
        :meth:`update` checks it.

        Args:
            robot: the robot (a qpik `Robot`).
            q: the configuration (nq) [rad or m]; default the neutral one.

        Raises:
            InputError: ``robot`` is not a :class:`Robot`, or ``q`` is not a configuration of it.
        """
        if not isinstance(robot, Robot):
            raise InputError(f"KinematicState takes a qpik Robot (Robot.from_urdf, load_arm), got {robot!r}")
        self.robot = robot
        self.model = robot.model
        self._data = robot.model.createData()
        self._q = pin.neutral(robot.model)
        self._joint_jacobians: dict[int, np.ndarray] = {}
        self._placement_refs: dict[tuple[int, ...], list] = {}
        self._frame_views: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        self._joint_frames = _placements_view(self._data.oMi)
        self._jacobian_columns: np.ndarray | None = None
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
        """Compute forward kinematics, joint Jacobians and frame placements at ``q`` (nq, copied).

        ``q`` is checked as :meth:`Robot.check_configuration` checks it, limits excepted: nq real, finite
        numbers, every continuous joint's (cos θ, sin θ) pair and every quaternion of unit norm (to 1e-6;
        nothing is normalised: ``pin.integrate`` keeps them unit). A measured configuration may lie past a
        joint limit, and the limit constraints bring it back, so the limits are not checked here. The
        check costs about 0.5 µs on a 7-joint arm (a copy and one dot product; the unit norms add about
        1.5 µs on robots that have such joints).

        Args:
            q: the configuration (nq) [rad or m]: a list, tuple or array of real numbers.

        Raises:
            InputError: one line naming what is wrong: the size, a non-finite or non-real entry, or the
                joint whose pair or quaternion is not unit.
        """
        q = self.robot.check_configuration(q, "configuration of the state", within_limits=False)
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
        """World placement T_world_frame of frame ``frame_id``.

        Args:
            frame_id: the frame's index (`robot.frame_id(name)`).
        """
        return self.data.oMf[frame_id]

    def frame_views(self, frame_id: int) -> tuple[np.ndarray, np.ndarray]:
        """(R_world_frame (3×3), p_world_frame (3,)) of frame ``frame_id`` as read-only views into the data.

        The views are made once and stay valid for the life of the state: every ``update`` rewrites the
        frame placements in place, so they always show the last update (read them, do not keep a copy
        expecting it to stay).

        Args:
            frame_id: the frame's index (`robot.frame_id(name)`).
        """
        data = self.data  # computes a lazy state's kinematics first
        views = self._frame_views.get(frame_id)
        if views is None:
            M = data.oMf[frame_id]
            R, p = M.rotation, M.translation
            R.setflags(write=False)
            p.setflags(write=False)
            views = self._frame_views[frame_id] = (R, p)
        return views

    @property
    def joint_frames(self) -> np.ndarray | None:
        """Every joint's world placement as one read-only (njoints, 12) view into the data: R column-major,
        then t (Pinocchio's SE3 layout), live across updates; None where the layout could not be checked."""
        if self._stale:
            self._compute()
        return self._joint_frames

    @property
    def jacobian_columns(self) -> np.ndarray:
        """The world Jacobian ``data.J`` transposed, (nv, 6): row i = [v_i, ω_i] (a live C-contiguous view)."""
        data = self.data
        cols = self._jacobian_columns
        if cols is None:
            cols = self._jacobian_columns = data.J.T
        return cols

    def frame_position(self, frame_id: int) -> np.ndarray:
        """World position of frame ``frame_id`` [m] (a copy).

        Args:
            frame_id: the frame's index (`robot.frame_id(name)`).
        """
        return np.array(self.data.oMf[frame_id].translation)

    def joint_placement(self, joint: int) -> pin.SE3:
        """World placement T_world_joint.

        Args:
            joint: the joint's index (`robot.joint_id(name)`).
        """
        return self.data.oMi[joint]

    def point_position(self, point: BodyPoint) -> np.ndarray:
        """World position of a point fixed to a joint frame [m].

        Args:
            point: a `BodyPoint` (`robot.body_point(frame, offset)`).
        """
        return self.data.oMi[point.joint].act(point.local)

    # ----------------------------------------------------------------- Jacobians
    def joint_jacobian(self, joint: int) -> np.ndarray:
        """6×nv Jacobian of joint ``joint``'s origin, LOCAL_WORLD_ALIGNED (cached per update).

        Args:
            joint: the joint's index (`robot.joint_id(name)`).
        """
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

        Args:
            joint: the index of the joint the point moves with.
            p_world: the point's world position (3,) [m].
        """
        J = self.data.J
        return (J[:3] - skew(p_world) @ J[3:]) * self.robot.support_mask[joint]

    def joint_transforms(self, joints: np.ndarray | tuple[int, ...]) -> np.ndarray:
        """World placements of ``joints`` as homogeneous matrices (K, 4, 4) (a new array).

        Args:
            joints: joint indices (K,).
        """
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
        """6×nv Jacobian of frame ``frame_id`` (linear rows first), LOCAL_WORLD_ALIGNED by default.

        Args:
            frame_id: the frame's index (`robot.frame_id(name)`).
            reference: the axes of the rows (a `pin.ReferenceFrame`); default world-aligned.
        """
        return pin.getFrameJacobian(self.model, self.data, frame_id, reference)

    def frame_position_jacobian(self, frame_id: int) -> np.ndarray:
        """3×nv Jacobian of the origin of frame ``frame_id`` in world axes.

        Args:
            frame_id: the frame's index (`robot.frame_id(name)`).
        """
        return pin.getFrameJacobian(self.model, self.data, frame_id, _LWA)[:3]


def _placements_view(placements) -> np.ndarray | None:
    """A read-only (N, 12) array over the memory of Pinocchio's placement vector, or None.

    Pinocchio stores an SE3 as its rotation (3×3, column-major) then its translation, 12 doubles, and a
    vector of them contiguously; the rotation and translation of every entry are live views into that
    memory, so one array over it reads every placement without a call per joint. The layout is checked
    entry by entry (addresses and values); where it does not hold, None (callers read the placements one
    by one instead).
    """
    n = len(placements)
    try:
        addr = placements[0].rotation.__array_interface__["data"][0]
        for i in range(n):
            M = placements[i]
            if (
                M.rotation.__array_interface__["data"][0] != addr + 96 * i
                or M.translation.__array_interface__["data"][0] != addr + 96 * i + 72
                or not M.rotation.flags.f_contiguous
            ):
                return None
        memory = memoryview((ctypes.c_double * (12 * n)).from_address(addr)).cast("B")
        view = np.frombuffer(memory, dtype=np.float64).reshape(n, 12)
    except (AttributeError, KeyError, TypeError, ValueError):
        return None
    for i in range(n):
        M = placements[i]
        if not (
            np.array_equal(view[i, :9], M.rotation.reshape(-1, order="F"))
            and np.array_equal(view[i, 9:], M.translation)
        ):
            return None
    view.setflags(write=False)
    return view
