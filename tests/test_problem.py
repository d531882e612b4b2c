"""The composable problem: tasks and constraints as objects, any of them at any level, solved in a user's loop."""

from __future__ import annotations

import json
import subprocess
import sys

import cascade_oracle as oracle
import numpy as np
import pinocchio as pin
import pytest
import qpsolvers

from qpik import KinematicState, Level, Problem, Robot
from qpik.constraints import Constraint, Inequality, JointPositionLimits, VelocityDamper, VelocityLimits
from qpik.exceptions import InputError
from qpik.geometry import Circle, Sphere
from qpik.problem import terms as terms_module
from qpik.robot import builtin_urdf
from qpik.runs import prepare_run
from qpik.scenarios.arms import PANDA_Q0, panda
from qpik.simulation import simulate
from qpik.tasks import ROWS, DistancePotentialTask, FrameTask, PostureTask, Task

PLANAR = Robot.from_urdf(builtin_urdf("planar4.urdf"))
Q0 = np.radians([30.0, 30.0, 60.0, 30.0])
C = np.array([2 * np.sqrt(3), 2.0])
CIRCLE = Circle("c0", center=C, radius=1.0)
DT = 0.01
PANDA_Q = np.array(PANDA_Q0)


class Wall(Constraint):
    """The tool's y stays below a wall: J_y Δq ≤ y_wall − y [m] (a user's constraint)."""

    def __init__(self, robot, y_wall=3.6):
        self.robot, self.y_wall = robot, y_wall
        self.frame = robot.frame_id("M_E")
        self.names = ("wall:tool_y",)

    def evaluate(self, state, dt):
        J = pin.getFrameJacobian(state.model, state.data, self.frame, pin.LOCAL_WORLD_ALIGNED)[1:2]
        return Inequality(J, np.array([self.y_wall - state.data.oMf[self.frame].translation[1]]), self.names)


class JointTarget(Task):
    """Joint 1 towards a value [rad] (a user's task: dim, name, error, jacobian and nothing else)."""

    def __init__(self, value=0.6):
        self.dim, self.name, self.value = 1, "j1", value

    def error(self, state):
        return np.array([self.value - state.q[0]])

    def jacobian(self, state):
        J = np.zeros((1, 4))
        J[0, 0] = 1.0
        return J


def _hard():
    return [
        VelocityDamper(PLANAR, [CIRCLE], d_s=0.05, d_infl=0.3, xi=0.25),
        JointPositionLimits(PLANAR),
        VelocityLimits(PLANAR),
    ]


def _tool(k=1):
    task = FrameTask(PLANAR, "M_E", rows="position2d")
    th = 2 * np.pi * k / 360
    task.set_target(position=[C[0] + 2 * np.cos(th), C[1] + 2 * np.sin(th), 0.0])
    return task


def _fd(f, q, model, eps=1e-6):
    cols = []
    for i in range(model.nv):
        d = np.zeros(model.nv)
        d[i] = eps
        cols.append((f(pin.integrate(model, q, d)) - f(pin.integrate(model, q, -d))) / (2 * eps))
    return np.array(cols).T


# ----------------------------------------------------------------------------- Jacobians against finite differences
@pytest.mark.parametrize("rows", sorted(ROWS))
def test_frame_task_jacobian_matches_finite_differences(rows):
    robot = panda()
    rng = np.random.default_rng(1)
    task = FrameTask(robot, "panda_hand", rows=rows)
    task.set_target(position=[0.3, 0.1, 0.5], rotation=pin.rpy.rpyToMatrix(0.1, 0.2, 0.3))
    fid = robot.frame_id("panda_hand")
    state = KinematicState(robot)
    for _ in range(3):
        q = PANDA_Q + rng.uniform(-0.5, 0.5, 7)
        state.update(q)
        J = task.jacobian(state)
        M = state.frame_placement(fid).copy()

        def motion(qq, R0=M.rotation):
            P = KinematicState(robot, qq).frame_placement(fid)
            return np.concatenate([P.translation, pin.log3(P.rotation @ R0.T)])

        J_fd = _fd(motion, q, robot.model)[task.rows]
        np.testing.assert_allclose(J, J_fd, atol=1e-6)


