"""The `qpik` command: JSON contract, exit codes, one-line errors without tracebacks."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest
from helpers import PAPER_TOML, PLANAR_URDF, paper_toml

from qpik.cli import main

REQUIRED_KEYS = [
    "scenario", "controller", "solver", "params", "steps", "completed_steps", "success",
    "first_failure_step", "arc_deg", "tracking_error_max", "tracking_error_rms", "min_clearance_links",
    "min_clearance_control_points", "penetration_steps", "joint_path_length", "max_joint_step",
    "step_time_median_us", "step_time_p95_us", "iterations_mean", "iterations_max",
]  # fmt: skip


def run_json(capsys, *args):
    code = main([*args, "--json", "-"])
    out = capsys.readouterr().out
    assert code == 0
    return json.loads(out)


def test_no_arguments_prints_help(capsys):
    assert main([]) == 0
    assert "usage: qpik" in capsys.readouterr().out


def test_run_pinv_json_contract(capsys):
    r = run_json(capsys, "run", "paper", "--controller", "pinv")
    assert [k for k in REQUIRED_KEYS if k not in r] == []
    assert r["completed_steps"] == 360 and r["steps"] == 360
    assert r["tracking_error_max"] < 1e-3
    assert r["penetration_steps"] > 0 and r["success"] is False
    # the paper's scene runs the faithful method: its limit_step=false applies to pinv
    assert r["solver"] is None and r["params"] == {"damping": 0.0, "limit_step": False}


def test_toml_run_gives_the_same_numbers(capsys):
    a = run_json(capsys, "run", "paper", "--controller", "pinv")
    # examples/paper.toml has no limit_step = false in its [controller] table (the built-in scene has)
    b = run_json(capsys, "run", str(PAPER_TOML), "--controller", "pinv", "--set", "limit_step=false")
    for key in REQUIRED_KEYS:
        if key.startswith("step_time") or key == "scenario":
            continue
        assert a[key] == b[key], key


def test_set_and_steps(capsys):
    r = run_json(capsys, "run", "paper", "-c", "pinv", "--set", "damping=0.01", "--steps", "20")
    assert r["params"]["damping"] == 0.01
    assert r["completed_steps"] == 20


def test_limit_step_is_a_parameter_of_the_paper_methods(capsys):
    for controller in ("pinv", "gpm", "ejm", "ejm-newton"):
        r = run_json(capsys, "run", "paper", "-c", controller, "--steps", "1", "--set", "limit_step=true")
        assert r["params"]["limit_step"] is True, controller
        r = run_json(capsys, "run", "paper", "-c", controller, "--steps", "1")
        assert r["params"]["limit_step"] is False, controller  # the scene's default
    assert main(["run", "paper", "-c", "pinv", "--set", "limit_step=maybe", "--steps", "1"]) == 2
    assert "limit_step" in capsys.readouterr().err


def test_ejm_first_sample_jump_is_flagged_or_limited(capsys):
    """EJM's first sample jumps ≈ 83° to the optimum of g: kept and flagged on the paper's scene, scaled into
    q̇_max dt = 0.1 rad with limit_step=true."""
    kept = run_json(capsys, "run", "paper", "-c", "ejm-newton", "--steps", "3")
    assert kept["statuses"] == {"over_velocity": 1, "ok": 2} and kept["max_joint_step"] > 0.5
    limited = run_json(capsys, "run", "paper", "-c", "ejm-newton", "--steps", "3", "--set", "limit_step=true")
    assert limited["statuses"] == {"limited": 3}  # still catching up with the optimum after the first sample
    assert limited["max_joint_step"] == pytest.approx(0.1, rel=1e-9)


def test_scenarios_and_solvers_list(capsys):
    assert main(["scenarios"]) == 0
    out = capsys.readouterr().out
    assert "paper" in out and "paper-g2" in out
    assert main(["solvers"]) == 0
    assert "daqp" in capsys.readouterr().out


def test_plot_is_written(tmp_path, capsys):
    png = tmp_path / "run.png"
    assert main(["run", "paper", "-c", "pinv", "--steps", "40", "--plot", str(png)]) == 0
    assert png.stat().st_size > 10_000


def _cli(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "qpik.cli", *args], capture_output=True, text=True, cwd=cwd)


def _bad(tmp_path, replace):
    return str(paper_toml(tmp_path, replace))


BAD_INPUTS = {
    "unknown scenario": (lambda tmp: ["run", "no-such-scene", "-c", "pinv"], "unknown scenario 'no-such-scene'"),
    "unknown controller": (lambda tmp: ["run", "paper", "-c", "gmp"], "unknown controller 'gmp'"),
    "unknown parameter": (lambda tmp: ["run", "paper", "-c", "pinv", "--set", "dampng=1"], "did you mean 'damping'"),
    "bad parameter value": (lambda tmp: ["run", "paper", "-c", "pinv", "--set", "damping=abc"], "expects float"),
    "missing urdf": (lambda tmp: ["run", _bad(tmp, {str(PLANAR_URDF): "/nowhere/arm.urdf"}), "-c", "pinv"],
                     "URDF file not found"),
    "malformed urdf": (lambda tmp: ["run", _malformed(tmp), "-c", "pinv"], "malformed URDF"),
    "unknown frame": (lambda tmp: ["run", _bad(tmp, {'end_effector = "M_E"': 'end_effector = "tip"'}), "-c", "pinv"],
                      "unknown frame 'tip'"),
    "nan in q0": (lambda tmp: ["run", _bad(tmp, {"q0 = [0.5235987755982988,": "q0 = [nan,"}), "-c", "pinv"],
                  "must be finite"),
    "negative radius": (lambda tmp: ["run", _bad(tmp, {"radius = 1.0": "radius = -1.0"}), "-c", "pinv"],
                        "radius must be a positive"),
    "unknown toml key": (lambda tmp: ["run", _bad(tmp, {"[task]": "[tsak]"}), "-c", "pinv"],
                         "unknown key 'tsak'"),
    "missing scenario file": (lambda tmp: ["run", str(tmp / "none.toml"), "-c", "pinv"], "scenario file not found"),
    "solver on pinv": (lambda tmp: ["run", "paper", "-c", "pinv", "--solver", "daqp"], "uses no QP solver"),
    "bad --set": (lambda tmp: ["run", "paper", "-c", "pinv", "--set", "damping"], "key=value"),
}  # fmt: skip


def _malformed(tmp):
    urdf = tmp / "bad.urdf"
    urdf.write_text("<robot name='x'><link name='a'>")
    return _bad(tmp, {str(PLANAR_URDF): str(urdf)})


@pytest.mark.parametrize("case", sorted(BAD_INPUTS))
def test_bad_input_exits_2_with_one_line(tmp_path, capsys, case):
    make_args, message = BAD_INPUTS[case]
    code = main(make_args(tmp_path))
    captured = capsys.readouterr()
    assert code == 2
    assert message in captured.err
    assert "Traceback" not in captured.err + captured.out
    assert len(captured.err.strip().splitlines()) == 1


def test_installed_command_reports_bad_input_without_traceback(tmp_path):
    proc = _cli("run", "papr", "--controller", "pinv", cwd=tmp_path)
    assert proc.returncode == 2
    assert "did you mean 'paper'" in proc.stderr
    assert "Traceback" not in proc.stderr


def test_bad_argument_syntax_exits_2(capsys):
    assert main(["run", "paper", "--steps", "many"]) == 2
    assert "invalid int value" in capsys.readouterr().err


def test_malformed_urdf_gives_one_stderr_line_from_the_command(tmp_path):
    proc = _cli("run", _malformed(tmp_path), "-c", "pinv", cwd=tmp_path)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "malformed URDF" in lines[0], proc.stderr
