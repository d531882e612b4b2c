"""GPM (paper eqs. 2.1–2.5): THEORY §5 step, projector properties, options, end-to-end on paper and paper-g2."""

from __future__ import annotations

import json

import numpy as np
import pytest
from helpers import step_beside_the_preset

from qpik.cli import main
from qpik.controllers.gpm import exact_projector
from qpik.exceptions import InputError, UnknownNameError
from qpik.presets import make_controller
from qpik.runs import scene_controller_settings
from qpik.simulation import simulate
from qpik.state import KinematicState
from tests.test_potentials import arm5_scene


def scene_gpm(scenario, params=None):
    """GPM with the scene's defaults under ``params``, as ``qpik run`` builds it (the paper's scenes run the
    faithful method: ``limit_step=False``)."""
    return make_controller("gpm", scenario, {**scene_controller_settings(scenario, "gpm")[0], **(params or {})})


def test_first_step_matches_theory_vector(paper):
    gpm = scene_gpm(paper, {"eta": 1.0, "rho0": 1.5})
    state = KinematicState(paper.robot, paper.q0)
    ref = paper.path.reference(1)
    np.testing.assert_allclose(ref.position[:2], [5.463797, 2.034905], atol=1e-6)
    z, U = gpm.method.null_space_vector(state)
    np.testing.assert_allclose(z, [-1, -1, -0.666667, 0], atol=1e-6)
    assert abs(U - 0.055556) < 1e-6
    J = gpm.task.jacobian(state)
    P, _, _ = exact_projector(J)
    np.testing.assert_allclose(P @ z, [0.076395, -0.092469, -0.084099, 0.225123], atol=1e-6)
    result = gpm.step(state, ref)
    assert result.status == "over_velocity"  # 0.226 rad on J4 > q̇_max dt = 0.1 rad, kept (the paper's step)
    np.testing.assert_allclose(result.dq, [0.071179, -0.094613, -0.083366, 0.226287], atol=1e-6)


def test_projector_properties_on_random_configurations(paper):
    rng = np.random.default_rng(10)
    task = paper.task()
    for _ in range(20):
        q = rng.uniform(-np.pi, np.pi, 4)
        J = task.jacobian(KinematicState(paper.robot, q))
        P, _, _ = exact_projector(J)
        np.testing.assert_allclose(P @ P, P, atol=1e-12)
        np.testing.assert_allclose(J @ P, 0, atol=1e-12)
        np.testing.assert_allclose(P, P.T, atol=1e-12)
        Jp = J.T @ np.linalg.inv(J @ J.T)
        np.testing.assert_allclose(P, np.eye(4) - Jp @ J, atol=1e-10)


def test_projector_stays_exact_at_a_singularity(paper):
    # the stretched arm: all links along +y, rank J = 1
    J = paper.task().jacobian(KinematicState(paper.robot, np.zeros(4)))
    P, s, _ = exact_projector(J)
    assert s[-1] < 1e-12
    np.testing.assert_allclose(P @ P, P, atol=1e-12)
    np.testing.assert_allclose(J @ P, 0, atol=1e-12)
    assert np.trace(P) == pytest.approx(3.0)


def test_singular_jacobian_is_a_status_and_damping_handles_it(paper):
    state = KinematicState(paper.robot, np.zeros(4))
    ref = paper.path.reference(1)
    result = make_controller("gpm", paper).step(state, ref)
    assert result.status == "singular" and np.all(result.dq == 0)
    # the damped step is finite and is the damped least-squares step plus P z; at the singularity it
    # exceeds q̇_max dt, so it is flagged (limit_step off, the paper's scene) or scaled into the limits
    faithful = scene_gpm(paper, {"damping": 0.1})
    damped = faithful.step(state, ref)
    assert damped.status == "over_velocity" and np.all(np.isfinite(damped.dq))
    J, e = faithful.task.jacobian(state), faithful.task.error(state)
    P, _, _ = exact_projector(J)
    z, _ = faithful.method.null_space_vector(state)
    Jd = J.T @ np.linalg.inv(J @ J.T + 0.01 * np.eye(2))
    np.testing.assert_allclose(damped.dq, Jd @ e + P @ z, atol=1e-12)
    limited = make_controller("gpm", paper, {"damping": 0.1}).step(state, ref)
    assert limited.status == "limited" and np.all(np.isfinite(limited.dq))
    ratio = np.abs(damped.dq).max() / (paper.robot.v_max.max() * paper.dt)
    np.testing.assert_allclose(limited.dq, damped.dq / ratio, atol=1e-12)


