"""qpik against Pink and mink on the peers' Panda benchmark, side by side in one process, pinned to one core.

The scenario is the built-in scene ``peer-panda`` (or ``peer-panda-sphere``): example-robot-data's Panda with
its fingers locked (7 DoF), q0 = [0, −0.785, 0, −2.356, 0, 1.571, 0.785], dt = 0.01 s, a pose task on
``panda_hand`` tracking a horizontal circle (centre (0.45, 0, 0.40) m, radius 0.10 m, period 4 s,
orientation held), a posture task towards q0, joint position and velocity limits; the sphere variant adds
a 0.05 m sphere at (0.45, 0.10, 0.40) m, the 15 link pairs and the safety distance 0.02 m.

The three libraries solve the same QP in Δq with the same backend (daqp by default):

    min ½‖J Δq − e‖² + ½ w_p‖Δq − k_p (q0 ⊖ q)‖² + ½ λ‖Δq‖²,  limits as boxes,  distances as rows

- qpik: the public API as a user writes it (:class:`QpikRunner`): a one-level ``Problem`` of a pose
  ``FrameTask``, a ``PostureTask``, the ``VelocityDamper`` on the same 15 bodies and the limits, on a
  persistent native daqp workspace, stepped in a plain loop; the step time is the whole control step
  (``problem.solve``, integration, kinematics update), the targets set before the timer as for the peers.
  :func:`qpik_parameters` gives the scene's controller parameters that all three copy.
- Pink: ``FrameTask(position_cost=1, orientation_cost=1)``, ``PostureTask(cost=√w_p, gain=k_p)``,
  ``ConfigurationLimit(gain 1)`` and ``VelocityLimit``, ``solve_ik(..., damping=λ, solver=daqp)`` through
  qpsolvers, then ``Configuration.integrate_inplace`` (which updates the kinematics and, with a collision
  model, every pair's distance). Pink has no obstacle constraint of its own: the sphere case uses
  ``pink.barriers.SelfCollisionBarrier`` on a geometry model holding the same 15 convex collision bodies and
  the sphere, with one pair per body (d_min = d_s; its gain set so that it allows the same approach per
  sample as qpik's damper, ξ/(d_infl − d_s); no safe-displacement term, so that the two QPs match).
- mink: a MuJoCo model compiled from the same URDF (:func:`mujoco_panda`: visuals dropped, ``package://``
  mesh paths made absolute, the finger joints made fixed at 0 as qpik locks them, static bodies kept so
  that ``panda_hand`` is a body; MuJoCo collides meshes through their convex hulls, as qpik's coal model),
  ``FrameTask("panda_hand", "body", position_cost=1, orientation_cost=1)``, ``PostureTask(cost=√w_p,
  gain=k_p)``, ``ConfigurationLimit(gain 1)``, ``VelocityLimit`` (the URDF's velocities),
  ``solve_ik(..., damping=λ, solver=daqp)`` through qpsolvers, then ``Configuration.integrate_inplace``
  (``mj_integratePos``, ``mj_kinematics``, ``mj_comPos``). The sphere case adds a sphere geom to the world
  body and a ``CollisionAvoidanceLimit`` between the 15 arm geoms of qpik's pairs and the sphere:
  ``minimum_distance_from_collisions`` = d_s, ``collision_detection_distance`` = d_infl (pairs farther away
  have no row, as the damper's), and the row −n·(J₂ − J₁) Δq ≤ gain (d − d_s)/dt: mink divides by dt although
  its QP variable is Δq, so gain = ξ dt/(d_infl − d_s) gives the damper's approach per sample.

Two times per control cycle: the step (solve, integration, kinematics update: the targets set before the
timer) and the whole cycle a user's loop runs (``cycle``: the frame target set through the library's own API,
the obstacles placed through it where there are some, then the step). The path's reference and the product
with the start rotation are computed before both timers (the scene's work, the same for all three).

The runs are interleaved pass by pass (one pass = the whole 400-sample circle from q0) after one warm-up
pass each, for ``--repeat`` rounds of ``--passes`` passes (the order rotated every round); the figures are
the median and 95th percentile of every timed step, the tracking error ‖x_ref − x‖ of panda_hand, and the
smallest link clearance measured by qpik's own distance model at every sample of every run. All loops
record only the configuration between steps and measure tracking and clearances after the pass.

    python benchmarks/bench_peers.py [--scene peer-panda|peer-panda-sphere|both] [--passes 5] [--repeat 3]
        [--core 1] [--solver daqp] [--peers pink,mink] [--json FILE]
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


def pin_to_core(core: int) -> int:
    """Pin this process to one core (the last one when ``core`` is out of range); returns it."""
    cores = sorted(os.sched_getaffinity(0))
    chosen = core if core in cores else cores[-1]
    os.sched_setaffinity(0, {chosen})
    return chosen


# --------------------------------------------------------------------------- qpik
def qpik_parameters(scenario, solver: str):
    """The scene's controller parameters as `qpik run` takes them (damping, posture, d_s, d_infl, ξ)."""
    return prepare_run(scenario.name, "qp", solver, {})[1].params


