"""qpik against Pink on the peers' Panda benchmark, side by side in one process, pinned to one core.

The scenario is the built-in scene ``peer-panda`` (or ``peer-panda-sphere``): example-robot-data's Panda
with its fingers locked (7 DoF), q0 = [0, −0.785, 0, −2.356, 0, 1.571, 0.785], dt = 0.01 s, a pose task on
``panda_hand`` tracking a horizontal circle (centre (0.45, 0, 0.40) m, radius 0.10 m, period 4 s,
orientation held), a posture task towards q0, joint position and velocity limits; the sphere variant adds
a 0.05 m sphere at (0.45, 0.10, 0.40) m, the 15 link pairs and the safety distance 0.02 m.

Both libraries solve the same QP in Δq with the same backend (daqp by default):

    min ½‖J Δq − e‖² + ½ w_p‖Δq − k_p (q0 ⊖ q)‖² + ½ λ‖Δq‖²,  limits as boxes,  distances as rows

- qpik: ``QPController`` (persistent native daqp workspace), stepped by :func:`qpik.simulation.simulate`,
  whose step time is the whole control step (controller, integration, kinematics update).
- Pink: ``FrameTask(position_cost=1, orientation_cost=1)``, ``PostureTask(cost=√w_p, gain=k_p)``,
  ``ConfigurationLimit(gain 1)`` and ``VelocityLimit``, ``solve_ik(..., damping=λ, solver=daqp)`` through
  qpsolvers, then ``Configuration.integrate_inplace`` (which updates the kinematics and, with a collision
  model, every pair's distance). Pink has no obstacle constraint of its own: the sphere case uses
  ``pink.barriers.SelfCollisionBarrier`` on a geometry model holding the same 15 convex collision bodies and
  the sphere, with one pair per body (d_min = d_s; its gain set so that it allows the same approach per
  sample as qpik's damper, ξ/(d_infl − d_s); no safe-displacement term, so that the two QPs match).

Both runs are interleaved pass by pass (one pass = the whole 400-sample circle from q0) after one warm-up
pass each, for ``--repeat`` rounds of ``--passes`` passes; the figures are the median and 95th percentile of
every timed step, the tracking error ‖x_ref − x‖ of panda_hand, and the smallest link clearance measured
by qpik's own distance model at every sample of both runs. Both loops record only the configuration
between steps and measure tracking and clearances after the pass.

    python benchmarks/bench_peers.py [--scene peer-panda|peer-panda-sphere|both] [--passes 5] [--repeat 3]
        [--core 1] [--solver daqp] [--json FILE]
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import os
import time

import numpy as np
import pinocchio as pin

from qpik.collision import obstacle_shape
from qpik.runs import prepare_run
from qpik.scenarios import load_scenario
from qpik.simulation import simulate


def pin_to_core(core: int) -> int:
    """Pin this process to one core (the last one when ``core`` is out of range); returns it."""
    cores = sorted(os.sched_getaffinity(0))
    chosen = core if core in cores else cores[-1]
    os.sched_setaffinity(0, {chosen})
    return chosen


# --------------------------------------------------------------------------- qpik
class QpikRunner:
    """qpik's QP controller on the scene, one pass = ``simulate`` over the whole path."""

    label = "qpik qp"

    def __init__(self, scenario, solver: str):
        self.scenario = scenario
        self.solver = solver
        self.label = f"qpik qp [{solver}]"

    def run_pass(self) -> dict:
        _, ctrl = prepare_run(self.scenario.name, "qp", self.solver, {})
        traj = simulate(ctrl, self.scenario)
        return {
            "times": traj.step_time,
            "tracking": traj.tracking_error[1:],
            "clearance": traj.clearance_links[1:],
            "statuses": {str(s) for s in traj.status},
            "failures": 0,
        }


