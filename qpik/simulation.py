"""Run a controller over a scenario, sample by sample, and record the trajectory.

Per sample k = 1..S, from θ(k−1): the controller computes Δq for the reference of sample k, the
configuration is integrated (θ(k) = pin.integrate(θ(k−1), Δq)) and the kinematics updated. The step
time is the whole control step (controller and kinematics update). The loop records q, the status and
the controller's indicators only; the metrics' end-effector positions and clearances are computed after
it, from the recorded q (on a state of their own), so that no bookkeeping runs between two control
steps (with ``stop_on_failure`` the clearances of each sample are also measured in the loop, untimed).

A :class:`~qpik.trajectory.Trajectory` holds every sample's q, end-effector position, reference,
clearances, status, iterations, time and the controller's scalar indicators (:mod:`qpik.trajectory`
saves and reads it).
"""

from __future__ import annotations

import itertools
import logging
import math
import time
from collections import deque
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path as PathLib
from typing import Any

import numpy as np
import pinocchio as pin

from qpik.constraints.damper import VIOLATION_TOLERANCE
from qpik.controllers.base import params_dict
from qpik.exceptions import InputError
from qpik.paths import Reference
from qpik.presets.base import Controller
from qpik.progress import RUN_DELAY, progress_bar
from qpik.result import StepResult
from qpik.scenarios.base import Scenario
from qpik.state import KinematicState
from qpik.trajectory import Trajectory

log = logging.getLogger(__name__)


#: spacing of the swept check [m]: sub-samples between two samples are refined until the motion bound of an
#: interval (robot and obstacles) is at most this, so a pass through an obstacle deeper than half of it is found
SWEPT_RESOLUTION = 5e-3
#: most sub-samples of the swept check per step: a larger motion (a runaway step of many turns) is checked at
#: this many points, refined breadth-first, so every part of it is looked at as finely as the budget allows
SWEPT_MAX_SUBSAMPLES = 256
#: a step whose velocity ratio exceeds 1 by more than this is beyond the velocity limits
VELOCITY_TOLERANCE = 1e-6


class _Measurer:
    """What the trajectory records of one sample: the end-effector position, the clearance of every link
    and the smallest control-point clearance, at q with the obstacles of that sample (on a state of its
    own, so the controller's state is never touched)."""

    def __init__(self, scenario: Scenario, link_model: Any, cp_model: Any, frame: int):
        self.scenario, self.link_model, self.cp_model, self.frame = scenario, link_model, cp_model, frame
        self.state = KinematicState(scenario.robot, scenario.q0)
        self.link_obstacles = self.cp_obstacles = tuple(scenario.obstacles)
        self.with_points = bool(scenario.control_points and scenario.obstacles)

    def links(self, q: np.ndarray, obstacles: tuple) -> np.ndarray:
        """The clearance of every link [m] at q among ``obstacles`` (the state is updated to q)."""
        if obstacles is not self.link_obstacles:
            self.link_model.set_obstacles(obstacles)
            self.link_obstacles = obstacles
        self.state.update(q)
        return self.link_model.evaluate(self.state, with_rows=False).per_body_min(len(self.link_model.body_names))

    def __call__(self, q: np.ndarray, obstacles: tuple) -> tuple[np.ndarray, np.ndarray, float]:
        """(x [m], per-link clearance [m], control-point clearance [m] or nan)."""
        per_link = self.links(q, obstacles)
        if obstacles is not self.cp_obstacles:
            self.cp_model.set_obstacles(obstacles)
            self.cp_obstacles = obstacles
        cp = self.cp_model.evaluate(self.state, with_rows=False).min() if self.with_points else np.nan
        return self.state.frame_position(self.frame), per_link, cp


_PRISMATIC = ("JointModelPX", "JointModelPY", "JointModelPZ")
_REVOLUTE = ("JointModelRX", "JointModelRY", "JointModelRZ")


