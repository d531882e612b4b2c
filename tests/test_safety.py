"""Safety and bad input (issue 14): sizes, booleans, huge obstacles, configurations, URDF structure.

Each test names the case of the issue it covers. The command-line cases run the module's command
(``python -m qpik.cli``) in a subprocess, as a user would, and check its exit status and its one line.
"""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys

import numpy as np
import pytest
from helpers import PLANAR_URDF, chain_urdf, continuous_urdf, mimic_urdf, paper_toml

from qpik.exceptions import InputError, RobotLoadError
from qpik.geometry import MAX_COORDINATE, Box, Capsule, Circle, Cylinder, HalfSpace, Sphere
from qpik.paths import MAX_SAMPLES, CirclePath
from qpik.presets import make_controller
from qpik.robot import MAX_JOINTS, Robot
from qpik.scenarios import load_scenario
from qpik.simulation import simulate
from qpik.solvers import DaqpSolver, Solution

PAPER = load_scenario("paper")


def _cli(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "qpik.cli", *args], capture_output=True, text=True, cwd=cwd)


def _one_line_error(proc, message):
    assert proc.returncode == 2, (proc.returncode, proc.stderr)
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0], proc.stderr
    assert "Traceback" not in proc.stderr


# --------------------------------------------------------------------------- case 16: sizes; case 17: one sample
@pytest.mark.parametrize(
    ("value", "message"),
    [("1e20", "in 2..1,000,000"), ("1e9", "in 2..1,000,000"), ("1", "in 2..1,000,000"), ("2.5", "whole number")],
)
def test_case16_17_samples_out_of_bounds_are_refused(value, message):
    with pytest.raises(InputError, match=message):
        PAPER.with_settings({"samples": value})


def test_case16_17_path_samples_bounds():
    for bad, message in ((MAX_SAMPLES + 1, "at most 1,000,000"), (9223372036854775807, "at most"), (1, "at least 2")):
        with pytest.raises(InputError, match=message):
            CirclePath(center=(0, 0, 0), radius=1.0, samples=bad)
    assert CirclePath(center=(0, 0, 0), radius=1.0, samples=2).samples == 2


def test_case16_toml_samples_beyond_int64_range_exit_2(tmp_path):
    scene = paper_toml(tmp_path, {"samples = 360": "samples = 9223372036854775807"})
    _one_line_error(_cli("run", str(scene), "-c", "pinv"), "path samples must be at most 1,000,000")


def test_case16_17_cli_samples_exit_2():
    _one_line_error(_cli("run", "paper", "-c", "pinv", "--set", "samples=1e20"), "samples must be a whole number in")
    _one_line_error(_cli("run", "paper", "-c", "pinv", "--set", "samples=1"), "samples must be a whole number in")


def test_case16_urdf_beyond_the_joint_bound_is_refused_before_loading(tmp_path):
    urdf = tmp_path / "chain.urdf"
    urdf.write_text(chain_urdf(MAX_JOINTS + 1))
    with pytest.raises(RobotLoadError, match=f"201 joints; qpik loads models of at most {MAX_JOINTS}"):
        Robot.from_urdf(urdf)
    urdf.write_text(chain_urdf(20))
    assert Robot.from_urdf(urdf).nq == 20


# --------------------------------------------------------------------------- case 19: booleans are not numbers
def test_case19_booleans_are_refused():
    with pytest.raises(InputError, match="booleans are not numbers"):
        Circle("c", center=(1.0, 2.0), radius=True)
    with pytest.raises(InputError, match="booleans are not numbers"):
        Sphere("s", center=(True, 0.0, 0.0), radius=0.1)
    with pytest.raises(InputError, match="boolean True"):
        PAPER.with_settings({"samples": True})
    with pytest.raises(InputError, match="'max_iter' expects int, got the boolean True"):
        make_controller("ejm", PAPER, {"max_iter": True})
    with pytest.raises(InputError, match="'eta' expects float, got the boolean"):
        make_controller("gpm", PAPER, {"eta": False})
    with pytest.raises(InputError, match="path dt must be a number of seconds, got True"):
        CirclePath(center=(0, 0, 0), radius=1.0, dt=True)
    with pytest.raises(InputError, match="circle path center must be 3 numbers"):
        CirclePath(center=(True, 0, 0), radius=1.0)
    with pytest.raises(InputError, match="circle path arc must be a number, got True"):
        CirclePath(center=(0, 0, 0), radius=1.0, arc=True)
    with pytest.raises(InputError, match="q0 must be a list of 4 numbers, got"):
        dataclasses.replace(PAPER, q0=[True, 0.5, 1.0, 0.5])
    with pytest.raises(InputError, match="tolerance must be a positive number"):
        dataclasses.replace(PAPER, tolerance=True)
    controller = make_controller("pinv", PAPER)
    for steps in (2.5, True, "3"):
        with pytest.raises(InputError, match="steps must be a whole number"):
            simulate(controller, PAPER, steps=steps)
    assert simulate(controller, PAPER, steps=np.int64(3)).completed_steps == 3


