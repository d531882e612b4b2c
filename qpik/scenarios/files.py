"""Scenario files (TOML). Paths inside a file are relative to the file.

    name = "..."                       description, tolerance [m] (optional)
    [robot]   urdf, package_dirs (optional), end_effector (frame), q0 (rad),
              control_points (frames, optional), links (pairs of frames, optional), locked_joints,
              collision (true: distances by coal on the URDF's collision geometry, as convex hulls),
              collision_bodies (links paired with obstacles; default all moving ones),
              activation_distance (broadphase threshold [m], default 0.3)
              (urdf and srdf may be "package://example-robot-data/robots/..." for the installed
              example-robot-data, whose package folders are then added)
    [self_collision]  srdf (its disable_collisions are left out), enabled (default true),
              exclude (bodies or [body_a, body_b] pairs left out), include (bodies or pairs checked even
              where the adjacency or the SRDF would leave them out); turns collision on
    [task]    type = "position2d" | "position" | "pose" | "pose2d"     (default "position")
    [[obstacles]]  type = "circle": center [x, y], radius | "sphere": center [x, y, z], radius |
                   "box": center, size (full side lengths), rpy | "capsule"/"cylinder": center, axis,
                   length, radius | "halfspace": normal, offset (solid where nᵀx ≤ offset);
                   optional name, velocity [m/s]
    [path]    type = "circle": center [x, y, z], radius, normal [x, y, z], start_angle (rad),
              arc (rad, signed), samples, dt (s), rotates;  type = "waypoints": points, samples, dt
    [controller]  type, solver, and the method's parameters by name

Every unknown key is an error that names the key and suggests the closest valid one.
"""

from __future__ import annotations

import dataclasses
import sys
from collections.abc import Mapping
from pathlib import Path as FilePath
from typing import Any

from qpik.exceptions import ScenarioError, UnknownNameError, suggestion
from qpik.geometry import Box, Capsule, Circle, Cylinder, HalfSpace, Obstacle, Sphere
from qpik.paths import CirclePath, WaypointsPath
from qpik.robot import Robot, Segment
from qpik.scenarios.base import Scenario

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

#: obstacle type name → class; the keys of a table are the class's fields (except ``name``: optional)
OBSTACLE_TYPES: dict[str, type[Obstacle]] = {
    "circle": Circle,
    "sphere": Sphere,
    "box": Box,
    "capsule": Capsule,
    "cylinder": Cylinder,
    "halfspace": HalfSpace,
}
PATH_TYPES = {"circle": CirclePath, "waypoints": WaypointsPath}
TOP_KEYS = {"name", "description", "tolerance", "robot", "task", "obstacles", "path", "controller", "self_collision"}
ROBOT_KEYS = {
    "urdf",
    "package_dirs",
    "end_effector",
    "q0",
    "control_points",
    "links",
    "locked_joints",
    "collision",
    "collision_bodies",
    "activation_distance",
}
SELF_COLLISION_KEYS = {"srdf", "enabled", "exclude", "include"}
_ERD = "package://example-robot-data/"


def _file(base: FilePath, value: Any, what: str) -> FilePath:
    """A file named in a scenario: relative to the scenario file, or in the installed example-robot-data."""
    if not isinstance(value, str):
        raise ScenarioError(f"{what} must be a path string, got {value!r}")
    if value.startswith(_ERD):
        from qpik.scenarios.arms import resolve_example_robot

        return resolve_example_robot(value)
    return base / value


TASK_KEYS = {"type"}


def _check_keys(table: Mapping[str, Any], allowed: set[str], where: str) -> None:
    for key in table:
        if key not in allowed:
            raise ScenarioError(
                f"unknown key {key!r} in {where}{suggestion(key, allowed)}; valid keys: {', '.join(sorted(allowed))}"
            )


def _table(data: Mapping[str, Any], key: str, required: bool = True) -> dict[str, Any]:
    value = data.get(key)
    if value is None:
        if required:
            raise ScenarioError(f"scenario file has no [{key}] table")
        return {}
    if not isinstance(value, dict):
        raise ScenarioError(f"[{key}] must be a table, got {type(value).__name__}")
    return value