def test_damping_keeps_an_exact_projector(paper):
    rng = np.random.default_rng(11)
    gpm = scene_gpm(paper, {"damping": 0.3, "eta": 1.0, "rho0": 3.0})
    plain = scene_gpm(paper, {"eta": 1.0, "rho0": 3.0})
    ref = paper.path.reference(1)
    for _ in range(5):
        q = paper.q0 + 0.2 * rng.standard_normal(4)
        state = KinematicState(paper.robot, q)
        J = gpm.task.jacobian(state)
        z, _ = gpm.method.null_space_vector(state)
        dq_d, dq_p = gpm.step(state, ref).dq, plain.step(state, ref).dq
        # the null-space parts agree exactly; only the task part is damped
        P, _, _ = exact_projector(J)
        tol = 1e-12 * (1.0 + np.linalg.norm(z))
        np.testing.assert_allclose(P @ dq_d, P @ z, atol=tol)
        np.testing.assert_allclose(P @ dq_p, P @ z, atol=tol)
        e = gpm.task.error(state)  # the step set the target from ref
        Jd = J.T @ np.linalg.inv(J @ J.T + 0.09 * np.eye(2))
        np.testing.assert_allclose(dq_d - P @ z, Jd @ e, atol=tol)


def test_rate_form_scales_the_null_space_term_by_dt(paper):
    state = KinematicState(paper.robot, paper.q0)
    ref = paper.path.reference(1)
    per_sample = scene_gpm(paper, {"eta": 1.0})
    rate = scene_gpm(paper, {"eta": 1.0, "rate_form": "true"})
    J = per_sample.task.jacobian(state)
    P, _, _ = exact_projector(J)
    z, _ = per_sample.method.null_space_vector(state)
    task_part = per_sample.step(state, ref).dq - P @ z
    np.testing.assert_allclose(rate.step(state, ref).dq, task_part + paper.dt * (P @ z), atol=1e-12)


def test_fixed_point_without_error_or_force(paper):
    gpm = make_controller("gpm", paper, {"rho0": 0.1})  # both control points are farther than ρ0
    state = KinematicState(paper.robot, paper.q0)
    ref = paper.path.reference(0)
    result = gpm.step(state, ref)
    np.testing.assert_allclose(result.dq, 0, atol=1e-15)
    assert result.info["U"] == 0


def test_control_points_can_be_chosen(paper):
    gpm = make_controller("gpm", paper, {"control_points": "J2,J3,J4,M_E", "eta": 1.0, "rho0": 3.0})
    state = KinematicState(paper.robot, paper.q0)
    z, _ = gpm.method.null_space_vector(state)
    assert [p.name for p in gpm.method.points] == ["J2", "J3", "J4", "M_E"]
    assert np.linalg.norm(z) > 0
    with pytest.raises(UnknownNameError, match="J4"):
        make_controller("gpm", paper, {"control_points": "J44"})


@pytest.mark.parametrize("bad", [{"eta": "-1"}, {"rho0": "0"}, {"damping": "-0.1"}, {"eta": "abc"}])
def test_bad_parameters_are_input_errors(paper, bad):
    with pytest.raises(InputError):
        make_controller("gpm", paper, bad)


def test_gpm_on_a_3d_arm(tmp_path):
    """Any arm with n > m: a 5-joint spatial arm with a 3D position task and a sphere."""
    # dt = 0.1 s: the first self-motions (up to 0.16 rad per sample) stay within q̇_max dt = 0.2 rad, so
    # every step is the method's own ("ok", not "limited")
    sc = arm5_scene(tmp_path, samples=20, ball_offset_y=0.25).with_settings({"dt": 0.1})
    state = KinematicState(sc.robot, sc.q0)
    gpm = make_controller("gpm", sc, {"eta": 0.01, "rho0": 0.5, "avoid": "points"})
    z, U = gpm.method.null_space_vector(state)
    assert U > 0 and np.linalg.norm(z) > 0
    traj = simulate(gpm, sc)
    assert traj.completed_steps == 20
    assert traj.tracking_error.max() < sc.tolerance
    assert set(traj.status) == {"ok"}


# ----------------------------------------------------------------------------- end to end
def _run(capsys, argv):
    code = main(argv)
    out = capsys.readouterr().out
    assert code == 0
    return json.loads(out)


def test_cli_gpm_paper_completes_the_circle(capsys):
    m = _run(capsys, ["run", "paper", "--controller", "gpm", "--json", "-"])
    assert m["success"] is True
    assert m["completed_steps"] == 360 and m["arc_deg"] == pytest.approx(360.0)
    assert m["min_clearance_links"] > 0.2
    assert m["tracking_error_max"] < 5e-3
    assert m["params"]["eta"] == 0.2 and m["params"]["rho0"] == 1.5
    assert m["penetration_steps"] == 0


def test_cli_gpm_paper_g2_fails_early(capsys):
    m = _run(capsys, ["run", "paper-g2", "--controller", "gpm", "--json", "-"])
    assert m["success"] is False
    assert m["first_failure_step"] is not None
    assert m["arc_deg"] <= 110
    assert m["failure_reason"]


def test_cli_bad_gpm_parameter_exits_2(capsys):
    assert main(["run", "paper", "--controller", "gpm", "--set", "eta=-2", "--steps", "2"]) == 2
    assert "eta" in capsys.readouterr().err


