"""Run a controller over a scenario, sample by sample, and record the trajectory.

Per sample k = 1..S, from θ(k−1): the controller computes Δq for the reference of sample k, the
configuration is integrated (θ(k) = pin.integrate(θ(k−1), Δq)) and the kinematics updated. The step
time is the whole control step (controller and kinematics update). The loop records q, the status and
the controller's indicators only; the metrics' end-effector positions and clearances are computed after
it, from the recorded q (on a state of their own), so that no bookkeeping runs between two control
steps (with ``stop_on_failure`` the clearances of each sample are also measured in the loop, untimed).

A :class:`Trajectory` holds every sample's q, end-effector position, reference, clearances, status,
iterations, time and the controller's scalar indicators; it saves to ``.npz`` (arrays) with a ``.json``
beside it (scenario, controller, parameters).
"""

from __future__ import annotations

import json
import logging
import math
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin

from qpik.controllers.base import Controller, StepResult
from qpik.controllers.base import params_dict as _params_dict
from qpik.exceptions import InputError
from qpik.scenarios.base import Scenario
from qpik.state import KinematicState

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Trajectory:
    """A recorded run. Arrays are indexed by sample: k = 0 is the start, 1..completed the steps.

    Attributes:
        scenario: scenario name.
        controller: controller name.
        solver: QP backend used (None for closed-form controllers).
        params: the controller's parameters.
        steps: samples asked for.
        step_angle_deg: path angle per sample [deg] (arc per sample for other paths).
        tolerance: tracking tolerance of the scenario [m].
        q: configurations (completed + 1, nq) [rad].
        x: end-effector positions (completed + 1, 3) [m].
        x_ref: references (completed + 1, 3) [m].
        clearance_links: min link clearance per sample (completed + 1,) [m].
        clearance_control_points: min control-point clearance per sample [m] (nan without points).
        status: controller status per step (completed,).
        iterations: iterations per step (completed,).
        step_time: wall time per step (completed,) [s].
        info: the controllers' per-step scalars (name → (completed,) array).
        link_names: names of the link segments.
        clearance_per_link: clearance of each link per sample (completed + 1, links) [m].
        stop_reason: why the run ended before ``steps`` ('' when it did not).
        scenario_ref: what ``load_scenario`` needs to rebuild the scenario (built-in name or file path).
    """

    scenario: str
    controller: str
    solver: str | None
    params: Mapping[str, Any]
    steps: int
    step_angle_deg: float
    tolerance: float
    q: np.ndarray
    x: np.ndarray
    x_ref: np.ndarray
    clearance_links: np.ndarray
    clearance_control_points: np.ndarray
    status: np.ndarray
    iterations: np.ndarray
    step_time: np.ndarray
    info: Mapping[str, np.ndarray] = field(default_factory=dict)
    link_names: tuple[str, ...] = ()
    clearance_per_link: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    stop_reason: str = ""
    scenario_ref: str = ""

    @property
    def completed_steps(self) -> int:
        """Number of control steps done."""
        return len(self.status)

    @property
    def tracking_error(self) -> np.ndarray:
        """‖x_ref − x‖ per sample [m]."""
        return np.linalg.norm(self.x_ref - self.x, axis=1)

    # ----------------------------------------------------------------- save/load
    _ARRAYS = (
        "q",
        "x",
        "x_ref",
        "clearance_links",
        "clearance_control_points",
        "status",
        "iterations",
        "step_time",
        "clearance_per_link",
    )
    _META = (
        "scenario",
        "controller",
        "solver",
        "params",
        "steps",
        "step_angle_deg",
        "tolerance",
        "link_names",
        "stop_reason",
        "scenario_ref",
    )

    def save(self, path: str | Path) -> Path:
        """Write ``path`` (.npz, arrays) and the same name with .json (metadata); returns the .npz path."""
        path = Path(path)
        if path.suffix != ".npz":
            path = path.with_suffix(".npz")
        arrays = {name: getattr(self, name) for name in self._ARRAYS}
        arrays["status"] = np.asarray(self.status, dtype=str)
        arrays.update({f"info__{k}": v for k, v in self.info.items()})
        np.savez_compressed(path, **arrays)
        meta = {name: getattr(self, name) for name in self._META}
        meta["link_names"] = list(self.link_names)
        path.with_suffix(".json").write_text(json.dumps(meta, indent=2, default=_jsonable))
        return path

    @classmethod
    def load(cls, path: str | Path) -> Trajectory:
        """Read a trajectory written by ``save``.

        Raises:
            InputError: missing or unreadable files.
        """
        path = Path(path)
        meta_path = path.with_suffix(".json")
        if not path.is_file() or not meta_path.is_file():
            raise InputError(f"trajectory files not found: {path} and {meta_path} are both needed")
        try:
            meta = json.loads(meta_path.read_text())
            with np.load(path, allow_pickle=False) as data:
                arrays = {k: data[k] for k in data.files}
        except (OSError, ValueError, json.JSONDecodeError) as err:
            raise InputError(f"cannot read trajectory {path}: {err}") from None
        info = {k[len("info__") :]: v for k, v in arrays.items() if k.startswith("info__")}
        kwargs = {k: arrays[k] for k in cls._ARRAYS if k in arrays}
        meta["link_names"] = tuple(meta.get("link_names", ()))
        return cls(**meta, **kwargs, info=info)