def test_case19_toml_radius_true_exit_2(tmp_path):
    scene = paper_toml(tmp_path, {"radius = 1.0": "radius = true"})
    _one_line_error(_cli("run", str(scene), "-c", "pinv"), "booleans are not numbers")


# --------------------------------------------------------------------------- case 3: huge obstacles
@pytest.mark.parametrize(
    "make",
    [
        lambda: Cylinder("c", center=(0.5, 0.0, 0.3), length=1e300, radius=0.05),
        lambda: Capsule("c", center=(0.5, 0.0, 0.3), length=1.0, radius=2e6),
        lambda: Circle("c", center=(1e150, 2.0), radius=1.0),
        lambda: Circle("c", center=(1e200, 2.0), radius=1.0),
        lambda: Box("b", center=(0.0, 0.0, 0.0), size=(1e300, 1e300, 1e300)),
        lambda: Box("b", center=(0.0, 0.0, 0.0), size=(1.0, 1.0, 1.0), rpy=(1e7, 0.0, 0.0)),
        lambda: Sphere("s", center=(0.0, 0.0, 0.0), radius=0.1, velocity=(0.0, 0.0, 1e7)),
        lambda: HalfSpace("h", offset=-1e300),
    ],
)
def test_case3_extents_coordinates_and_speeds_beyond_the_bound_are_refused(make):
    with pytest.raises(InputError, match="at most 1e\\+06"):
        make()


def test_case3_large_obstacles_within_the_bound_are_measured_exactly():
    """A box of side 1e6 m (the bound) whose top face lies 0.3 m under the UR5's box obstacle gives the same
    clearance as a 100 m one, and a circle at the bound is far away (clearance ≈ 1e6 m, finite)."""
    from qpik.collision import CoalDistanceModel
    from qpik.state import KinematicState

    ur5 = load_scenario("ur5-box")
    state = KinematicState(ur5.robot, ur5.q0)
    top = ur5.obstacles[0].center - np.array([0.0, 0.0, 0.3])
    clearances = []
    for side in (100.0, MAX_COORDINATE):
        box = Box("floor", center=top - np.array([0.0, 0.0, side / 2]), size=(side, side, side))
        clearances.append(CoalDistanceModel(ur5.robot, (box,)).evaluate(state, with_rows=False).d.min())
    assert abs(clearances[0] - clearances[1]) < 1e-6
    far = dataclasses.replace(PAPER, obstacles=(Circle("far", center=(MAX_COORDINATE, 2.0), radius=1.0),))
    traj = simulate(make_controller("pinv", far), far, steps=2)
    assert 0.99e6 < traj.clearance_links.min() < 1e6
    # a circle of radius ~1e6 m whose surface is the line x = 8 m: the clearance of the arm's farthest point
    radius = MAX_COORDINATE - 10.0
    wall = dataclasses.replace(PAPER, obstacles=(Circle("wall", center=(8.0 + radius, 2.0), radius=radius),))
    traj = simulate(make_controller("qp", wall), wall, steps=1)
    state = KinematicState(PAPER.robot, PAPER.q0)
    x_max = max(state.joint_placement(s.joint).act(s.b)[0] for s in PAPER.links)
    assert traj.clearance_links[0] == pytest.approx(8.0 - x_max, abs=1e-6)


def test_case3_obstacle_that_would_move_beyond_the_bound_is_refused():
    fast = Circle("fast", center=(1.0, 9.0), radius=0.3, velocity=(0.0, -1e6))
    with pytest.raises(InputError, match="obstacle 'fast' moving at"):
        dataclasses.replace(PAPER, obstacles=(fast,))


