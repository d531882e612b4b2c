"""Scenarios: the built-in scenes by name, and TOML scenario files."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from qpik.exceptions import UnknownNameError
from qpik.scenarios.base import SCENARIO_PARAMS, Scenario
from qpik.scenarios.files import load_scenario_file
from qpik.scenarios.paper import paper, paper_g2, paper_g3


def _arm(name: str, doc: str) -> Callable[[], Scenario]:
    def factory() -> Scenario:
        from qpik.scenarios import arms  # example-robot-data is only needed for these scenes

        return getattr(arms, name)()

    factory.__name__ = name
    factory.__doc__ = doc
    return factory


#: built-in scene name → factory
BUILTIN: dict[str, Callable[[], Scenario]] = {
    "paper": paper,
    "paper-g2": paper_g2,
    "paper-g3": paper_g3,
    "panda-sphere": _arm("panda_sphere", "Panda (7 DoF) tracks a horizontal circle whose path crosses a sphere."),
    "ur5-box": _arm("ur5_box", "UR5 moves its tool along an arc about its base around a box."),
    "peer-panda": _arm("peer_panda", "The peers' Panda benchmark (pose task on a circle, posture, limits)."),
    "peer-panda-sphere": _arm(
        "peer_panda_sphere", "The peers' Panda benchmark with a sphere, 15 link pairs, d_s = 0.02 m."
    ),
}


def load_scenario(name_or_path: str | Path) -> Scenario:
    """A built-in scene by name, or a scenario file (a path ending in .toml).

    Args:
        name_or_path: a built-in scene's name (`qpik scenarios`) or a scenario file's path (.toml).
    """
    text = str(name_or_path)
    if text in BUILTIN:
        return BUILTIN[text]()
    if text.endswith(".toml") or Path(text).is_file():
        return load_scenario_file(text)
    raise UnknownNameError("scenario", text, BUILTIN)


__all__ = ["BUILTIN", "SCENARIO_PARAMS", "Scenario", "load_scenario", "load_scenario_file"]
