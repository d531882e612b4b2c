"""JointPositionLimits: q_min ≤ q ⊕ Δq ≤ q_max as a box on Δq [rad] (independent of dt)."""

from __future__ import annotations

from typing import TYPE_CHECKING, ClassVar

import numpy as np
import pinocchio as pin

from qpik.constraints.base import Bounds, Constraint, velocity_names

if TYPE_CHECKING:
    from qpik.robot import Robot
    from qpik.state import KinematicState


class JointPositionLimits(Constraint):
    """q_min ≤ q ⊕ Δq ≤ q_max as the box q_min ⊖ q ≤ Δq ≤ q_max ⊖ q [rad] (independent of dt).

    Joints whose configuration is not a plain vector (nq ≠ nv: continuous, spherical, free-flyer)
    and limits beyond ±1e10 are free (±inf).

    Args:
        robot: the robot whose URDF limits are applied.
    """

    #: the box moves against the state: lower(q ⊕ p) = lower(q) − p (qpik.problem.horizon)
    state_gain: ClassVar[float] = 1.0

    def __init__(self, robot: Robot):
        #: the robot the limits are read from (a problem refuses the limits of another robot)
        self.robot = robot
        model = robot.model
        self.model = model
        self.names = velocity_names(robot, "joint_limit")
        lo, hi = np.array(model.lowerPositionLimit), np.array(model.upperPositionLimit)
        limited_q = np.zeros(model.nq, dtype=bool)
        limited_v = np.zeros(model.nv, dtype=bool)
        for j in range(1, model.njoints):
            jm = model.joints[j]
            if jm.nq == jm.nv:
                sq = slice(jm.idx_q, jm.idx_q + jm.nq)
                ok = np.isfinite(lo[sq]) & np.isfinite(hi[sq]) & (np.abs(lo[sq]) < 1e10) & (np.abs(hi[sq]) < 1e10)
                limited_q[sq] = ok
                limited_v[jm.idx_v : jm.idx_v + jm.nv] = ok
        self._limited_q, self._limited_v = limited_q, limited_v
        self._all = bool(limited_v.all()) and model.nq == model.nv
        self._lo, self._hi = lo, hi
        # vector-space joints only (revolute, prismatic, …): q_lim ⊖ q = q_lim − q
        self._vector = self._all and robot.vector_joints
        if self._vector:
            q = 0.5 * (lo + hi)
            self._vector = bool(np.array_equal(pin.difference(model, q, hi), hi - q))

    def arrays(self, state: KinematicState) -> tuple[np.ndarray, np.ndarray]:
        """(q_min ⊖ q, q_max ⊖ q) [rad] as two new arrays, without the Bounds wrapper (the hot path).

        When every joint is a plain vector joint (nq = nv, all limited) the difference is q_lim − q
        (exactly what pin.difference gives for such joints).
        """
        q = state.q
        if self._vector:
            return self._lo - q, self._hi - q
        b = self.evaluate(state)
        return b.lower, b.upper

    def evaluate(self, state: KinematicState, dt: float = 0.0) -> Bounds:
        """(q_min ⊖ q, q_max ⊖ q) [rad]; ``dt`` does not enter."""
        q = state.q
        if self._all:
            return Bounds(pin.difference(self.model, q, self._lo), pin.difference(self.model, q, self._hi), self.names)
        lo = pin.difference(self.model, q, np.where(self._limited_q, self._lo, q))
        hi = pin.difference(self.model, q, np.where(self._limited_q, self._hi, q))
        return Bounds(np.where(self._limited_v, lo, -np.inf), np.where(self._limited_v, hi, np.inf), self.names)