def _obstacle(spec: Mapping[str, Any], index: int) -> Obstacle:
    if not isinstance(spec, dict):
        raise ScenarioError(f"obstacle {index} must be a table, got {spec!r}")
    kind = spec.get("type")
    if not isinstance(kind, str) or kind not in OBSTACLE_TYPES:
        raise UnknownNameError("obstacle type", str(kind), OBSTACLE_TYPES)
    cls = OBSTACLE_TYPES[kind]
    fields = {f.name for f in dataclasses.fields(cls)}
    _check_keys(spec, fields | {"type"}, f"obstacle {index} ({kind})")
    kwargs = {k: v for k, v in spec.items() if k != "type"}
    kwargs.setdefault("name", f"{kind}{index}")
    _string(kwargs["name"], f"obstacle {index} name")
    return cls(**kwargs)


def _robot_and_distances(
    data: Mapping[str, Any],
    robot_spec: Mapping[str, Any],
    base: FilePath,
    urdf: FilePath,
    package_dirs: list[str],
    locked: list[str],
) -> tuple[Robot, Any]:
    """The robot, and the coal distance factory when ``collision`` (or a [self_collision] table) asks for it."""
    self_spec = _table(data, "self_collision", required=False)
    _check_keys(self_spec, SELF_COLLISION_KEYS, "[self_collision]")
    collision = robot_spec.get("collision", bool(self_spec))
    if not isinstance(collision, bool):
        raise ScenarioError(f"[robot] collision must be true or false, got {collision!r}")
    if not collision:
        for key in ("collision_bodies", "activation_distance"):
            if key in robot_spec:
                raise ScenarioError(f"[robot] {key} needs collision = true")
        return Robot.from_urdf(urdf, package_dirs, locked_joints=locked), None
    from qpik.collision import ACTIVATION_DISTANCE, coal_distance_factory, load_arm

    robot = load_arm(urdf, package_dirs, locked_joints=locked)
    enabled = self_spec.get("enabled", bool(self_spec))
    if not isinstance(enabled, bool):
        raise ScenarioError(f"[self_collision] enabled must be true or false, got {enabled!r}")
    srdf = _file(base, self_spec["srdf"], "[self_collision] srdf") if "srdf" in self_spec else None
    exclude, include = (_pair_specs(self_spec.get(key, []), key) for key in ("exclude", "include"))
    bodies = robot_spec.get("collision_bodies")
    if bodies is not None:
        bodies = _strings(bodies, "[robot] collision_bodies")
    activation = _number(robot_spec.get("activation_distance", ACTIVATION_DISTANCE), "activation_distance")
    factory = coal_distance_factory(bodies, activation, enabled, srdf, exclude, self_include=include)
    return robot, factory


def _pair_specs(value: Any, key: str) -> list[Any]:
    """[self_collision] exclude or include: body names and [body_a, body_b] pairs.

    Raises:
        ScenarioError: anything else.
    """
    if not isinstance(value, list) or not all(
        isinstance(p, str) or (isinstance(p, list) and len(p) == 2 and all(isinstance(x, str) for x in p))
        for p in value
    ):
        raise ScenarioError(
            f"[self_collision] {key} must be a list of body names and [body_a, body_b] pairs, got {value!r}"
        )
    return [p if isinstance(p, str) else tuple(p) for p in value]


def _path(spec: Mapping[str, Any]) -> CirclePath | WaypointsPath:
    kind = spec.get("type", "circle")
    if not isinstance(kind, str) or kind not in PATH_TYPES:
        raise UnknownNameError("path type", str(kind), PATH_TYPES)
    cls = PATH_TYPES[kind]
    fields = {f.name for f in dataclasses.fields(cls)}
    _check_keys(spec, fields | {"type"}, f"[path] ({kind})")
    missing = [
        f.name
        for f in dataclasses.fields(cls)
        if f.name not in spec and f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING
    ]
    if missing:
        raise ScenarioError(f"[path] ({kind}) lacks {', '.join(missing)}")
    return cls(**{k: v for k, v in spec.items() if k != "type"})


