"""The published campaign (docs/figures/campaign, docs/results.md §4) against today's code.

What is committed: ``scenes.json`` (every scene's circle, path, q0 and reachability verdict),
``summary.json`` (its settings and the success counts and medians per controller) and ``runs.json`` (one
row per run). The tests redraw every published scene from the published settings and compare it field by
field, rerun a few reachable scenes with every controller and compare each row with its published one (the
outcome exactly, the figures to tolerances that rounding on another machine cannot break: see
``run_differences``), and check what the publication states of every run: qp and hqp never
penetrate, all their failures are tracking failures.
"""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import numpy as np
import pytest

from qpik.studies.campaign.run import SceneTask, run_scene
from qpik.studies.campaign.scenes import CampaignConfig, draw_scene

PUBLISHED = Path(__file__).resolve().parent.parent / "docs" / "figures" / "campaign"
SCENES = json.loads((PUBLISHED / "scenes.json").read_text())
SUMMARY = json.loads((PUBLISHED / "summary.json").read_text())
RUNS = json.loads((PUBLISHED / "runs.json").read_text())
CONFIG = CampaignConfig(**{k: tuple(v) if isinstance(v, list) else v for k, v in SUMMARY["config"].items()})


# What a rerun must reproduce, and how closely. Floating point is not bit for bit the same across CPUs, BLAS
# builds and compilers (FMA contraction, summation order), so exact equality is kept for what is exact by
# construction (the outcome: counts, verdicts, sample indices) and every measured figure gets a tolerance far
# above rounding (seen across machines: 1e-9 to 3e-7 relative) and far below what a changed method moves.
#: the outcome, exact
OUTCOME = ("scenario", "controller", "solver", "params", "steps", "completed_steps", "success", "first_failure_step")
#: counts that hold exactly on a run that did not fail (a failed run's later samples describe a lost run)
COUNTS = ("penetration_steps", "swept_penetration_steps", "below_safety_steps", "over_velocity_steps")
#: figures of a run: (relative, absolute) tolerance. Clearances [m] absolute: the safety figure to 1 µm.
FIGURES = {
    "arc_deg": (0.0, 1e-9),
    "tracking_error_max": (1e-5, 1e-9),
    "tracking_error_rms": (1e-5, 1e-9),
    "min_clearance_links": (0.0, 1e-6),
    "min_clearance_control_points": (0.0, 1e-6),
    "min_clearance_swept": (0.0, 1e-6),
    "joint_path_length": (1e-5, 1e-9),
    "max_joint_step": (1e-5, 1e-9),
    "max_velocity_ratio": (1e-5, 1e-9),
    "orientation_error_max": (1e-5, 1e-9),
    "orientation_error_rms": (1e-5, 1e-9),
    # a solver's iteration counts move by one where rounding decides an active-set step (seen: 1 %)
    "iterations_mean": (0.05, 0.0),
    "iterations_max": (0.2, 2.0),
}
#: an indicator's min/max: (relative, absolute); its sign changes are counted exactly
INDICATOR = (1e-4, 1e-9)
NUMBER = re.compile(r"-?\d+(?:\.(\d+))?(?:e-?\d+)?")


def _close(published, today, tolerance: tuple[float, float]) -> bool:
    if published is None or today is None:
        return published is today
    return math.isclose(published, today, rel_tol=tolerance[0], abs_tol=tolerance[1])


def _same_text(published: str | None, today: str | None) -> bool:
    """Two sentences with the same words and the same numbers to one unit in the last digit printed."""
    if published is None or today is None:
        return published is today
    if NUMBER.sub("#", published) != NUMBER.sub("#", today):
        return False
    for a, b in zip(NUMBER.finditer(published), NUMBER.finditer(today), strict=True):
        unit = 10.0 ** -len(a.group(1) or "")
        if abs(float(a.group()) - float(b.group())) > 1.01 * unit:
            return False
    return True


#: parameters added since the publication, at the values that run the published method (gpm, ejm: the fixed
#: control points on the planar arm, no safety distance)
NEW_PARAMS = {"avoid": "points", "d_s": None, "d_s_self": 0.005}


