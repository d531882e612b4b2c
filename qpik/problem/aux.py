"""Auxiliary decision variables: tasks that own variables beside Δq (a path's progress σ).

A task with ``aux_dim`` = n_a > 0 returns a Jacobian of shape (dim, nv + n_a): Δq's columns, then its own
variables', and gives their box by ``aux_bounds()``. A problem holding such tasks decides x = [Δq; a],
a = the tasks' variables in the order of the levels. The terms are laid out over x by padding: every
other task's Jacobian and every constraint's G get zero columns for a, every Bounds ±∞ on a, and the
first level gets one hard Bounds per aux task (its ``aux_bounds``). So a constraint never sees a, the
damping ½λ‖x‖² pulls a towards 0, and in a cascade a is free at its task's level only: the levels above
have no row in a, and the levels below inherit the task's frozen rows, which fix a.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from qpik.constraints.base import Bounds, Constraint, Equality, Inequality
from qpik.problem.level import Level
from qpik.tasks.base import Task


def aux_tasks(levels: tuple[Level, ...]) -> list[Task]:
    """The tasks of ``levels`` that own auxiliary variables, in level order."""
    return [t for level in levels for t in level.tasks if getattr(t, "aux_dim", 0)]


class PaddedTask(Task):
    """A task's rows over x = [Δq; a]: its Δq columns, and its own variables' columns at ``offset``."""

    def __init__(self, task: Task, nv: int, nx: int, offset: int | None):
        self.task, self.nv, self.dim, self.name = task, nv, task.dim, task.name
        self.robot = getattr(task, "robot", None)
        self._J = np.zeros((task.dim, nx))
        own = int(getattr(task, "aux_dim", 0))
        self._columns = np.r_[0:nv, offset : offset + own] if offset is not None else None
        #: the task's own Jacobian spans x as it is (the one aux task, its variables last): handed on
        self._spans = offset == nv and nx == nv + own

    @property
    def constant_jacobian(self) -> bool:  # type: ignore[override]
        """The wrapped task's Jacobian is constant, and this task owns no variable (its padding is constant)."""
        return self._columns is None and bool(getattr(self.task, "constant_jacobian", False))

    @property
    def weight(self) -> Any:  # type: ignore[override]
        return self.task.weight

    @property
    def gain(self) -> float:  # type: ignore[override]
        return self.task.gain

    @property
    def lm_damping(self) -> float:  # type: ignore[override]
        return float(getattr(self.task, "lm_damping", 0.0))

    def error(self, state: Any) -> np.ndarray:
        return self.task.error(state)

    def jacobian(self, state: Any) -> np.ndarray:
        return self.place(self.task.jacobian(state))

    def place(self, J: np.ndarray) -> np.ndarray:
        """The task's Jacobian J laid out over x: its columns at Δq's and at its own variables'."""
        if self._spans:
            return J
        if self._columns is None:
            self._J[:, : self.nv] = J
        else:
            self._J[:, self._columns] = J
        return self._J

    def __repr__(self) -> str:
        return repr(self.task)


class PaddedConstraint(Constraint):
    """A constraint's rows over x = [Δq; a]: zero columns in G, ±∞ bounds on a."""

    def __init__(self, constraint: Constraint, nv: int, nx: int):
        self.constraint, self.nv, self.nx = constraint, nv, nx
        self.robot = getattr(constraint, "robot", None)
        self.hard = bool(getattr(constraint, "hard", False))  # type: ignore[misc]
        self._G: np.ndarray | None = None
        self._lower = np.full(nx, -np.inf)
        self._upper = np.full(nx, np.inf)
        self._box_names: tuple[str, ...] | None = None

    @property
    def names(self) -> tuple[str, ...]:  # type: ignore[override]
        """The wrapped constraint's names (with the aux entries of a box, once evaluated)."""
        return self._box_names if self._box_names is not None else tuple(self.constraint.names)

    def evaluate(self, state: Any, dt: float) -> Inequality | Bounds | Equality:
        return self.pad(self.constraint.evaluate(state, dt))

    def level_source(self) -> Any:
        """The wrapped constraint's level source (qpik.problem.terms), padded; its ``evaluate`` padded without one."""
        inner = getattr(self.constraint, "level_source", None)
        if inner is None:
            return self.evaluate
        source = inner()
        return lambda state, dt: self.pad(source(state, dt))

    def pad(self, value: Any) -> Inequality | Bounds | Equality:
        """The wrapped constraint's value (Bounds, rows G, h or equality rows A, b) laid out over x."""
        if isinstance(value, Bounds):
            self._lower[: self.nv] = value.lower
            self._upper[: self.nv] = value.upper
            if self._box_names is None:
                prefix = str(value.names[0]).split(":")[0] if len(value.names) else "bounds"
                extra = tuple(f"{prefix}:aux[{i}]" for i in range(self.nx - self.nv))
                self._box_names = tuple(value.names) + extra
            return Bounds(self._lower, self._upper, self._box_names)
        G = np.asarray(value.A if isinstance(value, Equality) else value.G)
        if self._G is None or self._G.shape[0] != G.shape[0]:
            self._G = np.zeros((G.shape[0], self.nx))
        self._G[:, : self.nv] = G
        if isinstance(value, Equality):
            return Equality(self._G, value.b, self.constraint.names)
        return Inequality(self._G, value.h, self.constraint.names)

    def __getattr__(self, name: str) -> Any:  # set_obstacles, resizable, … of the wrapped constraint
        return getattr(self.__dict__["constraint"], name)

    def __repr__(self) -> str:
        return repr(self.constraint)