def load_scenario_file(path: str | FilePath) -> Scenario:
    """Read a scenario from a TOML file.

    Raises:
        ScenarioError: missing file, TOML syntax error (with its line), unknown or missing keys.
        QpikError: any invalid value (robot, frame, obstacle, path) found while building it.
    """
    file = FilePath(path)
    data = _read_toml(file)
    robot_spec = _table(data, "robot")
    robot, distance_model, end_effector = _robot_section(data, robot_spec, file.resolve().parent)
    task_spec = _table(data, "task", required=False)
    _check_keys(task_spec, TASK_KEYS, "[task]")
    obstacles = data.get("obstacles", [])
    if not isinstance(obstacles, list):
        raise ScenarioError("obstacles must be an array of tables ([[obstacles]])")
    links = _links(robot, robot_spec, end_effector, bool(obstacles))
    controller = dict(_table(data, "controller", required=False))
    return Scenario(
        name=_string(data.get("name", file.stem), "name"),
        description=_string(data.get("description", f"scenario file {file.name}"), "description"),
        robot=robot,
        q0=robot_spec["q0"],
        end_effector=end_effector,
        task_type=_string(task_spec.get("type", "position"), "[task] type"),
        path=_path(_table(data, "path")),
        obstacles=tuple(_obstacle(o, i) for i, o in enumerate(obstacles)),
        links=tuple(links),
        control_points=tuple(
            robot.body_point(f) for f in _strings(robot_spec.get("control_points", []), "[robot] control_points")
        ),
        tolerance=_number(data.get("tolerance", 5e-3), "tolerance"),
        controller=controller,
        source=str(file),
        distance_model=distance_model,
    )


def _read_toml(file: FilePath) -> dict[str, Any]:
    """The file's TOML table, its top-level keys checked."""
    if not file.is_file():
        raise ScenarioError(f"scenario file not found: {file}")
    try:
        data = tomllib.loads(file.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as err:
        raise ScenarioError(f"TOML syntax error in {file}: {err}") from None
    except UnicodeDecodeError:
        raise ScenarioError(f"scenario file {file} is not UTF-8 text") from None
    except RecursionError:
        raise ScenarioError(f"scenario file {file} nests its arrays or tables too deeply to be read") from None
    _check_keys(data, TOP_KEYS, "the scenario file")
    return data


def _robot_section(data: Mapping[str, Any], robot_spec: Mapping[str, Any], base: FilePath) -> tuple[Robot, Any, str]:
    """The [robot] table: the robot, its distance model factory (or None) and the end-effector frame."""
    _check_keys(robot_spec, ROBOT_KEYS, "[robot]")
    for key in ("urdf", "end_effector", "q0"):
        if key not in robot_spec:
            raise ScenarioError(f"[robot] lacks {key!r}")
    package_dirs = [str(base / d) for d in _strings(robot_spec.get("package_dirs", []), "[robot] package_dirs")]
    urdf_name = _string(robot_spec["urdf"], "[robot] urdf")
    urdf = _file(base, urdf_name, "[robot] urdf")
    if urdf_name.startswith(_ERD):
        from qpik.scenarios.arms import example_robot_package_dirs

        package_dirs += example_robot_package_dirs()
    locked = _strings(robot_spec.get("locked_joints", []), "[robot] locked_joints")
    robot, distance_model = _robot_and_distances(data, robot_spec, base, urdf, package_dirs, locked)
    end_effector = _string(robot_spec["end_effector"], "[robot] end_effector")
    robot.frame_id(end_effector)
    return robot, distance_model, end_effector


def _links(robot: Robot, robot_spec: Mapping[str, Any], end_effector: str, obstacles: bool) -> list[Segment]:
    """The link segments: [robot] links as [frame, frame] pairs, or the chain to the end-effector.

    The links are what the controllers keep from the obstacles and what the metrics measure: with obstacles,
    every link of the chain to the end-effector must carry one (a body left out could cross an obstacle
    unseen, and the run still be called a success).
    """
    links_spec = robot_spec.get("links")
    chain = list(robot.chain_segments(end_effector))
    if links_spec is None:
        return chain
    if not isinstance(links_spec, list) or not all(
        isinstance(p, list) and len(p) == 2 and all(isinstance(f, str) for f in p) for p in links_spec
    ):
        raise ScenarioError(f"[robot] links must be a list of [frame, frame] pairs, got {links_spec!r}")
    links = [robot.segment(a, b) for a, b in links_spec]
    covered = {s.joint for s in links}
    missing = [s.name for s in chain if s.joint not in covered]
    if obstacles and missing:
        raise ScenarioError(
            f"[robot] links leave out the chain's link(s) {', '.join(missing)}: the controllers would not keep "
            "them from the obstacles and the metrics would not measure them; list a segment on each (or leave "
            "links out for the whole chain)"
        )
    return links


def _string(value: Any, what: str) -> str:
    if not isinstance(value, str):
        raise ScenarioError(f"{what} must be a string, got {value!r}")
    return value


def _strings(value: Any, what: str) -> list[str]:
    if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
        raise ScenarioError(f"{what} must be a list of strings, got {value!r}")
    return value


def _number(value: Any, what: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ScenarioError(f"{what} must be a number, got {value!r}")
    return float(value)
