"""The baseline: pseudoinverse tracking without any avoidance (it collides on the paper scene).

    δθ = J⁺ δx,   J⁺ = Jᵀ (J Jᵀ + λ² I)⁻¹

with λ = ``damping`` (0: the Moore–Penrose pseudoinverse of the paper's eq. 2.1 without its
null-space term; λ > 0: damped least squares, Wampler 1986 / Nakamura 1986).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from qpik.controllers.base import build_params
from qpik.controllers.step_limit import StepLimit
from qpik.exceptions import InputError
from qpik.result import StepResult
from qpik.robot import Robot
from qpik.state import KinematicState
from qpik.tasks.base import Task
from qpik.vecmath import all_finite, solve_small_spd


def damped_pinv(J: np.ndarray, damping: float = 0.0) -> np.ndarray:
    """Jᵀ (J Jᵀ + λ² I)⁻¹ (n×m) for a full-row-rank J (m×n); raises LinAlgError when singular."""
    JJt = J @ J.T
    if damping > 0.0:
        JJt = JJt + (damping * damping) * np.eye(J.shape[0])
    return np.linalg.solve(JJt, J).T


@dataclass(frozen=True)
class PinvParams:
    """Parameters of the pseudoinverse baseline.

    Attributes:
        damping: λ of damped least squares [m] (0 = exact pseudoinverse).
        limit_step: scale a step beyond the URDF velocity limits down to them (status "limited"); off, the
            step is kept and flagged "over_velocity" (the paper's scenes run the faithful method).
    """

    damping: float = 0.0
    limit_step: bool = True

    def validate(self) -> None:
        if self.damping < 0:
            raise InputError(f"damping must be ≥ 0, got {self.damping}")


class PseudoInverse:
    """δθ = J⁺ δx (no avoidance), for any task.

    Args:
        robot: the robot.
        task: the task to track (its target set by the caller).
        **params: :class:`PinvParams` by name.
    """

    name = "pinv"

    def __init__(self, robot: Robot, task: Task, **params: Any):
        self.robot, self.task = robot, task
        self.params = build_params(PinvParams, params, "PseudoInverse")
        self.limit = StepLimit(robot, self.params.limit_step)

    def solve(self, state: KinematicState, dt: float) -> StepResult:
        """One step towards the task's target."""
        J = self.task.jacobian(state)
        e = self.task.error(state)
        nv = state.model.nv
        if not all_finite(e):
            return StepResult(
                np.zeros(nv), "failed", message=f"task {self.task.name!r} has a non-finite error (target?)"
            )
        JJt = J @ J.T
        damping = self.params.damping
        if damping > 0.0:
            JJt += (damping * damping) * np.eye(J.shape[0])
        with np.errstate(all="ignore"):  # inf/NaN (J Jᵀ singular to rounding, an overflow) are reported below
            y = solve_small_spd(JJt, e)  # δθ = Jᵀ (J Jᵀ + λ² I)⁻¹ δx
        if y is None:
            return StepResult(np.zeros(nv), "singular", message="J Jᵀ is singular (use damping > 0)")
        dq = J.T @ y
        if not all_finite(dq):
            message = "Δq is not finite: J Jᵀ is singular to rounding (use damping > 0) or the error overflows"
            return StepResult(np.zeros(nv), "singular", message=message)
        return self.limit.apply(StepResult(dq, "ok"), dt)
