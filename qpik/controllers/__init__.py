"""Controllers, by name: pinv (baseline), gpm, ejm, ejm-newton, qp, hqp."""

from __future__ import annotations

import importlib

from qpik.controllers.base import STATUSES, Controller, StepResult
from qpik.exceptions import UnknownNameError

#: controller name → "module:Class" (imported on first use)
CONTROLLERS: dict[str, str] = {
    "pinv": "qpik.controllers.pinv:PinvController",
    "gpm": "qpik.controllers.gpm:GPMController",
    "ejm": "qpik.controllers.ejm:EJMController",
    "ejm-newton": "qpik.controllers.ejm:EJMNewtonController",
    "qp": "qpik.controllers.qp:QPController",
    "hqp": "qpik.controllers.hqp:HQPController",
}


def controller_class(name: str) -> type[Controller]:
    """The class of controller ``name``; raises UnknownNameError listing the known ones."""
    if name not in CONTROLLERS:
        raise UnknownNameError("controller", name, CONTROLLERS)
    module, cls = CONTROLLERS[name].split(":")
    return getattr(importlib.import_module(module), cls)


def make_controller(name: str, scenario, params=None, solver: str | None = None) -> Controller:
    """Controller ``name`` for ``scenario`` with named ``params`` and an optional QP ``solver``."""
    return controller_class(name)(scenario, params, solver)


__all__ = ["CONTROLLERS", "STATUSES", "Controller", "StepResult", "controller_class", "make_controller"]
