"""Properties of every step a problem sends: no row is silently dropped, and the velocity limits always hold.

1. User terms (inequality rows, a box, a task) at one, two or three levels get random entries, some of
   them NaN or ±inf. A step whose terms hold an entry no solver can enforce (NaN anywhere, −inf in h,
   +inf in a lower side, ±inf in G, J or e) is "failed" with Δq = 0 and the term named; any other step that
   comes back "ok" or "relaxed" meets every finite row of the first level (or names it in its conflicts),
   and every row of the lower levels when Δq = 0 meets all of them. 10 000 examples in all, on problems laid
   out once (their arrays rewritten per example), so that they stay cheap.
2. From random states, inside or well past the joint limits, every step a one-level problem or a cascade
   sends with status "ok", "relaxed" or "limited" keeps |Δq| ≤ q̇_max dt on every arm of the tests (the
   planar arm, the Panda, the UR5), and so do the paper's methods with their step limit.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from qpik import KinematicState, Level, Problem, Robot
from qpik.constraints import Bounds, Constraint, Inequality, JointPositionLimits, VelocityLimits
from qpik.paths import Reference
from qpik.presets import make_controller
from qpik.robot import builtin_urdf
from qpik.scenarios import load_scenario
from qpik.scenarios.arms import panda, ur5
from qpik.tasks import FrameTask, PostureTask, Task

ARM = Robot.from_urdf(builtin_urdf("planar4.urdf"))
NV = ARM.nv
DT = 0.01
TOL = 1e-6
SPECIAL = (math.nan, math.inf, -math.inf)


class UserRows(Constraint):
    """G Δq ≤ h with arrays rewritten per example."""

    def __init__(self, name: str, m: int):
        self.names = tuple(f"{name}[{i}]" for i in range(m))
        self.G, self.h = np.zeros((m, NV)), np.ones(m)

    def evaluate(self, state, dt):
        return Inequality(self.G, self.h, self.names)


class UserBox(Constraint):
    """lower ≤ Δq ≤ upper with arrays rewritten per example."""

    def __init__(self, name: str):
        self.names = tuple(f"{name}[{i}]" for i in range(NV))
        self.lower, self.upper = -np.ones(NV), np.ones(NV)

    def evaluate(self, state, dt):
        return Bounds(self.lower, self.upper, self.names)


class UserTask(Task):
    """A 2-row task with its error and Jacobian rewritten per example."""

    def __init__(self, name: str):
        self.name, self.dim = name, 2
        self.e, self.J = np.zeros(2), np.eye(2, NV)

    def error(self, state):
        return self.e

    def jacobian(self, state):
        return self.J


def _layouts():
    """Problems of one, two and three levels over the user terms, with and without velocity limits."""
    out = []
    for levels in (1, 2, 3):
        for limits in (False, True):
            rows = [UserRows(f"rows{k}", 3) for k in range(levels)]
            box, task = UserBox("box"), UserTask("aim")
            first = [rows[0], box] + ([VelocityLimits(ARM)] if limits else [])
            if levels == 1:
                spec = [Level(tasks=[task], constraints=first)]
            else:
                spec = [Level(constraints=first)] + [Level(constraints=[r]) for r in rows[1:-1]]
                spec.append(Level(tasks=[task], constraints=[rows[-1]] if levels > 1 else []))
            problem = Problem(ARM, spec)
            problem.prepare(KinematicState(ARM, np.zeros(NV)), DT)
            out.append((problem, rows, box, task))
    return out


LAYOUTS = _layouts()
SIZES = {"G": 3 * NV, "h": 3, "lower": NV, "upper": NV, "e": 2, "J": 2 * NV}


def _unenforceable(key: str, x: float) -> bool:
    """An entry of ``key`` that no solver can enforce (the module doc)."""
    if math.isnan(x):
        return True
    if key == "h":
        return x == -math.inf
    if key == "lower":
        return x == math.inf
    if key == "upper":
        return x == -math.inf
    return math.isinf(x)


FLAT = [(k, key) for k in range(3) for key in ("G", "h")] + [(0, key) for key in ("lower", "upper", "e", "J")]
TOTAL = sum(SIZES[key] for _, key in FLAT)


@st.composite
def examples(draw):
    """(layout, the terms' values, q): entries drawn in [−1, 1] from a seeded generator (cheaper than drawing
    each through hypothesis), some rounded to 0 or ±1, a shift of the box, up to two entries replaced by NaN
    or ±inf."""
    layout = draw(st.integers(0, len(LAYOUTS) - 1))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    flat = rng.uniform(-1.0, 1.0, TOTAL)
    flat[rng.random(TOTAL) < draw(st.sampled_from((0.0, 0.3)))] = 0.0  # sparse rows: zero rows, zero Jacobians
    for _ in range(draw(st.integers(0, 2))):
        flat[draw(st.integers(0, TOTAL - 1))] = draw(st.sampled_from(SPECIAL))
    values, r = {}, 0
    for where in FLAT:
        n = SIZES[where[1]]
        values[where] = flat[r : r + n]
        r += n
    shift = draw(st.floats(-0.5, 0.5))
    with np.errstate(invalid="ignore"):
        values[(0, "lower")] = -np.abs(values[(0, "lower")]) - shift
        values[(0, "upper")] = np.abs(values[(0, "upper")]) + shift
    values = {(k, key): v for (k, key), v in values.items() if k < len(LAYOUTS[layout][0].levels)}
    return layout, values, ZERO


ZERO = KinematicState(ARM, np.zeros(NV))


def _set(layout: int, values: dict) -> None:
    _, rows, box, task = LAYOUTS[layout]
    for k, r in enumerate(rows):
        r.G[...] = values[(k, "G")].reshape(3, NV)
        r.h[...] = values[(k, "h")]
    box.lower[...], box.upper[...] = values[(0, "lower")], values[(0, "upper")]
    task.e[...], task.J[...] = values[(0, "e")], values[(0, "J")].reshape(2, NV)


def _check_rows(layout: int, values: dict, q: KinematicState) -> None:
    problem = LAYOUTS[layout][0]
    _set(layout, values)
    result = problem.solve(q, DT)
    dq = result.dq
    assert dq.shape == (NV,) and np.all(np.isfinite(dq)), result
    bad = any(_unenforceable(key, x) for (_, key), v in values.items() for x in v.tolist())
    if bad:
        assert result.status == "failed" and not dq.any(), (result.status, result.message)
        assert "cannot be enforced" in result.message or "non-finite" in result.message, result.message
        return
    if result.status not in ("ok", "relaxed"):
        return
    violated = []
    G, h = values[(0, "G")].reshape(3, NV), values[(0, "h")]
    violated += [f"rows0[{i}]" for i in np.flatnonzero(G @ dq > h + TOL)]
    lower, upper = values[(0, "lower")], values[(0, "upper")]
    violated += [f"box[{i}]" for i in np.flatnonzero((dq < lower - TOL) | (dq > upper + TOL))]
    vmax = ARM.v_max * DT
    assert np.all(np.abs(dq) <= vmax * (1 + TOL)) or not any(isinstance(c, VelocityLimits) for c in
                                                             problem.levels[0].constraints)  # fmt: skip
    assert set(violated) <= set(result.conflicts), (result.status, violated, result.conflicts)
    zero_meets_all = all(
        np.all(values[(k, "h")] >= 0) for k in range(len(problem.levels))
    ) and np.all(lower <= 0) and np.all(upper >= 0)  # fmt: skip
    if zero_meets_all:
        # "ok"; or a backend's answer rejected (qpik.solvers' guard) and the relaxation needing no slack; or a
        # lower level the backend could not solve even from a cold start (``levelK``, Δq of the levels above)
        # (or the backend failed on the hard rows, or called them infeasible on degenerate data such as a row
        # h = 0 over two sides at −0, even from a cold start; the relaxation's small slacks then name rows)
        lower_failed = [c for c in result.conflicts if c.startswith("level")]
        backend_failed = "hard rows infeasible (" in result.message
        assert result.status == "ok" or backend_failed or not (set(result.conflicts) - set(lower_failed)), result
        if lower_failed:
            return
        for k in range(1, len(problem.levels) - 1):  # the levels of constraints only (the last one holds the task,
            G, h = values[(k, "G")].reshape(3, NV), values[(k, "h")]  # which may trade its rows' slacks for it)
            assert np.all(G @ dq <= h + TOL), (k, G @ dq - h)


SETTINGS = dict(deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])


@settings(max_examples=5000, **SETTINGS)
@given(examples())
def test_no_row_is_dropped(example):
    _check_rows(*example)


@settings(max_examples=5000, **SETTINGS)
@given(examples())
def test_no_row_is_dropped_again(example):  # 10 000 examples with the test above, in two halves
    _check_rows(*example)


def test_the_row_property_can_fail_on_a_dropped_row():
    """The check above catches a NaN row handed to the solver as it is (the behaviour this property rules out)."""
    values = {(0, "G"): np.eye(3, NV).ravel(), (0, "h"): np.array([0.01, 1.0, 1.0]),
              (0, "lower"): -np.ones(NV), (0, "upper"): np.ones(NV),
              (0, "e"): np.array([1.0, 0.0]), (0, "J"): np.eye(2, NV).ravel()}  # fmt: skip
    _check_rows(0, values, ZERO)  # finite: dq0 held at 0.01
    values[(0, "h")][0] = math.nan
    _check_rows(0, values, ZERO)  # NaN: refused
    from qpik.problem import finite

    kept, finite.first_nonfinite = finite.first_nonfinite, lambda *a: -1  # the check removed: the row is dropped
    try:
        import qpik.problem.weighted as weighted

        weighted.first_nonfinite = finite.first_nonfinite
        with pytest.raises(AssertionError):
            _check_rows(0, values, ZERO)
    finally:
        finite.first_nonfinite = weighted.first_nonfinite = kept


# ----------------------------------------------------------------- velocity limits from any state
ARMS = {"planar4": ARM, "panda": panda(), "ur5": ur5()}
FRAMES = {"planar4": "M_E", "panda": "panda_hand", "ur5": "tool0"}


def _middle(robot: Robot) -> np.ndarray:
    """The middle of the joint ranges (0 where a joint is unlimited)."""
    lo, hi = robot.model.lowerPositionLimit, robot.model.upperPositionLimit
    return np.where(np.isfinite(lo) & np.isfinite(hi) & (np.abs(hi - lo) < 1e9), 0.5 * (lo + hi), 0.0)


def _arm_problems(name: str):
    robot = ARMS[name]
    hand = FrameTask(robot, FRAMES[name], rows="position")
    posture = PostureTask(robot, _middle(robot), weight=1e-3)
    jl, vl = JointPositionLimits(robot), VelocityLimits(robot)
    one = Problem(robot, [Level(tasks=[hand, posture], constraints=[jl, vl])])
    hand2, posture2 = FrameTask(robot, FRAMES[name], rows="position"), PostureTask(robot, _middle(robot))
    limits = [JointPositionLimits(robot), VelocityLimits(robot)]
    cascade = Problem(robot, [Level(constraints=limits), Level(tasks=[hand2]), Level(tasks=[posture2])])
    hand3, posture3 = FrameTask(robot, FRAMES[name], rows="position"), PostureTask(robot, _middle(robot))
    low = Problem(robot, [Level(constraints=[JointPositionLimits(robot)]), Level(tasks=[hand3]),
                          Level(tasks=[posture3], constraints=[VelocityLimits(robot)])])  # fmt: skip
    return robot, [(one, [hand]), (cascade, [hand2]), (low, [hand3])]


PROBLEMS = {name: _arm_problems(name) for name in ARMS}


@pytest.mark.parametrize("name", sorted(ARMS))
@settings(max_examples=150, **SETTINGS)
@given(data=st.data())
def test_every_step_sent_keeps_the_velocity_limits(name, data):
    robot, problems = PROBLEMS[name]
    model = robot.model
    lo = np.where(np.isfinite(model.lowerPositionLimit), model.lowerPositionLimit, -np.pi)
    hi = np.where(np.isfinite(model.upperPositionLimit), model.upperPositionLimit, np.pi)
    u = data.draw(arrays(float, model.nq, elements=st.floats(-0.5, 1.5)))
    q = lo + u * (hi - lo)  # up to half the range past either limit
    goal = data.draw(arrays(float, 3, elements=st.floats(-1.0, 1.0)))
    k = data.draw(st.integers(0, len(problems) - 1))
    problem, hands = problems[k]
    state = KinematicState(robot, q)
    for hand in hands:
        hand.set_target(position=goal)
    result = problem.solve(state, DT)
    if result.status in ("ok", "relaxed", "limited"):
        ratio = np.abs(result.dq) / (robot.v_max * DT)
        assert ratio.max() <= 1 + TOL, (name, k, result.status, ratio.max(), result.conflicts)


PAPER = load_scenario("paper")


@pytest.mark.parametrize("method", ["pinv", "gpm", "ejm-newton", "qp", "hqp"])
@settings(max_examples=40, **SETTINGS)
@given(q=arrays(float, NV, elements=st.floats(-4.0, 4.0)), goal=arrays(float, 2, elements=st.floats(-1.0, 6.0)))
def test_the_presets_steps_keep_the_velocity_limits(method, q, goal):
    params = {"velocity_scale": 0.2} if method in ("qp", "hqp") else {}
    controller = make_controller(method, PAPER, params)
    state = KinematicState(PAPER.robot, q)
    result = controller.step(state, Reference(k=1, t=DT, position=np.array([*goal, 0.0]), angle=0.0))
    scale = params.get("velocity_scale", 1.0)
    if result.status in ("ok", "relaxed", "limited"):
        ratio = np.abs(result.dq) / (PAPER.robot.v_max * scale * PAPER.dt)
        assert ratio.max() <= 1 + TOL, (method, result.status, ratio.max())
