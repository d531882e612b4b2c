"""What a campaign produced: its draw, scenes, runs and summary (plain data, JSON-ready)."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

from qpik.studies.campaign.scenes import CampaignConfig, Scene


@dataclass(frozen=True)
class CampaignResult:
    """Everything a campaign produced.

    Attributes:
        config: the draw.
        controllers: the controllers run.
        scenes: every scene, classified.
        rows: one run object per (feasible scene, controller), plus the infeasible ones when asked.
        summary: :func:`summarise` of the runs.
        partial: Ctrl-C stopped the campaign; ``rows`` and ``summary`` hold the runs that finished.
    """

    config: CampaignConfig
    controllers: tuple[str, ...]
    scenes: tuple[Scene, ...]
    rows: tuple[dict[str, Any], ...]
    summary: dict[str, Any]
    partial: bool = False

    def summary_dict(self) -> dict[str, Any]:
        """The summary with the campaign's settings, JSON-ready (``partial``: interrupted by Ctrl-C)."""
        config = dataclasses.asdict(self.config)
        return {"config": config, **self.summary, "partial": self.partial}
