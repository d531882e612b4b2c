"""The figures' common ground: matplotlib without a display (Agg), and saving a figure.

The plots are imported only when a figure is asked for: nothing below them imports matplotlib.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt

__all__ = ["plt", "save_figure"]


def save_figure(fig: Any, path: str | Path, dpi: int = 110) -> Path:
    """Save ``fig`` to ``path`` (PNG), close it, return the path."""
    out = Path(path)
    fig.tight_layout()
    fig.savefig(out, dpi=dpi)
    plt.close(fig)
    return out


def grid_shape(n: int) -> tuple[int, int]:
    """Rows and columns of a panel grid for ``n`` panels (at most three per row)."""
    cols = min(3, max(n, 1))
    return (n + cols - 1) // cols, cols