def _jsonable(value: Any) -> Any:
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    return str(value)


class _Measurer:
    """What the trajectory records of one sample: the end-effector position, the clearance of every link
    and the smallest control-point clearance, at q with the obstacles of that sample (on a state of its
    own, so the controller's state is never touched)."""

    def __init__(self, scenario: Scenario, link_model, cp_model, frame: int):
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
        progress: log progress every 10% (INFO).
        obstacle_motion: move obstacles with their velocity (each sample, by velocity·dt).
        callback: called after each step (untimed) with (state, k, obstacles), e.g. a live viewer.

    Returns:
        The recorded trajectory. A step whose Δq is not finite ends the run with ``stop_reason``.
    """
    scenario = scenario or controller.scenario
    if steps is not None and (isinstance(steps, (bool, np.bool_)) or not isinstance(steps, (int, np.integer))):
        raise InputError(f"steps must be a whole number of samples, got {steps!r}")
    total = scenario.samples if steps is None else int(steps)
    if total < 1:
        raise InputError(f"steps must be at least 1, got {steps}")
    total = min(total, scenario.samples)
    model = scenario.robot.model
    state = KinematicState(scenario.robot, scenario.q0)
    link_model = scenario.link_distances()
    cp_model = scenario.control_point_distances()
    frame = scenario.robot.frame_id(scenario.end_effector)
    path = scenario.path

    qs = [np.array(scenario.q0)]
    refs = [path.reference(0).position]
    obstacles = tuple(scenario.obstacles)
    scene_log = [obstacles]  # the obstacles of each sample (the same tuple while they rest)
    statuses: list[str] = []
    iterations: list[int] = []
    times: list[float] = []
    info: dict[str, list[float]] = {}
    stop_reason = ""
    moving = obstacle_motion and any(np.any(getattr(o, "velocity", 0)) for o in obstacles)
    measure = _Measurer(scenario, link_model, cp_model, frame)
    controller.reset(state)
    for k in range(1, total + 1):
        reference = path.reference(k)
        if moving:
            obstacles = tuple(o.moved(np.asarray(o.velocity) * scenario.dt) for o in obstacles)
            set_obstacles(controller, obstacles)
        t0 = time.perf_counter()
        result: StepResult = controller.step(state, reference)
        dq = result.dq
        finite = math.isfinite(dq.sum()) or bool(np.all(np.isfinite(dq)))
        if finite:
            q = pin.integrate(model, state.q, dq)
            state.update(q)
        t1 = time.perf_counter()
        if not finite:
            stop_reason = f"step {k}: controller returned a non-finite Δq ({result.status}: {result.message})"
            log.error(stop_reason)
            break
        qs.append(state.q)  # a new read-only array per update
        refs.append(reference.position)
        scene_log.append(obstacles)
        statuses.append(result.status)
        iterations.append(result.iterations)
        times.append(t1 - t0)
        for name, value in result.info.items():
            info.setdefault(name, [np.nan] * (k - 1)).append(float(value))
        for name in info:
            if len(info[name]) < k:
                info[name].append(np.nan)
        if callback is not None:
            callback(state, k, obstacles)
        if progress and k % max(1, total // 10) == 0:
            log.info("%s/%s: sample %d of %d", scenario.name, controller.name, k, total)
        if stop_on_failure:
            x, per_link, _ = measure(state.q, obstacles)
            error = float(np.linalg.norm(reference.position - x))
            if per_link.min() < 0 or error > scenario.tolerance or result.status == "failed":
                stop_reason = f"step {k}: failure (stop_on_failure)"
                break

    # the metrics' kinematics and clearances, after the loop (bookkeeping, not part of any step)
    xs, links, cps = [], [], []
    for q, scene in zip(qs, scene_log, strict=True):
        x, per_link, cp = measure(q, scene)
        xs.append(x)
        links.append(per_link)
        cps.append(cp)
    per_link_arr = np.array(links)
    return Trajectory(
        scenario=scenario.name,
        controller=controller.name,
        solver=controller.solver_name,
        params=_params_dict(controller.params),
        steps=total,
        step_angle_deg=path.arc_deg(1),
        tolerance=scenario.tolerance,
        q=np.array(qs),
        x=np.array(xs),
        x_ref=np.array(refs),
        clearance_links=per_link_arr.min(axis=1) if per_link_arr.size else np.full(len(qs), np.inf),
        clearance_control_points=np.array(cps, dtype=float),
        status=np.array(statuses, dtype=str),
        iterations=np.array(iterations, dtype=int),
        step_time=np.array(times),
        info={k: np.array(v) for k, v in info.items()},
        link_names=tuple(link_model.body_names),
        scenario_ref=scenario.source or scenario.name,
        clearance_per_link=per_link_arr,
        stop_reason=stop_reason,
    )


def set_obstacles(controller: Controller, obstacles) -> None:
    """Tell the controller that obstacles moved (controllers that track obstacles define set_obstacles)."""
    setter = getattr(controller, "set_obstacles", None)
    if setter is not None:
        setter(obstacles)
