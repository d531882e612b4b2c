"""Rows that cannot be enforced, limits of another robot, joint limits past their range, the relaxation's size,
and user terms' arrays converted or refused (qpik.problem)."""

from __future__ import annotations

import math

import coal
import numpy as np
import pinocchio as pin
import pytest

from qpik import KinematicState, Level, Problem, Robot
from qpik.constraints import Bounds, Constraint, Inequality, JointPositionLimits, VelocityDamper, VelocityLimits
from qpik.exceptions import InputError
from qpik.geometry import Sphere
from qpik.robot import builtin_urdf
from qpik.scenarios.arms import PANDA_Q0, example_robot_data_dir, panda
from qpik.tasks import FrameTask, PostureTask, Task

ARM = Robot.from_urdf(builtin_urdf("planar4.urdf"))
Q0 = np.radians([30.0, 30.0, 60.0, 30.0])
DT = 0.01


class Cap(Constraint):
    """dq0 ≤ h, with G and h given as the user gives them."""

    def __init__(self, h, G=None):
        self.names, self.h, self.G = ("cap",), h, np.eye(1, 4) if G is None else G

    def evaluate(self, state, dt):
        return Inequality(self.G, np.array([self.h]) if np.isscalar(self.h) else self.h, self.names)


class Box(Constraint):
    def __init__(self, lower, upper):
        self.names, self.lower, self.upper = tuple(f"box{i}" for i in range(4)), lower, upper

    def evaluate(self, state, dt):
        return Bounds(self.lower, self.upper, self.names)


def _posture_problem(*constraints, levels=1):
    task = PostureTask(ARM, Q0 + np.array([0.1, 0, 0, 0]))
    if levels == 1:
        return Problem(ARM, [Level(tasks=[task], constraints=list(constraints))])
    return Problem(ARM, [Level(constraints=list(constraints)), Level(tasks=[task])])


@pytest.mark.parametrize("levels", [1, 2])
def test_a_nan_row_is_refused_not_dropped(levels):
    state = KinematicState(ARM, Q0)
    held = _posture_problem(Cap(0.01), levels=levels).solve(state, DT)
    assert held.status == "ok" and held.dq[0] == pytest.approx(0.01, abs=1e-9)
    for h, G in ((math.nan, None), (0.01, np.array([[math.nan, 0, 0, 0]])), (-math.inf, None)):
        r = _posture_problem(Cap(h, G), levels=levels).solve(state, DT)
        assert r.status == "failed" and not r.dq.any(), (h, G, r)
        assert "cap" in r.message and "cannot be enforced" in r.message and r.conflicts == ("cap",)
    lower = np.full(4, -1.0)
    lower[2] = math.nan
    r = _posture_problem(Box(lower, np.ones(4)), levels=levels).solve(state, DT)
    assert r.status == "failed" and "box2" in r.message and "NaN" in r.message
    # +inf in h is an inactive row, −inf on the free side of a box a free side: both accepted
    free = _posture_problem(Cap(math.inf), Box(np.full(4, -np.inf), np.full(4, np.inf)), levels=levels)
    assert free.solve(state, DT).status == "ok"


def test_a_damper_whose_distances_are_nan_fails_the_step():
    from qpik.collision import CoalDistanceModel

    class NanDistances:
        """A user's distance model that returns NaN distances (the coal model's pairs otherwise)."""

        def __init__(self, model):
            self.model, self.nan = model, False
            self.names, self.body_names = model.names, model.body_names

        @property
        def obstacles(self):
            return self.model.obstacles

        def set_obstacles(self, obstacles):
            self.model.set_obstacles(obstacles)

        def evaluate(self, state, with_rows=True):
            out = self.model.evaluate(state, with_rows=with_rows)
            if self.nan:
                out.d[:] = np.nan
            return out

    robot = panda()
    state = KinematicState(robot, np.array(PANDA_Q0))
    hand = FrameTask(robot, "panda_hand", rows="position")
    hand.set_target_from_state(state)
    distances = NanDistances(CoalDistanceModel(robot, [Sphere("s", (0.3, 0.0, 0.3), 0.05)]))
    damper = VelocityDamper(robot, d_s=0.02, d_infl=0.5, xi=0.04, distances=distances)
    problem = Problem(robot, [Level(tasks=[hand], constraints=[damper])])
    assert problem.solve(state, DT).status == "ok"
    distances.nan = True
    r = problem.solve(state, DT)
    assert r.status == "failed" and not r.dq.any() and "cannot be enforced" in r.message, r


