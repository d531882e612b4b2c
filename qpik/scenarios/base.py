"""Scenario: robot + start configuration + obstacles + reference path + sample time.

A scenario is everything a controller needs besides its own parameters; every controller runs on
the same scenario and is judged by the same metrics (:mod:`qpik.metrics`).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from qpik.distances import DistanceModel
from qpik.exceptions import InputError, UnknownNameError
from qpik.geometry import MAX_COORDINATE, Obstacle
from qpik.paths import MAX_SAMPLES, MIN_SAMPLES, CirclePath, Path, WaypointsPath
from qpik.robot import BodyPoint, Robot, Segment
from qpik.state import KinematicState
from qpik.tasks import FrameTask
from qpik.validation import has_boolean

#: the end-effector task types a scenario may name (rows of a FrameTask, qpik.tasks.ROWS)
TASK_TYPES = ("position", "position2d", "pose", "pose2d")

#: scenario settings that ``--set`` may change, with their meaning
SCENARIO_PARAMS = {
    "samples": "number of control steps of the path",
    "dt": "sample time [s]",
    "tolerance": "tracking error allowed for success [m]",
    "arc": "signed arc of a circle path [rad]",
}


@dataclass(frozen=True)
class Scenario:
    """A robot, its start, the obstacles and the end-effector's reference path.

    Attributes:
        name: the scenario's name.
        description: one paragraph on what it is (and what is reconstructed).
        robot: the arm.
        q0: start configuration (nq,) [rad].
        end_effector: name of the tracked frame.
        task_type: one of TASK_TYPES.
        path: the reference path (sampled at k = 0..samples).
        obstacles: the obstacles.
        links: the robot's link segments: distances and clearance metrics use them.
        control_points: the points GPM and EJM act on (the paper's J3 and J4).
        tolerance: largest tracking error [m] that still counts as success.
        controller: default controller settings (``type``, ``solver``, parameters).
        source: the file it came from, if any.
        distance_model: optional factory scenario → distance model (the interface of
            :class:`qpik.distances.DistanceModel`) used by ``link_distances``, e.g. the coal model of
            :func:`qpik.collision.coal_distance_factory` for a URDF arm's collision geometry; ``None``
            keeps the analytic link segments.
        settings: the SCENARIO_PARAMS applied by :meth:`with_settings` (a replay applies them again).
    """

    name: str
    description: str
    robot: Robot
    q0: np.ndarray
    end_effector: str
    task_type: str
    path: Path
    obstacles: tuple[Obstacle, ...]
    links: tuple[Segment, ...]
    control_points: tuple[BodyPoint, ...]
    tolerance: float = 5e-3
    controller: Mapping[str, Any] = field(default_factory=dict)
    source: str | None = None
    distance_model: Callable[[Scenario], Any] | None = None
    settings: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        object.__setattr__(self, "q0", self.robot.check_configuration(self.q0, f"scenario {self.name!r} q0"))
        self.robot.frame_id(self.end_effector)
        if self.task_type not in TASK_TYPES:
            raise UnknownNameError("task type", self.task_type, TASK_TYPES)
        if has_boolean(self.tolerance) or not (np.isfinite(self.tolerance) and self.tolerance > 0):
            raise InputError(f"scenario tolerance must be a positive number of metres, got {self.tolerance}")
        self._check_reach()
        self._check_obstacle_travel()

    def _check_obstacle_travel(self) -> None:
        """Refuse a moving obstacle that would leave the coordinate bound of :mod:`qpik.geometry` during the
        path (its position plus its speed times the path's duration beyond MAX_COORDINATE)."""
        duration = self.samples * self.dt
        for o in self.obstacles:
            velocity = np.asarray(getattr(o, "velocity", np.zeros(1)), dtype=float)
            if not np.any(velocity):
                continue
            where = np.asarray(getattr(o, "center", getattr(o, "offset", 0.0)), dtype=float)
            reach = float(np.abs(where).max() + np.abs(velocity).max() * duration)
            if reach > MAX_COORDINATE:
                raise InputError(
                    f"scenario {self.name!r}: obstacle {o.name!r} moving at {velocity.tolist()} m/s would reach "
                    f"{reach:.4g} m within the path's {duration:g} s, beyond the bound of {MAX_COORDINATE:g} m"
                )

    def __repr__(self) -> str:
        """A one-line summary (the robot's model is not printed)."""
        return (
            f"Scenario({self.name!r}: robot {self.robot.name!r} nq={self.robot.nq}, {self.task_type} task on "
            f"{self.end_effector!r}, {len(self.obstacles)} obstacle(s), {self.samples} samples of {self.dt:g} s)"
        )

    def _check_reach(self) -> None:
        """Refuse a path that leaves the arm's reach: a sphere about the first joint of the chain whose
        radius is the sum of the joint-to-joint distances to the end-effector (an upper bound)."""
        chain = self.robot.chain_segments(self.end_effector)
        if not chain:
            return
        state = KinematicState(self.robot, self.q0)
        base = state.joint_placement(chain[0].joint).act(chain[0].a)
        reach = sum(float(np.linalg.norm(s.b - s.a)) for s in chain)
        with np.errstate(over="ignore", invalid="ignore"):
            positions = np.array([self.path.reference(k).position for k in range(self.path.samples + 1)])
            dist = np.linalg.norm(positions - base, axis=1)
        worst = int(np.argmax(dist))
        if not dist[worst] <= reach * (1 + 1e-9):
            raise InputError(
                f"scenario {self.name!r}: the path leaves the arm's reach: sample {worst} at "
                f"({', '.join(f'{v:.4g}' for v in positions[worst])}) is {dist[worst]:.4g} m from the first joint, "
                f"the arm reaches at most {reach:.4f} m"
            )

    @property
    def samples(self) -> int:
        """Number of control steps."""
        return self.path.samples

    @property
    def dt(self) -> float:
        """Sample time [s]."""
        return self.path.dt

    @property
    def planar(self) -> bool:
        """True when the task lives in the xy-plane."""
        return self.task_type in ("position2d", "pose2d")

    def task(self) -> FrameTask:
        """A fresh end-effector task for this scenario, its target the end-effector's pose at q0."""
        task = FrameTask(
            self.robot, self.end_effector, rows=self.task_type, name=f"{self.task_type}:{self.end_effector}"
        )
        task.set_target_from_state(KinematicState(self.robot, self.q0))
        return task

    def link_distances(self) -> DistanceModel:
        """Distances of every link (segment, or collision body with ``distance_model``) to every obstacle."""
        if self.distance_model is not None:
            return self.distance_model(self)
        return DistanceModel(self.links, self.obstacles)

    def control_point_distances(self) -> DistanceModel:
        """Distances of the control points to every obstacle."""
        return DistanceModel(self.control_points, self.obstacles)

    def with_settings(self, settings: Mapping[str, Any]) -> Scenario:
        """A copy with SCENARIO_PARAMS changed (values may be strings from the command line)."""
        path_changes: dict[str, Any] = {}
        changes: dict[str, Any] = {}
        for key, value in settings.items():
            if key not in SCENARIO_PARAMS:
                raise UnknownNameError("scenario setting", key, SCENARIO_PARAMS)
            if has_boolean(value):
                raise InputError(f"scenario setting {key!r} expects a number, got the boolean {value!r}")
            try:
                number = float(value)
            except (TypeError, ValueError, OverflowError):
                raise InputError(f"scenario setting {key!r} expects a number, got {value!r}") from None
            if not math.isfinite(number):
                raise InputError(f"scenario setting {key!r} must be a finite number, got {value!r}")
            if key == "samples":
                if not number.is_integer():
                    raise InputError(f"samples must be a whole number, got {value!r}")
                if not MIN_SAMPLES <= number <= MAX_SAMPLES:
                    raise InputError(f"samples must be a whole number in {MIN_SAMPLES}..{MAX_SAMPLES:,}, got {value!r}")
                path_changes["samples"] = int(number)
            elif key == "arc":
                if not isinstance(self.path, CirclePath):
                    raise InputError("arc applies to circle paths only")
                path_changes["arc"] = number
            elif key == "dt":
                path_changes["dt"] = number
            else:
                changes["tolerance"] = number
        if path_changes and isinstance(self.path, (CirclePath, WaypointsPath)):
            changes["path"] = dataclasses.replace(self.path, **path_changes)
        changes["settings"] = {**self.settings, **{k: str(v) for k, v in settings.items()}}
        return dataclasses.replace(self, **changes)
