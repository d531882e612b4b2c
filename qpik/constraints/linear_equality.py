"""LinearEquality: A (q ⊖ q_ref) = b on the configuration, held as hard equality rows on Δq.

The rows ask one sample to remove the whole defect (or the fraction ``gain`` of it):

    A J_⊖ Δq = gain · (b − A (q ⊖ q_ref))          (rows ``NAME[i]``, units of b: rad or m)

with J_⊖ = ∂(q ⊖ q_ref)/∂Δq (``pin.dDifference``; the identity on revolute and prismatic joints), so that a
relation that holds keeps holding (A J_⊖ Δq = 0) and one that drifted is corrected. A problem meets these rows
exactly whenever it can (they are relaxed, and named in the conflicts, only when they cannot hold with the
other hard rows): a coupling, not a weighted preference.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np
import pinocchio as pin

from qpik.constraints.base import Constraint, Equality
from qpik.exceptions import InputError
from qpik.tasks.base import check_gain

if TYPE_CHECKING:
    from qpik.robot import Robot
    from qpik.state import KinematicState


class LinearEquality(Constraint):
    """A (q ⊖ q_ref) = b as hard rows A J_⊖ Δq = gain (b − A (q ⊖ q_ref)) (module doc).

    Args:
        robot: the robot.
        A: (m, nv) matrix on the tangent difference q ⊖ q_ref [unit of b per rad].
        b: (m,) right-hand side (default 0) [rad or m].
        q_ref: the configuration the difference is taken from (nq; default the neutral configuration).
        gain: fraction of a defect removed per sample, 0 < gain ≤ 1.
        name: prefix of the row names (``NAME[i]``).

    Raises:
        InputError: A or b of the wrong shape or not finite, a bad q_ref or gain.
    """

    def __init__(
        self,
        robot: Robot,
        A: Sequence[Sequence[float]] | np.ndarray,
        b: Sequence[float] | np.ndarray | None = None,
        q_ref: Sequence[float] | np.ndarray | None = None,
        gain: float = 1.0,
        name: str = "equality",
    ):
        self.robot, self.model = robot, robot.model
        try:
            A_arr = np.array(A, dtype=float, ndmin=2)
            b_arr = np.zeros(A_arr.shape[0]) if b is None else np.array(b, dtype=float).reshape(-1)
        except (TypeError, ValueError):
            raise InputError(f"{name}: A must be a matrix (m, {robot.nv}) and b a vector (m,) of numbers") from None
        if A_arr.ndim != 2 or A_arr.shape[1] != robot.nv or A_arr.shape[0] < 1:
            raise InputError(f"{name}: A must have shape (m, {robot.nv}) with m ≥ 1, got {A_arr.shape}")
        if b_arr.shape != (A_arr.shape[0],):
            raise InputError(f"{name}: b must have {A_arr.shape[0]} entries (one per row of A), got {b_arr.size}")
        if not (np.all(np.isfinite(A_arr)) and np.all(np.isfinite(b_arr))):
            raise InputError(f"{name}: A and b must be finite")
        self.gain = check_gain(gain, name)
        if self.gain == 0:
            raise InputError(f"{name}: gain must be in (0, 1] (0 would never correct a defect), got {gain!r}")
        self.A, self.b = A_arr, b_arr
        self.A.setflags(write=False)
        self.b.setflags(write=False)
        self.q_ref = pin.neutral(self.model) if q_ref is None else robot.check_configuration(q_ref, f"{name} q_ref")
        self.names = tuple(f"{name}[{i}]" for i in range(A_arr.shape[0]))
        self._vector = robot.vector_joints

    def defect(self, state: KinematicState) -> np.ndarray:
        """A (q ⊖ q_ref) − b [units of b]: zero when the relation holds."""
        return self.A @ self._difference(state.q) - self.b

    def _difference(self, q: np.ndarray) -> np.ndarray:
        return q - self.q_ref if self._vector else pin.difference(self.model, self.q_ref, q)

    def evaluate(self, state: KinematicState, dt: float = 0.0) -> Equality:
        """A J_⊖ Δq = −gain · defect; ``dt`` does not enter."""
        q = state.q
        if self._vector:
            rows = self.A
        else:
            rows = self.A @ pin.dDifference(self.model, self.q_ref, q, pin.ArgumentPosition.ARG1)
        return Equality(rows, -self.gain * (self.A @ self._difference(q) - self.b), self.names)
