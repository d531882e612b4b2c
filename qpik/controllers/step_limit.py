"""StepLimit: bound a method's step by the URDF velocity limits, |Δq| ≤ q̇_max dt.

The paper's methods (pinv, gpm, ejm) have no limits of their own. With ``scale`` (their parameter
``limit_step``, on by default) a step beyond q̇_max dt on some joint is scaled down uniformly (the
direction kept) to meet the tightest joint, with status "limited"; without it (the faithful method,
as the paper's scenes run it) the step is kept and flagged "over_velocity". Neither is ever "ok".
Joints without a positive finite limit are free.
"""

from __future__ import annotations

import math

import numpy as np

from qpik.exceptions import InputError
from qpik.kernels import qp as _qpk
from qpik.result import StepResult
from qpik.robot import Robot


class StepLimit:
    """Scale Δq into the velocity box |Δq| ≤ q̇_max dt (module doc).

    Args:
        robot: the robot (its URDF velocity limits).
        scale: scale the step down (True) or only flag it (False).
    """

    def __init__(self, robot: Robot, scale: bool = True):
        self.scale = scale
        v = np.array(robot.v_max, dtype=float)
        self.v_max = np.where(np.isfinite(v) & (v > 0), v, np.inf)
        self.active = bool(np.any(np.isfinite(self.v_max)))
        self._dt: float | None = None
        self._inv: list[float] = []
        self._lo = self._hi = self.v_max

    def box(self, dt: float) -> np.ndarray | None:
        """q̇_max dt per joint [rad] (inf where free) when steps are scaled into it, else None (no bound)."""
        return self.v_max * dt if self.scale and self.active else None

    def apply(self, result: StepResult, dt: float) -> StepResult:
        """``result`` with its Δq scaled into the box (status "limited" when it had to be)."""
        if dt != self._dt and (  # checked once per dt (a NaN: every call)
            isinstance(dt, bool) or not isinstance(dt, (int, float)) or not (math.isfinite(dt) and dt > 0)
        ):
            raise InputError(f"dt must be a positive number of seconds, got {dt!r}")
        if not self.active:
            self._dt = dt
            return result
        dq = result.dq
        if dt != self._dt:
            bound = self.v_max * dt
            self._dt, self._inv, self._hi, self._lo = dt, (1.0 / bound).tolist(), bound, -bound
        if _qpk is not None and _qpk.residual_sq(dq, None, None, self._lo, self._hi, None, None, None) == 0.0:
            return result  # within the box: one compiled call
        ratio = max(abs(a) * b for a, b in zip(dq.tolist(), self._inv, strict=False))
        if ratio <= 1.0:
            return result
        worst = int(np.argmax(np.abs(dq) / (self.v_max * dt)))
        what = f"scaled by 1/{ratio:.3g}" if self.scale else f"{ratio:.3g} times the limit, kept (limit_step off)"
        message = (
            f"step {np.abs(dq[worst]):.3g} rad on joint {worst} exceeds q̇_max dt = {self.v_max[worst] * dt:.3g} "
            f"rad: {what}" + (f"; {result.message}" if result.message else "")
        )
        status = result.status
        if status == "ok":
            status = "limited" if self.scale else "over_velocity"
        dq = dq / ratio if self.scale else dq
        return StepResult(dq, status, result.iterations, result.residuals, result.conflicts, result.info, message)