def test_posture_and_potential_jacobians_match_finite_differences():
    posture = PostureTask(PLANAR, Q0 + 0.1, weight=[1.0, 2.0, 3.0, 4.0], gain=0.5)
    q = Q0 + np.array([0.05, -0.1, 0.2, 0.0])
    state = KinematicState(PLANAR, q)
    J_fd = -_fd(lambda qq: posture.error(KinematicState(PLANAR, qq)), q, PLANAR.model)
    np.testing.assert_allclose(posture.jacobian(state), J_fd, atol=1e-8)
    # the potential's error is −κ∇g: compare ∇g with finite differences of g = Σ 1/d
    points = [PLANAR.body_point("J3"), PLANAR.body_point("J4")]
    potential = DistancePotentialTask(PLANAR, points, [CIRCLE], step=0.01)

    def g(qq):
        return float(np.sum(1.0 / potential.distances.evaluate(KinematicState(PLANAR, qq), with_rows=False).d))

    grad_fd = _fd(lambda qq: np.array([g(qq)]), q, PLANAR.model)[0]
    np.testing.assert_allclose(potential.gradient(state), grad_fd, rtol=1e-6)
    np.testing.assert_allclose(potential.error(state), -0.01 * grad_fd, rtol=1e-6)


def test_user_constraint_rows_match_finite_differences():
    wall = Wall(PLANAR)
    q = Q0 + 0.1
    G = wall.evaluate(KinematicState(PLANAR, q), DT).G
    h_fd = _fd(lambda qq: wall.evaluate(KinematicState(PLANAR, qq), DT).h, q, PLANAR.model)
    np.testing.assert_allclose(G, -h_fd, atol=1e-8)  # h = y_wall − y: ∂h/∂q = −J_y = −G


# ----------------------------------------------------------------------------- any term at any level
@pytest.mark.parametrize("where", [0, 1, 2])
def test_a_user_task_and_a_user_constraint_at_every_level(where):
    wall, joint, tool = Wall(PLANAR, y_wall=5.0), JointTarget(), _tool()
    levels = [[[], _hard()], [[tool], []], [[], []]]
    levels[where][0].append(joint)
    levels[where][1].append(wall)
    # the oracle is the plain cascade: first-order priorities (the check at q ⊕ Δq is tested below)
    problem = Problem(PLANAR, [Level(tasks=t, constraints=c) for t, c in levels if t or c], priority_tolerance=None)
    state = KinematicState(PLANAR, Q0)
    for k in range(1, 31):
        tool.set_target(position=[C[0] + 2 * np.cos(np.radians(k)), C[1] + 2 * np.sin(np.radians(k)), 0.0])
        res = problem.solve(state, DT)
        assert res.status in ("ok", "relaxed") and np.all(np.isfinite(res.dq))
        if where == 0:  # the wall and the joint task outrank the tool: the wall holds to first order
            assert wall.evaluate(state, DT).G @ res.dq <= wall.evaluate(state, DT).h + 1e-9
        dq_ref, residuals = oracle.cascade(problem, state, DT) if len(problem.levels) > 1 else (None, None)
        if dq_ref is not None:
            np.testing.assert_allclose(res.dq, dq_ref, atol=1e-8)
            np.testing.assert_allclose(res.residuals, residuals, atol=1e-8)
        state.update(pin.integrate(PLANAR.model, state.q, res.dq))
    assert abs(state.q[0] - 0.6) < abs(Q0[0] - 0.6)  # the user's task did act


