"""The broad phase (qpik.broadphase) and what it lets the dampers skip: capsules hold their bodies, gaps are lower
bounds of coal's distances, the compiled kernels equal their numpy twins, the damper rows of the pairs within the
cut-off are those of every pair measured, and a QP backend handed only the bounded rows gives the same steps."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from qpik.broadphase import fit_capsule, segment_distances
from qpik.collision import CoalDistanceModel, load_arm, pair_rows
from qpik.constraints import VelocityDamper
from qpik.geometry import Box, Capsule, Circle, Cylinder, HalfSpace, Sphere
from qpik.kernels import distance as compiled
from qpik.scenarios.arms import PANDA_Q0, example_robot_data_dir, example_robot_package_dirs, panda, panda_srdf
from qpik.solvers import COMPACT_ROWS, CompactRows, _backend, make_solver
from qpik.state import KinematicState
from qpik.support import geometry_support_points

needs_kernel = pytest.mark.skipif(compiled is None, reason="the compiled distance kernel is not built")
_TIAGO = None


def tiago():
    """TIAGo with its torso and arm moving, everything else locked, no SRDF: about a thousand self pairs."""
    global _TIAGO
    if _TIAGO is None:
        urdf = example_robot_data_dir() / "tiago_description/robots/tiago.urdf"
        full = pin.buildModelFromUrdf(str(urdf))
        keep = ["torso_lift_joint"] + [f"arm_{i}_joint" for i in range(1, 8)]
        locked = [n for n in list(full.names)[1:] if n not in keep]
        _TIAGO = load_arm(urdf, example_robot_package_dirs(), locked_joints=locked)
    return _TIAGO


def obstacles():
    hand = np.array([0.307, 0.0, 0.59])
    return [
        Sphere("sphere", center=hand + np.array([0.0, 0.18, -0.05]), radius=0.05),
        Box("box", center=hand + np.array([0.17, 0.0, -0.05]), size=[0.08, 0.2, 0.1], rpy=[0.1, 0.2, 0.3]),
        Capsule("capsule", center=hand + np.array([0.0, -0.2, -0.05]), axis=[1, 0, 0.3], length=0.2, radius=0.03),
        Cylinder("cylinder", center=hand + np.array([-0.1, 0.0, -0.3]), axis=[0, 1, 0], length=0.3, radius=0.05),
        HalfSpace("floor", normal=[0, 0, 1], offset=0.3),
        Circle("column", center=[0.7, 0.3], radius=0.05),
    ]


def test_a_fitted_capsule_holds_every_ball():
    rng = np.random.default_rng(1)
    for obj in panda().collision_model.geometryObjects:
        points, radii = geometry_support_points(obj)
        a, b, r = fit_capsule(points, radii)
        inside = segment_distances(points, points, np.tile(a, (len(points), 1)), np.tile(b, (len(points), 1)))
        assert np.all(inside + radii <= r + 1e-12), obj.name
    balls = rng.normal(size=(50, 3)) * [0.3, 0.05, 0.02]
    radii = rng.uniform(0.0, 0.04, 50)
    a, b, r = fit_capsule(balls, radii)
    inside = segment_distances(balls, balls, np.tile(a, (50, 1)), np.tile(b, (50, 1)))
    assert np.all(inside + radii <= r + 1e-12) and np.linalg.norm(b - a) > 0.3  # long along its axis


def test_segment_distances_against_dense_sampling():
    rng = np.random.default_rng(2)
    p1, q1, p2, q2 = (rng.normal(size=(40, 3)) for _ in range(4))
    q1[:5] = p1[:5]  # points
    q2[3:8] = p2[3:8]
    q2[10:15] = p2[10:15] + (q1[10:15] - p1[10:15]) * 0.5  # parallel segments
    d = segment_distances(p1, q1, p2, q2)
    s = np.linspace(0.0, 1.0, 401)
    for k in range(40):
        a = p1[k] + s[:, None] * (q1[k] - p1[k])
        b = p2[k] + s[:, None] * (q2[k] - p2[k])
        dense = np.linalg.norm(a[:, None, :] - b[None, :, :], axis=2).min()
        step = np.linalg.norm(q1[k] - p1[k]) + np.linalg.norm(q2[k] - p2[k])
        assert d[k] <= dense + 1e-12 and d[k] >= dense - 5e-3 * step - 1e-9, k


@pytest.mark.parametrize("robot_name", ["panda", "tiago"])
def test_gaps_are_lower_bounds_of_coal_distances(robot_name):
    """At random configurations every pair's gap is at most coal's distance (every obstacle type, self pairs), and
    the compiled gaps equal the numpy twin's, with and without a cut-off."""
    robot = panda() if robot_name == "panda" else tiago()
    srdf = panda_srdf() if robot_name == "panda" else None
    model = CoalDistanceModel(robot, obstacles(), self_collision=True, srdf=srdf)
    rng = np.random.default_rng(3)
    lo, hi = robot.model.lowerPositionLimit, robot.model.upperPositionLimit
    for _ in range(15):
        q = rng.uniform(np.maximum(lo, -2.5), np.minimum(hi, 2.5))
        state = KinematicState(robot, q)
        exact = model.evaluate(state, with_rows=False).d
        caps = model.capsules
        for cutoff in (np.inf, 0.1):
            numpy_gaps = caps.gaps_numpy(state.joint_frames, cutoff)
            assert np.all(numpy_gaps <= exact + 1e-9)
            if compiled is not None:
                caps.native = True
                np.testing.assert_allclose(caps.gaps(state.joint_frames, cutoff), numpy_gaps, rtol=0, atol=1e-12)
        far = caps.gaps_numpy(state.joint_frames, 0.1) >= 0.1
        assert np.all(exact[far] >= 0.1 - 1e-9)  # a pair left out is beyond the cut-off


