"""The named controllers of the application, by name: pinv (baseline), gpm, ejm, ejm-newton, qp, hqp, mpc.

Each preset builds the core objects (tasks, constraints, a Problem or a paper method) for a scenario
with named parameters, and steps them along the scenario's path (:mod:`qpik.presets.base`).
"""

from __future__ import annotations

import importlib
from collections.abc import Mapping
from typing import Any

from qpik.exceptions import UnknownNameError
from qpik.presets.base import Controller
from qpik.result import STATUSES, StepResult

#: controller name → "module:Class" (imported on first use)
CONTROLLERS: dict[str, str] = {
    "pinv": "qpik.presets.methods:PinvController",
    "gpm": "qpik.presets.methods:GPMController",
    "ejm": "qpik.presets.methods:EJMController",
    "ejm-newton": "qpik.presets.methods:EJMNewtonController",
    "qp": "qpik.presets.qp:QPController",
    "hqp": "qpik.presets.hqp:HQPController",
    "mpc": "qpik.presets.mpc:MPCController",
}


def controller_class(name: str) -> type[Controller]:
    """The class of controller ``name``; raises UnknownNameError listing the known ones."""
    if not isinstance(name, str) or name not in CONTROLLERS:
        raise UnknownNameError("controller", str(name), CONTROLLERS)
    module, cls = CONTROLLERS[name].split(":")
    return getattr(importlib.import_module(module), cls)


def make_controller(
    name: str, scenario: Any, params: Mapping[str, Any] | None = None, solver: str | None = None
) -> Controller:
    """Controller ``name`` for ``scenario`` with named ``params`` and an optional QP ``solver``.

    Args:
        name: the controller's name: pinv, gpm, ejm, ejm-newton, qp or hqp.
        scenario: the `Scenario` it runs on (`load_scenario`).
        params: its parameters by name, as in `--set` (values may be strings).
        solver: the QP backend for qp and hqp (`qpik solvers`); default daqp.
    """
    return controller_class(name)(scenario, params, solver)


__all__ = ["CONTROLLERS", "STATUSES", "Controller", "StepResult", "controller_class", "make_controller"]