def test_a_lower_level_never_degrades_a_higher_one():
    rng = np.random.default_rng(4)
    for _ in range(20):
        q = Q0 + rng.uniform(-0.3, 0.3, 4)
        state = KinematicState(PLANAR, q)
        a, b = _tool(int(rng.integers(1, 360))), None
        b = FrameTask(PLANAR, "M_E", rows="position2d")
        b.target_position = a.target_position.copy()
        three = Problem(PLANAR, [Level(constraints=_hard()), Level(tasks=[a]), Level(tasks=[JointTarget()])])
        two = Problem(PLANAR, [Level(constraints=_hard()), Level(tasks=[b])])
        r3, r2 = three.solve(state, DT), two.solve(state, DT)
        np.testing.assert_allclose(r3.residuals[:2], r2.residuals, atol=1e-9)
        J = a.jacobian(state)
        np.testing.assert_allclose(J @ r3.dq, J @ r2.dq, atol=1e-8)


def _tool_error(q, task):
    return float(np.linalg.norm(task.error(KinematicState(PLANAR, q))))


@pytest.mark.parametrize("tolerance", [1e-4, None])
def test_a_lower_level_does_not_degrade_a_higher_one_at_the_new_configuration(tolerance):
    """A joint task below the tool, driven to its velocity limit, moves the tool by its second-order term;
    with the check on, the tool's true error at q ⊕ Δq is at most its error at the tool level's point + τ."""
    a, b = _tool(), FrameTask(PLANAR, "M_E", rows="position2d")
    hard3, hard2 = _hard(), _hard()
    three = Problem(PLANAR, [Level(constraints=hard3), Level(tasks=[a]), Level(tasks=[JointTarget()])],
                    priority_tolerance=tolerance)  # fmt: skip
    two = Problem(PLANAR, [Level(constraints=hard2), Level(tasks=[b])])
    state = KinematicState(PLANAR, Q0)
    worst_excess, largest_step = -np.inf, 0.0
    for k in range(1, 361):
        a.set_target(position=_tool(k).target_position)
        b.set_target(position=a.target_position)
        q = np.array(state.q)
        r3, r2 = three.solve(state, DT), two.solve(state, DT)
        J = a.jacobian(state)
        np.testing.assert_allclose(J @ r3.dq, J @ r2.dq, atol=1e-8)  # first order: as without the level
        for c in hard3[:1]:  # the damper's rows hold to first order, as the tool level's point meets them
            v = c.evaluate(state, DT)
            assert np.all(v.G @ r3.dq <= v.h + 1e-8)
        assert np.all(np.abs(r3.dq) <= 10.0 * DT + 1e-12)  # the velocity box
        excess = _tool_error(pin.integrate(PLANAR.model, q, r3.dq), a) - _tool_error(
            pin.integrate(PLANAR.model, q, r2.dq), a
        )
        worst_excess = max(worst_excess, excess)
        largest_step = max(largest_step, float(np.abs(r3.dq - r2.dq).max()))
        state.update(pin.integrate(PLANAR.model, q, r3.dq))
    if tolerance is None:  # the second-order effect the check removes is there without it
        assert worst_excess > 1e-3
    else:
        assert worst_excess <= tolerance + 1e-12
    assert largest_step > 1e-3  # the joint task did move the arm


def test_the_check_at_the_new_configuration_leaves_a_harmless_lower_level_alone():
    """Small posture steps below the tool: the same Δq with and without the check."""
    levels = []
    for _ in range(2):
        posture = PostureTask(PLANAR, Q0 + 0.05, gain=0.01)
        levels.append([Level(constraints=_hard()), Level(tasks=[_tool(5)]), Level(tasks=[posture])])
    checked, plain = Problem(PLANAR, levels[0]), Problem(PLANAR, levels[1], priority_tolerance=None)
    state = KinematicState(PLANAR, Q0)
    r1, r2 = checked.solve(state, DT), plain.solve(state, DT)
    assert np.abs(r2.dq).max() > 0
    np.testing.assert_allclose(r1.dq, r2.dq, atol=1e-15)


