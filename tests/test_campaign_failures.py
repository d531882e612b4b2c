"""Runs sorted by the kind of their first failure (qpik.studies.campaign.failures)."""

from __future__ import annotations

from qpik.runs import execute, prepare_run
from qpik.studies.campaign.failures import failure_counts, failure_kind


def test_real_runs_are_sorted_by_their_first_failure():
    _, pinv = execute(prepare_run("paper", "pinv", None, {}))  # link4 enters the circle at sample 209
    _, gpm = execute(prepare_run("paper", "gpm", None, {}))
    _, far = execute(prepare_run("paper-g2", "gpm", None, {"samples": "120"}))  # out of reach: tracking
    assert failure_kind(pinv) == "penetration" and failure_kind(gpm) == "success"
    assert failure_kind(far) == "tracking"
    assert failure_counts([pinv, gpm, far, gpm]) == {"success": 2, "penetration": 1, "tracking": 1}


def test_the_other_kinds():
    capped = {"success": False, "failure_reason": "sample 3: controller status max_iter"}
    assert failure_kind(capped) == "status:max_iter"
    swept = "sample 9: link2 passes through an obstacle between samples 8 and 9 (swept clearance -0.0010 m; ...)"
    assert failure_kind({"success": False, "failure_reason": swept}) == "swept"
    inside = {"success": False, "failure_reason": "sample 5: panda_hand penetrates an obstacle (clearance -0.0020 m)"}
    assert failure_kind({**inside, "min_clearance_obstacle": 0.01}) == "self-collision"
    assert failure_kind({**inside, "min_clearance_obstacle": -0.002}) == "penetration"
    assert failure_kind({"error": "boom"}) == "error"
    assert failure_kind({"success": False, "failure_reason": "stopped after 3 of 300 samples"}) == "incomplete"
