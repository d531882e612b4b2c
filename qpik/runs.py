"""A run as library code: a scene by name or file, ``--set`` style settings, a controller.

Everything above this module (the command line, compare, sweep, campaign, the benchmarks and the
experiments) builds its runs here, so that a sweep row, a campaign row and a single ``qpik run`` with
the same settings compute the same thing:

- :func:`split_settings` reads ``key=value`` texts;
- :func:`prepare_run` loads the scene, applies the scenario settings (SCENARIO_PARAMS) and builds the
  controller with the rest (its parameters, by the names of the run JSON's ``params``);
- :func:`controller_settings` gives each of several controllers the settings it has;
- :func:`controller_names` reads a comma-separated list of controllers;
- :func:`execute` runs a prepared run to its trajectory and the DESIGN §2 run object;
- :func:`failed_row` is the run object of a run that raised (every key present, metrics None).

The controller registry (the presets of :mod:`qpik.presets`) is read here and in the studies only.
"""

from __future__ import annotations

import dataclasses
import importlib.util
import logging
from collections.abc import Iterable, Mapping, Sequence
from typing import Any, NamedTuple

from qpik.exceptions import InputError, UnknownNameError
from qpik.metrics import compute_metrics
from qpik.presets import CONTROLLERS, controller_class
from qpik.presets.base import Controller
from qpik.presets.follow import FOLLOW_NAMES, clock_only
from qpik.scenarios import SCENARIO_PARAMS, load_scenario
from qpik.scenarios.base import Scenario
from qpik.simulation import Trajectory, simulate

log = logging.getLogger(__name__)

#: keys of a run object that depend on the machine's speed and load, not on the computation
TIMING_KEYS = ("step_time_median_us", "step_time_p95_us")

#: the DESIGN §2 keys every run object carries (a run that raised has them too, as None)
RUN_KEYS = (
    "scenario",
    "controller",
    "solver",
    "params",
    "steps",
    "completed_steps",
    "success",
    "first_failure_step",
    "failure_reason",
    "arc_deg",
    "tracking_error_max",
    "tracking_error_rms",
    "min_clearance_links",
    "min_clearance_control_points",
    "penetration_steps",
    "joint_path_length",
    "max_joint_step",
    "step_time_median_us",
    "step_time_p95_us",
    "iterations_mean",
    "iterations_max",
)


#: the controllers' names, in the registry's order
CONTROLLER_NAMES = tuple(CONTROLLERS)


def controller_available(name: str) -> bool:
    """True when controller ``name`` is known and its module can be imported here."""
    module = CONTROLLERS.get(name, ":").split(":")[0]
    return bool(module) and importlib.util.find_spec(module) is not None


class PreparedRun(NamedTuple):
    """A scene with its settings applied and the controller built for it.

    Attributes:
        scenario: the scene (``--set`` scenario settings applied).
        controller: the controller, built for ``scenario``.
    """

    scenario: Scenario
    controller: Controller


class RunResult(NamedTuple):
    """A finished run.

    Attributes:
        trajectory: what the simulation recorded.
        metrics: the DESIGN §2 run object of ``trajectory``.
    """

    trajectory: Trajectory
    metrics: dict[str, Any]


def split_settings(pairs: Iterable[str]) -> dict[str, str]:
    """``["key=value", ...]`` as a dictionary of texts.

    Raises:
        InputError: a pair without ``=`` or with an empty key.
    """
    settings: dict[str, str] = {}
    for pair in pairs:
        key, sep, value = pair.partition("=")
        if not sep or not key.strip():
            raise InputError(f"--set expects key=value, got {pair!r}")
        settings[key.strip()] = value.strip()
    return settings


def parameter_names(controller: str) -> set[str]:
    """The parameter names of controller ``controller`` (its Params fields, and FollowParams' for the
    controllers that can follow a path: qp, hqp).

    Raises:
        UnknownNameError: not a controller name.
    """
    cls = controller_class(controller)
    own = {f.name for f in dataclasses.fields(cls.Params)}
    return own | FOLLOW_NAMES if cls.follows_paths else own


def uses_solver(controller: str) -> bool:
    """True when controller ``controller`` solves QPs (takes ``--solver``)."""
    return bool(controller_class(controller).uses_solver)


def controller_names(text: str, what: str = "--controllers") -> tuple[str, ...]:
    """A comma-separated list of controller names, each known and given once.

    Raises:
        InputError: an empty list, an unknown name, or a name given twice.
    """
    names = [c.strip() for c in text.split(",")]
    if not any(names):
        raise InputError(f"{what} expects a comma-separated list of controllers, got {text!r}")
    if "" in names:
        raise InputError(f"{what}: empty name in the list {text!r}")
    for name in names:
        controller_class(name)
        if names.count(name) > 1:
            raise InputError(f"{what}: controller {name!r} is given twice in {text!r}")
    return tuple(names)


def controller_settings(controllers: Sequence[str], settings: Mapping[str, str]) -> dict[str, dict[str, str]]:
    """Split ``--set`` values: each controller gets the parameters it has.

    Raises:
        UnknownNameError: a controller name, or a key no listed controller has.
    """
    fields = {name: parameter_names(name) for name in controllers}
    known: set[str] = set().union(*fields.values()) if fields else set()
    for key in settings:
        if key not in known:
            raise UnknownNameError("parameter of the campaign's controllers", key, known)
    return {name: {k: v for k, v in settings.items() if k in fields[name]} for name in controllers}


