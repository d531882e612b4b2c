"""Test helpers: scenario files derived from examples/paper.toml, a paper method in a user's loop."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin

from qpik.state import KinematicState

ROOT = Path(__file__).resolve().parent.parent
PAPER_TOML = ROOT / "examples" / "paper.toml"
PLANAR_URDF = ROOT / "urdf" / "planar4.urdf"


def paper_toml(tmp_path: Path, replace: dict[str, str] | None = None, append: str = "") -> Path:
    """A copy of examples/paper.toml in tmp_path with text replacements, the URDF path made absolute."""
    text = PAPER_TOML.read_text().replace('"../urdf/planar4.urdf"', f'"{PLANAR_URDF}"')
    for old, new in (replace or {}).items():
        if old not in text:
            raise KeyError(f"{old!r} not in paper.toml")
        text = text.replace(old, new)
    path = tmp_path / "scene.toml"
    path.write_text(text + append)
    return path


def chain_urdf(joints: int) -> str:
    """A URDF text: a chain of ``joints`` revolute joints without geometry."""
    links = "".join(f'<link name="l{i}"/>' for i in range(joints + 1))
    chain = "".join(
        f'<joint name="j{i}" type="revolute"><parent link="l{i}"/><child link="l{i + 1}"/>'
        f'<axis xyz="0 0 1"/><limit lower="-1" upper="1" effort="1" velocity="1"/></joint>'
        for i in range(joints)
    )
    return f'<robot name="chain">{links}{chain}</robot>'


def mimic_urdf() -> str:
    """planar4.urdf's text with J4 mimicking J3."""
    text = PLANAR_URDF.read_text()
    end = text.index("</joint>", text.index('<joint name="J4"'))
    return text[:end] + '<mimic joint="J3" multiplier="1"/>\n  ' + text[end:]


def continuous_urdf() -> str:
    """planar4.urdf's text with J1 continuous (q takes its (cos, sin) pair: nq = 5)."""
    return PLANAR_URDF.read_text().replace('name="J1" type="revolute"', 'name="J1" type="continuous"')


def step_beside_the_preset(
    method: Any,
    task: Any,
    preset: Any,
    scenario: Any,
    state: KinematicState,
    steps: int,
    status: str | None = None,
    check: Callable[[Any, Any], None] | None = None,
) -> np.ndarray:
    """Step a core ``method`` in a user's own loop along the paper's circle (centre (2√3, 2), R = 2, 1° per
    sample, the target written into ``task``), and at every sample compare it with the ``preset`` of
    ``scenario`` stepped from the same q: same status (``status`` when given), Δq to 1e-12, and
    ``check(result, expected)``. Returns the last q.
    """
    center = np.array([2 * np.sqrt(3), 2.0])
    q = np.array(state.q)
    for k in range(1, steps + 1):
        alpha = np.radians(k)
        task.set_target(position=[*(center + 2.0 * np.array([np.cos(alpha), np.sin(alpha)])), 0.0])
        state.update(q)
        result = method.solve(state, scenario.dt)
        expected = preset.step(KinematicState(scenario.robot, q), scenario.path.reference(k))
        assert result.status == expected.status
        assert status is None or result.status == status
        np.testing.assert_allclose(result.dq, expected.dq, rtol=0, atol=1e-12)
        if check is not None:
            check(result, expected)
        q = pin.integrate(state.robot.model, q, result.dq)
    return q
