"""Where a campaign's runs fail: each run's first failing sample, sorted into a few kinds.

A run's ``failure_reason`` (:func:`qpik.metrics.compute_metrics`) names its first failing sample and why; the
kinds are:

- ``penetration``: a body inside the obstacle (or, with ``obstacle_clearance`` ≥ 0 over the run, inside
  another body of the robot: ``self-collision``);
- ``swept``: both samples clear, a body through the obstacle between them;
- ``tracking``: the tracking (or, following the path, contour) error beyond the scene's tolerance;
- ``status:<s>``: the method's own failure (``max_iter``, ``singular``, ``failed``);
- ``incomplete``: the run stopped early or did not finish the path; ``error``: the run raised;
- ``success``: no failing sample.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterable, Mapping
from typing import Any

#: the kinds in the order the tables list them
KINDS = ("success", "penetration", "self-collision", "swept", "tracking", "status:max_iter", "status:singular",
         "status:failed", "incomplete", "error")  # fmt: skip


def failure_kind(row: Mapping[str, Any], obstacle_clearance: float | None = None) -> str:
    """The kind of ``row``'s first failure (module doc).

    Args:
        row: a run object (the JSON of ``qpik run``, or a campaign row with its ``error``).
        obstacle_clearance: the run's smallest body-to-obstacle distance [m] (without self pairs), to tell a
            penetration of the obstacle from one of the robot's own bodies; None: ``row["min_clearance_obstacle"]``
            when the row has it, else every penetration counts as the obstacle's.
    """
    if "error" in row:
        return "error"
    if row.get("success"):
        return "success"
    reason = str(row.get("failure_reason") or "")
    if "penetrates" in reason:
        clearance = row.get("min_clearance_obstacle") if obstacle_clearance is None else obstacle_clearance
        return "self-collision" if isinstance(clearance, (int, float)) and clearance >= 0 else "penetration"
    if "passes through" in reason:
        return "swept"
    if "error" in reason and "exceeds the tolerance" in reason:
        return "tracking"
    if "controller status" in reason:
        return "status:" + reason.rsplit(" ", 1)[-1]
    return "incomplete"


def failure_counts(rows: Iterable[Mapping[str, Any]]) -> dict[str, int]:
    """How many runs of ``rows`` fall in each kind (only the kinds that occur, in the order of KINDS)."""
    counts = Counter(failure_kind(r) for r in rows)
    return {k: counts[k] for k in (*KINDS, *sorted(set(counts) - set(KINDS))) if counts[k]}
