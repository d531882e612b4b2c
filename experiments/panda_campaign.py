"""Randomised benchmark on the Panda: seeded circle targets with a sphere near the path, per controller.

Run:  python experiments/panda_campaign.py --problems 200 --seed 7 --workers 2 [--out DIR] [--set KEY=VALUE ...]
      python experiments/panda_campaign.py --problems 200 --seed 7 --controllers qp,hqp --follow trajectory,path
      python experiments/panda_campaign.py ... --task position   (the same problems, the hand's orientation free)
      python experiments/panda_campaign.py --builtin     (the figures of panda-sphere and ur5-box)

The problems (the Panda at q0 holding its hand's orientation along a random circle, a random sphere
near the path) are described in :mod:`qpik.studies.campaign.panda`.

Every controller gets the scene's settings where it has the parameter: d_s = 0.02 m, d_infl = 0.10 m,
ξ = 0.04 m per sample (the panda-sphere defaults). A run succeeds (DESIGN §2) when every sample is
done, no body penetrates, no step fails and the tracking error stays within 0.12 m (the path may
cross the sphere, so the hand must leave it). Also counted: "safe", every body at least d_s − 1e-3 m
from the sphere and every self pair at least d_s_self − 1e-3 m (5 mm, the dampers' own safety distance
for self pairs) at every sample, and the tracking error where the path is
farther than d_infl from the sphere ("far tracking"). With ``--follow path`` (qp, hqp) the reference waits
while the hand is held (qpik.tasks.path): a run then succeeds when the path is completed within the budget
(2× the nominal samples), nothing penetrates, no step fails and the contour error (the distance to the path)
stays within 0.12 m; "far" is then the contour error where the moving reference is farther than d_infl from
the sphere, and the completion ratio (samples used / nominal samples) is reported. "Completed": the path
done within the budget, no penetration, no failed step (success without the 0.12 m tolerance).

The hand's own body reaches beyond its frame (the fingers, 0.1 m below it), so a path sample farther than
d_infl from the sphere can still put the hand's body, placed exactly on the path with the orientation held,
closer than d_s to it (:func:`qpik.studies.campaign.panda.hand_on_path_clearance`). "Reachable": no far
sample does so by more than 2 mm, the problems where far tracking within 2 mm is possible at all (for a
follower the bound is not strict: its contour error may stay small while the hand lags behind the
reference). "Far from the hand's body": the error where the hand's body, placed on the path at the
reference, is farther than d_infl from the sphere. Rates come with 95% Wilson intervals
(:func:`qpik.studies.campaign.statistics.wilson_interval`), metrics with medians over all runs of a controller.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import time
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin

from qpik.collision import CoalDistanceModel
from qpik.constraints.damper import SELF_SAFETY_DISTANCE
from qpik.distances import obstacle_velocity3
from qpik.presets import controller_class
from qpik.rigid import frame_body_clearance
from qpik.runs import (
    PreparedRun,
    build_controller,
    controller_settings,
    execute,
    parameter_names,
    prepare_run,
    split_settings,
)
from qpik.state import KinematicState
from qpik.studies.campaign.failures import KINDS, failure_counts
from qpik.studies.campaign.panda import SETTINGS, Problem, draw, path_body_clearance, problem_scenario
from qpik.studies.campaign.statistics import median, wilson_interval
from qpik.studies.parallel import run_tasks

log = logging.getLogger("panda_campaign")

MEDIAN_KEYS = (
    "tracking_error_max",
    "far_tracking_error_max",
    "min_clearance_links",
    "min_clearance_obstacle",
    "joint_path_length",
    "step_time_median_us",
)


#: the margin over d_s by which the hand's body, placed on the reference, must clear the sphere for a sample to
#: count as reachable in the fair far-tracking column [m] (--reach-margin)
REACH_MARGIN = 0.010


def sphere_at(sphere: Any, k: np.ndarray, dt: float) -> np.ndarray:
    """The sphere's centre at samples ``k`` (K, 3) [m] (it moves at its velocity)."""
    velocity = obstacle_velocity3(sphere)
    return np.asarray(sphere.center3)[None, :] + np.asarray(k, dtype=float)[:, None] * dt * velocity[None, :]