def _same_params(published: dict | None, today: dict | None) -> bool:
    """Every published parameter with its value, and only NEW_PARAMS besides, at their published-method values."""
    published, today = published or {}, today or {}
    extra = set(today) - set(published)
    return all(today.get(k) == v for k, v in published.items()) and all(
        k in NEW_PARAMS and today[k] == NEW_PARAMS[k] for k in extra
    )


def run_differences(published: dict, today: dict) -> list[str]:
    """The keys where a rerun differs from its published row beyond what rounding explains."""
    wrong = [k for k in OUTCOME if k != "params" and published.get(k) != today.get(k)]
    wrong += [] if _same_params(published.get("params"), today.get("params")) else ["params"]
    wrong += [k for k in ("failure_reason", "closest_link") if not _same_text(published.get(k), today.get(k))]
    if not published["success"]:
        # after the first failing sample a run is lost: EJM past its singularity diverges (joint path 1.7e-3
        # relative across machines), so only the outcome and where it failed are the published facts
        return wrong + [k for k in ("arc_deg",) if not _close(published.get(k), today.get(k), FIGURES[k])]
    wrong += [k for k in COUNTS if published.get(k) != today.get(k)]
    wrong += [k for k, tol in FIGURES.items() if not _close(published.get(k), today.get(k), tol)]
    statuses = published.get("statuses", {}), today.get("statuses", {})
    if set(statuses[0]) != set(statuses[1]):
        wrong.append("statuses")
    for name, published_indicator in published.get("indicators", {}).items():
        today_indicator = today.get("indicators", {}).get(name, {})
        for field, value in published_indicator.items():
            exact = field == "sign_changes"
            if not (
                value == today_indicator.get(field) if exact else _close(value, today_indicator.get(field), INDICATOR)
            ):
                wrong.append(f"indicators.{name}.{field}")
    return wrong


def test_the_comparison_catches_a_changed_run():
    """The tolerances are loose for rounding only: a run changed as a method change would change it fails."""
    published = next(r for r in RUNS if r["controller"] == "qp" and r["success"])
    assert run_differences(published, dict(published)) == []
    rounding = dict(published, joint_path_length=published["joint_path_length"] * (1 + 3e-7))
    assert run_differences(published, rounding) == []
    for key, changed in (
        ("joint_path_length", published["joint_path_length"] * 1.001),
        ("min_clearance_links", published["min_clearance_links"] - 1e-5),
        ("tracking_error_max", published["tracking_error_max"] * 1.0001),
        ("success", False),
        ("penetration_steps", 1),
        ("params", {**published["params"], "d_s": published["params"]["d_s"] + 0.01}),
        ("params", {**published["params"], "avoid": "links"}),
    ):
        assert run_differences(published, dict(published, **{key: changed})) == [key], key
    failed = next(r for r in RUNS if r["controller"] == "ejm-newton" and not r["success"])
    moved = dict(failed, failure_reason=failed["failure_reason"].replace("sample", "at sample"))
    assert run_differences(failed, moved) == ["failure_reason"]
    assert run_differences(failed, dict(failed, first_failure_step=failed["first_failure_step"] + 1)) != []


def _same(published, today, path="") -> list[str]:
    """The fields where two JSON values differ (a scene is drawn by exact arithmetic on the seed's draws, but its
    reachability figures pass through trigonometry: floats to 1e-12 relative)."""
    if isinstance(published, dict):
        keys = set(published) | set(today)
        return [d for k in sorted(keys) for d in _same(published.get(k), today.get(k), f"{path}.{k}")]
    if isinstance(published, list):
        if len(published) != len(today):
            return [path]
        return [d for i, (a, b) in enumerate(zip(published, today, strict=True)) for d in _same(a, b, f"{path}[{i}]")]
    if isinstance(published, float) and isinstance(today, float):
        return [] if math.isclose(published, today, rel_tol=1e-12, abs_tol=1e-15) else [path]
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
        assert run_differences(published, row) == [], (index, controller)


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