def test_past_a_joint_limit_the_cascade_keeps_the_velocity_limit_and_names_the_joint_limit():
    robot = panda()
    q = np.array(PANDA_Q0)
    q[3] = robot.model.lowerPositionLimit[3] - 0.5
    state = KinematicState(robot, q)
    vmax = robot.model.velocityLimit * DT
    for order in ((JointPositionLimits, VelocityLimits), (VelocityLimits, JointPositionLimits)):
        hand = FrameTask(robot, "panda_hand", rows="position")
        hand.set_target_from_state(state)
        posture = PostureTask(robot, np.array(PANDA_Q0), weight=1e-3, gain=0.1)
        limits = [c(robot) for c in order]
        for levels in ([Level(constraints=limits), Level(tasks=[hand, posture])],
                       [Level(tasks=[hand, posture], constraints=limits)]):  # fmt: skip
            r = Problem(robot, levels).solve(state, DT)
            assert r.status == "relaxed", r
            assert np.max(np.abs(r.dq) / vmax) <= 1 + 1e-6, (order, len(levels), np.abs(r.dq) / vmax)
            assert r.dq[3] == pytest.approx(vmax[3], rel=1e-6)  # back towards the range at full speed
            # the conflict is the joint limit's, whatever the order the limits are listed in
            assert "joint_limit:panda_joint4" in r.conflicts and not any(
                c.startswith("velocity_limit") for c in r.conflicts
            ), (order, r.conflicts)


def test_limits_of_another_robot_are_refused():
    robot = panda()
    xarm = Robot.from_urdf(example_robot_data_dir() / "xarm_description/urdf/xarm7.urdf")
    hand = FrameTask(robot, "panda_hand", rows="position")
    for limits in (VelocityLimits(xarm), JointPositionLimits(xarm)):
        with pytest.raises(InputError, match="built for robot 'UF_ROBOT', not this problem's robot 'panda'"):
            Problem(robot, [Level(tasks=[hand], constraints=[limits])])
    again = Robot.from_urdf(builtin_urdf("planar4.urdf"))  # a second load of the same description
    with pytest.raises(InputError, match="two loads of one robot description"):
        Problem(ARM, [Level(tasks=[PostureTask(ARM, Q0)], constraints=[VelocityLimits(again)])])
    problem = Problem(ARM, [Level(tasks=[PostureTask(ARM, Q0)])])
    with pytest.raises(InputError, match="two loads of one robot description"):
        problem.solve(KinematicState(again, Q0), DT)


def test_the_relaxation_gives_slacks_to_the_rows_that_may_bind_only():
    """One pair inside its safety distance among many far obstacles: the relaxed QP has the active rows only."""
    robot = panda()
    state = KinematicState(robot, np.array(PANDA_Q0))
    hp = state.frame_position(robot.frame_id("panda_hand"))
    rng = np.random.default_rng(0)
    far = [Sphere(f"s{i}", tuple(hp + rng.uniform(1.5, 3.0, 3) * rng.choice([-1, 1], 3)), 0.05) for i in range(60)]
    damper = VelocityDamper(robot, obstacles=[*far, Sphere("in", tuple(hp), 0.03)], d_s=0.02, d_infl=0.10, xi=0.04)
    hand = FrameTask(robot, "panda_hand", rows="pose")
    hand.set_target_from_state(state)
    problem = Problem(robot, [Level(tasks=[hand], constraints=[damper, VelocityLimits(robot)])])
    r = problem.solve(state, DT)
    assert r.status == "relaxed" and any(c.endswith("/in") for c in r.conflicts)
    qp = problem.inspect(state, DT)
    active = int(np.count_nonzero(np.isfinite(qp.upper)))
    assert 0 < active < len(qp.upper) // 10  # most rows are inactive (h = +inf)
    soft = problem._layout._soft[False]
    assert soft.rows == active  # one slack per row that may bind, none for the inactive ones


def test_user_terms_arrays_are_converted_or_refused_by_name():
    state = KinematicState(ARM, Q0)

    class Aim(Task):
        def __init__(self, e, J):
            self.name, self.dim, self.e, self.J = "aim", 2, e, J

        def error(self, state):
            return self.e

        def jacobian(self, state):
            return self.J

    J = np.eye(2, 4)
    reference = Problem(ARM, [Level(tasks=[Aim(np.array([0.01, 0.02]), J)])]).solve(state, DT).dq
    e0 = np.array([0.01, 0.02])
    for e, Jx in (([0.01, 0.02], J), (e0.astype(np.float32), J.astype(np.float32)), (e0, J.astype(int)),
                  (e0, np.asfortranarray(np.eye(4)[:2]))):  # fmt: skip
        dq = Problem(ARM, [Level(tasks=[Aim(e, Jx)])]).solve(state, DT).dq
        np.testing.assert_allclose(dq, reference, rtol=1e-6, atol=1e-9)
    with pytest.raises(InputError, match=r"task 'aim': error.*complex"):
        Problem(ARM, [Level(tasks=[Aim(np.array([0.01, 0.02j]), J)])]).solve(state, DT)
    # an inequality given as lists, or with integer G: converted; one that widens after layout: refused
    for G in ([[1, 0, 0, 0]], np.eye(1, 4, dtype=int)):
        for levels in (1, 2):
            r = _posture_problem(Cap(0.01, G), levels=levels).solve(state, DT)
            assert r.status == "ok" and r.dq[0] == pytest.approx(0.01, abs=1e-9), (G, levels, r)
    for others in ((), (Cap(1.0),)):
        cap = Cap(0.01)
        if others:
            others[0].names = ("other",)
        problem = _posture_problem(cap, *others)
        problem.solve(state, DT)
        cap.G = np.eye(1, 5)
        with pytest.raises(InputError, match=r"constraint Cap.*G has shape \(1, 5\), expected \(1, 4\)"):
            problem.solve(state, DT)
    with pytest.raises(InputError, match="Bounds lower holds complex"):
        _posture_problem(Box(np.full(4, -1j), np.ones(4))).solve(state, DT)


