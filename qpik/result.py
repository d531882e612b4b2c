"""The typed outcome of one control step, shared by every controller and by :class:`qpik.problem.Problem`.

Δq is a joint displacement for one sample [rad] (velocity = Δq/dt); the caller integrates it
(``pin.integrate(model, q, dq)``) or sends Δq/dt to the robot.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

#: Statuses of a step. "ok": the method did what it says; "relaxed": hard constraints had to be
#: softened (the conflicting rows are named in ``StepResult.conflicts``); "max_iter": an iterative
#: method hit its cap (Δq is its last iterate); "singular": a matrix the method inverts was singular;
#: "failed": no usable step, Δq is the safe fallback (zero); "limited": the method's step exceeded the
#: velocity limits and was scaled down to them (pinv, gpm, ejm with ``limit_step``); "over_velocity": it
#: exceeded them and was kept (``limit_step`` off: the faithful method); "below_safety": the step ended with a
#: pair more than 1 mm inside its safety distance (given by the simulation, which measures the state a step
#: leads to: a first-order damper cannot see it).
STATUSES = ("ok", "relaxed", "limited", "over_velocity", "below_safety", "max_iter", "singular", "failed")


@dataclass(frozen=True)
class StepResult:
    """What one control step produced.

    Attributes:
        dq: joint displacement (nv,) [rad]; always finite.
        status: one of STATUSES.
        iterations: iterations the method used (1 for closed-form steps).
        residuals: per-level residual norms (problems with levels) or the final error norm (iterative methods).
        conflicts: names of constraint rows that could not be met.
        info: scalar per-sample indicators (singular values, determinants, …), recorded by the simulation.
        message: a human-readable reason when status is not "ok".
        aux: the auxiliary variables of tasks that own some (qpik.problem.aux), by task name.
    """

    dq: np.ndarray
    status: str = "ok"
    iterations: int = 1
    residuals: tuple[float, ...] = ()
    conflicts: tuple[str, ...] = ()
    info: Mapping[str, float] = field(default_factory=dict)
    message: str = ""
    #: the values of the tasks' auxiliary variables (a path's progress σ), by task name
    aux: Mapping[str, np.ndarray] = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        """True when the step did what the method promises (no relaxation, no cap, no fallback)."""
        return self.status == "ok"
