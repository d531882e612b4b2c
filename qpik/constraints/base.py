"""The constraint interface: typed rows on the joint displacement Δq, one name per row.

Δq [rad] is the displacement of one sample (velocity = Δq/dt). A constraint's ``evaluate(state, dt)``
returns an :class:`Inequality` (G Δq ≤ h; a row with h = +inf is inactive), a :class:`Bounds` box
(lower ≤ Δq ≤ upper) or an :class:`Equality` (A Δq = b: hard equality rows, such as a joint coupling),
always with one name per row, so that a conflict can be reported by name.
The number of rows is fixed for the life of a problem (an inactive row keeps its place with h = +inf),
so persistent solvers keep their sizes from sample to sample.

A user's constraint subclasses :class:`Constraint` and defines ``names`` and ``evaluate``; nothing else
is needed (no base constructor to call).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import TYPE_CHECKING, ClassVar

import numpy as np

if TYPE_CHECKING:
    from qpik.robot import Robot
    from qpik.state import KinematicState


@dataclass(frozen=True)
class Inequality:
    """Rows G Δq ≤ h; a row with h = +inf is inactive.

    Attributes:
        G: (m, nv) [unit of h]/[rad].
        h: (m,) in the units the producing constraint states ([m] for dampers).
        names: one name per row.
    """

    G: np.ndarray
    h: np.ndarray
    names: tuple[str, ...]

    def __len__(self) -> int:
        return len(self.names)

    @property
    def active(self) -> np.ndarray:
        """Boolean mask of the rows with a finite h."""
        return np.isfinite(self.h)

    def violation(self, dq: np.ndarray) -> np.ndarray:
        """max(0, G Δq − h) per row (0 for inactive rows), in the units of h.

        Args:
            dq: a step Δq (nv) [rad].
        """
        if not len(self.names):
            return np.zeros(0)
        return np.maximum(self.G @ dq - self.h, 0.0)

    def restricted(self) -> Inequality:
        """Only the active rows."""
        mask = self.active
        return Inequality(self.G[mask], self.h[mask], tuple(n for n, a in zip(self.names, mask, strict=True) if a))


@dataclass(frozen=True)
class Equality:
    """Rows A Δq = b, hard: a problem meets them exactly whenever it can (relaxing them only when they cannot
    hold with the other hard rows, naming them in the conflicts).

    Attributes:
        A: (m, nv) [unit of b]/[rad].
        b: (m,) in the units the producing constraint states ([rad] for a joint coupling).
        names: one name per row.
    """

    A: np.ndarray
    b: np.ndarray
    names: tuple[str, ...]

    def __len__(self) -> int:
        return len(self.names)

    def violation(self, dq: np.ndarray) -> np.ndarray:
        """|A Δq − b| per row, in the units of b.

        Args:
            dq: a step Δq (nv) [rad].
        """
        if not len(self.names):
            return np.zeros(0)
        return np.abs(self.A @ dq - self.b)


@dataclass(frozen=True)
class Bounds:
    """A box lower ≤ Δq ≤ upper on every joint [rad]; ±inf where a side is free.

    Attributes:
        lower: (nv,) [rad].
        upper: (nv,) [rad].
        names: one name per joint velocity coordinate.
    """

    lower: np.ndarray
    upper: np.ndarray
    names: tuple[str, ...]

    def __len__(self) -> int:
        return len(self.names)

    def violation(self, dq: np.ndarray) -> np.ndarray:
        """max(0, lower − Δq, Δq − upper) per coordinate [rad].

        Args:
            dq: a step Δq (nv) [rad].
        """
        return np.maximum(np.maximum(self.lower - dq, dq - self.upper), 0.0)


class Constraint(ABC):
    """Base class: ``names`` (one per row) and ``evaluate(state, dt)`` → Inequality, Bounds or Equality."""

    names: tuple[str, ...]
    #: never softened when a problem must relax its rows (a box that always holds Δq = 0)
    hard: ClassVar[bool] = False
    #: the row count may change (through ``set_obstacles``): a problem then lays itself out again
    resizable: ClassVar[bool] = False
    #: a box that may exclude Δq = 0 with nothing violated (an acceleration limit while the joints move): a level
    #: does not take such a side for a row already violated at the state
    moving: ClassVar[bool] = False

    @abstractmethod
    def evaluate(self, state: KinematicState, dt: float) -> Inequality | Bounds | Equality:
        """The rows at ``state`` for sample time ``dt`` [s]."""

    def __repr__(self) -> str:
        return f"{type(self).__name__}({len(getattr(self, 'names', ()))} rows)"


def velocity_names(robot: Robot, prefix: str) -> tuple[str, ...]:
    """``prefix:JOINT`` per velocity coordinate (``JOINT[i]`` for multi-dof joints).

    Args:
        robot: the robot.
        prefix: the names' prefix (the constraint's name).
    """
    names = []
    model = robot.model
    for j in range(1, model.njoints):
        nv = model.joints[j].nv
        for i in range(nv):
            names.append(f"{prefix}:{model.names[j]}" + (f"[{i}]" if nv > 1 else ""))
    return tuple(names)