# --------------------------------------------------------------------------- case 6: mimic joints
def _mimic_urdf(tmp_path):
    urdf = tmp_path / "mimic.urdf"
    urdf.write_text(mimic_urdf())
    return urdf


def test_case6_mimic_joint_is_refused_unless_locked(tmp_path):
    urdf = _mimic_urdf(tmp_path)
    with pytest.raises(RobotLoadError, match="joint 'J4' mimics 'J3'"):
        Robot.from_urdf(urdf)
    assert Robot.from_urdf(urdf, locked_joints=["J4"]).nq == 3


def test_case6_mimic_joint_from_the_command_exit_2(tmp_path):
    scene = paper_toml(tmp_path, {str(PLANAR_URDF): str(_mimic_urdf(tmp_path))})
    _one_line_error(_cli("run", str(scene), "-c", "pinv"), "joint 'J4' mimics 'J3' (<mimic>)")


# --------------------------------------------------------------------------- case 7: configurations
def test_case7_start_outside_the_joint_limits_is_refused():
    with pytest.raises(InputError, match=r"joint 'J1' is at 13.09, outside its limits \[-6.28319, 6.28319\]"):
        dataclasses.replace(PAPER, q0=np.array([13.09, 0.5, 1.0, 0.5]))
    at_limit = dataclasses.replace(PAPER, q0=np.array([6.283185307179586, 0.5, 1.0, 0.5]))
    assert at_limit.q0[0] == pytest.approx(2 * np.pi)


def _continuous_robot(tmp_path):
    urdf = tmp_path / "continuous.urdf"
    urdf.write_text(continuous_urdf())
    return Robot.from_urdf(urdf)


@pytest.mark.parametrize("pair", [(0.0, 0.0), (0.5, 0.5), (2.0, 0.0)])
def test_case7_continuous_joint_takes_a_unit_cos_sin_pair(tmp_path, pair):
    robot = _continuous_robot(tmp_path)
    assert robot.nq == 5
    with pytest.raises(InputError, match=r"joint 'J1' .* continuous joints take a \(cos θ, sin θ\) pair"):
        robot.check_configuration([*pair, 0.5, 1.0, 0.5])
    ok = robot.check_configuration([np.cos(0.3), np.sin(0.3), 0.5, 1.0, 0.5])
    assert ok.shape == (5,)


def test_case7_zero_quaternion_is_refused():
    import pinocchio as pin

    model = pin.Model()
    model.addJoint(0, pin.JointModelSpherical(), pin.SE3.Identity(), "ball")
    robot = Robot(model=model, name="ball")
    with pytest.raises(InputError, match=r"joint 'ball' .* unit quaternion"):
        robot.check_configuration([0.0, 0.0, 0.0, 0.0])
    assert robot.check_configuration([0.0, 0.0, 0.0, 1.0])[3] == 1.0


def test_case7_toml_start_outside_the_limits_exit_2(tmp_path):
    scene = paper_toml(tmp_path, {"q0 = [0.5235987755982988,": "q0 = [13.09,"})
    _one_line_error(_cli("run", str(scene), "-c", "hqp"), "joint 'J1' is at 13.09, outside its limits")


def test_existing_scenes_load_with_the_stricter_checks():
    from qpik.scenarios import BUILTIN

    for name in BUILTIN:
        assert load_scenario(name).q0.size > 0


# --------------------------------------------------------------------------- case 22: short representations
def test_case22_scenario_and_robot_print_one_line():
    text = repr(PAPER)
    assert text.startswith("Scenario('paper'") and "\n" not in text and len(text) < 200
    assert "nq=4" in repr(PAPER.robot) and "\n" not in repr(PAPER.robot)
    assert json.dumps(str(PAPER))  # printable


# --------------------------------------------------------------------------- case 8: the QP backend guard
class _Broken(DaqpSolver):
    """A real daqp backend whose answer is replaced by ``answer(self, x)``, x being daqp's own solution."""

    answer = staticmethod(lambda solver, x: x)

    def solve(self, H, g, A, lo, up, lb, ub):
        sol = DaqpSolver.solve.__wrapped__(self, H, g, A, lo, up, lb, ub)
        out = type(self).answer(self, sol.x)
        return out if not isinstance(out, np.ndarray | list) else dataclasses.replace(sol, x=out)


