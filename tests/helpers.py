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
