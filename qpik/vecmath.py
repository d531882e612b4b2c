"""Small-array vector helpers, faster than their numpy generic counterparts for a few rows.

numpy's ``cross`` and ``linalg.norm(axis=1)`` carry a large fixed overhead (≈20 µs and ≈2 µs) that
dominates on the few rows of a control step; these do the same arithmetic with plain slicing.
"""

from __future__ import annotations

import numpy as np


def cross_rows(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise cross products of (K, 3) arrays."""
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    out[:, 0] = a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1]
    out[:, 1] = a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2]
    out[:, 2] = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]
    return out


def dot_rows(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise dot products of (K, n) arrays."""
    return np.einsum("ij,ij->i", a, b)


def norm_rows(a: np.ndarray) -> np.ndarray:
    """Row-wise Euclidean norms of a (K, n) array."""
    return np.sqrt(np.einsum("ij,ij->i", a, a))
