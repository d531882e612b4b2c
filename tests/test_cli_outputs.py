"""The command's outputs when standard output fails, JSON on stdout alone, and bounds on what a command accepts."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest


def qpik(*args: str, cwd: Path | None = None, stdout=subprocess.PIPE, timeout: float = 300):
    return subprocess.run([sys.executable, "-m", "qpik.cli", *args], stdout=stdout, stderr=subprocess.PIPE,
                          text=True, cwd=cwd, timeout=timeout)  # fmt: skip


def refused(proc) -> str:
    """The one line of a clean refusal (exit 2, no traceback)."""
    lines = [line for line in proc.stderr.splitlines() if line.strip()]
    assert proc.returncode == 2, (proc.returncode, proc.stderr)
    assert len(lines) == 1 and "Traceback" not in proc.stderr, proc.stderr
    return lines[0]


def test_the_files_are_written_when_stdout_fails(tmp_path):
    args = ("run", "paper", "-c", "pinv", "--steps", "5", "--save", "r.npz", "--plot", "r.png", "--json", "r.json")
    with open("/dev/full", "w") as full:
        proc = qpik(*args, cwd=tmp_path, stdout=full)
    assert proc.returncode == 1 and "cannot write to standard output" in proc.stderr, proc.stderr
    assert "Traceback" not in proc.stderr and "internal error" not in proc.stderr
    for name in ("r.npz", "r.png", "r.json"):
        assert (tmp_path / name).stat().st_size > 0, name
    # a closed pipe: the reader went away before the summary
    reader = subprocess.Popen(["true"], stdin=subprocess.PIPE)
    reader.wait()
    proc = subprocess.run([sys.executable, "-m", "qpik.cli", "compare", "paper", "--controllers", "pinv",
                           "--steps", "5", "--out", "cmp", "--no-progress"], stdout=reader.stdin,
                          stderr=subprocess.PIPE, text=True, cwd=tmp_path, timeout=300)  # fmt: skip
    reader.stdin.close()
    assert proc.returncode == 1 and "Traceback" not in proc.stderr, proc.stderr
    assert (tmp_path / "cmp" / "summary.json").stat().st_size > 0


def test_compare_json_on_stdout_is_json_alone(tmp_path):
    proc = qpik("compare", "paper", "--controllers", "pinv,qp", "--steps", "5", "--json", "-", "--no-progress",
                "--out", "cmp", cwd=tmp_path)  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    runs = json.loads(proc.stdout)
    assert [r["controller"] for r in runs] == ["pinv", "qp"]
    assert "wrote" in proc.stderr


@pytest.mark.parametrize("out", ["--save", "--json", "--plot"])
def test_empty_output_paths_are_refused(tmp_path, out):
    assert "empty" in refused(qpik("run", "paper", "-c", "pinv", "--steps", "2", out, "", cwd=tmp_path))


def test_empty_or_device_output_paths_are_refused(tmp_path):
    assert "--out is empty" in refused(qpik("compare", "paper", "--controllers", "pinv", "--out", "", cwd=tmp_path))
    assert "not a regular file" in refused(qpik("run", "paper", "-c", "pinv", "--save", "/dev/null", cwd=tmp_path))


@pytest.mark.parametrize("links", ["[]", '[["J1", "J2"]]'])
def test_links_that_leave_out_part_of_the_arm_are_refused(tmp_path, links):
    """A run whose links leave out bodies of the chain is not judged on them: it is refused, not a success."""
    from helpers import paper_toml

    scene = paper_toml(tmp_path, {'control_points = ["J3", "J4"]': f'control_points = ["J3", "J4"]\nlinks = {links}'})
    for controller in ("qp", "pinv"):
        line = refused(qpik("run", str(scene), "-c", controller, "--steps", "2", cwd=tmp_path))
        assert "links leave out the chain's link(s)" in line and "link4" in line, line
    whole = paper_toml(tmp_path, {'control_points = ["J3", "J4"]': 'control_points = ["J3", "J4"]\nlinks = '
                                  '[["J1", "J2"], ["J2", "J3"], ["J3", "J4"], ["J4", "M_E"]]'})  # fmt: skip
    assert qpik("run", str(whole), "-c", "pinv", "--steps", "2", cwd=tmp_path).returncode == 0


def test_an_unknown_flag_points_to_the_right_help():
    assert refused(qpik("--frobnicate")).endswith("(see 'qpik --help')")
    assert refused(qpik("run", "paper", "--steps", "x")).endswith("(see 'qpik run --help')")
