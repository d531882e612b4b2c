"""The baseline: pseudoinverse tracking without any avoidance (it collides on the paper scene).

    δθ = J⁺ δx,   J⁺ = Jᵀ (J Jᵀ + λ² I)⁻¹

with λ = ``damping`` (0: the Moore–Penrose pseudoinverse of the paper's eq. 2.1 without its
null-space term; λ > 0: damped least squares, Wampler 1986 / Nakamura 1986).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from qpik.controllers.base import Controller, StepResult
from qpik.exceptions import InputError
from qpik.paths import Reference
from qpik.state import KinematicState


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
    """

    damping: float = 0.0

    def validate(self) -> None:
        if self.damping < 0:
            raise InputError(f"damping must be ≥ 0, got {self.damping}")


class PinvController(Controller):
    """δθ = J⁺ δx (no avoidance)."""

    name = "pinv"
    Params = PinvParams

    def __init__(self, scenario, params=None, solver=None):
        super().__init__(scenario, params, solver)
        self.task = scenario.task()

    def step(self, state: KinematicState, reference: Reference) -> StepResult:
        J = self.task.jacobian(state)
        e = self.task.error(state, reference)
        try:
            with np.errstate(all="ignore"):  # inf/NaN (J Jᵀ singular to rounding, an overflow) are reported below
                dq = damped_pinv(J, self.params.damping) @ e
        except np.linalg.LinAlgError:
            return StepResult(np.zeros(state.model.nv), "singular", message="J Jᵀ is singular (use damping > 0)")
        if not np.all(np.isfinite(dq)):
            message = "Δq is not finite: J Jᵀ is singular to rounding (use damping > 0) or the error overflows"
            return StepResult(np.zeros(state.model.nv), "singular", message=message)
        return StepResult(dq, "ok")