class QpikRunner:
    """qpik's side as a user writes it: a Problem of one level (pose task, posture, dampers, limits) from the
    public API, stepped in a plain loop (targets set before the timer, as for the peers)."""

    def __init__(self, scenario, solver: str):
        from qpik import KinematicState, Level, Problem
        from qpik.constraints import JointPositionLimits, VelocityDamper, VelocityLimits
        from qpik.tasks import FrameTask, PostureTask

        self.scenario, self.solver, self.KinematicState = scenario, solver, KinematicState
        robot = scenario.robot
        p = qpik_parameters(scenario, solver)  # as `qpik run`: the scene's defaults
        self.hand = FrameTask(robot, scenario.end_effector, rows="pose")
        tasks = [self.hand]
        if p.posture > 0:
            tasks.append(PostureTask(robot, scenario.q0, weight=p.posture, gain=p.posture_gain))
        constraints = [JointPositionLimits(robot), VelocityLimits(robot)]
        if scenario.obstacles:
            bodies = scenario.link_distances().body_names  # the peers' 15 bodies
            damper = VelocityDamper(robot, list(scenario.obstacles), d_s=p.d_s, d_infl=p.d_infl, xi=p.xi, bodies=bodies)
            constraints.insert(0, damper)
        self.damper = constraints[0] if scenario.obstacles else None
        self.obstacles = list(scenario.obstacles)
        self.problem = Problem(robot, [Level(tasks=tasks, constraints=constraints)], solver=solver, damping=p.damping)
        self.label = f"qpik Problem [{solver}]"
        self.link_model = scenario.link_distances()
        self.frame_id = robot.frame_id(scenario.end_effector)
        self.rotation0 = np.array(_state(scenario, scenario.q0).frame_placement(self.frame_id).rotation)

    def run_pass(self) -> dict:
        scenario, problem, hand = self.scenario, self.problem, self.hand
        model, dt = scenario.robot.model, scenario.dt
        state = self.KinematicState(scenario.robot, scenario.q0)
        problem.reset()
        times, cycles, configurations, statuses = [], [], [], set()
        damper, obstacles = self.damper, self.obstacles
        for k in range(1, scenario.samples + 1):
            ref = scenario.path.reference(k)
            position, rotation = ref.position, ref.rotation @ self.rotation0
            tc = time.perf_counter()  # the whole cycle: targets, obstacles, solve, integration, state update
            hand.set_target(position=position, rotation=rotation)
            if damper is not None:
                damper.set_obstacles(obstacles)  # a loop that places the obstacles every cycle
            t0 = time.perf_counter()
            result = problem.solve(state, dt)
            state.update(pin.integrate(model, state.q, result.dq))
            t1 = time.perf_counter()
            times.append(t1 - t0)
            cycles.append(t1 - tc)
            configurations.append(np.array(state.q))
            statuses.add(result.status)
        out = _pass_metrics(scenario, self.link_model, self.frame_id, configurations, times, 0, cycles)
        out["statuses"] = statuses
        return out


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
        params = qpik_parameters(scenario, solver)  # as `qpik run`: the scene's defaults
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

    def _obstacle_placements(self):
        """(geometry index, placement) of every obstacle in the collision model, for re-placing them."""
        if self.collision_model is None:
            return []
        index = {o.name: i for i, o in enumerate(self.collision_model.geometryObjects)}
        return [(index[f"obstacle:{o.name}"], obstacle_shape(o)[1]) for o in self.scenario.obstacles]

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
        times, cycles, configurations = [], [], []
        failures = 0
        geometries = self.collision_model.geometryObjects if self.collision_model is not None else None
        placements = self._obstacle_placements()
        for k in range(1, scenario.samples + 1):
            ref = scenario.path.reference(k)
            position, rotation = ref.position, ref.rotation @ self.rotation0
            tc = time.perf_counter()
            self.ee_task.set_target(pin.SE3(rotation, np.array(position)))
            for index, placement in placements:  # Pink's obstacles are geometry objects: placed by hand
                geometries[index].placement = placement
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
            cycles.append(t1 - tc)
            configurations.append(np.array(config.q))
        return _pass_metrics(scenario, self.link_model, self.frame_id, configurations, times, failures, cycles)


