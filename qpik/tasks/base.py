"""The task interface: what the arm must do, as an error and a Jacobian.

A task's ``error(state)`` is the closed-loop error e = x_target − x(q) (the paper's δx of eq. 2.1:
imposed minus achieved) and ``jacobian(state)`` is J = ∂x/∂q, so that a joint displacement Δq reduces
the error to first order as e − J Δq. A problem level asks J Δq = gain · e, in the least-squares sense
weighted by ``weight`` (or as a strict priority in a cascade). The target lives in the task
(``set_target``), so a control loop sets it once per cycle and every controller reads it.

A user's task subclasses :class:`Task` and defines ``dim``, ``name``, ``error`` and ``jacobian``; no
base constructor needs to be called (``weight`` and ``gain`` default to 1).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Sequence
from typing import TYPE_CHECKING, ClassVar

import numpy as np

from qpik.exceptions import InputError

if TYPE_CHECKING:
    from qpik.state import KinematicState


class Task(ABC):
    """Base class of tasks: ``dim`` rows of error and Jacobian.

    Attributes:
        dim: number of rows.
        name: the task's name (used in messages, residuals and conflicts).
        weight: positive weight of the rows in a weighted level: a scalar or one per row [1/unit²].
        gain: fraction of the error corrected per sample, 0 ≤ gain ≤ 1 [1].
        constant_jacobian: True when J does not depend on the state (a problem then writes it once).
    """

    dim: int
    name: str
    weight: float | np.ndarray = 1.0
    gain: float = 1.0
    constant_jacobian: ClassVar[bool] = False

    @abstractmethod
    def error(self, state: KinematicState) -> np.ndarray:
        """e = x_target − x(q), shape (dim,) [m] or [rad]."""

    @abstractmethod
    def jacobian(self, state: KinematicState) -> np.ndarray:
        """J = ∂x/∂q, shape (dim, nv) [unit of e per rad]."""

    def __repr__(self) -> str:
        return f"{type(self).__name__}({getattr(self, 'name', '?')!r}, dim={getattr(self, 'dim', '?')})"


def check_weight(weight: float | Sequence[float] | np.ndarray, dim: int, name: str) -> float | np.ndarray:
    """A positive finite scalar, or ``dim`` of them (copied, read-only).

    Raises:
        InputError: a non-positive or non-finite weight, or the wrong count.
    """
    if isinstance(weight, bool):
        raise InputError(f"task {name!r}: weight must be a positive number or {dim} of them, got {weight!r}")
    try:
        w = np.array(weight, dtype=float)
    except (TypeError, ValueError):
        raise InputError(f"task {name!r}: weight must be a positive number or {dim} of them, got {weight!r}") from None
    if w.ndim == 0:
        if not (np.isfinite(w) and w > 0):
            raise InputError(f"task {name!r}: weight must be a positive finite number, got {weight!r}")
        return float(w)
    w = w.reshape(-1)
    if w.size != dim:
        raise InputError(f"task {name!r}: weight needs 1 or {dim} entries (one per row), got {w.size}")
    if not np.all(np.isfinite(w) & (w > 0)):
        raise InputError(f"task {name!r}: weights must be positive finite numbers, got {w.tolist()}")
    w.setflags(write=False)
    return w


def check_gain(gain: float, name: str) -> float:
    """A gain in [0, 1] (0: the task only damps Δq; 1: the whole error in one sample).

    Raises:
        InputError: outside [0, 1] or not a number.
    """
    if isinstance(gain, bool):
        raise InputError(f"task {name!r}: gain must be a number in [0, 1], got {gain!r}")
    try:
        g = float(gain)
    except (TypeError, ValueError):
        raise InputError(f"task {name!r}: gain must be a number in [0, 1], got {gain!r}") from None
    if not 0 <= g <= 1:
        raise InputError(f"task {name!r}: gain must be in [0, 1], got {gain!r}")
    return g
