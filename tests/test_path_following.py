"""Path following: the path task's progress variable, in a user's loop and in the presets."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from qpik import KinematicState, Level, Problem, Robot
from qpik.constraints import Constraint, Inequality, JointPositionLimits, VelocityLimits
from qpik.exceptions import InputError
from qpik.metrics import compute_metrics
from qpik.paths import CirclePath, WaypointsPath
from qpik.robot import builtin_urdf
from qpik.runs import parameter_names, prepare_run
from qpik.simulation import path_distances, simulate
from qpik.tasks import FrameTask, PathTask, PostureTask

PLANAR = Robot.from_urdf(builtin_urdf("planar4.urdf"))
Q0 = np.radians([30.0, 30.0, 60.0, 30.0])
DT = 0.01


def _start():
    return KinematicState(PLANAR, Q0).frame_placement(PLANAR.frame_id("M_E")).translation.copy()


class Freeze(Constraint):
    """Δq = 0 during the cycles ``blocked`` (a user's constraint that holds the arm still)."""

    def __init__(self, blocked):
        self.blocked, self.cycle = blocked, 0
        self.names = tuple(f"freeze:{i}:{s}" for s in ("up", "down") for i in range(4))

    def evaluate(self, state, dt):
        G = np.vstack([np.eye(4), -np.eye(4)])
        h = np.zeros(8) if self.cycle in self.blocked else np.full(8, np.inf)
        return Inequality(G, h, self.names)


@pytest.mark.parametrize(
    "path",
    [
        CirclePath(center=[1.0, 2.0, 0.5], radius=0.7, normal=[0.2, 0.3, 1.0], samples=90, rotates=True),
        WaypointsPath(points=[[0, 0, 0], [1, 0, 0], [1, 1, 0.5]], samples=50),
    ],
)
def test_the_path_derivatives_match_finite_differences(path):
    for s in (0.3, 7.7, 21.4, path.samples - 0.6):
        h = 1e-6
        dp = (path.at(s + h)[0] - path.at(s - h)[0]) / (2 * h)
        R1, R0 = path.at(s + h)[1], path.at(s - h)[1]
        omega = pin.log3(R1 @ R0.T) / (2 * h)
        dp_exact, omega_exact = path.rate(s)
        np.testing.assert_allclose(dp, dp_exact, atol=1e-7)
        np.testing.assert_allclose(omega, omega_exact, atol=1e-7)
    for k in (0, 1, path.samples // 2, path.samples):  # a whole progress is the sample's reference, exactly
        assert np.array_equal(path.at(float(k))[0], path.reference(k).position)


def test_with_nothing_in_the_way_the_path_run_is_the_trajectory_run():
    path = CirclePath(center=[2 * np.sqrt(3), 2.0, 0.0], radius=2.0, samples=120, arc=np.pi / 2)
    for kind in ("weighted", "cascade"):
        tool, follow = FrameTask(PLANAR, "M_E", rows="position2d"), PathTask(PLANAR, "M_E", path, rows="position2d")

        def levels(task, kind=kind):
            limits = [JointPositionLimits(PLANAR), VelocityLimits(PLANAR)]
            if kind == "weighted":
                return [Level(tasks=[task], constraints=limits)]
            return [Level(constraints=limits), Level(tasks=[task])]

        clock, along = Problem(PLANAR, levels(tool)), Problem(PLANAR, levels(follow))
        a, b = KinematicState(PLANAR, Q0), KinematicState(PLANAR, Q0)
        for k in range(1, path.samples + 1):
            tool.set_target(position=path.reference(k).position)
            ra = clock.solve(a, DT)
            rb = follow.step(along, b, DT)
            assert not follow.free and follow.sigma(rb) == 0.0  # the clock's step
            assert abs(rb.aux[follow.name][0]) < 1e-15
            follow.advance(rb)
            a.update(pin.integrate(PLANAR.model, a.q, ra.dq))
            b.update(pin.integrate(PLANAR.model, b.q, rb.dq))
            np.testing.assert_allclose(b.q, a.q, atol=1e-9)
        assert follow.completed and follow.s == path.samples


def test_a_blocked_arm_makes_the_reference_wait_and_the_run_still_completes():
    start = _start()
    path = WaypointsPath(points=[start, start + np.array([-0.6, 0.4, 0.0])], samples=60)
    follow = PathTask(PLANAR, "M_E", path, rows="position2d")
    freeze = Freeze(blocked=range(15, 35))
    problem = Problem(PLANAR, [Level(tasks=[follow], constraints=[freeze, VelocityLimits(PLANAR)])])
    state = KinematicState(PLANAR, Q0)
    behind, cycles, xs = 0.0, 0, []
    while not follow.completed and cycles < 2 * path.samples:
        cycles += 1
        freeze.cycle = cycles
        s_before = follow.s
        result = follow.step(problem, state, DT)
        mu, sigma = float(result.aux[follow.name][0]), follow.sigma(result)
        lower, upper = follow.aux_bounds()
        assert lower[0] - 1e-12 <= mu <= upper[0] + 1e-12  # the progress within its bounds
        assert s_before - 1e-12 <= follow.goal + sigma <= s_before + follow.catch_up + 1e-12
        follow.advance(result)
        assert follow.s >= s_before  # never back
        behind = max(behind, cycles - follow.s)
        state.update(pin.integrate(PLANAR.model, state.q, result.dq))
        xs.append(state.frame_placement(PLANAR.frame_id("M_E")).translation.copy())
    assert follow.completed and cycles < 2 * path.samples
    assert behind > 10  # held still for 20 cycles, the reference waited
    assert cycles >= path.samples  # caught up (at most κ = 2 samples per cycle) after the wait
    assert path_distances(path, np.array(xs)).max() < 2e-3  # the hand stayed on the path


def test_the_presets_follow_the_path_on_the_paper_scene_as_they_track_it():
    runs = {}
    for follow in ("trajectory", "path"):
        scenario, controller = prepare_run("paper", "qp", None, {"follow": follow})
        runs[follow] = compute_metrics(simulate(controller, scenario)).to_dict()
    a, b = runs["trajectory"], runs["path"]
    assert b["follow"] == "path" and b["path_completed"] and b["completion_ratio"] == 1.0 and b["lag_max"] == 0.0
    assert abs(a["joint_path_length"] - b["joint_path_length"]) < 1e-9
    assert b["contour_error_max"] <= b["tracking_error_max"] + 1e-12  # the distance to the path, not to a point
    assert a["follow"] == "trajectory" and a["path_completed"]


def test_follow_path_is_refused_where_it_does_not_apply():
    with pytest.raises(InputError, match="tracks the clock"):
        prepare_run("paper", "gpm", None, {"follow": "path"})
    with pytest.raises(InputError, match="tracks the clock"):
        prepare_run("paper", "ejm-newton", None, {"max_lag": "2"})
    assert prepare_run("paper", "gpm", None, {"follow": "trajectory"}).controller.path_task is None
    # a setting "for every controller that has it" (compare, campaigns) reaches only qp and hqp
    assert "follow" in parameter_names("qp") and "follow" in parameter_names("hqp")
    assert "follow" not in parameter_names("gpm") and "catch_up" not in parameter_names("pinv")
    with pytest.raises(InputError, match="follow mode"):
        prepare_run("paper", "qp", None, {"follow": "spline"})
    # kinematics=planar (the fused evaluator required) follows the path as the default layout does
    planar = prepare_run("paper", "qp", None, {"follow": "path", "kinematics": "planar"})
    auto = prepare_run("paper", "qp", None, {"follow": "path"})
    a, b = simulate(planar.controller, planar.scenario, steps=40), simulate(auto.controller, auto.scenario, steps=40)
    assert planar.controller.method.fused is not None
    np.testing.assert_allclose(a.q, b.q, rtol=0, atol=1e-12)
    with pytest.raises(InputError, match="catch_up"):
        prepare_run("paper", "hqp", None, {"follow": "path", "catch_up": "0.5"})
    with pytest.raises(InputError, match="start_rotation"):
        PathTask(PLANAR, "M_E", WaypointsPath(points=[[0, 0, 0], [1, 0, 0]]), rows="pose")


def test_a_path_run_saves_its_progress(tmp_path):
    scenario, controller = prepare_run("paper", "qp", None, {"follow": "path", "samples": "40"})
    traj = simulate(controller, scenario)
    saved = type(traj).load(traj.save(tmp_path / "run.npz"))
    assert saved.follow == "path" and saved.nominal_steps == 40 and saved.dt == scenario.dt
    np.testing.assert_array_equal(saved.progress, traj.progress)
    np.testing.assert_array_equal(saved.contour_error, traj.contour_error)
    assert len(saved.progress) == len(saved.q) and saved.progress[0] == 0.0
    assert np.all(np.diff(saved.progress) >= 0)  # the progress never goes back


def test_stop_on_failure_judges_a_path_run_by_its_contour_error():
    """A tolerance between the run's contour error (102.3 mm, going around the sphere) and its tracking error
    against the moving reference (104.4 mm): the run goes on and succeeds, judged by the distance to the path."""
    scenario, controller = prepare_run("panda-sphere", "qp", None, {"follow": "path", "tolerance": "0.1033"})
    traj = simulate(controller, scenario, stop_on_failure=True)
    m = compute_metrics(traj)
    assert m.path_completed and m.success and traj.stop_reason == ""
    assert m.tracking_error_max > scenario.tolerance > m.contour_error_max  # judged by the distance to the path


class StackedPosture(PostureTask):
    """A posture whose rows are stacked like any task's (its Jacobian not declared constant)."""

    constant_jacobian = False


def test_the_padded_layout_folds_the_posture_and_compiles_the_box_without_changing_the_step(monkeypatch):
    """With a progress variable, the weighted level folds a posture into the Δq block of H and keeps the
    compiled joint box: the steps equal those of the posture stacked as rows and of the generic box."""
    start = _start()
    path = WaypointsPath(points=[start, start + np.array([-0.6, 0.4, 0.0])], samples=60)

    def problem(posture_type):
        follow = PathTask(PLANAR, "M_E", path, rows="position2d", contour_weight=2.0)
        posture = posture_type(PLANAR, Q0 + 0.2, weight=0.05, gain=0.5)
        limits = [Freeze(blocked=range(10, 20)), JointPositionLimits(PLANAR), VelocityLimits(PLANAR)]
        return follow, Problem(PLANAR, [Level(tasks=[follow, posture], constraints=limits)])

    folded, stacked = problem(PostureTask), problem(StackedPosture)
    state = KinematicState(PLANAR, Q0)
    terms = folded[1]._ready(state, DT).terms
    assert [s.folds for s in terms.identity_tasks] == [4] and terms._box_source is not None
    assert not stacked[1]._ready(state, DT).terms.identity_tasks
    behind = 0.0
    for k in range(1, 40):
        for _, p in (folded, stacked):
            p.levels[0].constraints[0].cycle = k
        a = folded[0].step(folded[1], state, DT)
        b = stacked[0].step(stacked[1], state, DT)
        np.testing.assert_allclose(a.dq, b.dq, rtol=0, atol=1e-12)
        np.testing.assert_allclose(a.aux[folded[0].name], b.aux[stacked[0].name], rtol=0, atol=1e-12)
        assert folded[0].free == stacked[0].free
        folded[0].advance(a)
        stacked[0].advance(b)
        behind = max(behind, folded[0].cycle - folded[0].s)
        state.update(pin.integrate(PLANAR.model, state.q, a.dq))
    assert behind > 5  # the reference waited while the arm was held, with the progress free
    # the compiled box over [Δq; μ] is the generic intersection's
    lo, hi, outside = (x.copy() if isinstance(x, np.ndarray) else x for x in terms.box(state, DT))
    monkeypatch.setattr(terms, "_box_source", None)
    glo, ghi, goutside = terms.box(state, DT)
    np.testing.assert_array_equal(lo, glo)
    np.testing.assert_array_equal(hi, ghi)
    assert outside == goutside and lo.shape == (5,)


def test_the_fused_planar_evaluator_carries_the_progress_column():
    """On the paper's arm a path task runs on the fused planar evaluator (its frame task's J and e, the
    dampers' rows, padded over [Δq; μ]): the motion is the general path's to 1e-10."""
    runs = []
    for fuse in (True, False):
        scene, controller = prepare_run("paper", "qp", None, {"follow": "path", "contour_weight": 2.0})
        controller.method.fuse = fuse
        traj = simulate(controller, scene)
        runs.append((traj, controller.method.fused))
    (fused, evaluator), (general, none) = runs
    assert evaluator is not None and none is None
    np.testing.assert_allclose(fused.q, general.q, rtol=0, atol=1e-10)
    np.testing.assert_allclose(fused.progress, general.progress, rtol=0, atol=1e-9)
    assert fused.clearance_links.min() > 0.0


@pytest.mark.parametrize("weights", [(1.0, 1.0), (4.0, 4.0), (1.0, 3.0)])
def test_the_path_task_hands_its_rows_to_the_level_as_its_jacobian_and_error_give_them(weights):
    """PathTask.rows (its own buffers, the layout's hot path) gives jacobian() and error() exactly, across aims;
    CirclePath.frame_at gives at() and rate() exactly."""
    robot = Robot.from_urdf(builtin_urdf("planar4.urdf"))
    path = CirclePath(center=(2 * np.sqrt(3), 2.0, 0.0), radius=2.0, samples=90, arc=np.pi / 2)
    task = PathTask(robot, "M_E", path, rows="position2d", contour_weight=weights[0], lag_weight=weights[1])
    state = KinematicState(robot, np.radians([30.0, 30.0, 60.0, 30.0]))
    for goal in (0.0, 3.5, 17.0, 60.25):
        task._aim(goal)
        J, e = task.rows(state)
        np.testing.assert_array_equal(J, task.jacobian(state))
        np.testing.assert_array_equal(e, task.error(state))
        position, rotation, dp, omega = path.frame_at(goal)
        np.testing.assert_array_equal(position, path.at(goal)[0])
        np.testing.assert_array_equal(dp, path.rate(goal)[0])
        np.testing.assert_array_equal(rotation, path.at(goal)[1])
        np.testing.assert_array_equal(omega, path.rate(goal)[1])