def _pass_metrics(scenario, link_model, frame_id: int, configurations, times, failures: int, cycles) -> dict:
    """A peer's pass measured after the loop, as qpik's simulation records its metrics: tracking of the
    end effector and the smallest link clearance by qpik's own distance model, from the recorded q."""
    tracking, clearance = [], []
    state = _state(scenario, scenario.q0)
    for k, q in enumerate(configurations, start=1):
        state.update(q)
        tracking.append(float(np.linalg.norm(scenario.path.reference(k).position - state.frame_position(frame_id))))
        if scenario.obstacles:
            clearance.append(link_model.evaluate(state, with_rows=False).min())
    return {
        "times": np.array(times),
        "cycles": np.array(cycles),
        "tracking": np.array(tracking),
        "clearance": np.array(clearance) if clearance else np.full(len(times), np.inf),
        "statuses": set(),
        "failures": failures,
    }


def _state(scenario, q):
    from qpik.state import KinematicState

    return KinematicState(scenario.robot, q)


# --------------------------------------------------------------------------- mink
PANDA_URDF = "panda_description/urdf/panda.urdf"
PANDA_FINGER_JOINTS = ("panda_finger_joint1", "panda_finger_joint2")


def mujoco_panda(obstacles=()):
    """The MuJoCo model of example-robot-data's Panda URDF with its fingers fixed (7 DoF), plus the obstacles.

    The URDF text is rewritten before MuJoCo's URDF parser reads it: the visual elements dropped (MuJoCo reads
    no .dae), the ``package://example-robot-data/robots/`` mesh paths made absolute, the two prismatic finger
    joints made fixed (at 0, where qpik's ``panda()`` locks them), and a ``<mujoco><compiler>`` element that
    keeps the static bodies (``fusestatic="false"``: ``panda_link8``, ``panda_hand`` and the fingers stay bodies
    with the URDF links' frames) and the mesh paths. The collision meshes are STL files, which MuJoCo collides
    through their convex hulls. Each obstacle (spheres only) becomes a geom of the world body, named
    ``obstacle:<name>``.
    """
    import re

    import mujoco

    from qpik.geometry import Sphere
    from qpik.scenarios.arms import example_robot_data_dir

    robots = example_robot_data_dir()
    text = (robots / PANDA_URDF).read_text()
    text = re.sub(r"<visual>.*?</visual>", "", text, flags=re.S)
    text = text.replace("package://example-robot-data/robots/", f"{robots}/")
    for joint in PANDA_FINGER_JOINTS:
        text, n = re.subn(rf'(<joint\s+name="{joint}"\s+type=)"prismatic"', r'\1"fixed"', text)
        if n != 1:
            raise RuntimeError(f"{PANDA_URDF}: no prismatic joint {joint}")
    compiler = '<mujoco><compiler fusestatic="false" strippath="false" discardvisual="true"/></mujoco>'
    text = re.sub(r"(<robot[^>]*>)", rf"\1{compiler}", text, count=1)
    spec = mujoco.MjSpec.from_string(text)
    for o in obstacles:
        if not isinstance(o, Sphere):
            raise NotImplementedError(f"mink runner: obstacle {o.name} is not a sphere")
        spec.worldbody.add_geom(
            name=f"obstacle:{o.name}",
            type=mujoco.mjtGeom.mjGEOM_SPHERE,
            size=[float(o.radius), 0.0, 0.0],
            pos=[float(c) for c in o.center],
        )
    return spec.compile()