# --------------------------------------------------------------------------- Pink
class PinkRunner:
    """The same scene and QP in Pink (module doc)."""

    def __init__(self, scenario, solver: str):
        import pink
        from pink.limits import ConfigurationLimit, VelocityLimit
        from pink.tasks import FrameTask, PostureTask

        self.pink = pink
        self.scenario = scenario
        self.solver = solver
        self.label = f"Pink {pink.__version__} [{solver} via qpsolvers]"
        robot = scenario.robot
        self.model = robot.model
        params = prepare_run(scenario.name, "qp", solver, {})[1].params  # as `qpik run`: the scene's defaults
        self.damping = params.damping
        w_p, k_p = params.posture, params.posture_gain
        self.frame = scenario.end_effector
        self.ee_task = FrameTask(self.frame, position_cost=1.0, orientation_cost=1.0)
        self.tasks = [self.ee_task]
        if w_p > 0:
            posture = PostureTask(cost=math.sqrt(w_p), gain=k_p)
            posture.set_target(np.array(scenario.q0))
            self.tasks.append(posture)
        self.limits = [ConfigurationLimit(self.model, config_limit_gain=1.0), VelocityLimit(self.model)]
        self.barriers = []
        self.collision_model = None
        if scenario.obstacles:
            from pink.barriers import SelfCollisionBarrier

            d_s, d_infl, xi = params.d_s, params.d_infl, params.xi
            self.collision_model, pairs = self._collision_model(scenario)
            self.barrier_gain = xi / ((d_infl - d_s) * scenario.dt)
            self.barriers = [SelfCollisionBarrier(pairs, gain=self.barrier_gain, safe_displacement_gain=0.0, d_min=d_s)]
            self.label += f" + SelfCollisionBarrier ({pairs} pairs, gain {self.barrier_gain:.1f}/s)"
        self.link_model = scenario.link_distances()
        state = _state(scenario, scenario.q0)
        self.rotation0 = np.array(state.frame_placement(robot.frame_id(self.frame)).rotation)
        self.frame_id = robot.frame_id(self.frame)

    @staticmethod
    def _collision_model(scenario):
        """The robot's convex collision bodies of the scene's distance model, the obstacles, one pair each."""
        link_model = scenario.link_distances()
        robot_gm = scenario.robot.collision_model
        gm = pin.GeometryModel()
        ids = []
        names = {o.name: i for i, o in enumerate(robot_gm.geometryObjects)}
        link_of = {scenario.robot.model.frames[o.parentFrame].name: i for i, o in enumerate(robot_gm.geometryObjects)}
        for body in link_model.body_names:
            index = names.get(body, link_of.get(body))
            ids.append(gm.addGeometryObject(robot_gm.geometryObjects[index].copy()))
        pairs = 0
        for o in scenario.obstacles:
            shape, placement = obstacle_shape(o)
            og = gm.addGeometryObject(pin.GeometryObject(f"obstacle:{o.name}", 0, placement, shape))
            for g in ids:
                gm.addCollisionPair(pin.CollisionPair(g, og))
                pairs += 1
        return gm, pairs

    def run_pass(self) -> dict:
        pink, scenario = self.pink, self.scenario
        dt = scenario.dt
        q0 = np.array(scenario.q0)
        data = self.model.createData()
        if self.collision_model is not None:
            gdata = pin.GeometryData(self.collision_model)
            config = pink.Configuration(
                self.model, data, q0, collision_model=self.collision_model, collision_data=gdata
            )
        else:
            config = pink.Configuration(self.model, data, q0)
        times, configurations = [], []
        failures = 0
        for k in range(1, scenario.samples + 1):
            ref = scenario.path.reference(k)
            self.ee_task.set_target(pin.SE3(ref.rotation @ self.rotation0, np.array(ref.position)))
            t0 = time.perf_counter()
            try:
                v = pink.solve_ik(
                    config,
                    self.tasks,
                    dt,
                    solver=self.solver,
                    damping=self.damping,
                    limits=self.limits,
                    barriers=self.barriers,
                    safety_break=False,
                )
            except pink.exceptions.NoSolutionFound:
                v = np.zeros(self.model.nv)
                failures += 1
            config.integrate_inplace(v, dt)
            t1 = time.perf_counter()
            times.append(t1 - t0)
            configurations.append(np.array(config.q))
        # measured after the pass, as qpik's simulation records its metrics: no bookkeeping between steps
        tracking, clearance = [], []
        state = _state(scenario, q0)
        for k, q in enumerate(configurations, start=1):
            state.update(q)
            tracking.append(
                float(np.linalg.norm(scenario.path.reference(k).position - state.frame_position(self.frame_id)))
            )
            if scenario.obstacles:
                clearance.append(self.link_model.evaluate(state, with_rows=False).min())
        return {
            "times": np.array(times),
            "tracking": np.array(tracking),
            "clearance": np.array(clearance) if clearance else np.full(len(times), np.inf),
            "statuses": set(),
            "failures": failures,
        }


def _state(scenario, q):
    from qpik.state import KinematicState

    return KinematicState(scenario.robot, q)


# --------------------------------------------------------------------------- run
def summarise(passes: list[dict], transient: int) -> dict:
    t = np.concatenate([p["times"] for p in passes]) * 1e6
    track = np.concatenate([p["tracking"] for p in passes])
    steady = np.concatenate([p["tracking"][transient:] for p in passes])
    clear = np.concatenate([p["clearance"] for p in passes])
    return {
        "steps": int(t.size),
        "median_us": float(np.median(t)),
        "p95_us": float(np.percentile(t, 95)),
        "tracking_rms_m": float(np.sqrt(np.mean(track**2))),
        "tracking_max_after_1s_m": float(steady.max()),
        "min_clearance_m": float(clear.min()),
        "failures": int(sum(p["failures"] for p in passes)),
    }


