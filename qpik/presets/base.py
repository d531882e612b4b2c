"""The named controllers of the application: a method built for a scenario, stepped along its path.

A preset is built from a scenario (robot, start, end-effector task type, obstacles, link model,
control points) and a set of named parameters (``--set key=value``, the JSON's ``params``). It builds
the core objects — the end-effector :class:`qpik.tasks.FrameTask`, the obstacles, a
:class:`qpik.problem.Problem` or one of the paper's methods of :mod:`qpik.controllers` — and, per
sample, sets the task's target from the path's reference and calls the method's ``solve(state, dt)``.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Mapping, Sequence
from typing import Any, ClassVar, Protocol

import numpy as np

from qpik.controllers.base import build_params
from qpik.exceptions import InputError
from qpik.geometry import Obstacle
from qpik.paths import Reference
from qpik.presets.follow import FollowParams, check_path_following, split_follow
from qpik.result import StepResult
from qpik.state import KinematicState
from qpik.tasks import FrameTask, PathTask, Task


class Method(Protocol):
    """What a preset steps: ``solve(state, dt)`` (a Problem, or a method of qpik.controllers)."""

    def solve(self, state: KinematicState, dt: float) -> StepResult: ...


def scenario_task(scenario: Any) -> FrameTask:
    """The scenario's end-effector task (its ``task_type`` rows on its ``end_effector`` frame)."""
    kind = scenario.task_type
    return FrameTask(scenario.robot, scenario.end_effector, rows=kind, name=f"{kind}:{scenario.end_effector}")


class ReferenceTarget:
    """Sets a frame task's absolute target from a path's reference: the reference position, and the
    reference rotation (relative to the start) composed with the frame's orientation at q0."""

    def __init__(self, task: FrameTask, q0: np.ndarray):
        self.task = task
        state = KinematicState(task.robot, q0)
        self.rotation0 = np.array(state.frame_placement(task.frame_id).rotation)
        self._tracks_rotation = task.rotation_rows.size > 0
        self._last_rotation: np.ndarray | None = None

    def set(self, reference: Reference) -> None:
        """The target of ``reference``'s sample."""
        task = self.task
        task.target_position = reference.position
        if self._tracks_rotation and reference.rotation is not self._last_rotation:
            task.target_rotation = reference.rotation @ self.rotation0
            self._last_rotation = reference.rotation


class Controller(ABC):
    """Base class of the named controllers (presets).

    Subclasses set ``name`` and ``Params`` (a frozen dataclass of named parameters with defaults) and
    build ``self.method`` and ``self.task`` in ``build``.
    """

    name: ClassVar[str]
    Params: ClassVar[type]
    uses_solver: ClassVar[bool] = False
    #: the preset can follow the path with a progress variable (``follow = "path"``)
    follows_paths: ClassVar[bool] = False

    def __init__(self, scenario: Any, params: Mapping[str, Any] | None = None, solver: str | None = None):
        self.scenario = scenario
        self.robot = scenario.robot
        own, follow = split_follow(dict(params or {}))
        self.params = build_params(self.Params, own, f"controller {self.name!r}")
        self.follow: FollowParams = build_params(FollowParams, follow, f"controller {self.name!r}")
        if self.follow.follow == "path":
            check_path_following(self.name, self.follows_paths, self.params)
        if solver is not None and not self.uses_solver:
            raise InputError(f"controller {self.name!r} uses no QP solver, so --solver {solver!r} does not apply")
        self.solver_name: str | None = solver
        self.task = scenario_task(scenario)
        self.target = ReferenceTarget(self.task, scenario.q0)
        #: the path task when following the path (None: the clock's reference, through ``task``)
        self.path_task: PathTask | None = None
        if self.follow.follow == "path":
            self.path_task = PathTask(
                scenario.robot, scenario.end_effector, scenario.path, rows=scenario.task_type,
                start_rotation=self.target.rotation0, name=self.task.name, **self.follow.path_params(),
            )  # fmt: skip
        self.method: Method = self.build()

    @property
    def tracking(self) -> Task:
        """The end-effector task a preset puts in its problem: the path task, or the clock's frame task."""
        return self.path_task if self.path_task is not None else self.task

    @abstractmethod
    def build(self) -> Method:
        """The core object this preset steps."""

    def step(self, state: KinematicState, reference: Reference) -> StepResult:
        """One control step from ``state`` (θ(k−1)) towards ``reference`` (sample k).

        Raises:
            InputError: ``reference`` is not a :class:`qpik.paths.Reference` (or ``state`` not a KinematicState).
        """
        if not isinstance(reference, Reference):
            raise InputError(
                f"controller {self.name!r}: step(state, reference) needs a qpik.paths.Reference (e.g. "
                f"scenario.path.reference(k)), got {type(reference).__name__}"
            )
        if not isinstance(state, KinematicState):
            raise InputError(f"controller {self.name!r}: step needs a KinematicState, got {type(state).__name__}")
        if self.path_task is not None:
            result = self.path_task.step(self.method, state, self.scenario.dt)
            self.path_task.advance(result)
            return result
        self.target.set(reference)
        return self.method.solve(state, self.scenario.dt)

    def set_obstacles(self, obstacles: Sequence[Obstacle]) -> None:
        """Obstacles moved: every term that measures them follows."""
        setter = getattr(self.method, "set_obstacles", None)
        if setter is not None:
            setter(obstacles)

    def reset(self, state: KinematicState) -> None:
        """Called once before the first step, at q0 (warm starts, ramps, the path's progress)."""
        if self.path_task is not None:
            self.path_task.reset()
        reset = getattr(self.method, "reset", None)
        if reset is not None:
            reset(state)