def _joint_extents(link_model: Any) -> dict[int, float]:
    """Joint → largest distance from the joint's origin to the measured geometry fixed to it [m]."""
    extents = getattr(link_model, "joint_extents", None)
    if extents is not None:
        return extents()
    out: dict[int, float] = {}
    for seg in link_model.segments:
        out[seg.joint] = max(out.get(seg.joint, 0.0), float(np.linalg.norm(seg.a)), float(np.linalg.norm(seg.b)))
    return out


def motion_factors(model: pin.Model, extents: Mapping[int, float], qs: np.ndarray) -> np.ndarray:
    """Per velocity index v, a bound of how far [m] any measured point moves per unit of Δq_v [rad or m].

    For a revolute joint j: the largest distance from its origin to the geometry it moves, bounded without
    the configuration by Σ ‖placement‖ along the chain from j to each moved joint (a prismatic joint on the
    way adds the largest |q| it takes in ``qs``) plus that joint's geometry extent; for a prismatic joint 1;
    for other joints (spherical, planar, free) the larger of 1 and the lever. Then a motion q ⊕ tΔq,
    t ∈ [0, 1], moves every point by at most Σ_v |Δq_v| factor_v.
    """
    kinds = [model.joints[j].shortname() for j in range(model.njoints)]
    prismatic = {
        j: float(np.abs(qs[:, model.joints[j].idx_q]).max())
        for j in range(1, model.njoints)
        if (kinds[j] in _PRISMATIC or "Prismatic" in kinds[j]) and model.joints[j].nq == 1
    }
    factors = np.zeros(model.nv)
    for j in range(1, model.njoints):
        lever = 0.0
        for i in model.subtrees[j]:
            if i not in extents:
                continue
            reach, k = extents[i], i
            while k != j:
                reach += float(np.linalg.norm(model.jointPlacements[k].translation)) + prismatic.get(k, 0.0)
                k = model.parents[k]
            lever = max(lever, reach)
        joint = model.joints[j]
        if j in prismatic:
            factor = 1.0
        elif kinds[j] in _REVOLUTE or "Revolute" in kinds[j] or "RUB" in kinds[j]:
            factor = lever
        else:
            factor = max(1.0, lever)
        factors[joint.idx_v : joint.idx_v + joint.nv] = factor
    return factors


def swept_clearances(
    measure_links: Callable[[np.ndarray, tuple], np.ndarray],
    model: pin.Model,
    q0: np.ndarray,
    q1: np.ndarray,
    scene0: tuple,
    dt: float,
    c0: np.ndarray,
    c1: np.ndarray,
    factors: np.ndarray,
    relative: float = 1.0,
    resolution: float = SWEPT_RESOLUTION,
    max_subsamples: int = SWEPT_MAX_SUBSAMPLES,
) -> np.ndarray:
    """The clearance of each link over the motion from (q0, scene0) to (q1, scene0 moved by velocity · dt).

    Along t ∈ [0, 1] the arm follows pin.interpolate(q0, q1, t) and each obstacle moves linearly. Every
    point of the arm moves by at most δ_r = Σ |Δq_v| factor_v (:func:`motion_factors`), every obstacle by
    δ_o = max ‖velocity‖ dt, so a clearance changes by at most δ = ``relative`` · δ_r + δ_o over the motion
    (``relative`` = 2 when pairs of robot bodies are measured). An interval [a, b] whose clearances at its
    ends satisfy c_a + c_b ≥ δ (b − a) for every link cannot reach below 0 nor below the smallest clearance
    found so far; the others are halved, breadth-first, down to intervals of δ (b − a) ≤ ``resolution`` or
    until ``max_subsamples`` sub-samples are measured.

    Args:
        measure_links: (q, obstacles) → clearance of each link [m].
        model: the robot's model.
        q0, q1: the configurations of the two samples.
        scene0: the obstacles of the first sample.
        dt: sample time [s].
        c0, c1: the clearances of each link at the two samples [m].
        factors: :func:`motion_factors`.
        relative: multiplier of the arm's motion bound (2 when self pairs are measured).
        resolution: finest interval of motion [m].
        max_subsamples: most sub-samples measured.

    Returns:
        The smallest clearance of each link over the sub-samples, both samples included [m].
    """
    dq = pin.difference(model, q0, q1)
    velocities = [np.asarray(getattr(o, "velocity", np.zeros(3)), dtype=float) for o in scene0]
    delta_o = max((float(np.linalg.norm(v)) * dt for v in velocities), default=0.0)
    delta = relative * float(np.abs(dq) @ factors) + delta_o
    best = np.minimum(c0, c1)
    if not np.any(np.isfinite(best)):  # no obstacle near any link
        return best
    queue = deque([(0.0, 1.0, c0, c1)])
    budget = max_subsamples
    while queue and budget:
        a, b, ca, cb = queue.popleft()
        span = delta * (b - a)
        floor = np.minimum(best, 0.0)
        if np.all(0.5 * (ca + cb - span) >= floor) or span <= resolution:
            continue
        t = 0.5 * (a + b)
        scene = tuple(o.moved(v * dt * t) if np.any(v) else o for o, v in zip(scene0, velocities, strict=True))
        cm = measure_links(pin.interpolate(model, q0, q1, t), scene)
        budget -= 1
        np.minimum(best, cm, out=best)
        queue.append((a, t, ca, cm))
        queue.append((t, b, cm, cb))
    return best