class MinkRunner:
    """The same scene and QP in mink on a MuJoCo model of the same URDF (module doc)."""

    def __init__(self, scenario, solver: str):
        from importlib.metadata import version

        import mink

        self.mink = mink
        self.scenario = scenario
        self.solver = solver
        self.label = f"mink {version('mink')} [{solver} via qpsolvers]"
        robot = scenario.robot
        self.model = mujoco_panda(scenario.obstacles)
        joints = [self.model.joint(j).name for j in range(self.model.njnt)]
        if joints != list(robot.model.names[1:]):
            raise RuntimeError(f"mink model joints {joints} differ from qpik's {list(robot.model.names[1:])}")
        params = qpik_parameters(scenario, solver)  # as `qpik run`: the scene's defaults
        self.damping = params.damping
        w_p, k_p = params.posture, params.posture_gain
        self.frame = scenario.end_effector  # a body of the MuJoCo model (static bodies kept)
        self.ee_task = mink.FrameTask(self.frame, "body", position_cost=1.0, orientation_cost=1.0)
        self.tasks = [self.ee_task]
        if w_p > 0:
            posture = mink.PostureTask(self.model, cost=math.sqrt(w_p), gain=k_p)
            posture.set_target(np.array(scenario.q0))
            self.tasks.append(posture)
        velocities = {name: robot.model.velocityLimit[i] for i, name in enumerate(joints)}
        self.limits = [mink.ConfigurationLimit(self.model, gain=1.0), mink.VelocityLimit(self.model, velocities)]
        if scenario.obstacles:
            d_s, d_infl, xi = params.d_s, params.d_infl, params.xi
            arm, spheres = self._collision_geoms(scenario)
            self.collision_gain = xi * scenario.dt / (d_infl - d_s)
            limit = mink.CollisionAvoidanceLimit(
                self.model,
                [(arm, spheres)],
                gain=self.collision_gain,
                minimum_distance_from_collisions=d_s,
                collision_detection_distance=d_infl,
            )
            self.limits.append(limit)
            self.label += (
                f" + CollisionAvoidanceLimit ({len(limit.geom_id_pairs)} pairs, gain {self.collision_gain:.4f})"
            )
        self.link_model = scenario.link_distances()
        self.frame_id = robot.frame_id(self.frame)
        self.rotation0 = np.array(_state(scenario, scenario.q0).frame_placement(self.frame_id).rotation)

    def _collision_geoms(self, scenario):
        """The MuJoCo geoms of the bodies of qpik's link pairs (15: link2–7, the hand, 4 boxes per finger)."""
        robot_gm = scenario.robot.collision_model
        link_of = {o.name: scenario.robot.model.frames[o.parentFrame].name for o in robot_gm.geometryObjects}
        bodies = {link_of.get(b, b) for b in scenario.link_distances().body_names}
        model = self.model
        arm = [g for g in range(model.ngeom) if model.body(model.geom_bodyid[g]).name in bodies]
        expected = len(scenario.link_distances().body_names)
        if len(arm) != expected:
            raise RuntimeError(f"mink model: {len(arm)} collision geoms on {sorted(bodies)}, qpik has {expected}")
        return arm, [f"obstacle:{o.name}" for o in scenario.obstacles]

    def run_pass(self) -> dict:
        mink, scenario = self.mink, self.scenario
        dt = scenario.dt
        config = mink.Configuration(self.model, np.array(scenario.q0))
        times, cycles, configurations = [], [], []
        failures = 0
        model = self.model
        geoms = [(model.geom(f"obstacle:{o.name}").id, np.array(o.center)) for o in scenario.obstacles]
        for k in range(1, scenario.samples + 1):
            ref = scenario.path.reference(k)
            position, rotation = ref.position, ref.rotation @ self.rotation0
            tc = time.perf_counter()
            target = np.eye(4)
            target[:3, :3] = rotation
            target[:3, 3] = position
            self.ee_task.set_target(mink.SE3.from_matrix(target))
            for geom, center in geoms:  # mink's obstacles are MuJoCo geoms: placed in the model
                model.geom_pos[geom] = center
            t0 = time.perf_counter()
            try:
                v = mink.solve_ik(
                    config,
                    self.tasks,
                    dt,
                    solver=self.solver,
                    damping=self.damping,
                    limits=self.limits,
                    safety_break=False,
                )
            except mink.NoSolutionFound:
                v = np.zeros(self.model.nv)
                failures += 1
            config.integrate_inplace(v, dt)
            t1 = time.perf_counter()
            times.append(t1 - t0)
            cycles.append(t1 - tc)
            configurations.append(config.q)
        return _pass_metrics(scenario, self.link_model, self.frame_id, configurations, times, failures, cycles)


