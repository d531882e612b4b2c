"""One set of metrics for every controller (docs/theory.md, "Metrics").

Per sample k: tracking error e_k = ‖x_ref(k) − x(θ_k)‖ [m]; link clearance c_k = min over the
scenario's link segments and obstacles of the signed distance [m] (negative = penetration);
control-point clearance (the points GPM and EJM act on); joint step Δθ_k [rad].

Between samples (the swept check of :func:`qpik.simulation.swept_clearances`): the clearance of each link
over the motion from sample k − 1 to k, sub-sampled (the arm along pin.interpolate, the obstacles
linearly) to SWEPT_RESOLUTION; a step whose two samples are clear but whose motion is not is a *swept
penetration* (a fast obstacle or a large joint step passing through a link).

A sample fails when c_k < 0, when its motion is a swept penetration, when e_k exceeds the scenario's
tolerance, or when the controller's status is "failed", "max_iter" or "singular". ``success`` means every
sample was done and none failed.

Reported without failing the run: the samples whose link clearance is below the safety distance d_s of the
run's parameters by more than SAFETY_MARGIN (``below_safety_steps``, ``first_below_safety_step``; None for
a controller without d_s), the steps beyond the URDF velocity limits (``over_velocity_steps``: some
|Δq_v| > v_max,v · dt; None for a model without limits), and for pose tasks the orientation error
(``orientation_error_max``, ``orientation_error_rms`` [rad]; None for position tasks), and with self pairs, per
kind of reason (adjacent, srdf, excluded), the pair left out that came closest (``closest_left_out``: pair,
distance [m], sample, reason), so that a contact an SRDF hid shows.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from qpik.simulation import VELOCITY_TOLERANCE, Trajectory

FAILING_STATUSES = ("failed", "max_iter", "singular")
#: how far below d_s a sample's clearance must be to count in ``below_safety_steps`` [m]
SAFETY_MARGIN = 1e-3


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
    swept_penetration_steps: int = 0
    min_clearance_swept: float = math.inf
    below_safety_steps: int | None = None
    first_below_safety_step: int | None = None
    over_velocity_steps: int | None = None
    max_velocity_ratio: float | None = None
    orientation_error_max: float | None = None
    orientation_error_rms: float | None = None
    follow: str = "trajectory"
    path_completed: bool = False
    completion_ratio: float = 0.0
    contour_error_max: float | None = None
    contour_error_rms: float | None = None
    lag_max: float = 0.0
    closest_left_out: dict[str, Any] = field(default_factory=dict)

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


def swept_penetrations(traj: Trajectory) -> np.ndarray:
    """Boolean mask over steps 1..completed: both samples clear, the motion between them not."""
    swept = traj.swept_clearance_per_link
    if swept.shape[0] != len(traj.clearance_links) or not swept.size:
        return np.zeros(traj.completed_steps, dtype=bool)
    clear = traj.clearance_links >= 0
    return (swept.min(axis=1)[1:] < 0) & clear[1:] & clear[:-1]


def _error(traj: Trajectory) -> np.ndarray:
    """The error a sample is judged by, per sample [m]: the tracking error, or with follow=path the contour
    error (the distance to the path, since the reference may wait)."""
    if traj.follow == "path" and len(traj.contour_error) == len(traj.x):
        return traj.contour_error
    return traj.tracking_error


def failing_samples(traj: Trajectory) -> np.ndarray:
    """Boolean mask over steps 1..completed: the samples that fail (see module docstring)."""
    error = _error(traj)[1:]
    clearance = traj.clearance_links[1:]
    status_fail = np.isin(traj.status, FAILING_STATUSES)
    return (clearance < 0) | swept_penetrations(traj) | (error > traj.tolerance) | status_fail


def _below_safety(traj: Trajectory) -> tuple[int | None, int | None]:
    """(count, first sample) of the samples 1..completed whose link clearance is below d_s − SAFETY_MARGIN."""
    d_s = traj.params.get("d_s")
    if isinstance(d_s, bool) or not isinstance(d_s, (int, float)):
        return None, None
    below = np.flatnonzero(traj.clearance_links[1:] < d_s - SAFETY_MARGIN)
    return int(below.size), (int(below[0]) + 1 if below.size else None)


def _optional_stats(values: np.ndarray) -> tuple[float | None, float | None]:
    """(max, rms) of the finite values, or (None, None)."""
    v = values[np.isfinite(values)] if values.size else values
    if not v.size:
        return None, None
    return float(v.max()), float(np.sqrt(np.mean(v**2)))


def _path_completed(traj: Trajectory) -> bool:
    """The reference's progress reached the end of the path (follow=path)."""
    nominal = traj.nominal_steps or traj.steps
    return bool(len(traj.progress) and traj.progress[-1] >= nominal - 1e-9)