def _velocity_ratios(model: pin.Model, qs: np.ndarray, dt: float) -> np.ndarray:
    """max_v |Δq_v| / (v_max,v dt) of each step over the joints with a finite positive limit (nan: none)."""
    v_max = np.asarray(model.velocityLimit, dtype=float)
    limited = np.isfinite(v_max) & (v_max > 0)
    if not limited.any() or len(qs) < 2:
        return np.full(max(len(qs) - 1, 0), np.nan)
    steps = np.array([pin.difference(model, a, b) for a, b in itertools.pairwise(qs)])
    return (np.abs(steps[:, limited]) / (v_max[limited] * dt)).max(axis=1)


def _orientation_errors(scenario: Scenario, qs: np.ndarray, state: KinematicState, progress: list[float]) -> np.ndarray:
    """The rotation part of the task error per sample [rad]: ‖log₃(R_ref R(q)ᵀ)‖ over the tracked rotation
    rows (R_ref = the path's rotation at the sample's progress composed with the start orientation); empty
    for position tasks."""
    if scenario.task_type not in ("pose", "pose2d"):
        return np.zeros(0)
    task = scenario.task()  # its target: the pose at q0
    rotation0 = task.target_rotation
    skip = len(task.position_rows)
    out = np.empty(len(qs))
    for k, q in enumerate(qs):
        position, rotation = scenario.path.at(progress[k])
        task.target_position, task.target_rotation = position, rotation @ rotation0
        state.update(q)
        out[k] = np.linalg.norm(task.error(state)[skip:])
    return out