# --------------------------------------------------------------------------- run
def summarise(passes: list[dict], transient: int) -> dict:
    t = np.concatenate([p["times"] for p in passes]) * 1e6
    cycle = np.concatenate([p["cycles"] for p in passes]) * 1e6
    track = np.concatenate([p["tracking"] for p in passes])
    steady = np.concatenate([p["tracking"][transient:] for p in passes])
    clear = np.concatenate([p["clearance"] for p in passes])
    return {
        "steps": int(t.size),
        "median_us": float(np.median(t)),
        "p95_us": float(np.percentile(t, 95)),
        "cycle_median_us": float(np.median(cycle)),
        "tracking_rms_m": float(np.sqrt(np.mean(track**2))),
        "tracking_max_after_1s_m": float(steady.max()),
        "min_clearance_m": float(clear.min()),
        "failures": int(sum(p["failures"] for p in passes)),
    }


PEERS = {"pink": PinkRunner, "mink": MinkRunner}


def bench_scene(name: str, passes: int, repeat: int, solver: str, peers=("pink", "mink")) -> dict:
    scenario = load_scenario(name)
    runners = [QpikRunner(scenario, solver)] + [PEERS[p](scenario, solver) for p in peers]
    for r in runners:  # warm-up pass each (imports, workspaces, caches)
        r.run_pass()
    rounds: list[dict[str, list[dict]]] = []
    for i in range(repeat):
        collected: dict[str, list[dict]] = {r.label: [] for r in runners}
        shift = i % len(runners)
        order = runners[shift:] + runners[:shift]  # every library in every place of the pass order in turn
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
    qpik_label = runners[0].label
    for peer, r in zip(peers, runners[1:], strict=True):
        result[f"ratio_{peer}_over_qpik"] = (
            result["overall"][r.label]["median_us"] / result["overall"][qpik_label]["median_us"]
        )
        result[f"ratios_{peer}_per_round"] = [
            c[r.label]["median_us"] / c[qpik_label]["median_us"] for c in result["rounds"]
        ]
        result[f"cycle_ratio_{peer}_over_qpik"] = (
            result["overall"][r.label]["cycle_median_us"] / result["overall"][qpik_label]["cycle_median_us"]
        )
        result[f"cycle_ratios_{peer}_per_round"] = [
            c[r.label]["cycle_median_us"] / c[qpik_label]["cycle_median_us"] for c in result["rounds"]
        ]
    result["labels"] = [r.label for r in runners]
    result["peers"] = list(peers)
    return result