BROKEN_ANSWERS = {
    "None": (lambda s, x: None, "returned NoneType, not a Solution"),
    "a list": (lambda s, x: x.tolist(), "an x of type list"),
    "integers": (lambda s, x: np.zeros(s.n, dtype=int), "an x of type ndarray int64"),
    "wrong shape": (lambda s, x: np.zeros(s.n + 1), "expected ("),
    "1e300": (lambda s, x: np.full(s.n, 1e300), "outside its box"),
    "5x the velocity limit": (lambda s, x: np.full(s.n, 5 * 10.0 * PAPER.dt), "outside its box"),
    "a violated row": (lambda s, x: np.full(s.n, 0.05), "row 0 = 0.1 outside [-inf, 0.01]"),
    "unknown status": (lambda s, x: Solution(x, "solved!", 1, 0.0, s.name, s.path), "unknown status 'solved!'"),
}


def _broken_backend(case):
    answer, _ = BROKEN_ANSWERS[case]
    return type(f"Broken{case.title().replace(' ', '')}", (_Broken,), {"answer": staticmethod(answer)})


@pytest.mark.parametrize("case", sorted(BROKEN_ANSWERS))
def test_case8_a_broken_backend_answer_is_a_failed_solution(case):
    """A box |x| ≤ 0.1 and one row x₀ + x₁ ≤ 0.01 (x = (0.05, 0.05) keeps the box and breaks the row)."""
    n, m = 2, 1
    H, g = np.eye(n), -np.array([0.05, 0.05])
    A, lo, up = np.array([[1.0, 1.0]]), np.array([-np.inf]), np.array([0.01])
    lb, ub = np.full(n, -0.1), np.full(n, 0.1)
    sol = _broken_backend(case)(n, m).solve(H, g, A, lo, up, lb, ub)
    message = BROKEN_ANSWERS[case][1]
    assert sol.status == "failed" and not sol.ok
    assert np.array_equal(sol.x, np.zeros(n)) and sol.x.dtype == float
    assert message in sol.message, sol.message


def test_case8_daqp_itself_passes_the_guard():
    sol = DaqpSolver(2, 1).solve(
        np.eye(2), -np.array([0.05, 0.05]), np.array([[1.0, 1.0]]), np.array([-np.inf]), np.array([0.01]),
        np.full(2, -0.1), np.full(2, 0.1),
    )  # fmt: skip
    assert sol.status == "optimal" and sol.message == ""
    np.testing.assert_allclose(sol.x, [0.005, 0.005], atol=1e-9)


@pytest.mark.parametrize("case", ["None", "5x the velocity limit", "1e300"])
def test_case8_qp_step_with_a_broken_backend_fails_with_zero_step(monkeypatch, case):
    from qpik.problem import weighted as weighted_module
    from qpik.state import KinematicState

    backend = _broken_backend(case)
    monkeypatch.setattr(weighted_module, "make_solver", lambda name, n, m: backend(n, m))
    controller = make_controller("qp", PAPER)
    state = KinematicState(PAPER.robot, PAPER.q0)
    controller.reset(state)
    result = controller.step(state, PAPER.path.reference(1))
    assert result.status == "failed" and result.message
    np.testing.assert_array_equal(result.dq, 0.0)


def test_case8_clarabel_agrees_with_daqp_on_hqp():
    """hqp on paper (60 samples) with clarabel: the statuses of daqp, no false 'infeasible' failed steps
    (clarabel's AlmostSolved on the nearly degenerate slack levels is kept as 'inaccurate' and checked)."""
    pytest.importorskip("clarabel")
    scene = PAPER.with_settings({"samples": 60})
    runs = {s: simulate(make_controller("hqp", scene, solver=s), scene) for s in ("daqp", "clarabel")}
    statuses = {s: dict(zip(*np.unique(t.status, return_counts=True), strict=True)) for s, t in runs.items()}
    assert "failed" not in statuses["clarabel"], statuses
    assert statuses["clarabel"] == statuses["daqp"]
    np.testing.assert_allclose(runs["clarabel"].x, runs["daqp"].x, atol=1e-6)


# --------------------------------------------------------------------------- case 2: the motion between samples
INTRUDER = '\n[[obstacles]]\ntype = "circle"\nname = "i"\ncenter = [1.0, 9.0]\nradius = 0.3\nvelocity = [0.0, -200.0]\n'


def _run_json(*args):
    proc = _cli(*args, "--json", "-")
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout[proc.stdout.index("{") :])


