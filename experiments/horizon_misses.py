"""Why the horizon controller misses far and reachable samples on the Panda campaign: a diagnosis per problem.

Run:  python experiments/horizon_misses.py --runs DIR/runs.json [--workers 2] [--out DIR/misses.json]

For every problem where ``mpc`` (its defaults) is more than 2 mm off a far and reachable reference
(experiments/panda_campaign.py's fair column), the run is repeated with the plan recorded at every cycle, and at
the worst such sample the script reports: how long a body had been held at d_s from the sphere before it (the
pinned phase), how far the hand moved per cycle then, and how far the plan itself predicted the hand would move
over its horizon (1 + (N − 1) S samples) during that phase; together with what ``qp`` did on the same problem.
A plan that predicts the hand to stay where it is while the reference runs past the sphere is the horizon
problem's own optimum (the linearised stages see no way round within the horizon), not a solver's failure.
"""

from __future__ import annotations

import argparse
import json
import logging
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin

from qpik.collision import CoalDistanceModel
from qpik.runs import build_controller, parameter_names
from qpik.state import KinematicState
from qpik.studies.campaign.panda import SETTINGS, draw, path_body_clearance, problem_scenario
from qpik.studies.parallel import run_tasks

#: a body within this of d_s counts as held at d_s [m]
HELD = 2e-3


def diagnose(index: int) -> dict[str, Any]:
    """The diagnosis of problem ``index`` (module doc)."""
    scene = problem_scenario(draw(7, index))
    sphere, robot = scene.obstacles[0], scene.robot
    params = {k: v for k, v in SETTINGS.items() if k in parameter_names("mpc")}
    controller = build_controller(scene, "mpc", params, None)
    state = KinematicState(robot, scene.q0)
    controller.reset(state)
    frame = robot.frame_id(scene.end_effector)
    probe = KinematicState(robot, scene.q0)
    model = CoalDistanceModel(robot, scene.obstacles)
    xs, held, predicted, errors = [state.frame_position(frame)], [False], [0.0], [0.0]
    for k in range(1, scene.samples + 1):
        reference = scene.path.reference(k)
        result = controller.step(state, reference)
        state.update(pin.integrate(robot.model, state.q, result.dq))
        x = state.frame_position(frame)
        xs.append(x)
        errors.append(float(np.linalg.norm(reference.position - x)))
        held.append(bool(model.evaluate(state, with_rows=False).d.min() < SETTINGS["d_s"] + HELD))
        plan = controller.method.plan
        probe.update(plan[-1])
        predicted.append(float(np.linalg.norm(probe.frame_position(frame) - x)) if plan is not None else 0.0)
    x_ref = np.array([scene.path.reference(k).position for k in range(scene.samples + 1)])
    far = sphere.segment_distance(x_ref, x_ref).d > SETTINGS["d_infl"]
    reachable = far & (path_body_clearance(scene) >= SETTINGS["d_s"] + 0.010)
    error = np.array(errors)
    miss = reachable & (error > 2e-3)
    if not miss.any():
        return {"problem": index, "miss": False}
    worst = int(np.flatnonzero(reachable)[np.argmax(error[reachable])])
    start = worst
    while start > 0 and not held[start]:  # back to the last sample held at d_s
        start -= 1
    end = start
    while start > 0 and held[start - 1]:
        start -= 1
    steps = np.linalg.norm(np.diff(np.array(xs), axis=0), axis=1)
    phase = slice(start, end + 1)
    return {
        "problem": index, "miss": True, "worst_sample": worst, "worst_error": float(error[worst]),
        "held_from": start, "held_to": end, "held_samples": end - start + 1 if held[end] else 0,
        "hand_step_median_held": float(np.median(steps[start:end + 1])) if held[end] else None,
        "plan_travel_median_held": float(np.median(np.array(predicted)[phase])) if held[end] else None,
        "reference_travel_per_horizon": float(np.linalg.norm(x_ref[min(end + controller.method.span, 300)]
                                                             - x_ref[end])),
        "misses": int(miss.sum()),
    }  # fmt: skip


def failed(index: int, message: str) -> dict[str, Any]:
    return {"problem": index, "error": message}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=Path, required=True, help="a campaign's runs.json (with mpc rows)")
    parser.add_argument("--workers", type=int, default=1)
    parser.add_argument("--out", type=Path)
    args = parser.parse_args()
    logging.basicConfig(level=logging.WARNING)
    rows = json.loads(args.runs.read_text())
    misses = sorted(
        r["problem"] for r in rows
        if r.get("run") == "mpc" and r.get("far_reachable_error_max") is not None
        and r["far_reachable_error_max"] > 2e-3
    )  # fmt: skip
    qp = {r["problem"]: r for r in rows if r.get("run") == "qp"}
    batch = run_tasks(diagnose, misses, failure=failed, workers=args.workers, progress=True, label="misses")
    found = [r for r in batch.results if r is not None and r.get("miss")]
    for r in found:
        r["qp_far_reachable_error_max"] = qp.get(r["problem"], {}).get("far_reachable_error_max")
    held = [r for r in found if r["held_samples"]]
    print(f"{len(misses)} problems where mpc misses; {len(held)} of them with a body held at d_s before the worst "
          f"sample (median {np.median([r['held_samples'] for r in held]):.0f} samples held)")  # fmt: skip
    if held:
        print(
            "while held: the hand moves a median "
            f"{np.median([r['hand_step_median_held'] for r in held]) * 1e3:.2f} mm per cycle, the plan predicts it "
            f"{np.median([r['plan_travel_median_held'] for r in held]) * 1e3:.1f} mm further over its horizon, the "
            f"reference runs {np.median([r['reference_travel_per_horizon'] for r in held]) * 1e3:.0f} mm over the "
            "same horizon"
        )
    both = [r for r in found if r["qp_far_reachable_error_max"] is not None and r["qp_far_reachable_error_max"] > 2e-3]
    print(f"qp misses {len(both)} of these {len(found)} too")
    if args.out:
        args.out.write_text(json.dumps(found, indent=1))


if __name__ == "__main__":
    main()