class AuxBounds(Constraint):
    """The hard box of one task's auxiliary variables (its ``aux_bounds()``), free on Δq."""

    hard = True

    def __init__(self, task: Task, nv: int, nx: int, offset: int):
        self.task, self.nv, self.offset = task, nv, offset
        self.dim = int(task.aux_dim)  # type: ignore[attr-defined]
        self.names = tuple(f"aux:{task.name}:dq[{i}]" for i in range(nv)) + tuple(
            f"aux:{task.name}[{i}]" for i in range(nx - nv)
        )
        self._lower = np.full(nx, -np.inf)
        self._upper = np.full(nx, np.inf)

    def evaluate(self, state: Any, dt: float) -> Bounds:
        self.aux_box(self._lower, self._upper)
        return Bounds(self._lower, self._upper, self.names)

    def aux_box(self, lower: np.ndarray, upper: np.ndarray) -> None:
        """Write the task's ``aux_bounds()`` into its entries of a box over x (the other entries untouched)."""
        lo, hi = self.task.aux_bounds()  # type: ignore[attr-defined]
        rows = slice(self.offset, self.offset + self.dim)
        lower[rows], upper[rows] = lo, hi


def padded_levels(levels: tuple[Level, ...], nv: int) -> tuple[tuple[Level, ...], dict[str, slice], int]:
    """(the levels over x = [Δq; a], each aux task's slice of x, the size of x) (module doc)."""
    owners = aux_tasks(levels)
    offsets: dict[int, int] = {}
    slices: dict[str, slice] = {}
    nx = nv
    for t in owners:
        offsets[id(t)] = nx
        slices[t.name] = slice(nx, nx + int(t.aux_dim))  # type: ignore[attr-defined]
        nx += int(t.aux_dim)  # type: ignore[attr-defined]
    out = []
    for k, level in enumerate(levels):
        tasks = [PaddedTask(t, nv, nx, offsets.get(id(t))) for t in level.tasks]
        constraints: list[Constraint] = [PaddedConstraint(c, nv, nx) for c in level.constraints]
        if k == 0:
            constraints += [AuxBounds(t, nv, nx, offsets[id(t)]) for t in owners]
        out.append(Level(tasks=tasks, constraints=constraints, name=level.name or f"level {k + 1}"))
    return tuple(out), slices, nx


def aux_sources(levels: tuple[Level, ...]) -> dict[Any, Any]:
    """The padded tasks' fast sources: a task that owns variables, spans x and gives its rows in buffers of its
    own (``rows(state)``, e.g. :meth:`qpik.tasks.PathTask.rows`) hands them to its level as they are."""
    out: dict[Any, Any] = {}
    for level in levels:
        for task in level.tasks:
            rows = getattr(task.task, "rows", None) if isinstance(task, PaddedTask) and task._spans else None
            if callable(rows):
                out[id(task)] = rows
    return out


def padded_sources(levels: tuple[Level, ...], sources: dict[Any, Any]) -> dict[Any, Any]:
    """A fused evaluator's sources (qpik.planar, keyed by the original terms) for the padded terms of
    ``levels``: a frame task's (J, e) laid out over x, a path task's rows from its frame task's (J, e), a
    constraint's rows padded. The box keys are kept (the padded box compiles its own joint box)."""
    out = dict(sources)
    for level in levels:
        for task in level.tasks:
            if not isinstance(task, PaddedTask):
                continue
            inner = task.task
            frame = getattr(inner, "frame_task", None)
            if id(inner) in sources:
                out[id(task)] = _placed(task, sources[id(inner)])
            elif frame is not None and id(frame) in sources:
                out[id(task)] = _path_rows(task, inner, sources[id(frame)])
        for constraint in level.constraints:
            if isinstance(constraint, PaddedConstraint) and id(constraint.constraint) in sources:
                out[id(constraint)] = _padded(constraint, sources[id(constraint.constraint)])
    return out


def _placed(task: PaddedTask, source: Any) -> Any:
    def values(state: Any) -> tuple[np.ndarray, np.ndarray]:
        J, e = source(state)
        return task.place(J), e

    return values


def _path_rows(task: PaddedTask, path: Any, source: Any) -> Any:
    def values(state: Any) -> tuple[np.ndarray, np.ndarray]:
        J, e = source(state)
        return task.place(path.jacobian_from(J)), path.error_from(e)

    return values


def _padded(constraint: PaddedConstraint, source: Any) -> Any:
    def evaluate(state: Any, dt: float) -> Inequality | Bounds | Equality:
        return constraint.pad(source(state, dt))

    return evaluate
