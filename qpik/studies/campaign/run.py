"""Running a planar campaign: every controller on every reachable scene, in parallel, then summarised.

The scenes come from :mod:`qpik.studies.campaign.scenes`; the runs are spread by the studies'
executor (:mod:`qpik.studies.parallel`); the rates and medians come from
:mod:`qpik.studies.campaign.statistics`; the figures from :mod:`qpik.plots.campaign`. Bad input
(an unknown controller or parameter, a parameter value a controller refuses, a controller listed
twice) is refused before the first scene is drawn. Ctrl-C stops the campaign: what finished is kept
and the result is marked ``partial``.
"""

from __future__ import annotations

import dataclasses
import json
import logging
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from qpik import runs
from qpik.exceptions import InputError
from qpik.studies.campaign.result import CampaignResult
from qpik.studies.campaign.scenes import (
    CampaignConfig,
    Scene,
    base_scenario,
    classify_scene,
    draw_scenes,
    scene_scenario,
)
from qpik.studies.campaign.statistics import summarise
from qpik.studies.parallel import run_tasks

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class SceneTask:
    """One controller on one scene (plain data for the workers)."""

    config: CampaignConfig
    scene: Scene
    controller: str
    params: Mapping[str, str]
    solver: str | None
    steps: int | None


def run_scene(task: SceneTask) -> dict[str, Any]:
    """Run one controller on one scene; the DESIGN §2 object plus ``scene`` and ``feasible``."""
    try:
        scenario = scene_scenario(base_scenario(task.config.base), task.scene, task.config)
    except InputError as err:  # a ruled-out scene whose path leaves the reach: no Scenario, no run
        row = failed_scene(task, str(err))
        row["refused"] = True
        return row
    try:
        controller = runs.build_controller(scenario, task.controller, task.params, task.solver)
        row = runs.execute(runs.PreparedRun(scenario, controller), steps=task.steps).metrics
    except Exception as err:  # one scene must not lose the campaign
        message = f"{type(err).__name__}: {err}"
        log.warning("scene %d / %s failed: %s", task.scene.index, task.controller, message)
        return failed_scene(task, message)
    row["scene"] = task.scene.index
    row["feasible"] = task.scene.reach.feasible
    return row


def failed_scene(task: SceneTask, message: str) -> dict[str, Any]:
    """The row of a scene whose run raised (or could not be built): every DESIGN §2 key, metrics None."""
    row = runs.failed_row(f"scene-{task.scene.index}", task.controller, task.solver, {}, message)
    row.update(scene=task.scene.index, feasible=task.scene.reach.feasible)
    return row


def run_campaign(
    config: CampaignConfig,
    controllers: Sequence[str],
    settings: Mapping[str, str] | None = None,
    solver: str | None = None,
    steps: int | None = None,
    run_infeasible: bool = False,
    workers: int | None = 1,
    scheduler: Any = None,
    progress: bool = False,
) -> CampaignResult:
    """Draw and classify the scenes, run every controller on the feasible ones, summarise.

    Args:
        config: the random draw.
        controllers: controller names.
        settings: ``--set`` values, each given to the controllers that have that parameter.
        solver: QP backend for the controllers that use one.
        steps: samples per scene (None: all).
        run_infeasible: also run the scenes the geometric test rules out (a check of the test:
            no controller should succeed on them).
        workers: local processes (1: here; 0 or None: one per CPU).
        scheduler: Dask scheduler address or Client (overrides ``workers``).
        progress: progress bar on stderr.
    """
    if not controllers:
        raise InputError("a campaign needs at least one controller")
    if len(set(controllers)) != len(controllers):
        raise InputError(f"a campaign runs every controller once, got {', '.join(controllers)}")
    per_controller = runs.controller_settings(controllers, settings or {})
    base = base_scenario(config.base)
    for name in controllers:  # refuse bad parameter values before any scene is drawn
        runs.build_controller(base, name, per_controller[name], solver)
    scenes = draw_scenes(config)
    if steps is not None:
        if steps < 1:
            raise InputError(f"--steps must be at least 1, got {steps}")
        scenes = [
            s if not s.reach.feasible else dataclasses.replace(s, reach=classify_scene(config, s, steps))
            for s in scenes
        ]
    tasks = [
        SceneTask(config, scene, name, per_controller[name], solver, steps)
        for scene in scenes
        if scene.reach.feasible or run_infeasible
        for name in controllers
    ]
    batch = run_tasks(
        run_scene,
        tasks,
        failure=failed_scene,
        workers=workers,
        scheduler=scheduler,
        progress=progress,
        label=f"campaign {config.scenes} scenes",
        describe=lambda t: t.controller,
    )
    rows = [row for row in batch.results if row is not None]
    summary = summarise(scenes, rows, controllers)
    return CampaignResult(config, tuple(controllers), tuple(scenes), tuple(rows), summary, partial=batch.partial)


def format_summary(result: CampaignResult) -> str:
    """A Markdown table: success rate with its Wilson interval and the medians per controller."""
    s = result.summary
    c = result.config
    lines = [
        f"Campaign on `{c.base}`: {s['scenes']} scenes (seed {c.seed}), {s['feasible']} reachable, "
        f"{s['infeasible']} ruled out by the geometric test"
        + (": " + ", ".join(f"{k} {v}" for k, v in s["infeasible_by_reason"].items()) if s["infeasible"] else "")
        + "."
        + (" Interrupted: partial results." if result.partial else ""),
        "",
        "| controller | success | rate | 95% Wilson | median arc [deg] | median min clearance [m] "
        "| median joint path [rad] | median step [us] |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for row in s["controllers"]:
        m = row["medians"]

        def f(v: float | None, fmt: str) -> str:
            return "–" if v is None else format(v, fmt)

        rate = f(row["success_rate"], ".1%")
        lo, hi = row["wilson_95"]
        lines.append(
            f"| {row['controller']} | {row['successes']}/{row['runs']} | {rate} | [{lo:.1%}, {hi:.1%}] "
            f"| {f(m['arc_deg'], '.0f')} | {f(m['min_clearance_links'], '.3f')} "
            f"| {f(m['joint_path_length'], '.2f')} | {f(m['step_time_median_us'], '.0f')} |"
        )
    if any(r["infeasible_runs"] for r in s["controllers"]):
        lines += ["", "Runs on ruled-out scenes (a check of the test): "]
        lines[-1] += ", ".join(
            f"{r['controller']} {r['infeasible_successes']}/{r['infeasible_runs']} succeeded" for r in s["controllers"]
        )
        refused = s["controllers"][0]["infeasible_refused"]
        if refused:
            lines[-1] += f" ({refused} scenes per controller could not be built: their path leaves the arm's reach)"
    return "\n".join(lines)


def write_outputs(result: CampaignResult, out_dir: str | Path) -> list[Path]:
    """``scenes.json``, ``runs.json``, ``summary.json``, ``summary.md`` and the figures."""
    out = Path(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise InputError(f"cannot create output folder {out}: {err}") from None
    (out / "scenes.json").write_text(json.dumps([s.to_dict() for s in result.scenes], indent=2) + "\n")
    (out / "runs.json").write_text(json.dumps(list(result.rows), indent=2) + "\n")
    (out / "summary.json").write_text(json.dumps(result.summary_dict(), indent=2) + "\n")
    (out / "summary.md").write_text(format_summary(result) + "\n")
    files = [out / n for n in ("scenes.json", "runs.json", "summary.json", "summary.md")]
    from qpik.plots.campaign import plot_campaign

    return files + plot_campaign(result, out)