def prepare_run(
    scenario_name: str, controller: str | None, solver: str | None, settings: Mapping[str, Any]
) -> PreparedRun:
    """Load the scenario, apply ``--set`` settings and build the controller.

    The scene's own controller settings (e.g. its safety distance ``d_s``) apply to every controller
    that has them; the scene's solver applies to its own controller type only.

    Args:
        scenario_name: a built-in scene or a scenario file.
        controller: controller name (None: the scene's default, else ``pinv``).
        solver: QP backend (None: the scene's or the controller's default).
        settings: scenario settings (SCENARIO_PARAMS) and controller parameters, values as text or typed.

    Raises:
        InputError: (or a subclass) an unknown scene, controller or setting, or a value refused.
    """
    scenario = load_scenario(scenario_name)
    name = controller or scenario.controller.get("type") or "pinv"
    cls = controller_class(name)
    fields = parameter_names(name)
    defaults, solver = scene_controller_settings(scenario, name, solver)
    scenario_settings = {k: v for k, v in settings.items() if k in SCENARIO_PARAMS and k not in fields}
    own = {k: v for k, v in settings.items() if k not in scenario_settings}
    for key in own:
        if key in FOLLOW_NAMES and not cls.follows_paths:
            if key == "follow" and own[key] == "trajectory":
                continue
            raise clock_only(name, key)
        if key not in fields:
            raise UnknownNameError(
                f"parameter of controller {name!r} or scenario setting", key, sorted(fields | set(SCENARIO_PARAMS))
            )
    if scenario_settings:
        scenario = scenario.with_settings(scenario_settings)
    own = {k: v for k, v in own.items() if k in fields}
    return PreparedRun(scenario, cls(scenario, {**defaults, **own}, solver))


def scene_controller_settings(
    scenario: Scenario, name: str, solver: str | None = None
) -> tuple[dict[str, Any], str | None]:
    """The scene's own controller settings that apply to controller ``name``, and its solver.

    Settings the controller has (e.g. the safety distance ``d_s``, ``limit_step``) apply to every
    controller; the scene's solver and any other setting only to the scene's own controller type, except
    the parameters of other controllers (e.g. GPM's ``eta`` in a scene whose own type is qp), which only
    those get. ``solver`` given wins over the scene's.
    """
    defaults = dict(scenario.controller)
    default_type = defaults.pop("type", None)
    default_solver = defaults.pop("solver", None)
    fields = parameter_names(name)
    if name != default_type:
        defaults = {k: v for k, v in defaults.items() if k in fields}
    else:
        others = set().union(*(parameter_names(c) for c in CONTROLLER_NAMES if c != name))
        defaults = {k: v for k, v in defaults.items() if k in fields or k not in others}
    if solver is None and uses_solver(name) and name == default_type:
        solver = default_solver
    return defaults, solver


def build_controller(
    scenario: Scenario, name: str, params: Mapping[str, Any] | None = None, solver: str | None = None
) -> Controller:
    """Controller ``name`` for ``scenario`` with ``params`` over the scene's own settings for it.

    ``solver`` is used only by controllers that have one (None: the scene's or the controller's default).

    Raises:
        InputError: (or a subclass) an unknown controller, parameter or solver, or a value refused.
    """
    defaults, solver = scene_controller_settings(scenario, name, solver)
    return controller_class(name)(scenario, {**defaults, **(params or {})}, solver if uses_solver(name) else None)


def execute(run: PreparedRun, steps: int | None = None, progress: bool = False, **simulate_options: Any) -> RunResult:
    """Simulate a prepared run and compute its metrics.

    Args:
        run: the scene and controller.
        steps: samples to run (None: the whole path).
        progress: show a progress bar on a terminal (see :func:`qpik.simulation.simulate`).
        simulate_options: further options of :func:`qpik.simulation.simulate` (e.g. ``callback``).
    """
    traj = simulate(run.controller, run.scenario, steps=steps, progress=progress, **simulate_options)
    return RunResult(traj, compute_metrics(traj).to_dict())


def failed_row(
    scenario: str, controller: str | None, solver: str | None, params: Mapping[str, Any], message: str
) -> dict[str, Any]:
    """A run object for a run that raised: every DESIGN §2 key present, metrics None."""
    row: dict[str, Any] = dict.fromkeys(RUN_KEYS)
    row.update(
        scenario=scenario,
        controller=controller,
        solver=solver,
        params=dict(params),
        success=False,
        failure_reason=message,
        error=message,
    )
    return row


def comparable(row: Mapping[str, Any]) -> dict[str, Any]:
    """A run object without the keys that depend on the machine (timings), for comparing runs."""
    return {k: v for k, v in row.items() if k not in TIMING_KEYS}


def format_value(value: float | None, fmt: str, missing: str = "–") -> str:
    """``value`` formatted by ``fmt``, or ``missing`` when it is None (a metric the scene lacks)."""
    return missing if value is None else format(value, fmt)
