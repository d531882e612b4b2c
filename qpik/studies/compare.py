"""Compare controllers on one scenario: the same robot, scene, reference and metrics for each.

``compare(scenario, controllers)`` runs every controller in turn (one process, one after the other,
so that step times are not disturbed by each other) and returns their trajectories and metrics;
``write_report`` writes ``summary.json`` (a list of the DESIGN §2 JSON objects), ``summary.md`` (a
table), the figures and, when the viewer is available, an HTML animation of all the arms.
"""

from __future__ import annotations

import json
import logging
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple

from qpik import runs
from qpik.exceptions import InputError, QpikError
from qpik.runs import format_value
from qpik.scenarios import SCENARIO_PARAMS
from qpik.scenarios.base import Scenario
from qpik.simulation import Trajectory

log = logging.getLogger(__name__)

DEFAULT_CONTROLLERS = ("pinv", "gpm", "ejm", "ejm-newton", "qp", "hqp")


@dataclass(frozen=True)
class ComparisonRun:
    """One controller's run: its trajectory and its metrics (the JSON object)."""

    controller: str
    trajectory: Trajectory
    metrics: dict[str, Any]


def compare(
    scenario_name: str,
    controllers: Sequence[str] = DEFAULT_CONTROLLERS,
    settings: Mapping[str, str] | None = None,
    solver: str | None = None,
    steps: int | None = None,
    progress: bool = False,
) -> Comparison:
    """Run ``controllers`` on the scenario; ``settings`` apply to each where the name exists.

    Every controller is built (and its settings checked) before the first one runs.

    Args:
        scenario_name: a built-in scene or a scenario file.
        controllers: controller names, each once.
        settings: ``--set`` values, each given to the controllers that have that parameter.
        solver: QP backend for the controllers that use one.
        steps: samples per run (None: the whole path).
        progress: a progress bar per run that lasts (on a terminal).

    Raises:
        InputError: no controller, a controller given twice, or a setting none of them has.
    """
    names = list(controllers)
    if not names:
        raise InputError("compare needs at least one controller")
    if len(set(names)) != len(names):
        raise InputError(f"compare: every controller once, got {', '.join(names)}")
    settings = dict(settings or {})
    unknown = [k for k in settings if k not in SCENARIO_PARAMS and not any(k in runs.parameter_names(n) for n in names)]
    if unknown:
        raise QpikError(f"--set {unknown[0]!r} is a parameter of none of the compared controllers")
    prepared = []
    for name in names:
        own = runs.parameter_names(name)
        chosen = {k: v for k, v in settings.items() if k in own or k in SCENARIO_PARAMS}
        prepared.append(runs.prepare_run(scenario_name, name, solver if runs.uses_solver(name) else None, chosen))
    done = []
    for name, run in zip(names, prepared, strict=True):
        log.info("compare: running %s", name)
        result = runs.execute(run, steps=steps, progress=progress)
        done.append(ComparisonRun(name, result.trajectory, result.metrics))
    return Comparison(prepared[-1].scenario, done)


class Comparison(NamedTuple):
    """The runs of a comparison and the scene they ran on.

    Attributes:
        scenario: the scene (settings applied).
        runs: one run per controller, in the order asked.
    """

    scenario: Scenario
    runs: list[ComparisonRun]


def summary_table(runs: Sequence[ComparisonRun]) -> str:
    """A Markdown table of the main metrics, one row per controller."""
    head = (
        "| controller | success | arc [deg] | e_max [m] | e_rms [m] | min clear. links [m] | min clear. CP [m] "
        "| penetration | Σ‖Δθ‖₁ [rad] | max Δθ [rad] | t median [µs] | t p95 [µs] | iter. mean |\n"
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|\n"
    )
    rows = []
    for r in runs:
        m = r.metrics
        rows.append(
            f"| {m['controller']} | {'yes' if m['success'] else 'no'} | {m['arc_deg']:.0f} "
            f"| {m['tracking_error_max']:.2e} | {m['tracking_error_rms']:.2e} "
            f"| {format_value(m['min_clearance_links'], '.4f')} "
            f"| {format_value(m['min_clearance_control_points'], '.4f', '')} | {m['penetration_steps']} "
            f"| {m['joint_path_length']:.3f} "
            f"| {m['max_joint_step']:.4f} | {m['step_time_median_us']:.1f} | {m['step_time_p95_us']:.1f} "
            f"| {m['iterations_mean']:.1f} |"
        )
    return head + "\n".join(rows) + "\n"


def write_report(scenario: Scenario, runs: Sequence[ComparisonRun], out: str | Path, html: bool = True) -> list[Path]:
    """Write summary.json, summary.md, the figures and (if possible) animation.html into ``out``."""
    from qpik.plots.compare import comparison_figures

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    written = []
    summary = out / "summary.json"
    summary.write_text(json.dumps([r.metrics for r in runs], indent=2) + "\n")
    written.append(summary)
    md = out / "summary.md"
    failures = [f"- {r.controller}: {r.metrics['failure_reason']}" for r in runs if r.metrics["failure_reason"]]
    md.write_text(
        f"# Comparison on `{scenario.name}`\n\n{scenario.description}\n\n"
        + summary_table(runs)
        + ("\nFailures:\n\n" + "\n".join(failures) + "\n" if failures else "")
    )
    written.append(md)
    trajs = [r.trajectory for r in runs]
    written += comparison_figures(scenario, trajs, out)
    if html:
        try:
            from qpik.viewer import export_html
        except ImportError as err:  # the viewer needs meshcat
            log.warning("no HTML animation: %s", err)
        else:
            written.append(Path(export_html(scenario, trajs, out / "animation.html")))
    return written