def test_case2_a_fast_obstacle_through_the_arm_between_samples_is_a_penetration(tmp_path):
    """The issue's example: a circle falling at 200 m/s (2 m per sample) through the paper arm; the samples
    are clear, the motion between samples 2 and 3 is 0.30 m deep: qp is no longer a success."""
    scene = paper_toml(tmp_path, append=INTRUDER)
    r = _run_json("run", str(scene), "-c", "qp", "--set", "samples=60", "--set", "tolerance=10")
    assert r["penetration_steps"] == 0 and r["min_clearance_links"] > 0
    assert r["swept_penetration_steps"] >= 1
    assert r["min_clearance_swept"] < -0.25
    assert r["success"] is False and r["first_failure_step"] == 3
    assert "passes through an obstacle between samples 2 and 3" in r["failure_reason"]


def _link_measure(scenario):
    from qpik.distances import DistanceModel
    from qpik.state import KinematicState

    model = DistanceModel(scenario.links, scenario.obstacles)
    state = KinematicState(scenario.robot, scenario.q0)

    def measure(q, obstacles):
        model.set_obstacles(obstacles)
        state.update(q)
        return model.evaluate(state, with_rows=False).per_body_min(len(model.body_names))

    return model, measure


def test_case2_a_large_joint_step_through_a_static_obstacle_is_found():
    """J1 turns by 0.6 rad in one step; a small circle sits where link 2 is half-way: both samples are clear,
    the sub-sampled motion is not. Without the circle the same step is clear."""
    from qpik.simulation import motion_factors, swept_clearances

    robot = PAPER.robot
    q0, q1 = PAPER.q0, PAPER.q0 + np.array([0.6, 0.0, 0.0, 0.0])
    probe = dataclasses.replace(PAPER, obstacles=())
    from qpik.state import KinematicState

    mid = KinematicState(robot, 0.5 * (q0 + q1))
    a, b = mid.joint_placement(2).translation, mid.joint_placement(3).translation
    blob = Circle("blob", center=tuple(0.5 * (a + b))[:2], radius=0.1)
    scene = dataclasses.replace(probe, obstacles=(blob,))
    model, measure = _link_measure(scene)
    c0, c1 = measure(q0, (blob,)), measure(q1, (blob,))
    assert c0.min() > 0 and c1.min() > 0
    extents = {s.joint: max(np.linalg.norm(s.a), np.linalg.norm(s.b)) for s in model.segments}
    factors = motion_factors(robot.model, extents, np.array([q0, q1]))
    swept = swept_clearances(measure, robot.model, q0, q1, (blob,), PAPER.dt, c0, c1, factors)
    assert swept.min() < -0.09
    far = Circle("far", center=(50.0, 50.0), radius=0.1)
    c0, c1 = measure(q0, (far,)), measure(q1, (far,))
    assert np.array_equal(swept_clearances(measure, robot.model, q0, q1, (far,), PAPER.dt, c0, c1, factors),
                          np.minimum(c0, c1))  # fmt: skip


def test_case2_an_ordinary_run_has_no_swept_penetration():
    """On the paper's qp run the swept clearance equals the sampled one to within the motion of a step,
    and no step is a swept penetration."""
    traj = simulate(make_controller("qp", PAPER), PAPER, steps=120)
    swept = traj.swept_clearance_per_link.min(axis=1)[1:]
    ends = np.minimum(traj.clearance_links[:-1], traj.clearance_links[1:])
    assert np.all(swept <= ends) and np.all(swept > ends - 0.01)
    from qpik.metrics import compute_metrics

    assert compute_metrics(traj).swept_penetration_steps == 0


# --------------------------------------------------------------------------- cases 4, 5: below d_s, beyond v_max
def test_case4_samples_below_the_safety_distance_are_reported():
    r = _run_json("run", "paper", "-c", "qp", "--set", "samples=60", "--set", "tolerance=1")
    d_s = r["params"]["d_s"]
    assert r["min_clearance_links"] < d_s - 1e-3
    assert r["below_safety_steps"] >= 1 and 1 <= r["first_below_safety_step"] <= 60
    from qpik.metrics import compute_metrics

    scene = PAPER.with_settings({"samples": 60, "tolerance": 1})
    traj = simulate(make_controller("qp", scene), scene)
    below = np.flatnonzero(traj.clearance_links[1:] < d_s - 1e-3) + 1
    m = compute_metrics(traj)
    assert (m.below_safety_steps, m.first_below_safety_step) == (below.size, below[0])
    assert compute_metrics(simulate(make_controller("pinv", PAPER), PAPER, steps=5)).below_safety_steps is None


