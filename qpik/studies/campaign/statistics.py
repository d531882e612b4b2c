"""A campaign's statistics: success rates with 95% Wilson score intervals, medians of the metrics."""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import numpy as np

from qpik.exceptions import InputError
from qpik.studies.campaign.scenes import Scene

#: two-sided 95% normal quantile z_{0.975}
Z95 = 1.959963984540054

#: metrics summarised by their medians
MEDIAN_KEYS = (
    "arc_deg",
    "tracking_error_max",
    "tracking_error_rms",
    "min_clearance_links",
    "min_clearance_control_points",
    "joint_path_length",
    "max_joint_step",
    "step_time_median_us",
    "iterations_mean",
)


def wilson_interval(successes: int, n: int, z: float = Z95) -> tuple[float, float]:
    """Wilson score interval for a binomial proportion (Wilson 1927).

    With p̂ = k/n:  centre = (p̂ + z²/2n) / (1 + z²/n),
    half-width = z / (1 + z²/n) · √(p̂(1 − p̂)/n + z²/4n²).

    Args:
        successes: k, 0 ≤ k ≤ n.
        n: trials; n = 0 gives the uninformative (0, 1).
        z: normal quantile (1.96 for 95%).

    Raises:
        InputError: k outside 0..n.
    """
    if n < 0 or successes < 0 or successes > n:
        raise InputError(f"Wilson interval needs 0 ≤ successes ≤ n, got {successes} of {n}")
    if n == 0:
        return 0.0, 1.0
    p = successes / n
    z2 = z * z
    denom = 1.0 + z2 / n
    centre = (p + z2 / (2 * n)) / denom
    half = z / denom * math.sqrt(p * (1 - p) / n + z2 / (4 * n * n))
    return max(0.0, centre - half), min(1.0, centre + half)


def median(values: Iterable[Any]) -> float | None:
    """The median of the finite values among ``values`` (None values skipped), or None when there are none."""
    v = np.array([x for x in values if x is not None], dtype=float)
    v = v[np.isfinite(v)]
    return float(np.median(v)) if v.size else None


def summarise(scenes: Sequence[Scene], rows: Sequence[Mapping[str, Any]], controllers: Sequence[str]) -> dict[str, Any]:
    """Success rates (with 95% Wilson intervals) and medians per controller, and the scene counts."""
    feasible = [s for s in scenes if s.reach.feasible]
    reasons: dict[str, int] = {}
    for s in scenes:
        if not s.reach.feasible:
            reasons[s.reach.reason] = reasons.get(s.reach.reason, 0) + 1
    out_rows = []
    for name in controllers:
        mine = [r for r in rows if r.get("controller") == name and r.get("feasible")]
        ok = [r for r in mine if r.get("success")]
        lo, hi = wilson_interval(len(ok), len(mine))
        infeasible = [r for r in rows if r.get("controller") == name and not r.get("feasible")]
        out_rows.append(
            {
                "controller": name,
                "runs": len(mine),
                "successes": len(ok),
                "success_rate": len(ok) / len(mine) if mine else None,
                "wilson_95": [lo, hi],
                "errors": sum(1 for r in mine if r.get("error")),
                "medians": {k: median([r.get(k) for r in mine]) for k in MEDIAN_KEYS},
                "medians_success": {k: median([r.get(k) for r in ok]) for k in MEDIAN_KEYS},
                "infeasible_runs": len(infeasible),
                "infeasible_successes": sum(1 for r in infeasible if r.get("success")),
                "infeasible_refused": sum(1 for r in infeasible if r.get("refused")),
            }
        )
    return {
        "scenes": len(scenes),
        "feasible": len(feasible),
        "infeasible": len(scenes) - len(feasible),
        "infeasible_by_reason": dict(sorted(reasons.items())),
        "controllers": out_rows,
    }
