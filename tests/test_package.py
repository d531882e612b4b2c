"""Packaging: what a plain `pip install .` gets is the tree, compared file by file, not against a list.

The wheel must hold every Python and data file under ``qpik/`` and ``urdf/`` (installed as ``qpik.urdf``); the
sdist every file of both folders, the C sources included, so a wheel can be built from it. A file added later
with a suffix the package data does not name, or a package setuptools does not find, fails here.
"""

from __future__ import annotations

import shutil
import subprocess
import sys
import tarfile
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
# built from the sources at install time, never shipped as such in the wheel
SOURCE_ONLY = (".c", ".h")


def tree_files() -> list[str]:
    """The files of qpik/ and urdf/ in the tree, as paths relative to the root (caches and builds left out)."""
    files = []
    for top in ("qpik", "urdf"):
        for path in sorted((ROOT / top).rglob("*")):
            if path.is_dir() or "__pycache__" in path.parts or path.suffix in (".so", ".pyc", ".pyd"):
                continue
            files.append(path.relative_to(ROOT).as_posix())
    return files


def missing_from_wheel(wheel_names: set[str]) -> list[str]:
    """Tree files a wheel lacks (urdf/X installs as qpik/urdf/X; C sources are compiled, not shipped)."""
    wanted = [f for f in tree_files() if not f.endswith(SOURCE_ONLY)]
    return [f for f in wanted if ("qpik/" + f if f.startswith("urdf/") else f) not in wheel_names]


def missing_from_sdist(sdist_names: set[str]) -> list[str]:
    """Tree files an sdist lacks (its members sit under one top folder, qpik-VERSION/)."""
    inside = {name.split("/", 1)[1] for name in sdist_names if "/" in name}
    return [f for f in tree_files() if f not in inside]


def fresh_copy(dest: Path) -> Path:
    """The tree as a fresh clone has it: the files git tracks or would track, none of the build's leftovers
    (a stale ``build/`` or ``*.egg-info/SOURCES.txt`` would otherwise fill a gap in the package settings)."""
    listed = subprocess.run(
        ["git", "ls-files", "--cached", "--others", "--exclude-standard", "-z"],
        cwd=ROOT,
        capture_output=True,
        check=True,
    ).stdout.decode()
    for name in filter(None, listed.split("\0")):
        source = ROOT / name
        if source.is_file():
            (dest / name).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(source, dest / name)
    return dest


@pytest.fixture(scope="module")
def built(tmp_path_factory) -> dict[str, Path]:
    """An sdist of a fresh copy of the tree, and a wheel built from that sdist (what `python -m build` does)."""
    if shutil.which("git") is None or not (ROOT / ".git").exists():
        pytest.skip("the packaging check copies the tree with git")
    source = fresh_copy(tmp_path_factory.mktemp("clone"))
    out = tmp_path_factory.mktemp("dist")
    proc = subprocess.run(
        [sys.executable, "-m", "build", "--outdir", str(out), str(source)], capture_output=True, text=True
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    return {"wheel": next(out.glob("qpik-*.whl")), "sdist": next(out.glob("qpik-*.tar.gz"))}


def wheel_names(built) -> set[str]:
    return set(zipfile.ZipFile(built["wheel"]).namelist())


def test_the_wheel_holds_every_file_of_the_tree(built):
    names = wheel_names(built)
    assert missing_from_wheel(names) == []
    assert "qpik/py.typed" in names  # the package's type hints are for its users too


def test_the_wheel_holds_the_compiled_kernels(built):
    names = wheel_names(built)
    for kernel in ("_planar_kernel", "_qp_kernel", "_distance_kernel"):
        assert any(n.startswith(f"qpik/{kernel}.") and n.endswith(".so") for n in names), kernel


def test_the_sdist_holds_every_file_of_the_tree(built):
    with tarfile.open(built["sdist"]) as archive:
        assert missing_from_sdist(set(archive.getnames())) == []


def test_the_comparison_notices_a_missing_package_or_data_file(built):
    """The check itself can fail: drop a whole package, then one data file, and it names what is gone."""
    names = wheel_names(built)
    without_package = {n for n in names if not n.startswith("qpik/problem/")}
    assert "qpik/problem/__init__.py" in missing_from_wheel(without_package)
    without_data = names - {"qpik/urdf/planar4.urdf"}
    assert missing_from_wheel(without_data) == ["urdf/planar4.urdf"]
    without_toml = {n for n in names if not n.endswith(".toml")}
    assert {"qpik/scenarios/panda_sphere.toml", "qpik/scenarios/ur5_box.toml"} <= set(missing_from_wheel(without_toml))


def test_one_version(built):
    import qpik

    assert built["wheel"].name.startswith(f"qpik-{qpik.__version__}-"), (built["wheel"].name, qpik.__version__)


def test_builtin_urdf_resolves():
    from qpik.robot import builtin_urdf

    assert builtin_urdf("planar4.urdf").is_file()