class _Recorder:
    """The per-sample record of a run: q, reference, obstacles, status, iterations, time, indicators."""

    def __init__(self, scenario: Scenario):
        self.qs = [np.array(scenario.q0)]
        self.refs = [scenario.path.reference(0).position]
        self.scene_log = [tuple(scenario.obstacles)]  # the obstacles of each sample (one tuple while they rest)
        self.statuses: list[str] = []
        self.iterations: list[int] = []
        self.times: list[float] = []
        self.info: dict[str, list[float]] = {}
        self.progress: list[float] = [0.0]

    def record(
        self, k: int, q: np.ndarray, reference: Reference, obstacles: tuple, result: StepResult, t: float
    ) -> None:
        """Sample ``k`` done: its configuration, reference, obstacles, the step's result and time [s]."""
        self.qs.append(q)  # a new read-only array per update
        self.refs.append(reference.position)
        self.progress.append(float(k))
        self.scene_log.append(obstacles)
        self.statuses.append(result.status)
        self.iterations.append(result.iterations)
        self.times.append(t)
        for name, value in result.info.items():
            self.info.setdefault(name, [np.nan] * (k - 1)).append(float(value))
        for name in self.info:
            if len(self.info[name]) < k:
                self.info[name].append(np.nan)

    def trajectory(
        self, controller: Controller, scenario: Scenario, total: int, measure: _Measurer, stop_reason: str
    ) -> Trajectory:
        """The Trajectory, with the metrics' kinematics and clearances computed now (untimed bookkeeping)."""
        xs, links, cps = [], [], []
        for q, scene in zip(self.qs, self.scene_log, strict=True):
            x, per_link, cp = measure(q, scene)
            xs.append(x)
            links.append(per_link)
            cps.append(cp)
        per_link_arr = np.array(links)
        q_arr = np.array(self.qs)
        statuses = np.array(self.statuses, dtype=object)
        clearance = per_link_arr.min(axis=1) if per_link_arr.size else np.full(len(self.qs), np.inf)
        threshold = _safety_threshold(controller, measure.link_model)
        if threshold is not None and len(statuses):
            statuses[(statuses == "ok") & (clearance[1:] < threshold)] = "below_safety"
        source = scenario.source
        model = scenario.robot.model
        path_task = getattr(controller, "path_task", None)
        return Trajectory(
            scenario=scenario.name,
            controller=controller.name,
            solver=controller.solver_name,
            params=params_dict(controller.params),
            steps=total,
            step_angle_deg=scenario.path.arc_deg(1),
            tolerance=scenario.tolerance,
            q=q_arr,
            x=np.array(xs),
            x_ref=np.array(self.refs),
            clearance_links=clearance,
            clearance_control_points=np.array(cps, dtype=float),
            status=statuses.astype(str),
            iterations=np.array(self.iterations, dtype=int),
            step_time=np.array(self.times),
            info={k: np.array(v) for k, v in self.info.items()},
            link_names=tuple(measure.link_model.body_names),
            scenario_ref=str(PathLib(source).resolve()) if source else scenario.name,
            settings=dict(scenario.settings),
            clearance_per_link=per_link_arr,
            stop_reason=stop_reason,
            swept_clearance_per_link=self.swept(measure, per_link_arr, scenario.dt),
            velocity_ratio=_velocity_ratios(model, q_arr, scenario.dt),
            orientation_error=_orientation_errors(scenario, q_arr, measure.state, self.progress),
            follow="path" if path_task is not None else "trajectory",
            nominal_steps=scenario.samples,
            dt=scenario.dt,
            progress=np.array(self.progress),
            contour_error=path_distances(scenario.path, np.array(xs)),
            closest_left_out=closest_left_out(measure.link_model, measure.state, self.qs),
        )

    def swept(self, measure: _Measurer, per_link: np.ndarray, dt: float) -> np.ndarray:
        """Each link's clearance over the motion into each sample (:func:`swept_clearances`), row 0 the start."""
        swept = per_link.copy()
        if not per_link.size or len(self.qs) < 2:
            return swept
        model, link_model = measure.scenario.robot.model, measure.link_model
        factors = motion_factors(model, _joint_extents(link_model), np.array(self.qs))
        relative = 2.0 if len(getattr(link_model, "self_pairs", ())) else 1.0
        for k in range(1, len(self.qs)):
            swept[k] = swept_clearances(
                measure.links, model, self.qs[k - 1], self.qs[k], self.scene_log[k - 1], dt,
                per_link[k - 1], per_link[k], factors, relative,
            )  # fmt: skip
        return swept


def closest_left_out(link_model: Any, state: KinematicState, qs: Sequence[np.ndarray]) -> dict[str, dict[str, Any]]:
    """Per kind of reason (adjacent, srdf, excluded), the self pair left out that came closest over the run:
    {"pair": "a/b", "distance" [m], "sample", "reason"}, measured by coal at every recorded q (nothing without
    self pairs). A pair an SRDF left out that the run drove together shows here (qpik.self_pairs)."""
    left_out = getattr(link_model, "left_out", None)
    if left_out is None:
        return {}
    out: dict[str, dict[str, Any]] = {}
    for k, q in enumerate(qs):
        state.update(q)
        names, d, reasons = left_out(state)
        for name, value, reason in zip(names, d.tolist(), reasons, strict=True):
            kind = reason.split(" ")[0].rstrip(":")
            best = out.get(kind)
            if best is None or value < best["distance"]:
                out[kind] = {"pair": name, "distance": value, "sample": k, "reason": reason}
    return out


