"""The ``mpc`` preset: the ``qp`` level planned over the next N samples of the path (receding horizon).

The same tasks and constraints as ``qp`` (tracking, posture, dampers on every link × obstacle pair, joint and
velocity limits), handed to a :class:`qpik.problem.HorizonProblem`: every cycle it plans the steps of samples
k … k + N − 1 (the tasks' targets from the path's samples, the last one held past the path's end; moving
obstacles at their predicted positions) and sends the first. Its parameters are ``qp``'s and those of
:class:`MPCParams` (docs/qp.md).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from qpik.exceptions import InputError
from qpik.paths import Reference
from qpik.planar import check_kinematics
from qpik.presets.qp import QPController, QPParams
from qpik.problem import HorizonProblem
from qpik.problem.horizon import MAX_HORIZON
from qpik.result import StepResult
from qpik.state import KinematicState


@dataclass(frozen=True)
class MPCParams(QPParams):
    """Parameters of the horizon controller: ``qp``'s (see QPParams) and

    Attributes:
        horizon: N, stages planned per cycle (1: the ``qp`` step) [stages].
        stride: S, samples per stage after the first [samples]; the horizon spans 1 + (N − 1) S samples.
        stage_weight: ω of the tracking cost at the middle stages, relative to the first [1].
        terminal_weight: ω of the last stage [1].
        relinearise: R, most cycles a middle stage's linearisation is kept [cycles] (1: every cycle).
    """

    horizon: int = 8
    stride: int = 4
    stage_weight: float = 0.1
    terminal_weight: float = 0.1
    relinearise: int = 1

    def validate(self) -> None:
        super().validate()
        if not 1 <= self.horizon <= MAX_HORIZON:
            raise InputError(f"horizon must be in [1, {MAX_HORIZON}] samples, got {self.horizon}")
        for name in ("stage_weight", "terminal_weight"):
            if not getattr(self, name) > 0:
                raise InputError(f"{name} must be > 0, got {getattr(self, name)}")
        if not 1 <= self.stride <= MAX_HORIZON:
            raise InputError(f"stride must be in [1, {MAX_HORIZON}] samples, got {self.stride}")
        if self.relinearise < 1:
            raise InputError(f"relinearise must be ≥ 1 cycle, got {self.relinearise}")
        if not self.damping > 0:
            raise InputError(f"damping must be > 0 for the horizon QP, got {self.damping}")


class MPCController(QPController):
    """The qp level over a receding horizon (module doc)."""

    name = "mpc"
    Params = MPCParams
    follows_paths = False

    def build(self) -> HorizonProblem:  # type: ignore[override]
        sc, p = self.scenario, self.params
        check_kinematics(p.kinematics)
        self._k = 1
        horizon = HorizonProblem(
            sc.robot, self.scene_level(), preview=self.preview, horizon=p.horizon, stride=p.stride,
            stage_weight=p.stage_weight, terminal_weight=p.terminal_weight, relinearise=p.relinearise,
            solver=self.solver_name, damping=p.damping, slack_weight=p.slack_weight,
        )  # fmt: skip
        horizon.one_step.fuse = p.kinematics != "pinocchio"
        horizon.one_step.require_fused = p.kinematics == "planar"
        return horizon

    def preview(self, offset: int) -> None:
        """The tracking task's target ``offset`` samples past this cycle's: the path's sample k + offset (its
        last sample past the end)."""
        path = self.scenario.path
        self.target.set(path.reference(min(self._k + offset, path.samples)))

    def step(self, state: KinematicState, reference: Reference) -> StepResult:
        """One cycle towards ``reference`` (sample k), planning samples k … k + N − 1."""
        if isinstance(reference, Reference):
            self._k = int(reference.k)
        return super().step(state, reference)

    def reset(self, state: Any) -> None:
        self._k = 1
        super().reset(state)
