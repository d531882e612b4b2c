"""TaskEquality: any task held exactly, J Δq = gain · e, as hard equality rows instead of a weighted objective.

A closed chain (two hands holding one rigid box: a :class:`qpik.tasks.RelativeFrameTask` of one hand in the
other), a contact that must not slip (a foot's :class:`qpik.tasks.FrameTask`), or any user task. The rows are
the task's own (``NAME[i]``, in the task's units: m, rad); a problem meets them exactly whenever it can, and
relaxes them, naming them in the conflicts, only when they cannot hold with the other hard rows.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from qpik.constraints.base import Constraint, Equality
from qpik.exceptions import InputError

if TYPE_CHECKING:
    from qpik.state import KinematicState
    from qpik.tasks.base import Task


class TaskEquality(Constraint):
    """The task's rows J Δq = gain · e as hard equalities (module doc).

    Args:
        task: the task (its gain applies; its weight does not).
        name: prefix of the row names (default the task's name).

    Raises:
        InputError: not a task.
    """

    def __init__(self, task: Task, name: str | None = None):
        for attr in ("dim", "name", "error", "jacobian"):
            if not hasattr(task, attr):
                raise InputError(f"TaskEquality needs a task (dim, name, error, jacobian), got {task!r}")
        self.task = task
        self.robot = getattr(task, "robot", None)
        prefix = name or f"equality:{task.name}"
        self.names = tuple(f"{prefix}[{i}]" for i in range(task.dim))

    def evaluate(self, state: KinematicState, dt: float = 0.0) -> Equality:
        """J Δq = gain · e (``dt`` does not enter)."""
        task = self.task
        e = task.error(state)
        return Equality(task.jacobian(state), e if task.gain == 1.0 else task.gain * e, self.names)