def reference_body_clearance(scene: Any, progress: np.ndarray) -> np.ndarray:
    """The sphere's distance to the hand's body placed on the reference at each recorded sample (the path's point
    at the sample's progress, the start orientation turned by the path), the sphere where it is at that sample [m]."""
    robot, path, sphere = scene.robot, scene.path, scene.obstacles[0]
    start = KinematicState(robot, scene.q0).frame_placement(robot.frame_id(scene.end_effector))
    poses = []
    for s in progress.tolist():
        position, rotation = path.at(min(float(s), float(path.samples)))
        poses.append(pin.SE3(rotation @ start.rotation, position))
    velocity = obstacle_velocity3(sphere)
    if not np.any(velocity):
        return frame_body_clearance(robot, scene.end_effector, poses, [sphere])
    moved = [[sphere.moved(velocity * path.dt * k)] for k in range(len(poses))]
    return frame_body_clearance(robot, scene.end_effector, poses, moved)


def run_one(
    task: tuple[Problem, str, str, str]
    | tuple[Problem, str, str, str, dict[str, Any]]
    | tuple[Problem, str, str, str, dict[str, Any], dict[str, Any]],
) -> dict[str, Any]:
    """Run one controller on one problem: the DESIGN §2 metrics plus the campaign's own figures.

    ``task`` is (problem, controller, follow, task type) and, optionally, parameters of the controller over the
    campaign's (a parameter study's point) and the options ``blocker`` ("static" or "moving") and ``margin`` (the
    fair column's reach margin [m])."""
    problem, name, follow, task_type, *more = task
    options = more[1] if len(more) > 1 else {}
    blocker, margin = options.get("blocker", "static"), options.get("margin", REACH_MARGIN)
    scene = problem_scenario(problem, task_type, blocker)
    params: dict[str, Any] = {k: v for k, v in SETTINGS.items() if k in parameter_names(name)}
    params.update(more[0] if more else {})
    if follow != "trajectory":
        params["follow"] = follow
    traj, row = execute(PreparedRun(scene, build_controller(scene, name, params, None)))
    sphere = scene.obstacles[0]
    model = CoalDistanceModel(scene.robot, scene.obstacles)
    state = KinematicState(scene.robot, scene.q0)
    obstacle = []
    for q, obstacles in zip(traj.q, _scenes(scene, len(traj.q)), strict=True):
        if obstacles is not None:
            model.set_obstacles(obstacles)
        state.update(q)
        obstacle.append(model.evaluate(state, with_rows=False).d.min())
    k = np.arange(len(traj.q))
    centers = sphere_at(sphere, k, scene.dt)
    far = np.linalg.norm(traj.x_ref - centers, axis=1) - sphere.radius > SETTINGS["d_infl"]
    error = traj.contour_error if follow == "path" else traj.tracking_error
    # the hand's own body on the path: exact tracking is out of reach below d_s − 2 mm
    hand = path_body_clearance(scene)
    points = np.array([scene.path.at(float(k))[0] for k in range(len(hand))])
    path_far = np.linalg.norm(points - sphere_at(sphere, np.arange(len(hand)), scene.dt), axis=1) - sphere.radius \
        > SETTINGS["d_infl"]  # fmt: skip
    progress = traj.progress if follow == "path" else np.arange(len(error), dtype=float)
    body_far = far & (hand[np.clip(np.rint(progress).astype(int), 0, len(hand) - 1)] > SETTINGS["d_infl"])
    # the fair column: far samples where the hand's body, placed on the reference, clears the sphere by d_s + margin
    reachable = far & (reference_body_clearance(scene, progress) >= SETTINGS["d_s"] + margin)
    row.update(
        problem=problem.index,
        min_clearance_obstacle=float(min(obstacle)),
        far_samples=int(far.sum()),
        far_tracking_error_max=float(error[far].max()) if far.any() else None,
        far_reachable_samples=int(reachable.sum()),
        far_reachable_error_max=float(error[reachable].max()) if reachable.any() else None,
        hand_on_path_clearance_far=float(hand[path_far].min()) if path_far.any() else None,
        far_reachable=bool(not path_far.any() or hand[path_far].min() >= SETTINGS["d_s"] - 2e-3),
        body_far_error_max=float(error[body_far].max()) if body_far.any() else None,
        safe=bool(
            (row["path_completed"] if follow == "path" else traj.completed_steps == traj.steps)
            and min(obstacle) >= SETTINGS["d_s"] - 1e-3
            and traj.clearance_links.min() >= SELF_SAFETY_DISTANCE - 1e-3  # the self pairs' own d_s
        ),
        run=f"{name}/{follow}" if follow != "trajectory" else name,
        blocker=blocker,
    )
    return row