def test_recorded_sigma_min_is_the_smallest_singular_value(paper):
    rng = np.random.default_rng(17)
    gpm = make_controller("gpm", paper)
    ref = paper.path.reference(1)
    for _ in range(5):
        state = KinematicState(paper.robot, rng.uniform(-np.pi, np.pi, 4))
        result = gpm.step(state, ref)
        s = np.linalg.svd(gpm.task.jacobian(state), compute_uv=False)
        assert abs(result.info["sigma_min_JE"] - s[-1]) < 1e-12


# ----------------------------------------------------------------------------- limit_step
def test_runaway_step_is_scaled_into_the_velocity_limits_or_flagged(paper):
    """36° per sample: GPM's step leaves the velocity box; limit_step scales it (same direction) onto the
    box's tightest joint ("limited"), limit_step=false keeps it ("over_velocity"); neither is "ok"."""
    coarse = paper.with_settings({"samples": 10})
    state = KinematicState(coarse.robot, coarse.q0)
    ref = coarse.path.reference(1)
    bound = coarse.robot.v_max * coarse.dt
    kept = make_controller("gpm", coarse, {"limit_step": False}).step(state, ref)
    scaled = make_controller("gpm", coarse, {"limit_step": True}).step(state, ref)
    ratio = float(np.max(np.abs(kept.dq) / bound))
    assert ratio > 1
    assert kept.status == "over_velocity" and "limit_step off" in kept.message
    assert scaled.status == "limited" and "scaled" in scaled.message
    np.testing.assert_allclose(scaled.dq, kept.dq / ratio, rtol=0, atol=1e-15)
    assert np.all(np.abs(scaled.dq) <= bound * (1 + 1e-12))
    assert np.max(np.abs(scaled.dq) / bound) == pytest.approx(1.0, abs=1e-12)
    # a step within the box is untouched and stays "ok"
    small = make_controller("gpm", paper, {"limit_step": True, "rho0": 0.1}).step(state, paper.path.reference(0))
    assert small.status == "ok"


@pytest.mark.parametrize("limit", ["true", "false"])
def test_cli_runaway_gpm_is_limited_or_flagged_never_ok(capsys, limit):
    m = _run(
        capsys, ["run", "paper", "-c", "gpm", "--set", "samples=10", "--set", f"limit_step={limit}", "--json", "-"]
    )
    assert m["params"]["limit_step"] is (limit == "true")
    assert m["completed_steps"] == 10
    assert "ok" not in m["statuses"]
    bound = 10.0 * 0.01  # planar4.urdf: 10 rad/s, dt = 0.01 s
    if limit == "true":
        assert m["statuses"] == {"limited": 10}
        assert m["max_joint_step"] == pytest.approx(bound, rel=1e-12)
    else:
        assert m["statuses"] == {"over_velocity": 10}
        assert m["max_joint_step"] > bound


def test_cli_paper_runs_gpm_without_the_step_limit(capsys):
    """The paper's scene sets limit_step=false, which `qpik run` applies; --set overrides it."""
    assert _run(capsys, ["run", "paper", "-c", "gpm", "--steps", "2", "--json", "-"])["params"]["limit_step"] is False
    on = _run(capsys, ["run", "paper", "-c", "gpm", "--steps", "2", "--set", "limit_step=true", "--json", "-"])
    assert on["params"]["limit_step"] is True


# ----------------------------------------------------------------------------- the core object in a user's loop
def test_gradient_projection_in_a_user_loop_equals_the_preset(paper):
    """GradientProjection built from a FrameTask without a Scenario, stepped in the user's own loop on the
    paper's arm, gives the preset's Δq on the same state (1e-12) and the same run as `qpik run paper -c gpm`."""

    from qpik.controllers import GradientProjection
    from qpik.geometry import Circle
    from qpik.robot import Robot, builtin_urdf
    from qpik.tasks import FrameTask

    robot = Robot.from_urdf(builtin_urdf("planar4.urdf"))
    center = np.array([2 * np.sqrt(3), 2.0])
    circle = Circle("c", center=tuple(center), radius=1)
    task = FrameTask(robot, "M_E", rows="position2d")
    gpm = GradientProjection(robot, task, [circle], avoid="points", limit_step=False)  # default points: J3, J4
    assert [(p.name, p.joint) for p in gpm.points] == [(p.name, p.joint) for p in paper.control_points]
    steps = 40
    state = KinematicState(robot, np.radians([30.0, 30.0, 60.0, 30.0]))
    gpm.reset(state)
    q = step_beside_the_preset(gpm, task, scene_gpm(paper), paper, state, steps)
    traj = simulate(scene_gpm(paper), paper, steps=steps)
    np.testing.assert_allclose(q, traj.q[-1], rtol=0, atol=1e-10)
    assert traj.tracking_error.max() < paper.tolerance