def bench_scene(name: str, passes: int, repeat: int, solver: str) -> dict:
    scenario = load_scenario(name)
    runners = [QpikRunner(scenario, solver), PinkRunner(scenario, solver)]
    for r in runners:  # warm-up pass each (imports, workspaces, caches)
        r.run_pass()
    rounds: list[dict[str, list[dict]]] = []
    for i in range(repeat):
        collected: dict[str, list[dict]] = {r.label: [] for r in runners}
        order = runners if i % 2 == 0 else runners[::-1]
        for _ in range(passes):
            for r in order:
                collected[r.label].append(r.run_pass())
        rounds.append(collected)
    transient = round(1.0 / scenario.dt)
    result = {"scene": name, "samples_per_pass": scenario.samples, "rounds": [], "overall": {}}
    for collected in rounds:
        result["rounds"].append({label: summarise(p, transient) for label, p in collected.items()})
    for r in runners:
        result["overall"][r.label] = summarise([p for c in rounds for p in c[r.label]], transient)
    q, p = (result["overall"][r.label] for r in runners)
    result["ratio_pink_over_qpik"] = p["median_us"] / q["median_us"]
    qpik_label, pink_label = runners[0].label, runners[1].label
    result["ratios_per_round"] = [c[pink_label]["median_us"] / c[qpik_label]["median_us"] for c in result["rounds"]]
    result["labels"] = [r.label for r in runners]
    return result


def print_scene(result: dict) -> None:
    print(f"\nscene {result['scene']}: {result['samples_per_pass']} samples per pass; times in microseconds")
    header = f"{'library':62s} {'steps':>6s} {'median':>8s} {'p95':>8s} "
    header += f"{'track rms':>10s} {'track>1s':>9s} {'min clear':>10s}"
    print(header)
    for label in result["labels"]:
        s = result["overall"][label]
        clear = "-" if math.isinf(s["min_clearance_m"]) else f"{s['min_clearance_m']:.4f}"
        print(
            f"{label:62s} {s['steps']:6d} {s['median_us']:8.1f} {s['p95_us']:8.1f} {s['tracking_rms_m']:10.4f} "
            f"{s['tracking_max_after_1s_m']:9.4f} {clear:>10s}"
            + (f"  ({s['failures']} failed solves)" if s["failures"] else "")
        )
    rounds = ", ".join(
        f"{c[result['labels'][0]]['median_us']:.1f}/{c[result['labels'][1]]['median_us']:.1f}" for c in result["rounds"]
    )
    print(f"per round median qpik/Pink [us]: {rounds}")
    print(
        f"Pink / qpik (median): {result['ratio_pink_over_qpik']:.2f}  "
        f"(per round: {', '.join(f'{r:.2f}' for r in result['ratios_per_round'])})"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scene", default="both", help="peer-panda, peer-panda-sphere or both")
    parser.add_argument("--passes", type=int, default=5, help="passes of the 400-sample path per round (default 5)")
    parser.add_argument("--repeat", type=int, default=3, help="rounds (default 3)")
    parser.add_argument("--core", type=int, default=1, help="core to pin to (default 1)")
    parser.add_argument("--solver", default="daqp", help="QP backend for both libraries (default daqp)")
    parser.add_argument("--json", default=None, help="write the figures to this JSON file")
    args = parser.parse_args()
    logging.basicConfig(level=logging.ERROR)
    core = pin_to_core(args.core)
    import numpy
    import pink

    print(
        f"pinned to core {core}; python {'.'.join(map(str, os.sys.version_info[:3]))}, numpy {numpy.__version__}, "
        f"pinocchio {pin.__version__}, pink {pink.__version__}; load average {os.getloadavg()[0]:.2f}"
    )
    scenes = ["peer-panda", "peer-panda-sphere"] if args.scene == "both" else [args.scene]
    results = []
    for name in scenes:
        result = bench_scene(name, args.passes, args.repeat, args.solver)
        print_scene(result)
        results.append(result)
    print(f"\nload average after the run {os.getloadavg()[0]:.2f}")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(_json_safe(results), fh, indent=2)


def _json_safe(value):
    """``value`` with non-finite floats (no obstacle: infinite clearance) as null, which strict JSON allows."""
    if isinstance(value, dict):
        return {k: _json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_json_safe(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


if __name__ == "__main__":
    main()
