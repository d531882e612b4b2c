"""One set of metrics for every controller (docs/theory.md, "Metrics").

Per sample k: tracking error e_k = ‖x_ref(k) − x(θ_k)‖ [m]; link clearance c_k = min over the
scenario's link segments and obstacles of the signed distance [m] (negative = penetration);
control-point clearance (the points GPM and EJM act on); joint step Δθ_k [rad].

A sample fails when c_k < 0, when e_k exceeds the scenario's tolerance, or when the controller's
status is "failed", "max_iter" or "singular". ``success`` means every sample was done and none failed.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from qpik.simulation import Trajectory

FAILING_STATUSES = ("failed", "max_iter", "singular")


@dataclass(frozen=True)
class Metrics:
    """The metrics of one run; ``to_dict`` gives the JSON object of the command-line contract."""

    scenario: str
    controller: str
    solver: str | None
    params: dict[str, Any]
    steps: int
    completed_steps: int
    success: bool
    first_failure_step: int | None
    failure_reason: str
    arc_deg: float
    tracking_error_max: float
    tracking_error_rms: float
    min_clearance_links: float
    min_clearance_control_points: float | None
    penetration_steps: int
    joint_path_length: float
    max_joint_step: float
    step_time_median_us: float
    step_time_p95_us: float
    iterations_mean: float
    iterations_max: int
    statuses: dict[str, int]
    closest_link: str
    indicators: dict[str, dict[str, float]] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dictionary (NaN and infinities become None)."""
        return _clean(asdict(self))


def _clean(value: Any) -> Any:
    if isinstance(value, dict):
        return {k: _clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_clean(v) for v in value]
    if isinstance(value, (np.floating, float)):
        v = float(value)
        return v if math.isfinite(v) else None
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, np.bool_):
        return bool(value)
    return value


def _indicator_summary(values: np.ndarray) -> dict[str, float]:
    v = values[np.isfinite(values)]
    if v.size == 0:
        return {}
    signs = np.sign(v)
    signs = signs[signs != 0]
    return {
        "min": float(v.min()),
        "max": float(v.max()),
        "min_abs": float(np.abs(v).min()),
        "sign_changes": int(np.count_nonzero(np.diff(signs))) if signs.size > 1 else 0,
    }


def failing_samples(traj: Trajectory) -> np.ndarray:
    """Boolean mask over steps 1..completed: the samples that fail (see module docstring)."""
    error = traj.tracking_error[1:]
    clearance = traj.clearance_links[1:]
    status_fail = np.isin(traj.status, FAILING_STATUSES)
    return (clearance < 0) | (error > traj.tolerance) | status_fail


def compute_metrics(traj: Trajectory) -> Metrics:
    """The metrics of a recorded run."""
    n = traj.completed_steps
    error = traj.tracking_error[1:] if n else np.zeros(0)
    fails = failing_samples(traj) if n else np.zeros(0, dtype=bool)
    first = int(np.argmax(fails)) + 1 if fails.any() else None
    reason = ""
    if first is not None:
        k = first
        if traj.clearance_links[k] < 0:
            link = traj.link_names[int(np.argmin(traj.clearance_per_link[k]))] if traj.link_names else "a link"
            reason = f"sample {k}: {link} penetrates an obstacle (clearance {traj.clearance_links[k]:.4f} m)"
        elif error[k - 1] > traj.tolerance:
            reason = f"sample {k}: tracking error {error[k - 1]:.4g} m exceeds the tolerance {traj.tolerance:g} m"
        else:
            reason = f"sample {k}: controller status {traj.status[k - 1]}"
    elif n < traj.steps:
        reason = traj.stop_reason or f"stopped after {n} of {traj.steps} samples"
    done = first - 1 if first is not None else n
    dq = np.diff(traj.q, axis=0) if n else np.zeros((0, traj.q.shape[1]))
    times = traj.step_time * 1e6
    cp = traj.clearance_control_points
    cp_min = float(np.nanmin(cp)) if cp.size and np.any(np.isfinite(cp)) else None
    closest = ""
    if traj.clearance_per_link.size and traj.link_names:
        worst_sample, worst_link = np.unravel_index(np.argmin(traj.clearance_per_link), traj.clearance_per_link.shape)
        closest = f"{traj.link_names[int(worst_link)]} at sample {int(worst_sample)}"
    statuses, counts = np.unique(traj.status, return_counts=True)
    return Metrics(
        scenario=traj.scenario,
        controller=traj.controller,
        solver=traj.solver,
        params=dict(traj.params),
        steps=traj.steps,
        completed_steps=n,
        success=bool(n == traj.steps and first is None),
        first_failure_step=first,
        failure_reason=reason,
        arc_deg=float(done * traj.step_angle_deg),
        tracking_error_max=float(error.max()) if n else 0.0,
        tracking_error_rms=float(np.sqrt(np.mean(error**2))) if n else 0.0,
        min_clearance_links=float(traj.clearance_links.min()),
        min_clearance_control_points=cp_min,
        penetration_steps=int(np.count_nonzero(traj.clearance_links[1:] < 0)),
        joint_path_length=float(np.abs(dq).sum()),
        max_joint_step=float(np.abs(dq).max()) if n else 0.0,
        step_time_median_us=float(np.median(times)) if n else 0.0,
        step_time_p95_us=float(np.percentile(times, 95)) if n else 0.0,
        iterations_mean=float(traj.iterations.mean()) if n else 0.0,
        iterations_max=int(traj.iterations.max()) if n else 0,
        statuses={str(s): int(c) for s, c in zip(statuses, counts, strict=True)},
        closest_link=closest,
        indicators={name: _indicator_summary(v) for name, v in traj.info.items()},
    )