def test_case5_steps_beyond_the_velocity_limits_are_counted():
    r = _run_json("run", "paper", "-c", "gpm", "--set", "samples=10")
    assert r["over_velocity_steps"] == 10 and r["max_velocity_ratio"] > 1e6
    from qpik.metrics import compute_metrics

    traj = simulate(make_controller("qp", PAPER), PAPER, steps=60)
    v_max = PAPER.robot.v_max
    ratio = (np.abs(np.diff(traj.q, axis=0)) / (v_max * PAPER.dt)).max(axis=1)
    np.testing.assert_allclose(traj.velocity_ratio, ratio, rtol=1e-12)
    m = compute_metrics(traj)
    assert m.over_velocity_steps == np.count_nonzero(ratio > 1 + 1e-6) == 0
    assert m.max_velocity_ratio == pytest.approx(ratio.max())


# --------------------------------------------------------------------------- case 22: orientation error
def test_case22_orientation_error_of_a_pose2d_task():
    """paper-g3 tracks the tool's angle φ = π/2 − Σθ, whose reference is φ(θ0) + α_k: the metric is
    |wrap(φ_ref − φ)| per sample, computed here from q alone."""
    from qpik.metrics import compute_metrics

    g3 = load_scenario("paper-g3")
    traj = simulate(make_controller("qp", g3), g3, steps=80)
    phi = np.pi / 2 - traj.q.sum(axis=1)
    phi_ref = np.pi / 2 - g3.q0.sum() + np.array([g3.path.reference(k).angle for k in range(len(traj.q))])
    expected = np.abs(np.angle(np.exp(1j * (phi_ref - phi))))
    np.testing.assert_allclose(traj.orientation_error, expected, atol=1e-9)
    m = compute_metrics(traj)
    assert m.orientation_error_max == pytest.approx(expected[1:].max())
    assert m.orientation_error_rms == pytest.approx(np.sqrt(np.mean(expected[1:] ** 2)))
    assert compute_metrics(simulate(make_controller("qp", PAPER), PAPER, steps=5)).orientation_error_max is None


# --------------------------------------------------------------------------- case 23: self pairs
def _pair_links(robot, pairs):
    objs = robot.collision_model.geometryObjects
    return {frozenset((objs[i].name, objs[j].name)) for i, j in pairs}


def test_case23_self_pairs_no_free_joint_can_change_are_dropped():
    """On the UR5, pinning the shoulder-lift and elbow joints (equal lower and upper limits) makes the
    shoulder link and the forearm one rigid body: their pair goes; pairs across a free joint stay."""
    import pinocchio as pin

    from qpik.collision import self_collision_pairs

    robot = load_scenario("ur5-box").robot
    free = _pair_links(robot, self_collision_pairs(robot))
    model = pin.Model(robot.model)
    for name in ("shoulder_lift_joint", "elbow_joint"):
        i = model.joints[model.getJointId(name)].idx_q
        model.lowerPositionLimit[i] = model.upperPositionLimit[i] = 0.0
    pinned = _pair_links(robot, self_collision_pairs(dataclasses.replace(robot, model=model)))
    gone = free - pinned
    assert gone == {frozenset(("shoulder_link_0", "forearm_link_0"))}, gone
    assert frozenset(("base_link_0", "forearm_link_0")) in pinned  # the pan joint still moves them


def test_case23_pairs_within_names_the_self_pairs_closer_than_a_distance():
    from qpik.state import KinematicState

    ur5 = load_scenario("ur5-box")
    model = ur5.link_distances()
    state = KinematicState(ur5.robot, ur5.q0)
    d = dict(zip(model.names, model.evaluate(state, with_rows=False).d, strict=True))
    self_d = {name: d[name] for name in model.self_pairs}
    closest = min(self_d, key=self_d.get)
    assert model.pairs_within(state, self_d[closest] + 1e-9) == [closest]
    assert model.pairs_within(state, -1.0) == []
    assert sorted(model.pairs_within(state, 100.0)) == sorted(model.self_pairs)
    with pytest.raises(InputError, match="finite number of metres"):
        model.pairs_within(state, float("nan"))