# ----------------------------------------------------------------------------- targets
def test_holding_the_current_absolute_pose_gives_no_motion():
    robot = panda()
    state = KinematicState(robot, PANDA_Q)
    hand = FrameTask(robot, "panda_hand", rows="pose")
    hand.set_target_from_state(state)
    M = state.frame_placement(hand.frame_id)
    for problem in (
        Problem(robot, [Level(tasks=[hand], constraints=[JointPositionLimits(robot), VelocityLimits(robot)])]),
        Problem(robot, [Level(constraints=[VelocityLimits(robot)]), Level(tasks=[hand])]),
    ):
        hand.set_target(pin.SE3(M.rotation.copy(), M.translation.copy()))
        assert np.abs(problem.solve(state, DT).dq).max() < 1e-12


def test_a_reused_target_array_is_read_afresh_and_copied():
    robot = panda()
    state = KinematicState(robot, PANDA_Q)
    hand = FrameTask(robot, "panda_hand", rows="orientation")
    R = state.frame_placement(hand.frame_id).rotation.copy()
    hand.set_target(rotation=R)
    problem = Problem(robot, [Level(tasks=[hand], constraints=[VelocityLimits(robot)])])
    assert np.abs(problem.solve(state, DT).dq).max() < 1e-12
    R[:] = pin.rpy.rpyToMatrix(0.0, 0.0, 0.3) @ R  # the same buffer, a new value
    assert np.abs(problem.solve(state, DT).dq).max() < 1e-12  # copied at set_target: not seen yet
    hand.set_target(rotation=R)
    assert np.abs(problem.solve(state, DT).dq).max() > 1e-3  # read afresh


def test_targets_are_checked():
    task = FrameTask(PLANAR, "M_E", rows="pose")
    with pytest.raises(InputError, match="finite"):
        task.set_target(position=[np.nan, 0.0, 0.0])
    with pytest.raises(InputError, match="not a rotation"):
        task.set_target(rotation=np.diag([1.0, 1.0, 2.0]))
    with pytest.raises(InputError, match="not a rotation"):
        task.set_target(rotation=np.diag([1.0, 1.0, -1.0]))
    with pytest.raises(InputError, match="3×3"):
        task.set_target(rotation=np.eye(2))
    problem = Problem(PLANAR, [Level(tasks=[task])])
    with pytest.raises(InputError, match="no target"):
        problem.solve(KinematicState(PLANAR, Q0), DT)


# ----------------------------------------------------------------------------- variants of a term agree
@pytest.mark.parametrize("cascade", [False, True])
def test_the_fused_planar_evaluator_equals_the_terms(cascade):
    def build(fuse):
        tool = _tool()
        posture = PostureTask(PLANAR, Q0, weight=1e-3, gain=0.1)
        hard = [VelocityDamper(PLANAR, [CIRCLE], d_s=0.05, d_infl=0.3, xi=0.25, distances=None),
                JointPositionLimits(PLANAR), VelocityLimits(PLANAR)]  # fmt: skip
        if cascade:
            levels = [Level(constraints=hard), Level(tasks=[tool]), Level(tasks=[posture])]
        else:
            levels = [Level(tasks=[tool, posture], constraints=hard)]
        problem = Problem(PLANAR, levels)
        problem.fuse = fuse
        return problem, tool

    (fused, t1), (plain, t2) = build(True), build(False)
    s1, s2 = KinematicState(PLANAR, Q0), KinematicState(PLANAR, Q0)
    for k in range(1, 200):
        for t in (t1, t2):
            th = np.radians(k)
            t.set_target(position=[C[0] + 2 * np.cos(th), C[1] + 2 * np.sin(th), 0.0])
        a, b = fused.solve(s1, DT), plain.solve(s2, DT)
        assert fused.fused is not None and plain.fused is None
        np.testing.assert_allclose(a.dq, b.dq, rtol=0, atol=1e-10)
        assert a.status == b.status and a.conflicts == b.conflicts
        s1.update(pin.integrate(PLANAR.model, s1.q, a.dq))
        s2.update(pin.integrate(PLANAR.model, s2.q, a.dq))


