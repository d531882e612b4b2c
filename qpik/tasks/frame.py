"""FrameTask: the position and/or orientation of one frame, in world axes, towards an absolute target.

Rows are taken from [x, y, z, ωx, ωy, ωz]: the position error p_target − p [m] and the orientation
error e_R = log₃(R_target Rᵀ) [rad], both in world axes. With the frame turning at ω (world axes), E = R_target Rᵀ
moves as E exp(−[ω]× dt), so ė_R = −Jlog₃(E) ω: the orientation rows of J are

- ``jacobian="world"`` (default): J_ω, the world angular Jacobian (``LOCAL_WORLD_ALIGNED``): the rate of e_R at
  the target (Jlog₃(I) = I) and its first-order rate near it; a step asks the frame to turn about the error's
  axis by its angle (the axis is an eigenvector of Jlog₃(E), so a pure rotation error is corrected along the
  geodesic). One matrix less per solve.
- ``jacobian="jlog"``: Jlog₃(E) J_ω, the exact derivative of e_R everywhere (the peers' frame tasks).

Both converge to the same target; on the peers' convergence tests both need no more iterations than the
peers (tests/test_peer_convergence.py), the orientation errors there being small. Far from the target (more
than about a radian) "jlog" follows the linearisation of the log₃ error exactly, "world" the rotation's own
rate.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np
import pinocchio as pin

from qpik.exceptions import InputError, UnknownNameError
from qpik.kernels import qp as _qpk
from qpik.tasks.base import Task, check_gain, check_lm_damping, check_weight
from qpik.validation import real_array

if TYPE_CHECKING:
    from qpik.robot import Robot
    from qpik.state import KinematicState

_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
#: a target rotation R must have max |RᵀR − I| within this (and det R > 0)
ROTATION_TOLERANCE = 1e-6
# a kernel built before rotation_defect existed has the same layout otherwise: check for the function itself
_rotation_defect = getattr(_qpk, "rotation_defect", None)

#: named row sets of a frame task (indices into [x, y, z, ωx, ωy, ωz])
ROWS: dict[str, tuple[int, ...]] = {
    "position": (0, 1, 2),
    "orientation": (3, 4, 5),
    "pose": (0, 1, 2, 3, 4, 5),
    "position2d": (0, 1),
    "pose2d": (0, 1, 5),
}


def frame_rows(rows: str | Sequence[int]) -> np.ndarray:
    """The sorted row indices of ``rows`` (a name of :data:`ROWS` or indices in 0..5).

    Raises:
        UnknownNameError: an unknown name.
        InputError: indices outside 0..5, repeated, or none.
    """
    if isinstance(rows, str):
        if rows not in ROWS:
            raise UnknownNameError("frame task rows", rows, ROWS)
        return np.array(ROWS[rows], dtype=int)
    try:
        idx = [int(r) for r in rows]
    except (TypeError, ValueError):
        raise InputError(
            f"frame task rows must be a name ({', '.join(ROWS)}) or indices in 0..5, got {rows!r}"
        ) from None
    if not idx or min(idx) < 0 or max(idx) > 5 or len(set(idx)) != len(idx):
        raise InputError(f"frame task rows must be distinct indices in 0..5 of [x y z ωx ωy ωz], got {list(rows)}")
    return np.array(sorted(idx), dtype=int)


#: the orientation rows of a frame task's Jacobian (module doc)
JACOBIANS = ("world", "jlog")


def check_jacobian(kind: str, name: str) -> str:
    """``kind`` if it names an orientation Jacobian of :data:`JACOBIANS`.

    Raises:
        UnknownNameError: another name.
    """
    if kind not in JACOBIANS:
        raise UnknownNameError(f"orientation Jacobian of task {name!r}", str(kind), JACOBIANS)
    return kind


def parse_target(
    target: object, position: object, rotation: object, name: str, what: tuple[str, str]
) -> tuple[np.ndarray | None, np.ndarray | None]:
    """(position, rotation) of a pose target given as a ``pin.SE3`` or by sides, checked (None: a side not given).

    Args:
        target: a ``pin.SE3``, or None.
        position: the position (3,) [m], or None.
        rotation: the rotation (3×3), or None.
        name: the task's name (messages).
        what: how messages call the position and the rotation.

    Raises:
        InputError: a target that is not an SE3, nothing given, a non-finite position or not a rotation.
    """
    if target is not None:
        if not isinstance(target, pin.SE3):
            raise InputError(f"task {name!r}: set_target takes a pin.SE3 or position=/rotation=, got {target!r}")
        position, rotation = target.translation, target.rotation
    if position is None and rotation is None:
        raise InputError(f"task {name!r}: set_target needs a pin.SE3, position= or rotation=")
    return (
        None if position is None else check_position(position, what[0]),
        None if rotation is None else check_rotation(rotation, what[1]),
    )


def check_position(value: object, what: str) -> np.ndarray:
    """A finite world position (3,) [m], copied.

    A float64 array of shape (3,) is copied and checked on Python floats (about 0.4 µs); anything else is
    converted first (lists, integers), booleans, complex numbers and strings refused.
    """
    if value.__class__ is np.ndarray and value.dtype == np.float64 and value.shape == (3,):
        p = value.copy()
    else:
        p = real_array(value, what, "3 numbers [m]").reshape(-1)
        if p.size != 3:
            raise InputError(f"{what} must be 3 numbers [m], got {p.size}")
    x, y, z = p.tolist()
    if not math.isfinite(x + y + z):
        raise InputError(f"{what} must be finite, got {p.tolist()}")
    return p


def check_rotation(value: object, what: str) -> np.ndarray:
    """A rotation matrix (3×3, orthonormal to 1e-6, det +1), copied (C order).

    A control loop sets a target every cycle: the check runs in the compiled kernel where it is built
    (``rotation_defect``, about 0.1 µs), else on Python floats (the nine entries, about 1.5 µs; numpy's
    reductions of RᵀR − I and det R would cost ten times as much).

    Raises:
        InputError: wrong shape, a non-finite or non-real entry, or not a rotation.
    """
    if value.__class__ is np.ndarray and value.dtype == np.float64 and value.shape == (3, 3):
        R = np.array(value, order="C")
        if _rotation_defect is not None and _rotation_defect(R) <= ROTATION_TOLERANCE:
            return R  # the compiled check (about 0.1 µs); a refusal's message is worked out below
    else:
        R = np.ascontiguousarray(real_array(value, what, "a 3×3 rotation matrix"))
        if R.shape != (3, 3):
            raise InputError(f"{what} must be a 3×3 rotation matrix, got shape {R.shape}")
    a, b, c, d, e, f, g, h, i = R.ravel().tolist()
    if not math.isfinite(a + b + c + d + e + f + g + h + i):
        raise InputError(f"{what} must be finite, got {R.tolist()}")
    error = max(
        abs(a * a + d * d + g * g - 1.0),
        abs(b * b + e * e + h * h - 1.0),
        abs(c * c + f * f + i * i - 1.0),
        abs(a * b + d * e + g * h),
        abs(a * c + d * f + g * i),
        abs(b * c + e * f + h * i),
    )
    det = a * (e * i - f * h) - b * (d * i - f * g) + c * (d * h - e * g)
    if error > ROTATION_TOLERANCE or det < 0:
        raise InputError(
            f"{what} is not a rotation matrix (‖RᵀR − I‖ = {error:.2g}, det = {det:.3g}); "
            "expected an orthonormal matrix with det +1"
        )
    return R


class FrameTask(Task):
    """Position and/or orientation of one frame towards an absolute world target.

    Args:
        robot: the robot.
        frame: the frame's name.
        rows: "position", "orientation", "pose", "position2d" (x, y), "pose2d" (x, y, ωz) or indices
            into [x, y, z, ωx, ωy, ωz].
        weight: a scalar or one weight per row [1/m², 1/rad²] (0 disables a row).
        gain: fraction of the error corrected per sample [0, 1].
        name: the task's name (default ``frame:FRAME``).
        jacobian: the orientation rows' Jacobian: "world" (J_ω) or "jlog" (Jlog₃(R_target Rᵀ) J_ω, exact); see
            the module doc.
        lm_damping: μ of the error-scaled (Levenberg-Marquardt) damping μ‖W^{1/2} k e‖² this task adds [1].

    The target is set with :meth:`set_target` (position [m] and rotation, world frame); until then the
    task has none and a problem refuses to solve it.

    Raises:
        FrameNotFound: ``frame`` is not a frame of the robot.
        InputError: bad rows, weight, gain or lm_damping.
        UnknownNameError: an unknown ``jacobian``.
    """

    def __init__(
        self,
        robot: Robot,
        frame: str,
        rows: str | Sequence[int] = "pose",
        weight: float | Sequence[float] = 1.0,
        gain: float = 1.0,
        name: str | None = None,
        jacobian: str = "world",
        lm_damping: float = 0.0,
    ):
        self.robot = robot
        self.frame = frame
        self.frame_id = robot.frame_id(frame)
        self.rows = frame_rows(rows)
        self.position_rows = self.rows[self.rows < 3]
        self.rotation_rows = self.rows[self.rows >= 3] - 3
        self.dim = int(self.rows.size)
        self.name = name or f"frame:{frame}"
        self.weight = check_weight(weight, self.dim, self.name)
        self.gain = check_gain(gain, self.name)
        self.jacobian_kind = check_jacobian(jacobian, self.name)
        self.lm_damping = check_lm_damping(lm_damping, self.name)
        self._jlog = self.jacobian_kind == "jlog" and self.rotation_rows.size > 0
        self.target_position: np.ndarray | None = None
        self.target_rotation: np.ndarray | None = None
        self._labels = self._label(self.name)
        contiguous = np.array_equal(self.position_rows, np.arange(self.position_rows.size))
        self._p_rows = slice(0, int(self.position_rows.size)) if contiguous else self.position_rows
        self._full_pose = self.dim == 6

    def set_target(
        self,
        target: pin.SE3 | None = None,
        *,
        position: Sequence[float] | np.ndarray | None = None,
        rotation: np.ndarray | None = None,
    ) -> None:
        """Set the absolute world target: a ``pin.SE3``, or ``position`` [m] and/or ``rotation`` (3×3).

        The arrays are copied; a side left out keeps its previous value.

        Args:
            target: the target placement T_world_target (a `pin.SE3`), or None to give the sides by name.
            position: the target position in the world (3,) [m].
            rotation: the target rotation R_world_target (3×3), orthonormal with det +1.

        Raises:
            InputError: a non-finite position, a matrix that is not a rotation, or nothing given.
        """
        labels = self._labels if self._labels[0] == self.name else self._label(self.name)
        p, R = parse_target(target, position, rotation, self.name, labels[1:])
        if p is not None:
            self.target_position = p
        if R is not None:
            self.target_rotation = R

    def _label(self, name: str) -> tuple[str, str, str]:
        """(name, what the target position is, what the target rotation is) for error messages, made once
        per name rather than every cycle."""
        self._labels = (name, f"target position of task {name!r}", f"target rotation of task {name!r}")
        return self._labels

    def set_target_from_state(self, state: KinematicState) -> None:
        """Hold the frame where it is at ``state`` (copied; a placement of the kinematics needs no check).

        Raises:
            InputError: ``state`` is of another robot.
        """
        if state.robot is not self.robot:
            raise InputError(
                f"task {self.name!r}: the state is of another robot ({state.robot!r}); the task is of {self.robot!r}"
            )
        R, p = state.frame_views(self.frame_id)
        self.target_position = p.copy()
        self.target_rotation = np.array(R, order="C")

    def _missing(self) -> InputError:
        side = "position" if self.target_position is None and self.position_rows.size else "rotation"
        return InputError(f"task {self.name!r} has no target {side}: call set_target first")

    def error(self, state: KinematicState) -> np.ndarray:
        """[p_target − p ; log₃(R_target Rᵀ)] restricted to the tracked rows [m, rad]."""
        R, p = state.frame_views(self.frame_id)
        if self.rotation_rows.size == 0:
            if self.target_position is None:
                raise self._missing()
            return (self.target_position - p)[self._p_rows]
        if self.target_rotation is None or (self.position_rows.size and self.target_position is None):
            raise self._missing()
        if self._full_pose and _qpk is not None:  # one compiled call (qpik/_qp_kernel.c pose_error)
            e = np.empty(6)
            _qpk.pose_error(self.target_position, self.target_rotation, p, R, e)
            return e
        e_r = pin.log3(self.target_rotation @ R.T)
        if self._full_pose:
            e = np.empty(6)
            np.subtract(np.asarray(self.target_position), p, out=e[:3])
            e[3:] = e_r
            return e
        if not self.position_rows.size:
            return e_r[self.rotation_rows]
        return np.concatenate(((self.target_position - p)[self.position_rows], e_r[self.rotation_rows]))

    def jacobian(self, state: KinematicState) -> np.ndarray:
        """World-aligned frame Jacobian rows (dim, nv); with ``jacobian="jlog"`` the orientation rows are
        Jlog₃(R_target Rᵀ) J_ω."""
        J = pin.getFrameJacobian(state.model, state.data, self.frame_id, _LWA)
        if self._jlog:
            if self.target_rotation is None:
                raise self._missing()
            R, _ = state.frame_views(self.frame_id)
            J[3:] = pin.Jlog3(self.target_rotation @ R.T) @ J[3:]
        if self._full_pose:
            return J
        if self.rotation_rows.size == 0:
            return J[self._p_rows]
        return J[self.rows]
