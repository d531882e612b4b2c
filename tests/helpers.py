"""Test helpers: scenario files derived from examples/paper.toml."""

from __future__ import annotations

from pathlib import Path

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
