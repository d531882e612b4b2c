"""A safety distance for the paper's methods: their step, filtered so that no pair comes closer than it.

GPM and EJM track the end-effector task exactly and avoid in its null space. A body that the null space
cannot move goes where the task takes it: under a pose task every body rigid with the hand, and any body
once the r = n − m redundant directions are used up. When the path itself runs into an obstacle, no
method that tracks it exactly stays clear (its bound is the pseudoinverse's penetration).

With a safety distance s_j for each pair (``d_s`` for robot-body × obstacle pairs, ``d_s_self`` for self
pairs), the method's step δθ_m is checked to first order, d_j + ∇d_j δθ_m ≥ s_j. When a pair would break
it, the step is replaced by the closest one that keeps every pair (a safety filter, as in control barrier
functions: Ames et al. 2019, with the one-sample condition γ = 1):

    δθ = argmin ½ (δθ − δθ_m)ᵀ (JᵀJ + ε I) (δθ − δθ_m)
         s.t.  ∇d_j δθ ≥ s_j − d_j      for the pairs within WINDOW of their safety distance
          |δθ| ≤ q̇_max dt           (the method's velocity bound, when it has one)

with J the task Jacobian: the task changes as little as the distances allow, and among the steps that
change it equally the filter keeps the method's own null-space motion (ε = REGULARIZATION [m²/rad²]). A
pair already inside its distance is pushed back out in that sample. When the rows conflict (no step
keeps them all), slack variables with weight SLACK_WEIGHT soften them and the result says "relaxed". When
no pair is predicted below its distance, the step is the method's own, untouched (the filter costs one
product per pair). The QP is solved by :data:`qpik.solvers.DEFAULT_SOLVER` (daqp, exact).

This is where the paper's methods meet the QP controllers: the filtered step solves a QP with the
dampers' kind of rows, the method's step taking the place of the QP's damping and posture terms.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from qpik.exceptions import InputError
from qpik.solvers import DEFAULT_SOLVER, QPSolver, make_solver

#: ε of the filter's metric JᵀJ + εI [m²/rad²]: 1 rad of joint motion weighs as 1 mm of task error
REGULARIZATION = 1e-6
#: pairs farther than this above their safety distance get no row [m] (no step of a sample moves a body as far)
WINDOW = 0.1
#: weight of the squared slacks when the rows conflict [1/m² relative to the metric]
SLACK_WEIGHT = 1e6


def check_safety(d_s: float | None, d_s_self: float, owner: str) -> None:
    """Validate a method's ``d_s`` (None: off) and ``d_s_self`` [m].

    Raises:
        InputError: a negative or non-finite distance.
    """
    if d_s is not None and not (math.isfinite(d_s) and d_s >= 0):
        raise InputError(f"{owner}: d_s must be a distance ≥ 0 [m] (or none: no safety distance), got {d_s}")
    if not (math.isfinite(d_s_self) and d_s_self >= 0):
        raise InputError(f"{owner}: d_s_self must be a distance ≥ 0 [m], got {d_s_self}")


class SafetyFilter:
    """The safety filter of the module doc for one pair layout (obstacle pairs first, then self pairs).

    Args:
        d_s: safety distance of the obstacle pairs [m].
        d_s_self: safety distance of the self pairs [m].
    """

    def __init__(self, d_s: float, d_s_self: float):
        self.d_s, self.d_s_self = float(d_s), float(d_s_self)
        self._layout: tuple[int, int, int] | None = None
        self.threshold = np.zeros(0)
        self._hard: QPSolver | None = None
        self._soft: QPSolver | None = None

    def prepare(self, obstacle_pairs: int, pairs: int, nv: int) -> None:
        """Per-pair safety distances s_j [m] and the two solvers, once per layout (called again by every
        :meth:`apply`; calling it when the method is built keeps the solvers' set-up out of the first step)."""
        if self._layout == (obstacle_pairs, pairs, nv):
            return
        self._layout = (obstacle_pairs, pairs, nv)
        self.threshold = np.full(pairs, self.d_s)
        self.threshold[obstacle_pairs:] = self.d_s_self
        self._hard = make_solver(DEFAULT_SOLVER, nv, pairs)
        self._soft = make_solver(DEFAULT_SOLVER, nv + pairs, pairs)

    def needed(self, d: np.ndarray, rows: np.ndarray, obstacle_pairs: int, dq: np.ndarray) -> bool:
        """True when some pair is predicted below its safety distance after ``dq`` (first order)."""
        self.prepare(obstacle_pairs, len(d), rows.shape[1])
        return bool(np.any(d + rows @ dq < self.threshold))

    def apply(
        self,
        d: np.ndarray,
        rows: np.ndarray,
        obstacle_pairs: int,
        dq: np.ndarray,
        J: Any,
        box: np.ndarray | None = None,
    ) -> tuple[np.ndarray, str, int]:
        """(δθ, status, pairs held): the filtered step (module doc), "ok", or "relaxed" when the rows conflict.

        Args:
            d: distances (P,) [m]; rows: their gradients ∇d (P, nv) [m/rad]; obstacle_pairs: the first pairs.
            dq: the method's step δθ_m (nv,) [rad].
            J: the rows (m, nv) of the filter's metric: the task Jacobian, or EJM's J_ext (a list of rows too).
            box: |δθ| ≤ box per joint [rad] (the velocity limits times dt; inf: free), or None.
        """
        if not self.needed(d, rows, obstacle_pairs, dq):
            return dq, "ok", 0
        nv, P = rows.shape[1], len(d)
        J = np.asarray(J, dtype=float)
        W = J.T @ J
        W[np.diag_indices(nv)] += REGULARIZATION
        lo = self.threshold - d
        lo[lo < -WINDOW] = -np.inf
        up = np.full(P, np.inf)
        free = np.full(nv, np.inf) if box is None else np.asarray(box, dtype=float)
        solution = self._hard.solve(W, -(W @ dq), rows, lo, up, -free, free)  # type: ignore[union-attr]
        if solution.ok:
            x, status = solution.x, "ok"
        else:
            H = np.zeros((nv + P, nv + P))
            H[:nv, :nv] = W
            H[np.arange(nv, nv + P), np.arange(nv, nv + P)] = SLACK_WEIGHT
            g = np.concatenate([-(W @ dq), np.zeros(P)])
            A = np.concatenate([rows, np.eye(P)], axis=1)
            lb = np.concatenate([-free, np.zeros(P)])
            ub = np.concatenate([free, np.full(P, np.inf)])
            soft = self._soft.solve(H, g, A, lo, up, lb, ub)  # type: ignore[union-attr]
            if not soft.ok:
                return np.zeros(nv), "failed", 0
            x, status = soft.x[:nv], "relaxed"
        held = int(np.count_nonzero(d + rows @ x < self.threshold + 1e-9))
        return x, status, held