def test_the_compiled_box_equals_the_generic_intersection(monkeypatch):
    limits = [JointPositionLimits(PLANAR), VelocityLimits(PLANAR, 0.5)]
    rng = np.random.default_rng(0)
    compiled = Problem(PLANAR, [Level(tasks=[_tool()], constraints=limits)])
    compiled.fuse = False
    state = KinematicState(PLANAR, Q0)
    layout = compiled._ready(state, DT)
    monkeypatch.setattr(terms_module, "_qpk", None)
    plain = Problem(
        PLANAR, [Level(tasks=[_tool()], constraints=[JointPositionLimits(PLANAR), VelocityLimits(PLANAR, 0.5)])]
    )
    plain.fuse = False
    generic = plain._ready(state, DT)
    assert layout.terms._box_source is not None and generic.terms._box_source is None
    for _ in range(20):
        state.update(rng.uniform(-7, 7, 4))
        a = [x.copy() if isinstance(x, np.ndarray) else x for x in layout.terms.box(state, DT)]
        b = generic.terms.box(state, DT)
        np.testing.assert_array_equal(a[0], b[0])
        np.testing.assert_array_equal(a[1], b[1])
        assert a[2] == b[2]


# ----------------------------------------------------------------------------- presets give today's motion
@pytest.mark.parametrize("scene", ["paper", "panda-sphere", "ur5-box"])
@pytest.mark.parametrize("controller", ["qp", "hqp"])
def test_the_presets_move_as_before(scene, controller):
    """The qp and hqp presets, now built on Problem, give the motion recorded before the redesign: to 1e-8 rad
    on paper; on the 3D scenes to 1e-6, since coal's GJK (tolerance 1e-9) warm-starts its support search from
    the shared convex hulls' earlier queries, which other tests of the same process change (the recorded
    run was a process of its own; in a fresh process the motion is the same to 1e-8: the next test).

    Rounding differs across CPUs and builds (FMA contraction, summation order) and an active-set change
    amplifies it: on the recording machine's kind the runs differ by up to 4e-13 (paper) and 2.7e-10 rad
    (ur5-box/hqp) with the kernels built -O3 -march=native -ffp-contract=fast; 1e-8 leaves a margin of 37
    over that, and any change of the method moves q by far more. ur5-box was recorded again, in a process of
    its own, when a body paired with a flat-faced obstacle (its box) came to hold rows at several support points
    (qpik.support; the wrist's corner then keeps d_s)."""
    before = np.load(oracle.DATA / "presets_before.npz")
    sc, ctrl = prepare_run(scene, controller, None, {})
    traj = simulate(ctrl, sc)
    atol = 1e-8 if scene == "paper" else 1e-6
    np.testing.assert_allclose(traj.q, before[f"{scene}/{controller}/q"], rtol=0, atol=atol)
    # a step is "relaxed" where a pair starts more than 1 mm inside d_s (before: any amount inside), so the
    # relaxed steps now are among the relaxed steps then
    old = np.asarray(before[f"{scene}/{controller}/status"])
    assert set(np.flatnonzero(traj.status == "relaxed")) <= set(np.flatnonzero(old == "relaxed"))
    assert set(traj.status) <= {"ok", "relaxed", "below_safety"}


_FRESH_PRESETS = """
import json, sys
import numpy as np
from qpik.runs import prepare_run
from qpik.simulation import simulate
before = np.load(sys.argv[1])
out = {}
for scene in ("panda-sphere", "ur5-box"):
    for controller in ("qp", "hqp"):
        sc, ctrl = prepare_run(scene, controller, None, {})
        traj = simulate(ctrl, sc)
        out[scene + "/" + controller] = float(np.abs(traj.q - before[scene + "/" + controller + "/q"]).max())
print(json.dumps(out))
"""


def test_the_3d_presets_move_as_before_to_1e_8_in_a_process_of_their_own():
    """In a process of their own, as the recorded runs were, coal's warm starts begin where the recording's
    did, and the 3D presets give the recorded motion to 1e-8 rad (the test above runs among other tests;
    the tolerance: the test above)."""
    run = subprocess.run([sys.executable, "-c", _FRESH_PRESETS, str(oracle.DATA / "presets_before.npz")],
                         capture_output=True, text=True, timeout=600, check=False)  # fmt: skip
    assert run.returncode == 0, run.stderr[-2000:]
    differences = json.loads(run.stdout.strip().splitlines()[-1])
    assert set(differences) == {"panda-sphere/qp", "panda-sphere/hqp", "ur5-box/qp", "ur5-box/hqp"}
    for key, difference in differences.items():
        assert difference <= 1e-8, f"{key}: q differs by {difference:.2e} rad"


