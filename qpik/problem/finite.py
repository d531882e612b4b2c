"""The checks of the arrays a level hands its QP solver: float64 of the laid-out shapes, every row enforceable.

A QP backend compares G x with h; a NaN makes every comparison false, so a row with NaN in G or h (or a
box side with NaN) is silently never enforced. Every level therefore checks, before its solve, that

- each inequality row has a finite G row and an h that is finite or +inf (inactive); −inf (a row no
  finite Δq meets) and NaN are refused;
- each box side is finite or free (lower −inf, upper +inf); NaN, lower = +inf and upper = −inf are refused;
- each task row (A, b; for a weighted level the objective's g) is finite,

and a level that fails the check returns status "failed", Δq = 0, naming the term (see
:func:`nonfinite_step`). One compiled call (qpik/_qp_kernel.c ``nonfinite``) on the level's arrays, numpy
when the kernel is not built.

Users' terms may return lists, integer or float32 arrays, or non-contiguous views: :func:`as_matrix` and
:func:`as_vector` convert what is real (integers, floats) to contiguous float64 and refuse the rest (complex,
boolean, objects, strings, wrong shapes) with an InputError naming the term. They run only when a term's
array is not already a float64 array of the laid-out shape (one identity and one shape test per array).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from qpik.exceptions import InputError
from qpik.kernels import qp as _qpk
from qpik.result import StepResult
from qpik.state import KinematicState

#: the dtype every array handed to a solver has
F64 = np.dtype(np.float64)


def first_nonfinite(n: int, G: Any, h: Any, lower: Any, upper: Any, E: Any, b: Any) -> int:
    """−1, or the index of the first entry a solver cannot enforce (module doc): i < m a row of (G, h),
    m + k a box coordinate, m + n + i a task row of (E, b) (m = len(h); any pair may be None)."""
    if _qpk is not None:
        return int(_qpk.nonfinite(n, G, h, lower, upper, E, b))
    m = 0 if h is None else len(h)
    with np.errstate(invalid="ignore"):
        if h is not None and m:
            bad = ~(np.asarray(h) > -np.inf)
            if G is not None:
                bad |= ~np.all(np.isfinite(np.asarray(G).reshape(m, n)), axis=1)
            if bad.any():
                return int(np.argmax(bad))
        box = np.zeros(n, dtype=bool)
        if lower is not None:
            box |= ~(np.asarray(lower) < np.inf)
        if upper is not None:
            box |= ~(np.asarray(upper) > -np.inf)
        if box.any():
            return m + int(np.argmax(box))
        if b is not None and len(b):
            bad = ~np.isfinite(np.asarray(b))
            if E is not None:
                bad |= ~np.all(np.isfinite(np.asarray(E).reshape(len(b), n)), axis=1)
            if bad.any():
                return m + n + int(np.argmax(bad))
    return -1


def _real_array(value: Any, what: str) -> np.ndarray:
    """``value`` as a float64 array when it holds real numbers (integers, floats), else InputError."""
    try:
        array = np.asarray(value)
    except (TypeError, ValueError) as err:
        raise InputError(f"{what} is not an array of numbers ({err})") from None
    if array.dtype.kind not in "iuf":
        kind = {"c": "complex", "b": "boolean", "O": "object", "U": "string", "S": "bytes"}.get(array.dtype.kind)
        raise InputError(f"{what} holds {kind or array.dtype} values; expected real numbers (float64)")
    return np.ascontiguousarray(array, dtype=float)


def as_matrix(value: Any, shape: tuple[int, int], what: str) -> np.ndarray:
    """``value`` as a contiguous float64 array of ``shape`` (converted when it holds real numbers).

    Raises:
        InputError: complex, boolean or non-numeric entries, or another shape (named by ``what``).
    """
    array = _real_array(value, what)
    if array.shape != shape:
        raise InputError(f"{what} has shape {array.shape}, expected {shape}")
    return array


def as_vector(value: Any, size: int, what: str) -> np.ndarray:
    """``value`` as a contiguous float64 vector of ``size`` entries (:func:`as_matrix`)."""
    array = _real_array(value, what)
    if array.shape != (size,):
        raise InputError(f"{what} has shape {array.shape}, expected ({size},)")
    return array


def is_rows(value: Any, shape: tuple[int, ...]) -> bool:
    """``value`` is already a contiguous float64 array of ``shape`` (the hot path's test)."""
    return type(value) is np.ndarray and value.dtype is F64 and value.shape == shape and bool(value.flags.c_contiguous)


def describe_value(x: Any) -> str:
    """'NaN', '+inf' or '-inf' for a non-finite entry (its value otherwise)."""
    x = float(x)
    if math.isnan(x):
        return "NaN"
    return "+inf" if x > 0 and math.isinf(x) else ("-inf" if math.isinf(x) else repr(x))


def nonfinite_step(
    terms: Any, index: int, G, h, lo, hi, state: KinematicState, dt: float, objective: bool = False
) -> StepResult:
    """Status "failed", Δq = 0, for a level whose arrays hold an entry no solver can enforce, named by its
    terms (:meth:`qpik.problem.terms.LevelTerms.nonfinite`)."""
    message, names = terms.nonfinite(index, G, h, lo, hi, state, dt, objective)
    return StepResult(np.zeros(terms.nv), "failed", 0, conflicts=names, message=f"{message}; Δq = 0")
