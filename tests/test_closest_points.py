"""The links' closest points for GPM and EJM on 3D arms, and the safety filter of the paper's methods.

What these protect: the potential's force at the moving witness points is the gradient of the summed potential
(finite differences of coal's distances), the filter keeps every pair at its safety distance to first order and
leaves the method's step alone when nothing is in the way, the 3D scenes' defaults keep every body out of the
obstacle (clearances recomputed with coal on the saved motion), and the paper's published runs do not move.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from qpik.closest_points import ClosestPoints, link_distance_model
from qpik.collision import CoalDistanceModel
from qpik.controllers import GradientProjection
from qpik.controllers.safety import SafetyFilter
from qpik.geometry import Sphere
from qpik.potentials import repulsive_potential
from qpik.runs import execute, prepare_run
from qpik.scenarios.arms import PANDA_Q0, panda
from qpik.state import KinematicState
from qpik.tasks import FrameTask

ROOT = Path(__file__).resolve().parent.parent
PUBLISHED = json.loads((ROOT / "docs" / "figures" / "compare" / "summary.json").read_text())


@pytest.fixture(scope="module")
def elbow_scene():
    """The Panda at a configuration off q0 and a sphere 4 cm from its upper arm (link 3)."""
    robot = panda()
    q = np.array(PANDA_Q0) + np.array([0.1, 0.2, -0.1, 0.3, 0.2, -0.2, 0.1])
    state = KinematicState(robot, q)
    elbow = state.joint_placement(4).translation
    sphere = Sphere("s", center=elbow + np.array([0.0, 0.2, 0.0]), radius=0.05)
    return robot, q, sphere


def test_closest_points_raise_the_broadphase_to_the_reach(elbow_scene):
    robot, q, sphere = elbow_scene
    model = CoalDistanceModel(robot, [sphere], activation_distance=0.05)
    pairs = ClosestPoints(robot, model, 0.25)
    assert model.activation_distance == 0.25
    assert pairs.obstacle_pairs == pairs.pair_count == len(model.names)
    state = KinematicState(robot, q)
    got = pairs.evaluate(state)
    exact = CoalDistanceModel(robot, [sphere]).evaluate(state, with_rows=False).d
    near = exact < 0.25
    assert near.sum() >= 3
    np.testing.assert_allclose(got.d[near], exact[near], atol=1e-7)


def test_obstacle_only_drops_the_self_pairs_and_keeps_the_distances(elbow_scene):
    robot, q, sphere = elbow_scene
    from qpik.scenarios.arms import panda_srdf

    full = ClosestPoints(robot, CoalDistanceModel(robot, [sphere], self_collision=True, srdf=panda_srdf()), 0.3)
    assert full.self_pairs > 0
    alone = full.obstacle_only()
    assert alone.self_pairs == 0 and alone.pair_count == full.obstacle_pairs
    state = KinematicState(robot, q)
    exact, broad = alone.evaluate(state).d, full.evaluate(state).obstacle_d
    near = broad < 0.3  # beyond its activation distance the full model gives a bounding-sphere lower bound
    assert near.sum() >= 3
    np.testing.assert_allclose(exact[near], broad[near], atol=1e-9)
    assert np.all(exact[~near] >= broad[~near] - 1e-12)


def _potential(robot, sphere, q, eta, rho0):
    """ΣU over every body × sphere pair, from coal's exact distances (an independent model)."""
    state = KinematicState(robot, q)
    d = CoalDistanceModel(robot, [sphere]).evaluate(state, with_rows=False).d
    return float(repulsive_potential(d, eta, rho0).sum())