def print_scene(result: dict) -> None:
    print(f"\nscene {result['scene']}: {result['samples_per_pass']} samples per pass; times in microseconds")
    width = max(62, *(len(label) for label in result["labels"]))
    header = f"{'library':{width}s} {'steps':>6s} {'median':>8s} {'p95':>8s} {'cycle':>8s} "
    header += f"{'track rms':>10s} {'track>1s':>9s} {'min clear':>10s}"
    print(header)
    for label in result["labels"]:
        s = result["overall"][label]
        clear = "-" if math.isinf(s["min_clearance_m"]) else f"{s['min_clearance_m']:.4f}"
        print(
            f"{label:{width}s} {s['steps']:6d} {s['median_us']:8.1f} {s['p95_us']:8.1f} {s['cycle_median_us']:8.1f} "
            f"{s['tracking_rms_m']:10.4f} "
            f"{s['tracking_max_after_1s_m']:9.4f} {clear:>10s}"
            + (f"  ({s['failures']} failed solves)" if s["failures"] else "")
        )
    names = ["qpik", *result["peers"]]
    rounds = ", ".join("/".join(f"{c[label]['median_us']:.1f}" for label in result["labels"]) for c in result["rounds"])
    print(f"per round median {'/'.join(names)} [us]: {rounds}")
    for peer in result["peers"]:
        print(
            f"{peer} / qpik (median): step {result[f'ratio_{peer}_over_qpik']:.2f}  "
            f"(per round: {', '.join(f'{r:.2f}' for r in result[f'ratios_{peer}_per_round'])}); "
            f"whole cycle {result[f'cycle_ratio_{peer}_over_qpik']:.2f}  "
            f"(per round: {', '.join(f'{r:.2f}' for r in result[f'cycle_ratios_{peer}_per_round'])})"
        )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scene", default="both", help="peer-panda, peer-panda-sphere or both")
    parser.add_argument("--passes", type=int, default=5, help="passes of the 400-sample path per round (default 5)")
    parser.add_argument("--repeat", type=int, default=3, help="rounds (default 3)")
    parser.add_argument("--core", type=int, default=1, help="core to pin to (default 1)")
    parser.add_argument("--solver", default="daqp", help="QP backend for every library (default daqp)")
    parser.add_argument("--peers", default="pink,mink", help="peers to run against qpik (default pink,mink)")
    parser.add_argument("--json", default=None, help="write the figures to this JSON file")
    args = parser.parse_args()
    logging.basicConfig(level=logging.ERROR)
    core = pin_to_core(args.core)
    from importlib.metadata import version

    peers = tuple(p.strip() for p in args.peers.split(",") if p.strip())
    unknown = [p for p in peers if p not in PEERS]
    if unknown:
        parser.error(f"unknown peers {unknown}: choose among {sorted(PEERS)}")
    versions = ", ".join(
        f"{name} {version(dist)}"
        for name, dist in [("numpy", "numpy"), ("pinocchio", "pin"), ("daqp", "daqp"), ("qpsolvers", "qpsolvers")]
        + [{"pink": ("pink", "pin-pink"), "mink": ("mink", "mink")}[p] for p in peers]
        + ([("mujoco", "mujoco")] if "mink" in peers else [])
    )
    print(
        f"pinned to core {core}; python {'.'.join(map(str, os.sys.version_info[:3]))}, {versions}; "
        f"load average {os.getloadavg()[0]:.2f}"
    )
    scenes = ["peer-panda", "peer-panda-sphere"] if args.scene == "both" else [args.scene]
    results = []
    for name in scenes:
        result = bench_scene(name, args.passes, args.repeat, args.solver, peers)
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
