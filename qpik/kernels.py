"""The optional compiled kernels, loaded once and checked against the layout this version of qpik calls.

- ``planar``: ``qpik._planar_kernel`` (qpik/_planar_kernel.c), the per-sample terms of :mod:`qpik.planar`.
- ``qp``: ``qpik._qp_kernel`` (qpik/_qp_kernel.c), a weighted level's objective and box, the
  cascade's level solve and residuals (qpik.problem), and the bounded rows handed to a backend (qpik.solvers).
- ``distance``: ``qpik._distance_kernel`` (qpik/_distance_kernel.c), the dampers' segment × sphere/circle
  distances and rows (qpik.constraints.damper), the support points of a contact (qpik.support), the broad
  phase's gaps (qpik.broadphase).

Each is None when it is not built (no C compiler at install) or stale (built from another version of its
source: reinstall qpik); the modules that use them then run the same computations in Python or numpy.
"""

from __future__ import annotations

import importlib
import logging

import numpy as np

log = logging.getLogger(__name__)

#: the layout (version of the functions and their packing) each kernel must report
LAYOUTS = {"_planar_kernel": 2, "_qp_kernel": 5, "_distance_kernel": 4}


def _load(name: str):
    """The compiled module ``qpik.<name>``, or None when it is missing or stale (logged)."""
    try:
        module = importlib.import_module(f"qpik.{name}")
    except ImportError:
        log.debug("qpik.%s is not built: the Python path runs instead", name)
        return None
    layout = getattr(module, "LAYOUT", None)
    if layout != LAYOUTS[name]:
        log.warning(
            "qpik.%s is stale (layout %s, expected %s): reinstall qpik; using Python", name, layout, LAYOUTS[name]
        )
        return None
    return module


planar = _load("_planar_kernel")
qp = _load("_qp_kernel")
distance = _load("_distance_kernel")


def contiguous(a: np.ndarray) -> np.ndarray:
    """``a`` itself when C-contiguous (a kernel reads it in place), else a contiguous copy."""
    return a if a.flags.c_contiguous else np.ascontiguousarray(a)
