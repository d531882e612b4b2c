"""Replays: the trajectories of ``qpik view`` and the scene they ran on, rebuilt as it was.

A trajectory stores its scene as a built-in name or an absolute file path, with the ``--set``
scenario settings applied to it, so a replay rebuilds the same scene from any folder.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from qpik.exceptions import InputError
from qpik.scenarios import load_scenario
from qpik.scenarios.base import Scenario
from qpik.trajectory import Trajectory, load_trajectory
from qpik.viewer.scene import check_trajectories


def replay_scenario(traj: Trajectory) -> Scenario:
    """The scene ``traj`` ran on: its ``scenario_ref`` with its ``settings`` applied."""
    scenario = load_scenario(traj.scenario_ref or traj.scenario)
    return scenario.with_settings(traj.settings) if traj.settings else scenario


def load_replay(paths: str | Path | Sequence[str | Path]) -> tuple[Scenario, list[Trajectory]]:
    """The trajectories saved at ``paths`` and the scenario they ran on.

    Raises:
        InputError: unreadable or damaged files, trajectories of different scenes, or one that does
            not fit the scene's robot.
    """
    if isinstance(paths, (str, Path)):
        paths = [paths]
    trajectories = [load_trajectory(p) for p in paths]
    if not trajectories:
        raise InputError("no trajectory file given")
    scenes = {(t.scenario_ref or t.scenario, tuple(sorted(t.settings.items()))) for t in trajectories}
    if len(scenes) > 1:
        raise InputError(f"the trajectories come from different scenes: {sorted(s[0] for s in scenes)}")
    scenario = replay_scenario(trajectories[0])
    return scenario, check_trajectories(scenario, trajectories)
