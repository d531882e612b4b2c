"""The controller interface: parameters by name, one ``step`` per sample, a typed result.

A controller is built for a scenario (robot, task, obstacles, control points) and a set of named
parameters. ``step(state, reference)`` reads the kinematic state at θ(k−1) and returns the joint
displacement Δq [rad] that takes the arm to θ(k) = θ(k−1) ⊕ Δq, with a status the caller can act on.
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from abc import ABC, abstractmethod
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from qpik.exceptions import InputError, UnknownNameError
from qpik.paths import Reference
from qpik.state import KinematicState

#: Statuses of a step. "ok": the method did what it says; "relaxed": hard constraints had to be
#: softened (the conflicting rows are named in ``StepResult.conflicts``); "max_iter": an iterative
#: method hit its cap (Δq is its last iterate); "singular": a matrix the method inverts was singular;
#: "failed": no usable step, Δq is the safe fallback (zero).
STATUSES = ("ok", "relaxed", "max_iter", "singular", "failed")


@dataclass(frozen=True)
class StepResult:
    """What one control step produced.

    Attributes:
        dq: joint displacement (nv,) [rad]; always finite.
        status: one of STATUSES.
        iterations: iterations the method used (1 for closed-form steps).
        residuals: per-level residual norms (HQP) or the final error norm (iterative methods).
        conflicts: names of constraint rows that could not be met.
        info: scalar per-sample indicators (singular values, determinants, …), recorded by the simulation.
        message: a human-readable reason when status is not "ok".
    """

    dq: np.ndarray
    status: str = "ok"
    iterations: int = 1
    residuals: tuple[float, ...] = ()
    conflicts: tuple[str, ...] = ()
    info: Mapping[str, float] = field(default_factory=dict)
    message: str = ""

    @property
    def ok(self) -> bool:
        """True when the step did what the method promises (no relaxation, no cap, no fallback)."""
        return self.status == "ok"


def _coerce(value: Any, annotation: Any, name: str) -> Any:
    """Convert ``value`` (possibly a string from the command line) to the parameter's type."""
    origin = typing.get_origin(annotation)
    args = typing.get_args(annotation)
    if origin in (typing.Union, types.UnionType):
        is_none = value is None or (isinstance(value, str) and value.lower() in ("none", "null"))
        if is_none and type(None) in args:
            return None
        last: Exception | None = None
        for arg in (a for a in args if a is not type(None)):
            try:
                return _coerce(value, arg, name)
            except InputError as err:
                last = err
        raise last or InputError(f"parameter {name!r}: cannot use {value!r}")
    if origin in (tuple, list):
        items = value.split(",") if isinstance(value, str) else list(value)
        inner = args[0] if args else str
        return tuple(_coerce(v.strip() if isinstance(v, str) else v, inner, name) for v in items if v != "")
    if annotation in (int, float) and isinstance(value, (bool, np.bool_)):
        raise InputError(f"parameter {name!r} expects {annotation.__name__}, got the boolean {value!r}")
    try:
        if annotation is bool:
            if isinstance(value, str):
                low = value.lower()
                if low not in ("true", "false", "1", "0", "yes", "no"):
                    raise ValueError
                return low in ("true", "1", "yes")
            return bool(value)
        if annotation is int:
            if isinstance(value, float) and not value.is_integer():
                raise ValueError
            return int(value)
        if annotation is float:
            x = float(value)
        if annotation is str:
            return str(value)
    except (TypeError, ValueError):
        raise InputError(
            f"parameter {name!r} expects {getattr(annotation, '__name__', annotation)}, got {value!r}"
        ) from None
    if annotation is float:
        if not math.isfinite(x):
            raise InputError(f"parameter {name!r} must be a finite number, got {value!r}")
        return x
    return value


def build_params(cls: type, values: Mapping[str, Any], owner: str) -> Any:
    """An instance of the parameter dataclass ``cls`` with ``values`` applied by name.

    Raises:
        UnknownNameError: a name that is not a field (the closest field is suggested).
        InputError: a value of the wrong type, or one that the class's ``validate`` refuses.
    """
    hints = typing.get_type_hints(cls)
    fields = {f.name for f in dataclasses.fields(cls)}
    kwargs = {}
    for key, value in values.items():
        if key not in fields:
            raise UnknownNameError(f"parameter of {owner}", key, fields)
        kwargs[key] = _coerce(value, hints[key], key)
    params = cls(**kwargs)
    validate = getattr(params, "validate", None)
    if validate is not None:
        validate()
    return params


def params_dict(params: Any) -> dict[str, Any]:
    """The parameters as JSON-ready values (tuples as lists)."""
    out = {}
    for f in dataclasses.fields(params):
        v = getattr(params, f.name)
        out[f.name] = list(v) if isinstance(v, tuple) else v
    return out


class Controller(ABC):
    """Base class of all controllers.

    Subclasses set ``name`` and ``Params`` (a frozen dataclass of named parameters with defaults)
    and implement ``step``.
    """

    name: ClassVar[str]
    Params: ClassVar[type]
    uses_solver: ClassVar[bool] = False

    def __init__(self, scenario, params: Mapping[str, Any] | None = None, solver: str | None = None):
        self.scenario = scenario
        self.robot = scenario.robot
        self.params = build_params(self.Params, dict(params or {}), f"controller {self.name!r}")
        if solver is not None and not self.uses_solver:
            raise InputError(f"controller {self.name!r} uses no QP solver, so --solver {solver!r} does not apply")
        self.solver_name: str | None = solver

    @abstractmethod
    def step(self, state: KinematicState, reference: Reference) -> StepResult:
        """One control step from ``state`` (θ(k−1)) towards ``reference`` (sample k)."""

    def reset(self, state: KinematicState) -> None:  # noqa: B027 - optional hook
        """Called once before the first step, at q0 (warm starts, ramps)."""