def simulate(
    controller: Controller,
    scenario: Scenario | None = None,
    steps: int | None = None,
    stop_on_failure: bool = False,
    progress: bool = False,
    obstacle_motion: bool = True,
    callback: Callable[[KinematicState, int, tuple], None] | None = None,
) -> Trajectory:
    """Run ``controller`` on ``scenario`` (default: the controller's own) for ``steps`` samples.

    Args:
        controller: a controller built for the scenario.
        scenario: the scenario; defaults to ``controller.scenario``.
        steps: samples to run (default: all of the path's samples).
        stop_on_failure: end the run at the first failing sample (penetration, tracking error beyond
            tolerance, or a failed step) instead of going on.
        progress: a progress bar on stderr when the run lasts longer than a couple of seconds (on a
            terminal only), and a log line every 10% (INFO).
        obstacle_motion: move obstacles with their velocity (each sample, by velocity·dt): the controller is
            told where they are when a step starts (with θ(k − 1); the dampers feed their motion over the step
            forward), and the record pairs θ(k) with where they are at its end.
        callback: called after each step (untimed) with (state, k, obstacles), e.g. a live viewer.

    Returns:
        The recorded trajectory. A step whose Δq is not finite ends the run with ``stop_reason``.
    """
    scenario = scenario or controller.scenario
    total = _sample_count(scenario, steps)
    path_task = getattr(controller, "path_task", None)
    if path_task is not None and steps is None:  # the reference may wait: up to the budget
        total = math.ceil(controller.follow.budget * scenario.samples)
    # a follow=path sample fails on its distance to the path, measured against the polyline built once
    polyline = path_polyline(scenario.path) if path_task is not None and stop_on_failure else None
    model = scenario.robot.model
    state = KinematicState(scenario.robot, scenario.q0)
    measure = _Measurer(
        scenario,
        scenario.link_distances(),
        scenario.control_point_distances(),
        scenario.robot.frame_id(scenario.end_effector),
    )
    record = _Recorder(scenario)
    obstacles = tuple(scenario.obstacles)
    moving = obstacle_motion and any(np.any(getattr(o, "velocity", 0)) for o in obstacles)
    stop_reason = ""
    bar = progress_bar(total, f"{scenario.name}/{controller.name}", enabled=progress, delay=RUN_DELAY)
    controller.reset(state)
    try:
        for k in range(1, total + 1):
            reference = scenario.path.reference(k)
            if moving:  # where they are when the step starts, with θ(k − 1): the dampers feed their motion forward
                set_obstacles(controller, obstacles)
            t0 = time.perf_counter()
            result: StepResult = controller.step(state, reference)
            dq = result.dq
            finite = math.isfinite(dq.sum()) or bool(np.all(np.isfinite(dq)))
            if finite:
                state.update(pin.integrate(model, state.q, dq))
            t1 = time.perf_counter()
            if not finite:
                stop_reason = f"step {k}: controller returned a non-finite Δq ({result.status}: {result.message})"
                log.error(stop_reason)
                break
            if moving:  # where they are at the end of the step, with θ(k)
                obstacles = tuple(o.moved(np.asarray(o.velocity) * scenario.dt) for o in obstacles)
            record.record(k, state.q, reference, obstacles, result, t1 - t0)
            if path_task is not None:
                record.refs[-1] = path_task.reference_position()
                record.progress[-1] = path_task.s
            bar.update(1)
            if callback is not None:
                callback(state, k, obstacles)
            if progress and k % max(1, total // 10) == 0:
                log.info("%s/%s: sample %d of %d", scenario.name, controller.name, k, total)
            failing = stop_on_failure and _failing(
                scenario, measure, state, record.refs[-1], obstacles, result, polyline
            )
            if failing:
                stop_reason = f"step {k}: failure (stop_on_failure)"
                break
            if path_task is not None and path_task.completed:
                break
    finally:
        bar.close()
    return record.trajectory(controller, scenario, total, measure, stop_reason)


def _safety_threshold(controller: Controller, link_model: Any) -> float | None:
    """The clearance below which a step is not "ok" [m]: the controller's safety distance (the smaller of d_s and
    d_s_self where self pairs are measured) less VIOLATION_TOLERANCE; None for a controller without one."""
    params = params_dict(controller.params)
    d_s = params.get("d_s")
    if isinstance(d_s, bool) or not isinstance(d_s, (int, float)):
        return None
    if len(getattr(link_model, "self_pairs", ())) and isinstance(params.get("d_s_self"), (int, float)):
        d_s = min(d_s, params["d_s_self"])
    return float(d_s) - VIOLATION_TOLERANCE


def _sample_count(scenario: Scenario, steps: int | None) -> int:
    """The samples to run: ``steps`` (a whole number, at least 1) capped by the path's, or all of them."""
    if steps is not None and (isinstance(steps, (bool, np.bool_)) or not isinstance(steps, (int, np.integer))):
        raise InputError(f"steps must be a whole number of samples, got {steps!r}")
    total = scenario.samples if steps is None else int(steps)
    if total < 1:
        raise InputError(f"steps must be at least 1, got {steps}")
    return min(total, scenario.samples)


def _failing(
    scenario: Scenario,
    measure: _Measurer,
    state: KinematicState,
    reference: np.ndarray,
    obstacles: tuple,
    result: StepResult,
    polyline: np.ndarray | None = None,
) -> bool:
    """True when the sample just done fails: a link penetrates, the tracking error (with the path's
    ``polyline``: the distance to the path, follow=path) beyond tolerance, or a failed step."""
    x, per_link, _ = measure(state.q, obstacles)
    if polyline is None:
        error = float(np.linalg.norm(reference - x))
    else:
        error = float(path_distances(scenario.path, x[None], polyline)[0])
    return bool(per_link.min() < 0 or error > scenario.tolerance or result.status == "failed")


#: points per path sample of the polyline that :func:`path_distances` measures against
PATH_POLYLINE_DENSITY = 8


def path_polyline(path: Any) -> np.ndarray:
    """The points (PATH_POLYLINE_DENSITY · samples + 1, 3) [m] of the polyline through ``path.at(s)`` that
    :func:`path_distances` measures against (chord error of a circle of radius R: R Δα²/(8·64))."""
    s = np.linspace(0.0, float(path.samples), PATH_POLYLINE_DENSITY * int(path.samples) + 1)
    return np.array([path.at(v)[0] for v in s])


def path_distances(path: Any, xs: np.ndarray, polyline: np.ndarray | None = None) -> np.ndarray:
    """The distance from each of ``xs`` (n, 3) to the path [m]: to its polyline (:func:`path_polyline`, or
    ``polyline`` when the caller holds it)."""
    if not len(xs):
        return np.zeros(0)
    points = path_polyline(path) if polyline is None else polyline
    a, ab = points[:-1], np.diff(points, axis=0)
    length2 = np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-300)
    out = np.empty(len(xs))
    for start in range(0, len(xs), 32):  # 32 points × the polyline at a time
        x = xs[start : start + 32, None, :]
        t = np.clip(np.einsum("nij,ij->ni", x - a, ab) / length2, 0.0, 1.0)
        d = a + t[..., None] * ab - x
        out[start : start + 32] = np.sqrt(np.einsum("nij,nij->ni", d, d).min(axis=1))
    return out


def set_obstacles(controller: Controller, obstacles: tuple) -> None:
    """Tell the controller that obstacles moved (controllers that track obstacles define set_obstacles)."""
    setter = getattr(controller, "set_obstacles", None)
    if setter is not None:
        setter(obstacles)
