"""Named parameters of the methods: frozen dataclasses filled from keyword arguments or ``--set`` strings.

Every method (pinv, gpm, ejm, the QP presets) declares its parameters as a frozen dataclass with
defaults and a ``validate`` method; :func:`build_params` fills one from a mapping (values may be strings
from the command line) with clear errors, and :func:`params_dict` gives them back as JSON values.
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from collections.abc import Mapping
from typing import Any

import numpy as np

from qpik.exceptions import InputError, UnknownNameError
from qpik.result import STATUSES, StepResult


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


__all__ = ["STATUSES", "StepResult", "build_params", "params_dict"]