# ----------------------------------------------------------------------------- inspecting a level's QP
def test_inspect_gives_the_qp_the_solver_sees():
    tool = _tool(40)
    state = KinematicState(PLANAR, np.radians([40.0, 20.0, 70.0, 35.0]))
    one = Problem(PLANAR, [Level(tasks=[tool], constraints=_hard())])
    qp = one.inspect(state, DT)
    assert qp.H.shape == (4, 4) and qp.A.shape == (4, 4) and qp.row_names[0].startswith("damper:")
    finite = np.isfinite(qp.upper)
    x = qpsolvers.solve_qp(qp.H, qp.g, qp.A[finite], qp.upper[finite], lb=qp.lb, ub=qp.ub, solver="quadprog")
    np.testing.assert_allclose(one.solve(state, DT).dq, x, atol=1e-9)
    cascade = Problem(PLANAR, [Level(constraints=_hard()), Level(tasks=[tool]), Level(tasks=[JointTarget()])])
    last = cascade.inspect(state, DT, level=2)
    assert last.A.shape[0] == 4 + 2  # the frozen damper rows and the tool's two frozen rows
    assert last.row_names[-1] == "frozen:frame:M_E[1]"
    eq = last.lower == last.upper
    ineq = np.isfinite(last.upper) & ~eq
    x = qpsolvers.solve_qp(last.H, last.g, last.A[ineq], last.upper[ineq], last.A[eq], last.upper[eq],
                           np.maximum(last.lb, -1e30), np.minimum(last.ub, 1e30), solver="daqp")  # fmt: skip
    np.testing.assert_allclose(cascade.solve(state, DT).dq, x[:4], atol=1e-8)
    with pytest.raises(InputError, match="level"):
        cascade.inspect(state, DT, level=3)


# ----------------------------------------------------------------------------- bad input names the object
def test_bad_input_gets_one_clear_error_naming_the_object():
    robot = panda()
    with pytest.raises(InputError, match="nothing in it"):
        Level()
    with pytest.raises(InputError, match="at least one Level"):
        Problem(PLANAR, [])
    with pytest.raises(InputError, match="priority_tolerance"):
        Problem(PLANAR, [Level(tasks=[_tool()])], priority_tolerance=-1.0)
    with pytest.raises(InputError, match="built for robot"):
        Problem(PLANAR, [Level(tasks=[FrameTask(robot, "panda_hand")])])
    with pytest.raises(InputError, match="used twice"):
        Problem(PLANAR, [Level(constraints=[Wall(PLANAR)]), Level(constraints=[Wall(PLANAR)])])
    tool = _tool()
    with pytest.raises(InputError, match="appears twice"):
        Problem(PLANAR, [Level(tasks=[tool]), Level(tasks=[tool])])
    with pytest.raises(InputError, match="not a task"):
        Level(tasks=[object()])
    with pytest.raises(InputError, match="list of tasks"):
        Level(tasks=_tool())
    with pytest.raises(InputError, match="obstacles must be a list"):
        VelocityDamper(PLANAR, CIRCLE)
    with pytest.raises(InputError, match="distinct"):
        VelocityDamper(PLANAR, [CIRCLE, Circle("c0", center=(0, 5), radius=0.2)])
    damper = VelocityDamper(PLANAR, [CIRCLE])
    with pytest.raises(InputError, match=r"qpik\.geometry"):
        damper.set_obstacles([(0.6, 0.0, 0.3)])
    problem = Problem(PLANAR, [Level(tasks=[_tool()], constraints=[Wall(PLANAR)])])
    with pytest.raises(InputError, match="KinematicState"):
        problem.solve(Q0, DT)
    with pytest.raises(InputError, match="robot"):
        problem.solve(KinematicState(robot, PANDA_Q), DT)
    with pytest.raises(InputError, match="dt"):
        problem.solve(KinematicState(PLANAR, Q0), 0.0)

    class Growing(Wall):
        """Its first evaluation gives one row, every later one two (under the same single name)."""

        calls = 0

        def evaluate(self, state, dt):
            self.calls += 1
            value = super().evaluate(state, dt)
            if self.calls == 1:
                return value
            return Inequality(np.vstack([value.G, value.G]), np.concatenate([value.h, value.h]), ("a", "b"))

    growing = Problem(PLANAR, [Level(tasks=[_tool()], constraints=[Growing(PLANAR), VelocityLimits(PLANAR)])])
    growing.fuse = False
    with pytest.raises(InputError, match="row count"):
        growing.solve(KinematicState(PLANAR, Q0), DT)