def test_a_zero_row_that_excludes_zero_is_never_reported_met():
    """daqp reports success from a warm start with 0·Δq ≤ −0.04 among its rows (and every other row then
    violated too); the guard checks its rows and box, and the problem relaxes the row instead."""
    from qpik.solvers import make_solver

    solver = make_solver("daqp", 4, 3)
    solver.declare_equalities(np.zeros(3, dtype=bool))
    H, g, lo, lb, ub = np.eye(4), np.full(4, -0.1), np.full(3, -np.inf), -np.ones(4), np.ones(4)
    A, up = np.eye(3, 4), np.array([0.01, 1.0, 1.0])
    for _ in range(3):
        assert solver.solve(H, g, A, lo, up, lb, ub).ok
    A[1], up[1] = 0.0, -0.04
    sol = solver.solve(H, g, A, lo, up, lb, ub)
    assert not sol.ok or np.all(A @ sol.x <= up + 1e-6), (sol.status, A @ sol.x - up)
    state = KinematicState(ARM, Q0)
    cap = Cap(0.01)
    problem = _posture_problem(cap, VelocityLimits(ARM))
    for _ in range(3):
        assert problem.solve(state, DT).status == "ok"
    cap.G, cap.h = np.zeros((1, 4)), -0.04
    r = problem.solve(state, DT)
    assert r.status == "relaxed" and r.conflicts == ("cap",), r


def test_hand_on_path_clearance_measures_each_sample_afresh():
    """A coal DistanceResult reused after a penetrating call keeps its stale minimum (coal 3.0.3): the function
    gives, at every sample, the distance a fresh result gives."""
    from qpik.collision import obstacle_shape
    from qpik.studies.campaign.panda import draw, hand_on_path_clearance, problem_scenario

    problem = draw(7, 25)  # a reused result is wrong by up to 79 mm per call on this path
    out = hand_on_path_clearance(problem)
    assert (out < 0).any()  # the fingers cross the sphere on this path: penetrating calls happen
    robot = panda()
    model, geometry = robot.model, robot.collision_model
    data, gdata = model.createData(), geometry.createData()
    pin.framesForwardKinematics(model, data, np.array(PANDA_Q0))
    pin.updateGeometryPlacements(model, data, geometry, gdata)
    hand = robot.frame_id("panda_hand")
    start, joint = data.oMf[hand], model.frames[hand].parentJoint
    rigid = [(o.geometry, start.actInv(gdata.oMg[g])) for g, o in enumerate(geometry.geometryObjects)
             if o.parentJoint == joint]  # fmt: skip
    sphere, at = obstacle_shape(Sphere("sphere", center=np.array(problem.sphere_center), radius=problem.sphere_radius))
    path = problem_scenario(problem).path
    request = coal.DistanceRequest()
    for k in range(len(out)):
        position, rotation = path.at(float(k))
        placed = pin.SE3(rotation @ start.rotation, position)
        fresh = min(coal.distance(s, placed * o, sphere, at, request, coal.DistanceResult()) for s, o in rigid)
        assert out[k] == pytest.approx(fresh, abs=1e-12), k


def test_the_paper_methods_refuse_a_bad_dt():
    from qpik.presets import make_controller
    from qpik.scenarios import load_scenario

    paper = load_scenario("paper")
    state = KinematicState(paper.robot, paper.q0)
    for name in ("pinv", "gpm", "ejm-newton"):
        method = make_controller(name, paper).method
        method.task.set_target(position=paper.path.reference(1).position)
        for dt in (-0.01, 0.0, math.nan, math.inf, True):
            with pytest.raises(InputError, match="dt must be a positive number of seconds"):
                method.solve(state, dt)


def test_dask_missing_gives_the_documented_hint(monkeypatch):
    import sys

    from qpik.studies.parallel import run_tasks

    monkeypatch.setitem(sys.modules, "dask.distributed", None)  # import dask.distributed fails
    with pytest.raises(InputError, match=r"--scheduler needs dask.distributed.*pip install 'qpik\[dask\]'"):
        run_tasks(abs, [1, 2], lambda t, m: 0, scheduler="tcp://127.0.0.1:1")
