"""Checks shared by the constructors that validate user input (geometry, paths, configurations)."""

from __future__ import annotations

from typing import Any

import numpy as np

from qpik.exceptions import InputError


def has_boolean(value: Any) -> bool:
    """True when ``value`` is a boolean, or a list, tuple or array holding one (at any depth).

    Python and numpy take True for 1 and False for 0; a boolean where a number is expected (TOML
    ``radius = true``) is a mistake to report, not a value to use.
    """
    if isinstance(value, (bool, np.bool_)):
        return True
    if isinstance(value, np.ndarray):
        return value.dtype == np.bool_ or (value.dtype == object and any(has_boolean(v) for v in value.flat))
    if isinstance(value, (list, tuple)):
        return any(has_boolean(v) for v in value)
    return False


def real_array(value: Any, what: str, expected: str) -> np.ndarray:
    """``value`` as a new float64 array, refusing what is not real numbers.

    Integers convert; booleans, complex numbers, strings and other objects are refused (numpy would take
    True for 1, drop an imaginary part with a warning, or parse "1.5"). A float64 array takes one copy and
    no further check, so the control loop's own arrays pass at the cost of that copy.

    Args:
        value: the array-like to convert.
        what: what the value is, for the message ("q", "target position of task 'hand'").
        expected: what was expected, for the message ("7 numbers [rad]").

    Raises:
        InputError: the value is not made of real numbers.
    """
    if value.__class__ is np.ndarray and value.dtype == np.float64:
        return value.copy()
    bad = has_boolean(value)
    if not bad:
        try:
            raw = np.asarray(value)
            bad = raw.dtype.kind not in "fiu" and not (raw.dtype == object and _all_real(raw))
            if not bad:
                return np.array(raw, dtype=float)
        except (TypeError, ValueError, OverflowError):
            bad = True
    why = " (booleans are not numbers)" if has_boolean(value) else ""
    raise InputError(f"{what} must be {expected}, got {_short(value)}{why}")


def _all_real(raw: np.ndarray) -> bool:
    """Every entry of an object array is a real number (int, float or a numpy real scalar), none a bool."""
    return all(isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, bool) for v in raw.flat)


def _short(value: Any, limit: int = 120) -> str:
    """``repr(value)`` cut to ``limit`` characters for an error message."""
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."