def test_link_force_is_minus_the_gradient_of_the_summed_potential(elbow_scene):
    """z = Σ_j w_j ∇d_j at the moving witness points equals −∂(ΣU)/∂q by central differences (1e-6 relative)."""
    robot, q, sphere = elbow_scene
    eta, rho0 = 1e-5, 0.15
    gpm = GradientProjection(robot, FrameTask(robot, "panda_hand", rows="position"), [sphere], eta=eta, rho0=rho0)
    assert gpm.avoid == "links" and gpm.points == ()
    state = KinematicState(robot, q)
    z, U = gpm.null_space_vector(state)
    assert pytest.approx(_potential(robot, sphere, q, eta, rho0), rel=1e-9) == U
    assert np.linalg.norm(z) > 1e-3
    h = 1e-6
    grad = np.empty(robot.nv)
    for k in range(robot.nv):
        e = np.zeros(robot.nv)
        e[k] = h
        up = _potential(robot, sphere, pin.integrate(robot.model, q, e), eta, rho0)
        down = _potential(robot, sphere, pin.integrate(robot.model, q, -e), eta, rho0)
        grad[k] = (up - down) / (2 * h)
    np.testing.assert_allclose(z, -grad, rtol=1e-5, atol=1e-6 * np.abs(z).max())


def test_link_form_keeps_the_task_and_moves_in_its_null_space(elbow_scene):
    robot, q, sphere = elbow_scene
    task = FrameTask(robot, "panda_hand", rows="position")
    state = KinematicState(robot, q)
    task.set_target(position=state.frame_position(task.frame_id) + np.array([0.002, 0.0, -0.001]))
    gpm = GradientProjection(robot, task, [sphere], eta=1e-5, rho0=0.15, limit_step=False)
    result = gpm.solve(state, 0.01)
    J, e = task.jacobian(state), task.error(state)
    np.testing.assert_allclose(J @ result.dq, e, atol=1e-12)
    plain = np.linalg.pinv(J) @ e
    assert np.linalg.norm(result.dq - plain) > 1e-4  # the potential moved the arm in the null space


def test_default_link_model_is_coal_on_collision_bodies(elbow_scene):
    robot, _, sphere = elbow_scene
    assert isinstance(link_distance_model(robot, [sphere]), CoalDistanceModel)


# ----------------------------------------------------------------------------- the safety filter
def _filter_case(seed=3, n=7, pairs=6):
    rng = np.random.default_rng(seed)
    J = rng.normal(size=(3, n))
    rows = rng.normal(size=(pairs, n)) * 0.3
    d = rng.uniform(0.021, 0.06, pairs)
    return J, rows, d, rng


def test_filter_leaves_a_safe_step_alone():
    J, rows, d, _rng = _filter_case()
    f = SafetyFilter(0.02, 0.005)
    dq = np.zeros(7)
    out, status, held = f.apply(d, rows, len(d), dq, J)
    assert out is dq and status == "ok" and held == 0


def test_filter_holds_every_pair_and_changes_the_task_least():
    J, rows, d, _rng = _filter_case()
    f = SafetyFilter(0.02, 0.005)
    dq = -0.2 * rows[0] / np.linalg.norm(rows[0])  # drives pair 0 through its safety distance
    assert d[0] + rows[0] @ dq < 0.02
    out, status, held = f.apply(d, rows, len(d), dq, J)
    assert status == "ok" and held >= 1
    assert np.all(d + rows @ out >= 0.02 - 1e-9)
    # no feasible step on the segment from dq to zero changes the task less (the filter is the optimum)
    cost = lambda x: float(np.sum((J @ (x - dq)) ** 2))  # noqa: E731
    for t in np.linspace(0.0, 1.0, 21):
        x = t * dq
        if np.all(d + rows @ x >= 0.02 - 1e-12):
            assert cost(out) <= cost(x) + 1e-12


def test_filter_self_pairs_use_their_own_distance_and_the_box():
    J, rows, d, _rng = _filter_case()
    f = SafetyFilter(0.02, 0.005)
    d = d.copy()
    d[-1] = 0.004  # a self pair (the last) inside its own distance: pushed out to 5 mm, not to 20 mm
    dq = np.zeros(7)
    out, status, _ = f.apply(d, rows, len(d) - 1, dq, J, box=np.full(7, 0.5))
    assert status == "ok"
    assert d[-1] + rows[-1] @ out == pytest.approx(0.005, abs=1e-9)
    assert np.all(np.abs(out) <= 0.5 + 1e-12)


def test_filter_softens_conflicting_distances():
    f = SafetyFilter(0.02, 0.005)
    row = np.array([1.0, 0.0])
    rows = np.array([row, -row])  # two pairs pushed apart by the same motion: no step holds both at 2 cm
    d = np.array([0.0, 0.0])
    out, status, _ = f.apply(d, rows, 2, np.zeros(2), np.eye(2))
    assert status == "relaxed" and np.all(np.isfinite(out))