def test_a_damper_whose_obstacles_change_in_number_is_laid_out_again():
    ball = Sphere("ball", center=(2.0, 4.0, 0.0), radius=0.3)
    damper = VelocityDamper(PLANAR, [CIRCLE], d_s=0.05, d_infl=0.3, xi=0.25)
    problem = Problem(PLANAR, [Level(tasks=[_tool()], constraints=[damper])])
    state = KinematicState(PLANAR, Q0)
    assert problem.solve(state, DT).status == "ok"
    damper.set_obstacles([CIRCLE, ball])
    res = problem.solve(state, DT)
    assert res.status in ("ok", "relaxed") and len(problem.inspect(state, DT).row_names) == 2 * len(
        damper.distances.segments
    )


def test_the_compiled_pose_error_equals_pinocchio(monkeypatch):
    """FrameTask's pose error in one compiled call (qpik/_qp_kernel.c pose_error) equals p_t − p, log₃(R_t Rᵀ)."""
    from qpik.tasks import frame as frame_module

    robot = panda()
    rng = np.random.default_rng(3)
    task = FrameTask(robot, "panda_hand", rows="pose")
    state = KinematicState(robot, PANDA_Q)
    for i in range(50):
        state.update(PANDA_Q + rng.uniform(-1, 1, 7))
        angle = [1e-8, 0.5, 2.0, np.pi - 1e-4][i % 4]
        axis = rng.normal(size=3)
        R = pin.exp3(angle * axis / np.linalg.norm(axis)) @ state.frame_placement(task.frame_id).rotation
        task.set_target(position=rng.normal(size=3), rotation=R)
        compiled = task.error(state)
        with monkeypatch.context() as m:
            m.setattr(frame_module, "_qpk", None)
            plain = task.error(state)
        np.testing.assert_allclose(compiled, plain, rtol=0, atol=1e-9 if angle > 3 else 1e-12)


def test_misuse_of_the_library_gets_clear_errors():
    from qpik.paths import Reference
    from qpik.presets import make_controller
    from qpik.scenarios import load_scenario

    paper = load_scenario("paper")
    qp = make_controller("qp", paper)
    with pytest.raises(InputError, match="KinematicState"):
        qp.step(paper.q0, paper.path.reference(1))
    with pytest.raises(InputError, match="Reference"):
        qp.step(KinematicState(paper.robot, paper.q0), paper.path.reference(1).position)
    twice = __import__("dataclasses").replace(paper, obstacles=(CIRCLE, Circle("c0", center=(0.0, 6.0), radius=0.3)))
    with pytest.raises(InputError, match="distinct"):
        make_controller("qp", twice)
    far = Reference(k=1, t=0.01, position=np.array([np.nan, 0.0, 0.0]), angle=0.0)
    for name in ("qp", "hqp", "gpm", "ejm-newton"):
        res = make_controller(name, paper).step(KinematicState(paper.robot, paper.q0), far)
        # a non-finite task row is refused before the solve at every level: "failed", Δq = 0
        assert res.status == "failed" and np.abs(res.dq).max() < 1e-12, name
        assert "non-finite" in res.message and "M_E" in res.message, (name, res.message)
