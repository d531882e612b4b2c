"""Packaging: the URDFs ship inside the wheel, so a non-editable install finds them."""

from __future__ import annotations

import subprocess
import sys
import zipfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def test_wheel_contains_the_urdfs_and_the_compiled_kernels(tmp_path):
    proc = subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "-w", str(tmp_path), str(ROOT)],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    wheel = next(tmp_path.glob("qpik-*.whl"))
    names = zipfile.ZipFile(wheel).namelist()
    assert "qpik/urdf/planar4.urdf" in names
    assert "qpik/urdf/planar4_textbook.urdf" in names
    assert "qpik/cli.py" in names
    assert "qpik/py.typed" in names  # the package's type hints are for its users too
    for module in ("runs", "studies/parallel", "studies/campaign/scenes", "plots/sweep", "viewer/server"):
        assert f"qpik/{module}.py" in names
    for kernel in ("_planar_kernel", "_qp_kernel", "_distance_kernel"):  # the compiled kernels are built into the wheel
        assert any(n.startswith(f"qpik/{kernel}.") and n.endswith(".so") for n in names), names


def test_builtin_urdf_resolves():
    from qpik.robot import builtin_urdf

    assert builtin_urdf("planar4.urdf").is_file()