def _scenes(scene: Any, samples: int) -> list[Any]:
    """The obstacles of each recorded sample (None where they are the scene's, at rest)."""
    if not any(np.any(getattr(o, "velocity", 0)) for o in scene.obstacles):
        return [None] * samples
    return [[o.moved(np.asarray(o.velocity) * scene.dt * k) for o in scene.obstacles] for k in range(samples)]


def failed(task: tuple, message: str) -> dict[str, Any]:
    """The row of a run that raised (one problem must not lose the campaign)."""
    problem, name, follow, *_ = task
    return {"problem": problem.index, "controller": name, "run": name if follow == "trajectory" else f"{name}/{follow}",
            "error": message}  # fmt: skip


def summarise(rows: list[dict[str, Any]], controllers: list[str]) -> list[dict[str, Any]]:
    """Per controller: success and safe rates with 95% Wilson intervals, medians of MEDIAN_KEYS."""
    out = []
    for name in controllers:
        mine = [r for r in rows if r["run"] == name]
        n = len(mine)
        ok = sum(1 for r in mine if r.get("success"))
        completed = sum(1 for r in mine if _completed(r))
        safe = sum(1 for r in mine if r.get("safe"))
        far = [r for r in mine if r.get("far_tracking_error_max") is not None]
        far_ok = sum(1 for r in far if r["far_tracking_error_max"] <= 2e-3)
        reachable = [r for r in far if r.get("far_reachable")]
        reachable_ok = sum(1 for r in reachable if r["far_tracking_error_max"] <= 2e-3)
        body = [r for r in mine if r.get("body_far_error_max") is not None]
        body_ok = sum(1 for r in body if r["body_far_error_max"] <= 2e-3)
        fair = [r for r in mine if r.get("far_reachable_error_max") is not None]
        fair_ok = sum(1 for r in fair if r["far_reachable_error_max"] <= 2e-3)
        out.append(
            {
                "controller": name,
                "runs": n,
                "errors": sum(1 for r in mine if "error" in r),
                "successes": ok,
                "success_wilson_95": wilson_interval(ok, n),
                "completed": completed,
                "completed_wilson_95": wilson_interval(completed, n),
                "safe": safe,
                "safe_wilson_95": wilson_interval(safe, n),
                "far_runs": len(far),
                "far_within_2mm": far_ok,
                "far_wilson_95": wilson_interval(far_ok, len(far)),
                "far_reachable_runs": len(reachable),
                "far_reachable_within_2mm": reachable_ok,
                "far_reachable_wilson_95": wilson_interval(reachable_ok, len(reachable)),
                "body_far_runs": len(body),
                "body_far_within_2mm": body_ok,
                "body_far_wilson_95": wilson_interval(body_ok, len(body)),
                "fair_runs": len(fair),
                "fair_within_2mm": fair_ok,
                "fair_wilson_95": wilson_interval(fair_ok, n),
                "medians": {k: median(r.get(k) for r in mine) for k in MEDIAN_KEYS},
                "completion_ratio_median": median(r.get("completion_ratio") for r in mine),
                "completion_ratio_p90": _percentile([r.get("completion_ratio") for r in mine], 90),
                "failures": failure_counts(mine),
            }
        )
    return out


