"""Small-array vector helpers, faster than their numpy generic counterparts for a few rows.

numpy's ``cross`` and ``linalg.norm(axis=1)`` carry a large fixed overhead (≈20 µs and ≈2 µs) that
dominates on the few rows of a control step; these do the same arithmetic with plain slicing.
"""

from __future__ import annotations

import math

import numpy as np

_I1 = np.array([1, 2, 0])
_I2 = np.array([2, 0, 1])


def cross_rows(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise cross products of (K, 3) arrays (or arrays that broadcast, last axis of size 3).

    (a × b)_x = a_y b_z − a_z b_y, … : four ``take`` along the last axis and three products, the
    cheapest formulation for a few rows (np.cross costs ≈15 µs there).
    """
    return a.take(_I1, -1) * b.take(_I2, -1) - a.take(_I2, -1) * b.take(_I1, -1)


def dot_rows(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise dot products of (K, n) arrays."""
    return np.einsum("ij,ij->i", a, b)


def norm_rows(a: np.ndarray) -> np.ndarray:
    """Row-wise Euclidean norms of a (K, n) array."""
    return np.sqrt(np.einsum("ij,ij->i", a, a))


def solve_small_spd(A: np.ndarray, b: np.ndarray) -> np.ndarray | None:
    """x with A x = b for the small symmetric A = J Jᵀ (closed form for 2×2), None when A is singular."""
    if A.shape == (2, 2):
        a, c, d = float(A[0, 0]), float(A[0, 1]), float(A[1, 1])
        det = a * d - c * c
        if det == 0.0 or not math.isfinite(det):
            return None
        b0, b1 = float(b[0]), float(b[1])
        return np.array([(d * b0 - c * b1) / det, (a * b1 - c * b0) / det])
    try:
        with np.errstate(all="ignore"):
            return np.linalg.solve(A, b)
    except np.linalg.LinAlgError:
        return None


def all_finite(x: np.ndarray) -> bool:
    """True when every entry of ``x`` is finite: the sum of the entries is finite (a NaN or ±inf entry makes
    it NaN or ±inf), or, when the sum overflows, every entry is. On Python floats: for the few entries
    of a Δq this is cheaper than a numpy reduction."""
    return math.isfinite(sum(x.tolist())) or bool(np.all(np.isfinite(x)))


#: arrays longer than this are reduced by numpy, shorter ones on Python floats (cheaper for a few entries)
_SHORT = 48


def least(x: np.ndarray) -> float:
    """The smallest entry of a non-empty 1-D array: on Python floats for a few entries (≈0.3 µs against ≈1 µs
    for a numpy reduction), by numpy for long ones (1061 entries: ≈2 µs against ≈15 µs through a list)."""
    return min(x.tolist()) if len(x) <= _SHORT else float(x.min())
