"""The grid language of sweeps: axes ``name=values`` whose Cartesian product is swept.

Axis values are written as a list ``eta=0.05,0.1,0.2``, a linear range ``eta=linspace:START:STOP:N``
(N values from START to STOP inclusive, like ``numpy.linspace``) or a geometric range
``eta=logspace:START:STOP:N`` (N values from START to STOP inclusive, equal ratios, like
``numpy.geomspace``; START and STOP are the values themselves, not exponents). Values are handed to
the controller as text, exactly as ``--set`` does, and recorded typed (numbers as numbers).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from qpik.exceptions import InputError


@dataclass(frozen=True)
class GridAxis:
    """One axis of a grid.

    Attributes:
        name: the parameter or scenario setting (as named in the run JSON's ``params`` or in
            ``qpik.scenarios.SCENARIO_PARAMS``).
        texts: the values as handed to ``--set`` (text).
        values: the same values typed (int, float, bool or str) for JSON, CSV and axis labels.
    """

    name: str
    texts: tuple[str, ...]
    values: tuple[Any, ...]

    def __len__(self) -> int:
        return len(self.texts)


def typed_value(text: str) -> Any:
    """``text`` as an int, float or bool when it reads as one, else the text itself."""
    low = text.strip().lower()
    if low in ("true", "false"):
        return low == "true"
    try:
        return int(text)
    except ValueError:
        pass
    try:
        x = float(text)
    except ValueError:
        return text.strip()
    return x if math.isfinite(x) else text.strip()


def _number(text: str, what: str, spec: str) -> float:
    try:
        x = float(text)
    except ValueError:
        raise InputError(f"grid {spec!r}: {what} must be a number, got {text!r}") from None
    if not math.isfinite(x):
        raise InputError(f"grid {spec!r}: {what} must be finite, got {text!r}")
    return x


def _format(x: float) -> str:
    """A float as the shortest text that reads back to a float rounded to 12 significant digits."""
    return repr(float(f"{x:.12g}"))


def _identity(value: Any) -> tuple[str, Any]:
    """What makes two axis values the same point: numbers by their value (1 and 1.0 are one point)."""
    if isinstance(value, bool):
        return ("bool", value)
    if isinstance(value, (int, float)):
        return ("number", float(value))
    return ("text", value)


def parse_grid(spec: str) -> GridAxis:
    """Parse one ``--grid`` specification.

    Forms: ``name=v1,v2,...``; ``name=linspace:START:STOP:N``; ``name=logspace:START:STOP:N``
    (START, STOP > 0: geometric spacing between the values themselves).

    Raises:
        InputError: no ``=``, an empty name or value, a malformed range, N < 1, a non-positive
            logspace bound, or a value given twice (numbers compare by value).
    """
    name, sep, rest = spec.partition("=")
    name = name.strip()
    rest = rest.strip()
    if not sep or not name or not rest:
        raise InputError(
            f"--grid expects name=v1,v2,... or name=linspace:START:STOP:N or name=logspace:START:STOP:N, got {spec!r}"
        )
    kind = rest.split(":", 1)[0].strip().lower()
    if kind in ("linspace", "logspace"):
        parts = rest.split(":")
        if len(parts) != 4:
            raise InputError(f"grid {spec!r}: {kind} expects {kind}:START:STOP:N (three fields), got {rest!r}")
        start = _number(parts[1], "START", spec)
        stop = _number(parts[2], "STOP", spec)
        try:
            n = int(parts[3])
        except ValueError:
            raise InputError(f"grid {spec!r}: N must be a whole number, got {parts[3]!r}") from None
        if n < 1:
            raise InputError(f"grid {spec!r}: N must be at least 1, got {n}")
        if kind == "logspace":
            if start <= 0 or stop <= 0:
                raise InputError(f"grid {spec!r}: logspace bounds must be positive, got {start:g} and {stop:g}")
            numbers = np.geomspace(start, stop, n)
        else:
            numbers = np.linspace(start, stop, n)
        texts = tuple(_format(x) for x in numbers)
    else:
        texts = tuple(t.strip() for t in rest.split(","))
        if any(t == "" for t in texts):
            raise InputError(f"grid {spec!r}: empty value in the list {rest!r}")
    values = tuple(typed_value(t) for t in texts)
    seen: dict[tuple[str, Any], Any] = {}
    for v in values:
        key = _identity(v)
        if key in seen:
            raise InputError(f"grid {spec!r}: value {v!r} is the same point as {seen[key]!r}: give each value once")
        seen[key] = v
    return GridAxis(name=name, texts=texts, values=values)


def parse_grids(specs: Sequence[str], settings: Mapping[str, str] | None = None) -> tuple[GridAxis, ...]:
    """Parse every ``--grid``; names must be distinct and not also fixed by ``--set``.

    Raises:
        InputError: no axis, a bad specification, or a name given twice.
    """
    if not specs:
        raise InputError("a sweep needs at least one --grid name=values")
    axes = tuple(parse_grid(s) for s in specs)
    names = [a.name for a in axes]
    for name in names:
        if names.count(name) > 1:
            raise InputError(f"--grid {name!r} is given more than once")
        if settings and name in settings:
            raise InputError(f"{name!r} is both swept (--grid) and fixed (--set): keep one")
    return axes


def axis_label(value: Any) -> str:
    """An axis value as a label: floats by ``%g``, the rest as text."""
    return f"{value:g}" if isinstance(value, float) else str(value)