# ----------------------------------------------------------------------------- the scenes' defaults, end to end
def _coal_clearances(run, traj):
    """(obstacle clearance, self clearance) over the saved motion, by fresh coal models (not the controller's)."""
    from qpik.scenarios.arms import panda_srdf, ur5_srdf

    sc = run.scenario
    srdf = panda_srdf() if sc.name.startswith("panda") else ur5_srdf()
    obstacle = CoalDistanceModel(sc.robot, sc.obstacles)
    both = CoalDistanceModel(sc.robot, sc.obstacles, self_collision=True, srdf=srdf)
    state = KinematicState(sc.robot, sc.q0)
    o, s = math.inf, math.inf
    for q in traj.q:
        state.update(q)
        o = min(o, obstacle.evaluate(state, with_rows=False).d.min())
        s = min(s, both.evaluate(state, with_rows=False).d[len(obstacle.names) :].min())
    return o, s


@pytest.mark.parametrize("scene", ["panda-sphere", "ur5-box"])
def test_gpm_defaults_keep_every_body_out_of_the_obstacle(scene):
    run = prepare_run(scene, "gpm", None, {})
    assert run.controller.params.avoid == "links" and run.controller.params.d_s == 0.02
    traj, row = execute(run)
    assert row["completed_steps"] == row["steps"] and row["penetration_steps"] == 0
    obstacle, own = _coal_clearances(run, traj)
    assert obstacle >= 0.02 - 1e-3 and own > 0


def test_without_the_safety_distance_the_hand_enters_the_sphere():
    """panda-sphere's path runs into its sphere: the hand's bodies, which a pose task fixes, cannot avoid it in the
    null space (the bound the filter lifts)."""
    run = prepare_run("panda-sphere", "gpm", None, {"d_s": "none", "samples": "130"})
    _traj, row = execute(run)
    assert row["penetration_steps"] > 0 and "panda_hand" in row["failure_reason"]


# ----------------------------------------------------------------------------- the paper's runs unchanged
@pytest.mark.parametrize("controller", ["gpm", "ejm-newton"])
def test_paper_runs_equal_the_published_ones(controller):
    """`qpik run paper -c gpm | ejm-newton` gives docs/figures/compare's numbers to 1e-9 (timings aside; the
    parameters may only grow by the new ones, at their defaults)."""
    published = next(r for r in PUBLISHED if r["controller"] == controller)
    _, row = execute(prepare_run("paper", controller, None, {}))
    for key, value in published.items():
        if key in ("step_time_median_us", "step_time_p95_us"):
            continue
        if key == "params":
            assert {k: row["params"][k] for k in value} == value
            assert set(row["params"]) - set(value) <= {"avoid", "d_s", "d_s_self"}
            assert row["params"].get("d_s") is None
        else:
            _same(row[key], value, key)


def _same(got, want, where):
    """Equal JSON values, numbers to 1e-9 (relative above 1, absolute below: near-zero indicators such as
    min ‖f_c‖ ≈ 5e-10 carry the rounding of the machine), nested dicts compared key by key."""
    if isinstance(want, dict):
        assert set(got) == set(want), where
        for k in want:
            _same(got[k], want[k], f"{where}.{k}")
    elif isinstance(want, float):
        assert got == pytest.approx(want, rel=1e-9, abs=1e-9), where
    else:
        assert got == want, where


# ----------------------------------------------------------------------------- EJM over the links' closest points
def _objective(robot, sphere, q):
    """g = Σ 1/d over every body × sphere pair, from coal's exact distances (an independent model)."""
    d = CoalDistanceModel(robot, [sphere]).evaluate(KinematicState(robot, q), with_rows=False).d
    return float(np.sum(1.0 / d))


def _numeric_gradient(f, robot, q, h=1e-6):
    out = np.empty(robot.nv)
    for k in range(robot.nv):
        e = np.zeros(robot.nv)
        e[k] = h
        out[k] = (f(pin.integrate(robot.model, q, e)) - f(pin.integrate(robot.model, q, -e))) / (2 * h)
    return out


