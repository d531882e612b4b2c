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

import math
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
        weight: weight of the rows in a weighted level, ≥ 0 (0 disables a row): a scalar or one per row
            [1/unit²].
        gain: fraction of the error corrected per sample, 0 ≤ gain ≤ 1 [1].
        lm_damping: μ ≥ 0 of the error-scaled (Levenberg-Marquardt) damping: the task adds
            μ‖W^{1/2} k e‖² to the damping of its level's ½‖Δq‖² [1] (0: none).
        constant_jacobian: True when J does not depend on the state (a problem then writes it once).
    """

    dim: int
    name: str
    weight: float | np.ndarray = 1.0
    gain: float = 1.0
    lm_damping: float = 0.0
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
    """A finite scalar ≥ 0, or ``dim`` of them (copied, read-only); 0 disables a row (it adds nothing to its
    level, and a cascade does not freeze it for the levels below).

    Raises:
        InputError: a negative or non-finite weight, or the wrong count.
    """
    if isinstance(weight, bool):
        raise InputError(f"task {name!r}: weight must be a number ≥ 0 or {dim} of them, got {weight!r}")
    try:
        w = np.array(weight, dtype=float)
    except (TypeError, ValueError):
        raise InputError(f"task {name!r}: weight must be a number ≥ 0 or {dim} of them, got {weight!r}") from None
    if w.ndim == 0:
        if not (np.isfinite(w) and w >= 0):
            raise InputError(f"task {name!r}: weight must be a finite number ≥ 0 (0 disables the task), got {weight!r}")
        return float(w)
    w = w.reshape(-1)
    if w.size != dim:
        raise InputError(f"task {name!r}: weight needs 1 or {dim} entries (one per row), got {w.size}")
    if not np.all(np.isfinite(w) & (w >= 0)):
        raise InputError(f"task {name!r}: weights must be finite numbers ≥ 0 (0 disables a row), got {w.tolist()}")
    w.setflags(write=False)
    return w


def check_lm_damping(value: float, name: str) -> float:
    """μ ≥ 0 of a task's error-scaled (Levenberg-Marquardt) damping, finite.

    Raises:
        InputError: negative, not finite or not a number.
    """
    if (
        isinstance(value, bool)
        or not isinstance(value, (int, float, np.floating))
        or not (math.isfinite(value) and value >= 0)
    ):
        raise InputError(f"task {name!r}: lm_damping must be a finite number ≥ 0, got {value!r}")
    return float(value)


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
