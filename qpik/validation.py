"""Checks shared by the constructors that validate user input (geometry, paths, configurations)."""

from __future__ import annotations

from typing import Any

import numpy as np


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
