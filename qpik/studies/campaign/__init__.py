"""Randomised campaigns: many random scenes, success rates with 95% Wilson intervals.

- :mod:`~qpik.studies.campaign.scenes`: the planar arm's random scenes (circle, path, start pose);
- :mod:`~qpik.studies.campaign.reach`: their geometric reachability test;
- :mod:`~qpik.studies.campaign.panda`: the Panda's random problems (a circle and a sphere near it);
- :mod:`~qpik.studies.campaign.statistics`: Wilson intervals, medians, the summary per controller;
- :mod:`~qpik.studies.campaign.run`: running the controllers on the scenes and writing the results.

The figures are in :mod:`qpik.plots.campaign`.
"""

from __future__ import annotations

from qpik.studies.campaign.reach import Reachability, arm_geometry, classify, classify_points, rope_length
from qpik.studies.campaign.result import CampaignResult
from qpik.studies.campaign.run import format_summary, run_campaign, run_scene, write_outputs
from qpik.studies.campaign.scenes import (
    CampaignConfig,
    Scene,
    base_scenario,
    classify_scene,
    draw_scene,
    draw_scenes,
    scene_scenario,
)
from qpik.studies.campaign.statistics import summarise, wilson_interval

__all__ = [
    "CampaignConfig",
    "CampaignResult",
    "Reachability",
    "Scene",
    "arm_geometry",
    "base_scenario",
    "classify",
    "classify_points",
    "classify_scene",
    "draw_scene",
    "draw_scenes",
    "format_summary",
    "rope_length",
    "run_campaign",
    "run_scene",
    "scene_scenario",
    "summarise",
    "wilson_interval",
    "write_outputs",
]
