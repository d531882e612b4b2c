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

import logging
import math
import time
from collections.abc import Callable
from pathlib import Path as PathLib
from typing import Any

import numpy as np
import pinocchio as pin

from qpik.controllers.base import Controller, StepResult
from qpik.controllers.base import params_dict as _params_dict
from qpik.exceptions import InputError
from qpik.paths import Reference
from qpik.progress import RUN_DELAY, progress_bar
from qpik.scenarios.base import Scenario
from qpik.state import KinematicState
from qpik.trajectory import Trajectory

log = logging.getLogger(__name__)


class _Measurer:
    """What the trajectory records of one sample: the end-effector position, the clearance of every link
    and the smallest control-point clearance, at q with the obstacles of that sample (on a state of its
    own, so the controller's state is never touched)."""

    def __init__(self, scenario: Scenario, link_model: Any, cp_model: Any, frame: int):
        self.scenario, self.link_model, self.cp_model, self.frame = scenario, link_model, cp_model, frame
        self.state = KinematicState(scenario.robot, scenario.q0)
        self.obstacles = tuple(scenario.obstacles)
        self.with_points = bool(scenario.control_points and scenario.obstacles)

    def __call__(self, q: np.ndarray, obstacles: tuple) -> tuple[np.ndarray, np.ndarray, float]:
        """(x [m], per-link clearance [m], control-point clearance [m] or nan)."""
        if obstacles is not self.obstacles:
            self.link_model.set_obstacles(obstacles)
            self.cp_model.set_obstacles(obstacles)
            self.obstacles = obstacles
        state = self.state
        state.update(q)
        per_link = self.link_model.evaluate(state, with_rows=False).per_body_min(len(self.link_model.body_names))
        cp = self.cp_model.evaluate(state, with_rows=False).min() if self.with_points else np.nan
        return state.frame_position(self.frame), per_link, cp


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

    def record(
        self, k: int, q: np.ndarray, reference: Reference, obstacles: tuple, result: StepResult, t: float
    ) -> None:
        """Sample ``k`` done: its configuration, reference, obstacles, the step's result and time [s]."""
        self.qs.append(q)  # a new read-only array per update
        self.refs.append(reference.position)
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
        source = scenario.source
        return Trajectory(
            scenario=scenario.name,
            controller=controller.name,
            solver=controller.solver_name,
            params=_params_dict(controller.params),
            steps=total,
            step_angle_deg=scenario.path.arc_deg(1),
            tolerance=scenario.tolerance,
            q=np.array(self.qs),
            x=np.array(xs),
            x_ref=np.array(self.refs),
            clearance_links=per_link_arr.min(axis=1) if per_link_arr.size else np.full(len(self.qs), np.inf),
            clearance_control_points=np.array(cps, dtype=float),
            status=np.array(self.statuses, dtype=str),
            iterations=np.array(self.iterations, dtype=int),
            step_time=np.array(self.times),
            info={k: np.array(v) for k, v in self.info.items()},
            link_names=tuple(measure.link_model.body_names),
            scenario_ref=str(PathLib(source).resolve()) if source else scenario.name,
            settings=dict(scenario.settings),
            clearance_per_link=per_link_arr,
            stop_reason=stop_reason,
        )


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
        obstacle_motion: move obstacles with their velocity (each sample, by velocity·dt).
        callback: called after each step (untimed) with (state, k, obstacles), e.g. a live viewer.

    Returns:
        The recorded trajectory. A step whose Δq is not finite ends the run with ``stop_reason``.
    """
    scenario = scenario or controller.scenario
    total = _sample_count(scenario, steps)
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
            if moving:
                obstacles = tuple(o.moved(np.asarray(o.velocity) * scenario.dt) for o in obstacles)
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
            record.record(k, state.q, reference, obstacles, result, t1 - t0)
            bar.update(1)
            if callback is not None:
                callback(state, k, obstacles)
            if progress and k % max(1, total // 10) == 0:
                log.info("%s/%s: sample %d of %d", scenario.name, controller.name, k, total)
            if stop_on_failure and _failing(scenario, measure, state, reference, obstacles, result):
                stop_reason = f"step {k}: failure (stop_on_failure)"
                break
    finally:
        bar.close()
    return record.trajectory(controller, scenario, total, measure, stop_reason)


def _sample_count(scenario: Scenario, steps: int | None) -> int:
    """The samples to run: ``steps`` (at least 1) capped by the path's, or all of them."""
    total = scenario.samples if steps is None else int(steps)
    if total < 1:
        raise InputError(f"steps must be at least 1, got {steps}")
    return min(total, scenario.samples)


def _failing(
    scenario: Scenario,
    measure: _Measurer,
    state: KinematicState,
    reference: Reference,
    obstacles: tuple,
    result: StepResult,
) -> bool:
    """True when the sample just done fails: a link penetrates, tracking beyond tolerance, or a failed step."""
    x, per_link, _ = measure(state.q, obstacles)
    error = float(np.linalg.norm(reference.position - x))
    return bool(per_link.min() < 0 or error > scenario.tolerance or result.status == "failed")


def set_obstacles(controller: Controller, obstacles: tuple) -> None:
    """Tell the controller that obstacles moved (controllers that track obstacles define set_obstacles)."""
    setter = getattr(controller, "set_obstacles", None)
    if setter is not None:
        setter(obstacles)