@pytest.mark.parametrize("robot_name", ["panda", "tiago"])
def test_the_damper_rows_of_the_pairs_within_the_cutoff_are_those_of_every_pair(robot_name):
    """With one row per pair (contact_points=1), the broad-phase rows equal the rows of every pair measured
    (DistanceSet) where d < cut-off, and the pairs beyond it have d = +inf and a zero row."""
    robot = panda() if robot_name == "panda" else tiago()
    cutoff = 0.1
    model = CoalDistanceModel(robot, obstacles(), self_collision=True, contact_points=1)
    rng = np.random.default_rng(4)
    lo, hi = robot.model.lowerPositionLimit, robot.model.upperPositionLimit
    seen = 0
    for _ in range(15):
        state = KinematicState(robot, rng.uniform(np.maximum(lo, -2.5), np.minimum(hi, 2.5)))
        cold_start(model)
        d, rows, normal, _ = model.damper_terms(state, cutoff)
        full = model.evaluate(state)
        near = full.d < cutoff
        seen += int(near.sum())
        np.testing.assert_allclose(d[near], full.d[near], rtol=0, atol=1e-9)
        np.testing.assert_allclose(normal[near], full.normal[near], rtol=0, atol=1e-6)
        np.testing.assert_allclose(rows[near], full.rows[near], rtol=0, atol=1e-6)
        assert np.all(np.isinf(d[~near])) and not rows[~near].any()
    assert seen > 20


def cold_start(model: CoalDistanceModel) -> None:
    """Both GeometryData's queries from coal's default GJK guess: where two features are parallel (a face on a
    face) the normal is not unique, and GJK's answer depends on where it starts."""
    for gdata in (model._gdata, model._sparse_gdata):
        for request in gdata.distanceRequests:
            request.cached_gjk_guess = np.array([1.0, 0.0, 0.0])
            request.cached_support_func_guess = np.zeros(2, dtype=np.int32)


@needs_kernel
def test_compiled_pair_rows_equal_the_numpy_twin(monkeypatch):
    import qpik.collision as collision

    robot = tiago()
    state = KinematicState(robot, pin.neutral(robot.model))
    rng = np.random.default_rng(5)
    model = CoalDistanceModel(robot, obstacles(), self_collision=True)
    P, R, nv = 30, 40, robot.model.nv
    ja = rng.integers(1, robot.model.njoints, P).astype(float)
    jb = np.where(rng.random(P) < 0.5, -1, rng.integers(1, robot.model.njoints, P)).astype(float)
    d, p, n = rng.uniform(-0.01, 0.1, P), rng.normal(size=(P, 3)), rng.normal(size=(P, 3))
    n[3] = 0.0  # a zero normal: left for the caller
    at = rng.permutation(R)[:P].astype(float)
    clear = np.array([0.0, 5.0, 7.0])
    outs = []
    for kernel in (compiled, None):
        monkeypatch.setattr(collision, "_dk", kernel)
        out = (np.full(R, 7.0), np.zeros((R, 3)), np.ones((R, nv)))
        zero = pair_rows(state, model._support, ja, jb, d, n.copy(), p, at, clear, True, *out)
        outs.append((zero, out))
    assert outs[0][0] == outs[1][0] == 1
    for a, b in zip(outs[0][1], outs[1][1], strict=True):
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-12)


