"""GPM (paper eqs. 2.1–2.5): THEORY §5 step, projector properties, options, end-to-end on paper and paper-g2."""

from __future__ import annotations

import json

import numpy as np
import pytest

from qpik.cli import main
from qpik.controllers import make_controller
from qpik.controllers.gpm import exact_projector
from qpik.exceptions import InputError, UnknownNameError
from qpik.simulation import simulate
from qpik.state import KinematicState
from tests.test_potentials import arm5_scene


def test_first_step_matches_theory_vector(paper):
    gpm = make_controller("gpm", paper, {"eta": 1.0, "rho0": 1.5})
    state = KinematicState(paper.robot, paper.q0)
    ref = paper.path.reference(1)
    np.testing.assert_allclose(ref.position[:2], [5.463797, 2.034905], atol=1e-6)
    z, U = gpm.null_space_vector(state)
    np.testing.assert_allclose(z, [-1, -1, -0.666667, 0], atol=1e-6)
    assert abs(U - 0.055556) < 1e-6
    J = gpm.task.jacobian(state)
    P, _, _ = exact_projector(J)
    np.testing.assert_allclose(P @ z, [0.076395, -0.092469, -0.084099, 0.225123], atol=1e-6)
    result = gpm.step(state, ref)
    assert result.status == "ok"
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
    damped = make_controller("gpm", paper, {"damping": 0.1}).step(state, ref)
    assert damped.status == "ok" and np.all(np.isfinite(damped.dq))


def test_damping_keeps_an_exact_projector(paper):
    rng = np.random.default_rng(11)
    gpm = make_controller("gpm", paper, {"damping": 0.3, "eta": 1.0, "rho0": 3.0})
    plain = make_controller("gpm", paper, {"eta": 1.0, "rho0": 3.0})
    ref = paper.path.reference(1)
    for _ in range(5):
        q = paper.q0 + 0.2 * rng.standard_normal(4)
        state = KinematicState(paper.robot, q)
        J = gpm.task.jacobian(state)
        z, _ = gpm.null_space_vector(state)
        dq_d, dq_p = gpm.step(state, ref).dq, plain.step(state, ref).dq
        # the null-space parts agree exactly; only the task part is damped
        P, _, _ = exact_projector(J)
        tol = 1e-12 * (1.0 + np.linalg.norm(z))
        np.testing.assert_allclose(P @ dq_d, P @ z, atol=tol)
        np.testing.assert_allclose(P @ dq_p, P @ z, atol=tol)
        e = gpm.task.error(state, ref)
        Jd = J.T @ np.linalg.inv(J @ J.T + 0.09 * np.eye(2))
        np.testing.assert_allclose(dq_d - P @ z, Jd @ e, atol=tol)


def test_rate_form_scales_the_null_space_term_by_dt(paper):
    state = KinematicState(paper.robot, paper.q0)
    ref = paper.path.reference(1)
    per_sample = make_controller("gpm", paper, {"eta": 1.0})
    rate = make_controller("gpm", paper, {"eta": 1.0, "rate_form": "true"})
    J = per_sample.task.jacobian(state)
    P, _, _ = exact_projector(J)
    z, _ = per_sample.null_space_vector(state)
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
    z, _ = gpm.null_space_vector(state)
    assert [p.name for p in gpm.points] == ["J2", "J3", "J4", "M_E"]
    assert np.linalg.norm(z) > 0
    with pytest.raises(UnknownNameError, match="J4"):
        make_controller("gpm", paper, {"control_points": "J44"})


@pytest.mark.parametrize("bad", [{"eta": "-1"}, {"rho0": "0"}, {"damping": "-0.1"}, {"eta": "abc"}])
def test_bad_parameters_are_input_errors(paper, bad):
    with pytest.raises(InputError):
        make_controller("gpm", paper, bad)


def test_gpm_on_a_3d_arm(tmp_path):
    """Any arm with n > m: a 5-joint spatial arm with a 3D position task and a sphere."""
    sc = arm5_scene(tmp_path, samples=20, ball_offset_y=0.25)
    state = KinematicState(sc.robot, sc.q0)
    gpm = make_controller("gpm", sc, {"eta": 0.01, "rho0": 0.5})
    z, U = gpm.null_space_vector(state)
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