def _progress_at(traj: Trajectory, k: int) -> float:
    """The reference's progress at sample k [samples] (k itself when not recorded)."""
    return float(traj.progress[k]) if len(traj.progress) > k else float(k)


def _lag_max(traj: Trajectory) -> float:
    """max over samples of (k − s_k) dt [s]: how far the reference fell behind the clock (0 on the clock)."""
    if traj.follow != "path" or len(traj.progress) < 2:
        return 0.0
    behind = np.arange(len(traj.progress)) - traj.progress
    return float(behind.max() * traj.dt)


def compute_metrics(traj: Trajectory) -> Metrics:
    """The metrics of a recorded run.

    Args:
        traj: the run's `Trajectory` (`simulate`).
    """
    n = traj.completed_steps
    completed = _path_completed(traj) if traj.follow == "path" else n == traj.steps
    error = _error(traj)[1:] if n else np.zeros(0)
    tracking = traj.tracking_error[1:] if n else np.zeros(0)
    fails = failing_samples(traj) if n else np.zeros(0, dtype=bool)
    swept = swept_penetrations(traj) if n else np.zeros(0, dtype=bool)
    first = int(np.argmax(fails)) + 1 if fails.any() else None
    reason = ""
    if first is not None:
        k = first
        if traj.clearance_links[k] < 0:
            link = traj.link_names[int(np.argmin(traj.clearance_per_link[k]))] if traj.link_names else "a link"
            reason = f"sample {k}: {link} penetrates an obstacle (clearance {traj.clearance_links[k]:.4f} m)"
        elif swept[k - 1]:
            per_link = traj.swept_clearance_per_link[k]
            link = traj.link_names[int(np.argmin(per_link))] if traj.link_names else "a link"
            reason = (
                f"sample {k}: {link} passes through an obstacle between samples {k - 1} and {k} "
                f"(swept clearance {per_link.min():.4f} m; both samples are clear)"
            )
        elif error[k - 1] > traj.tolerance:
            what = "contour error" if traj.follow == "path" else "tracking error"
            reason = f"sample {k}: {what} {error[k - 1]:.4g} m exceeds the tolerance {traj.tolerance:g} m"
        else:
            reason = f"sample {k}: controller status {traj.status[k - 1]}"
    elif not completed:
        done_what = f"the path was not completed in {n} samples (progress {traj.progress[-1]:.1f})"
        if traj.follow != "path":
            done_what = f"stopped after {n} of {traj.steps} samples"
        reason = traj.stop_reason or done_what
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
    below, first_below = _below_safety(traj)
    ratio = traj.velocity_ratio
    limited = ratio.size == n and n > 0 and bool(np.any(np.isfinite(ratio)))
    swept_all = traj.swept_clearance_per_link if traj.swept_clearance_per_link.size else traj.clearance_per_link
    orientation_max, orientation_rms = _optional_stats(traj.orientation_error[1:])
    contour_max, contour_rms = _optional_stats(traj.contour_error[1:])

    return Metrics(
        scenario=traj.scenario,
        controller=traj.controller,
        solver=traj.solver,
        params=dict(traj.params),
        steps=traj.steps,
        completed_steps=n,
        success=bool(completed and first is None),
        first_failure_step=first,
        failure_reason=reason,
        arc_deg=float(_progress_at(traj, done) * traj.step_angle_deg),
        tracking_error_max=float(tracking.max()) if n else 0.0,
        tracking_error_rms=float(np.sqrt(np.mean(tracking**2))) if n else 0.0,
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
        swept_penetration_steps=int(np.count_nonzero(swept)),
        min_clearance_swept=float(swept_all.min()) if swept_all.size else float(traj.clearance_links.min()),
        below_safety_steps=below,
        first_below_safety_step=first_below,
        over_velocity_steps=int(np.count_nonzero(ratio > 1.0 + VELOCITY_TOLERANCE)) if limited else None,
        max_velocity_ratio=float(np.nanmax(ratio)) if limited else None,
        orientation_error_max=orientation_max,
        orientation_error_rms=orientation_rms,
        follow=traj.follow,
        path_completed=bool(completed),
        completion_ratio=float(n / nominal) if (nominal := traj.nominal_steps or traj.steps) else 0.0,
        contour_error_max=contour_max,
        contour_error_rms=contour_rms,
        lag_max=_lag_max(traj),
        closest_left_out={kind: dict(v) for kind, v in traj.closest_left_out.items()},
    )