@pytest.mark.parametrize(("rows", "r"), [("pose", 1), ("position", 4)])
def test_ejm_links_objective_on_the_panda(elbow_scene, rows, r):
    """Any degree of redundancy: N is n × r with J_E N = 0, ∇g at the moving witness points is the gradient of
    Σ 1/d (finite differences of coal's distances), f_c = Nᵀ∇g, and J_ext is square."""
    from qpik.controllers import ExtendedJacobianNewton

    robot, q, sphere = elbow_scene
    task = FrameTask(robot, "panda_hand", rows=rows)
    task.set_target_from_state(KinematicState(robot, q))
    ejm = ExtendedJacobianNewton(robot, task, [sphere], objective="links")
    assert ejm.objective == "links"
    s = ejm.extended.evaluate(q)
    assert s.N.shape == (7, r) and s.J_ext.shape == (7, 7)
    np.testing.assert_allclose(s.JE @ s.N, 0, atol=1e-12 * np.abs(s.N).max())
    assert s.g == pytest.approx(_objective(robot, sphere, q), rel=1e-9)
    grad = _numeric_gradient(lambda x: _objective(robot, sphere, x), robot, q)
    np.testing.assert_allclose(s.grad, grad, rtol=1e-5, atol=1e-6 * np.abs(grad).max())
    np.testing.assert_allclose(s.fc, s.N.T @ s.grad, rtol=1e-12)


def test_ejm_newton_reaches_an_optimum_of_g_on_the_self_motion(elbow_scene):
    """Pose task (r = 1): one sample converges (‖ε‖ ≤ ε_d) to a configuration where ∇g, by finite differences of
    coal's distances, has no component along the self-motion (the null vector of J_E by SVD); θ was not one, so
    the faithful method jumps there in one sample (flagged over_velocity). From there the transpose iteration
    (eq. 3.5) converges for the next reference."""
    from qpik.controllers import ExtendedJacobian, ExtendedJacobianNewton

    robot, q, sphere = elbow_scene
    state = KinematicState(robot, q)
    task = FrameTask(robot, "panda_hand", rows="pose")
    task.set_target_from_state(state)
    start = state.frame_position(task.frame_id)
    task.target_position = start + np.array([0.003, -0.002, 0.001])
    newton = ExtendedJacobianNewton(robot, task, [sphere], objective="links", limit_step=False)
    newton.reset(state)
    result = newton.solve(state, 0.01)
    assert result.status == "over_velocity" and result.info["eps_norm"] <= 1e-3
    q1 = pin.integrate(robot.model, q, result.dq)

    def along_self_motion(x):
        v = np.linalg.svd(task.jacobian(KinematicState(robot, x)))[2][-1]
        grad = _numeric_gradient(lambda y: _objective(robot, sphere, y), robot, x)
        return abs(v @ grad) / np.linalg.norm(grad)

    assert along_self_motion(q1) < 1e-3 < 0.1 < along_self_motion(q)
    task.target_position = start + np.array([0.005, -0.002, 0.001])
    transpose = ExtendedJacobian(robot, task, [sphere], objective="links", limit_step=False)
    state1 = KinematicState(robot, q1)
    transpose.reset(state1)
    step = transpose.solve(state1, 0.01)
    assert step.status == "ok" and step.iterations > 1 and step.info["eps_norm"] <= 1e-3


def test_ejm_newton_defaults_on_panda_sphere_keep_the_bodies_out():
    """ejm-newton as `qpik run panda-sphere` builds it, past the samples where the hand meets the sphere: no
    body inside it (coal on the saved motion), the singularity indicators recorded."""
    run = prepare_run("panda-sphere", "ejm-newton", None, {})
    assert run.controller.params.objective == "links" and run.controller.params.d_s == 0.02
    traj, row = execute(run, steps=150)
    obstacle, own = _coal_clearances(run, traj)
    assert row["penetration_steps"] == 0 and obstacle >= 0.02 - 1e-3 and own > 0
    assert traj.info["held_pairs"].max() >= 1  # the filter held the hand off the path
    assert {"det_Jext", "det_Ja", "algorithmic_crossings"} <= set(row["indicators"])