def _completed(row: dict[str, Any]) -> bool:
    """The path was completed within the budget (every sample for follow=trajectory), nothing penetrated
    (at the samples or between them), no step failed: success without the tracking or contour tolerance."""
    statuses = row.get("statuses") or {}
    return bool(
        row.get("path_completed") and row.get("penetration_steps") == 0 and row.get("swept_penetration_steps") == 0
        and not statuses.get("failed")
    )  # fmt: skip


def _percentile(values: list[Any], p: float) -> float | None:
    """The p-th percentile of the numbers among ``values`` (None when there are none)."""
    numbers = [float(v) for v in values if isinstance(v, (int, float))]
    return float(np.percentile(numbers, p)) if numbers else None


def markdown(summary: list[dict[str, Any]]) -> str:
    def rate(k, n, ci):
        return f"{k}/{n} ({ci[0]:.2f}–{ci[1]:.2f})"

    def mm(v):
        return "–" if v is None else f"{v * 1e3:.1f}"

    lines = [
        "| controller | success (95% CI) | completed (95% CI) | safe (95% CI) | far tracking ≤ 2 mm (95% CI) "
        "| … where reachable (95% CI) | far from the hand's body ≤ 2 mm (95% CI) | far & reachable ≤ 2 mm (95% CI) "
        "| median max error [mm] | median far error [mm] | median min clearance [mm] | median step [µs] "
        "| completion ratio median / p90 |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for s in summary:
        m = s["medians"]
        lines.append(
            f"| {s['controller']} | {rate(s['successes'], s['runs'], s['success_wilson_95'])} "
            f"| {rate(s['completed'], s['runs'], s['completed_wilson_95'])} "
            f"| {rate(s['safe'], s['runs'], s['safe_wilson_95'])} "
            f"| {rate(s['far_within_2mm'], s['far_runs'], s['far_wilson_95'])} "
            f"| {rate(s['far_reachable_within_2mm'], s['far_reachable_runs'], s['far_reachable_wilson_95'])} "
            f"| {rate(s['body_far_within_2mm'], s['body_far_runs'], s['body_far_wilson_95'])} "
            f"| {rate(s['fair_within_2mm'], s['runs'], s['fair_wilson_95'])} "
            f"| {mm(m['tracking_error_max'])} | {mm(m['far_tracking_error_max'])} "
            f"| {mm(m['min_clearance_links'])} | {m['step_time_median_us']:.0f} "
            f"| {s['completion_ratio_median']:.2f} / {s['completion_ratio_p90']:.2f} |"
        )
    return "\n".join(lines)


def failure_markdown(summary: list[dict[str, Any]]) -> str:
    """Per controller, its runs by the kind of their first failure (qpik.studies.campaign.failures)."""
    kinds = [k for k in KINDS if any(s["failures"].get(k) for s in summary)]
    kinds += sorted({k for s in summary for k in s["failures"]} - set(kinds))
    lines = ["| controller | " + " | ".join(kinds) + " |", "|---|" + "---|" * len(kinds)]
    for s in summary:
        lines.append(f"| {s['controller']} | " + " | ".join(str(s["failures"].get(k, 0)) for k in kinds) + " |")
    return "\n".join(lines)


def builtin_figures(controllers: list[str]) -> str:
    """A table of panda-sphere and ur5-box runs: clearances, tracking away from the obstacle, step times."""
    from qpik.metrics import compute_metrics
    from qpik.presets.qp import QPParams
    from qpik.simulation import simulate

    lines = [
        "| scene | controller | d_s / d_infl [m] | min clearance to obstacle [mm] | incl. self pairs [mm] "
        "| far samples | max error far [mm] | max error [mm] | median step [µs] | success |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for name in ("panda-sphere", "ur5-box"):
        for c in controllers:
            scene, ctl = prepare_run(name, c, None, {})
            traj = simulate(ctl, scene)
            m = compute_metrics(traj)
            model = CoalDistanceModel(scene.robot, scene.obstacles)
            state = KinematicState(scene.robot, scene.q0)
            obstacle = []
            for q in traj.q:
                state.update(q)
                obstacle.append(model.evaluate(state, with_rows=False).d.min())
            # controllers without dampers: the scene's (or the QP's default) d_s and d_infl
            d_s = getattr(ctl.params, "d_s", scene.controller.get("d_s", QPParams.d_s))
            d_infl = getattr(ctl.params, "d_infl", scene.controller.get("d_infl", QPParams.d_infl))
            x_ref = traj.x_ref
            far = np.min([o.segment_distance(x_ref, x_ref).d for o in scene.obstacles], axis=0) > d_infl
            e = traj.tracking_error
            lines.append(
                f"| {name} | {c} | {d_s:g} / {d_infl:g} | {min(obstacle) * 1e3:.1f} "
                f"| {m.min_clearance_links * 1e3:.1f} "
                f"| {far.sum()}/{len(far)} | {e[far].max() * 1e3:.3f} | {e.max() * 1e3:.1f} "
                f"| {m.step_time_median_us:.0f} | {m.success} |"
            )
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--problems", type=int, default=200)
    parser.add_argument("--seed", type=int, default=7)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--controllers", default="pinv,gpm,ejm-newton,qp,hqp")
    parser.add_argument("--follow", default="trajectory", help="trajectory, path or both (comma-separated)")
    parser.add_argument("--task", choices=("pose", "position"), default="pose",
                        help="the hand holds its orientation (pose, the campaign's) or not (position)")  # fmt: skip
    parser.add_argument("--blocker", choices=("static", "moving"), default="static",
                        help="the sphere at rest (the campaign's) or crossing the path and leaving")  # fmt: skip
    parser.add_argument("--reach-margin", type=float, default=REACH_MARGIN,
                        help="margin over d_s [m] of the fair far-tracking column's reachable samples")  # fmt: skip
    parser.add_argument("--out", type=Path, help="write problems.json, runs.json, summary.json, summary.md")
    parser.add_argument("--builtin", action="store_true", help="only print the panda-sphere and ur5-box figures")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="a parameter over the campaign's, for every controller that has it")  # fmt: skip
    args = parser.parse_args()
    logging.basicConfig(level=logging.WARNING)
    controllers = [c.strip() for c in args.controllers.split(",") if c.strip()]
    if args.builtin:
        print(builtin_figures(controllers))
        return
    t0 = time.perf_counter()
    problems = [draw(args.seed, i) for i in range(args.problems)]
    modes = [f.strip() for f in args.follow.split(",") if f.strip()]
    extra = controller_settings(controllers, split_settings(args.set))
    options = {"blocker": args.blocker, "margin": args.reach_margin}
    # follow=path for the controllers that can follow a path (mpc plans the clock's samples)
    runs = [(c, f) for c in controllers for f in modes if f == "trajectory" or controller_class(c).follows_paths]
    tasks = [(p, c, f, args.task, extra[c], options) for p in problems for c, f in runs]
    controllers = [c if f == "trajectory" else f"{c}/{f}" for c, f in runs]
    batch = run_tasks(run_one, tasks, failure=failed, workers=args.workers, progress=True, label="panda campaign")
    rows = [r for r in batch.results if r is not None]
    summary = summarise(rows, controllers)
    wall = time.perf_counter() - t0
    table = markdown(summary)
    print(
        f"{args.problems} problems (seed {args.seed}, {args.task} task, {args.blocker} sphere"
        f"{''.join(', ' + s for s in args.set)}), {len(controllers)} runs, "
        f"{args.workers} workers: {wall:.0f} s; draws per problem: mean "
        f"{np.mean([p.draws for p in problems]):.2f}; far samples per problem: median "
        f"{np.median([r.get('far_samples', 0) for r in rows if r['run'] == controllers[0]]):.0f}"
    )
    print(table)
    print("\nFirst failure of each run, by kind:\n")
    print(failure_markdown(summary))
    if args.out:
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / "problems.json").write_text(json.dumps([dataclasses.asdict(p) for p in problems], indent=1))
        (args.out / "runs.json").write_text(json.dumps(rows, indent=1))
        (args.out / "summary.json").write_text(json.dumps(summary, indent=1))
        (args.out / "summary.md").write_text(table + "\n\n" + failure_markdown(summary) + "\n")


if __name__ == "__main__":
    main()
