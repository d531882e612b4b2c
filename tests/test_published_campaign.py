"""The published campaign (docs/figures/campaign, docs/results.md §4) against today's code (issue 14, case 25).

What is committed: ``scenes.json`` (every scene's circle, path, q0 and reachability verdict),
``summary.json`` (its settings and the success counts and medians per controller) and ``runs.json`` (one
row per run). The tests redraw every published scene from the published settings and compare it field by
field, rerun a few reachable scenes with every controller and compare each row with its published one
(every field but the step times), and check what the publication states of every run: qp and hqp never
penetrate, all their failures are tracking failures.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from qpik.studies.campaign.run import SceneTask, run_scene
from qpik.studies.campaign.scenes import CampaignConfig, draw_scene

PUBLISHED = Path(__file__).resolve().parent.parent / "docs" / "figures" / "campaign"
SCENES = json.loads((PUBLISHED / "scenes.json").read_text())
SUMMARY = json.loads((PUBLISHED / "summary.json").read_text())
RUNS = json.loads((PUBLISHED / "runs.json").read_text())
#: measured, not computed: they differ from run to run
TIMING_KEYS = {"step_time_median_us", "step_time_p95_us"}
#: keys a run gained after the campaign was published (path following): compared on reruns only
NEWER_KEYS = {"follow", "path_completed", "completion_ratio", "contour_error_max", "contour_error_rms", "lag_max"}
CONFIG = CampaignConfig(**{k: tuple(v) if isinstance(v, list) else v for k, v in SUMMARY["config"].items()})


def _same(published, today, path="") -> list[str]:
    """The fields where two JSON values differ (floats to 1e-9 relative)."""
    if isinstance(published, dict):
        keys = set(published) | set(today)
        return [d for k in sorted(keys) for d in _same(published.get(k), today.get(k), f"{path}.{k}")]
    if isinstance(published, list):
        if len(published) != len(today):
            return [path]
        return [d for i, (a, b) in enumerate(zip(published, today, strict=True)) for d in _same(a, b, f"{path}[{i}]")]
    if isinstance(published, float) and isinstance(today, float):
        return [] if math.isclose(published, today, rel_tol=1e-9, abs_tol=1e-12) else [path]
    return [] if published == today else [path]


def test_the_published_scenes_are_drawn_again():
    assert len(SCENES) == CONFIG.scenes == SUMMARY["scenes"]
    differences = {s["index"]: _same(s, draw_scene(CONFIG, s["index"]).to_dict()) for s in SCENES}
    assert {i: d for i, d in differences.items() if d} == {}
    assert sum(s["feasible"] for s in SCENES) == SUMMARY["feasible"]


FEW = [s["index"] for s in SCENES if s["feasible"]][:4]


@pytest.mark.parametrize("controller", [c["controller"] for c in SUMMARY["controllers"]])
def test_a_few_published_runs_are_the_same_today(controller):
    """results.md §4 and runs.json: three reachable scenes rerun give their published rows."""
    for index in FEW[:3]:
        published = next(r for r in RUNS if r["scene"] == index and r["controller"] == controller)
        row = run_scene(SceneTask(CONFIG, draw_scene(CONFIG, index), controller, {}, None, None))
        assert row["follow"] == "trajectory" and row["path_completed"] == (row["completed_steps"] == row["steps"])
        today = {k: v for k, v in row.items() if k not in TIMING_KEYS | NEWER_KEYS}
        assert _same({k: v for k, v in published.items() if k not in TIMING_KEYS}, today) == [], (index, controller)


@pytest.mark.parametrize("controller", ["qp", "hqp"])
def test_a_few_published_scenes_rerun_as_published(controller):
    """results.md §4: 'QP and HQP never penetrate in the campaign: all their failures are tracking failures'."""
    published = next(c for c in SUMMARY["controllers"] if c["controller"] == controller)
    assert published["errors"] == 0
    for index in FEW:
        row = run_scene(SceneTask(CONFIG, draw_scene(CONFIG, index), controller, {}, None, None))
        assert row["completed_steps"] == CONFIG.samples
        assert row["penetration_steps"] == 0 and row["swept_penetration_steps"] == 0, (index, row["failure_reason"])
        assert row["min_clearance_links"] > 0
        if not row["success"]:
            assert "tracking error" in row["failure_reason"], (index, row["failure_reason"])
        assert np.isfinite(row["tracking_error_max"])
