"""Level: the tasks and constraints of one priority level of a :class:`qpik.problem.Problem`."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

from qpik.constraints.base import Constraint
from qpik.exceptions import InputError
from qpik.tasks.base import Task, check_lm_damping


def _check_task(task: object, where: str) -> None:
    for attr in ("dim", "name", "error", "jacobian"):
        if not hasattr(task, attr):
            raise InputError(f"{where}: {task!r} is not a task (it needs dim, name, error(state) and jacobian(state))")
    dim = getattr(task, "dim", None)
    if isinstance(dim, bool) or not isinstance(dim, int) or dim < 1:
        raise InputError(f"{where}: task {getattr(task, 'name', '?')!r} has dim {dim!r}; expected a positive integer")


def _check_constraint(constraint: object, where: str) -> None:
    if not hasattr(constraint, "names") or not hasattr(constraint, "evaluate"):
        raise InputError(f"{where}: {constraint!r} is not a constraint (it needs names and evaluate(state, dt))")
    names = constraint.names
    if not isinstance(names, (tuple, list)) or not all(isinstance(n, str) for n in names):
        raise InputError(
            f"{where}: constraint {constraint!r} must name its rows with a tuple of strings, got {names!r}"
        )


@dataclass(frozen=True)
class Level:
    """One priority level: tasks (least-squares objectives) and constraints (rows on Δq).

    In a problem of one level, the tasks are weighted against each other and the constraints are hard
    (relaxed in a documented order only when they cannot all hold). In a cascade, a level is solved
    after the levels above it without degrading them: its constraints are softened by slacks that it
    minimises, its tasks are minimised, and both are frozen for the levels below.

    Attributes:
        tasks: the level's tasks (:class:`qpik.tasks.Task`).
        constraints: the level's constraints (:class:`qpik.constraints.Constraint`).
        name: a label for messages (default ``level K``).
        lm_damping: μ ≥ 0 of the level's error-scaled (Levenberg-Marquardt) damping: μ‖W^{1/2} k e‖² over all its
            tasks' rows is added to the damping of its ½‖Δq‖² (large far from the targets, nothing at them) [1].

    Raises:
        InputError: a level with nothing in it, an object that is not a task or a constraint, or a bad lm_damping.
    """

    tasks: Sequence[Task] = field(default=())
    constraints: Sequence[Constraint] = field(default=())
    name: str | None = None
    lm_damping: float = 0.0

    def __post_init__(self) -> None:
        if isinstance(self.tasks, Task) or not isinstance(self.tasks, (list, tuple)):
            raise InputError(f"Level tasks must be a list of tasks, got {type(self.tasks).__name__}")
        if isinstance(self.constraints, Constraint) or not isinstance(self.constraints, (list, tuple)):
            raise InputError(f"Level constraints must be a list of constraints, got {type(self.constraints).__name__}")
        object.__setattr__(self, "tasks", tuple(self.tasks))
        object.__setattr__(self, "constraints", tuple(self.constraints))
        where = f"Level {self.name!r}" if self.name else "Level"
        if not self.tasks and not self.constraints:
            raise InputError(f"{where} has nothing in it: give it tasks=[...] and/or constraints=[...]")
        for t in self.tasks:
            _check_task(t, where)
        object.__setattr__(self, "lm_damping", check_lm_damping(self.lm_damping, where))
        for c in self.constraints:
            _check_constraint(c, where)