@needs_kernel
def test_compiled_damper_rows_equal_the_numpy_path(monkeypatch):
    """h = gain (d − d_s), +inf from d_infl on, and G = −rows, compiled and on numpy, from the same distances."""
    import qpik.constraints.damper as damper_module

    robot = tiago()
    state = KinematicState(robot, np.array([0.269, 0.575, -0.668, -1.254, 1.782, 1.097, 0.68, -1.289]))
    damper = VelocityDamper(robot, [Sphere("ball", (0.5, -0.1, 0.9), 0.05)], d_s=0.02, d_infl=0.1, xi=0.04,
                            self_collision=True)  # fmt: skip
    d, rows, n, v = (np.array(x) if x is not None else None for x in damper.measure(state))
    d[:3] = [0.05, 0.1, np.nan]  # inside the influence, at its edge, not a number
    monkeypatch.setattr(damper, "measure", lambda state: (d, rows, n, v))
    a = damper.evaluate(state, 0.01)
    monkeypatch.setattr(damper_module, "_dk", None)
    b = damper.evaluate(state, 0.01)
    assert len(a.h) >= damper_module._MANY_ROWS and np.isfinite(a.h).sum() >= 5
    np.testing.assert_array_equal(a.h, b.h)
    np.testing.assert_array_equal(a.G, b.G)
    assert a.h[1] == np.inf and np.isnan(a.h[2])


# ----------------------------------------------------------------------------- rows left out of the QP
def qp_sequence(m: int = 300, n: int = 7, steps: int = 60):
    """QPs whose bounded rows come and go (3 to 40 of m, more than a backend's first slots at times; two
    equality rows throughout), each feasible at a fixed x*."""
    rng = np.random.default_rng(6)
    eq = np.zeros(m, dtype=bool)
    eq[[10, 200]] = True
    A = rng.normal(size=(m, n))
    x_star = rng.normal(size=n) * 0.01
    for step in range(steps):
        count = [3, 12, 40, 5, 25][step % 5]
        H = np.eye(n) + 0.1 * np.diag(rng.random(n))
        g = rng.normal(size=n)
        lo, up = np.full(m, -np.inf), np.full(m, np.inf)
        live = rng.choice(m, count, replace=False)
        up[live] = A[live] @ x_star + rng.uniform(0.0, 0.02, count)
        lo[eq] = up[eq] = A[eq] @ x_star
        yield eq, (H, g, A, lo, up, np.full(n, -0.05), np.full(n, 0.05))


@pytest.mark.parametrize("native", [True, False])
def test_a_backend_handed_only_the_bounded_rows_gives_the_same_steps(native):
    """CompactRows (warm-started) and a backend made afresh for every QP, on every row: the same x."""
    backend = "daqp"
    compact = make_solver(backend, 7, 300)
    assert isinstance(compact, CompactRows) and COMPACT_ROWS <= 300
    compact.native = native and compact.native
    for step, (eq, qp) in enumerate(qp_sequence()):
        if step == 0:
            compact.declare_equalities(eq)
        cold = _backend(backend, 7, 300)
        cold.declare_equalities(eq)
        a, b = compact.solve(*qp), cold.solve(*qp)
        assert a.ok and b.ok, (step, a.status, b.status)
        np.testing.assert_allclose(a.x, b.x, rtol=0, atol=1e-7)


def test_other_backends_get_every_row():
    assert not isinstance(make_solver("proxqp", 7, 300), CompactRows)
    assert not isinstance(make_solver("daqp", 7, COMPACT_ROWS - 1), CompactRows)


def test_daqp_warm_started_on_rows_that_lose_their_bounds():
    """daqp's warm start on rows of its working set that lost their bounds: NaN with success (every second QP of
    this sequence), so DaqpSolver sets the QP up anew then: the cold solution."""
    warm = _backend("daqp", 7, 300)
    for step, (eq, qp) in enumerate(qp_sequence(steps=20)):
        if step == 0:
            warm.declare_equalities(eq)
        cold = _backend("daqp", 7, 300)
        cold.declare_equalities(eq)
        a, b = warm.solve(*qp), cold.solve(*qp)
        assert a.ok, (step, a.status)
        np.testing.assert_allclose(a.x, b.x, rtol=0, atol=1e-7)


def test_the_damper_keeps_its_row_count_while_pairs_come_and_go():
    robot = panda()
    damper = VelocityDamper(robot, [HalfSpace("wall", (-1.0, 0.0, 0.0), -0.45)], d_s=0.02, d_infl=0.1, xi=0.04,
                            self_collision=True, srdf=panda_srdf())  # fmt: skip
    rng = np.random.default_rng(7)
    counts = set()
    for _ in range(10):
        state = KinematicState(robot, np.array(PANDA_Q0) + rng.uniform(-0.5, 0.5, 7))
        ineq = damper.evaluate(state, 0.01)
        assert len(ineq.h) == len(damper.names)
        counts.add(int(np.isfinite(ineq.h).sum()))
    assert len(counts) > 1


def test_coal_sees_only_the_pairs_the_broad_phase_keeps():
    robot = tiago()
    model = CoalDistanceModel(robot, [Sphere("ball", (0.6, -0.1, 0.9), 0.05)], self_collision=True)
    state = KinematicState(robot, np.array([0.269, 0.575, -0.668, -1.254, 1.782, 1.097, 0.68, -1.289]))
    model.damper_terms(state, 0.1)
    active = int(np.sum(model._sparse_gdata.activeCollisionPairs))
    assert 0 < active < 0.1 * len(model.names), active
