"""Progress bars (tqdm) on stderr: shown on a terminal, quiet otherwise.

Sweeps and campaigns advance a bar once per finished task; a single run advances one per sample and
shows it only when the run lasts longer than :data:`RUN_DELAY` seconds (EJM's transpose iteration
on ``paper`` runs for tens of seconds).
"""

from __future__ import annotations

import sys
from typing import TextIO

from tqdm import tqdm

#: a single run's bar appears only after this many seconds [s]
RUN_DELAY = 2.0


def on_terminal(stream: TextIO | None = None) -> bool:
    """True when ``stream`` (stderr by default) is a terminal."""
    stream = stream if stream is not None else sys.stderr
    isatty = getattr(stream, "isatty", None)
    try:
        return bool(isatty and isatty())
    except ValueError:  # a closed stream
        return False


def progress_bar(
    total: int, label: str = "", enabled: bool = True, stream: TextIO | None = None, delay: float = 0.0
) -> tqdm:
    """A tqdm bar of ``total`` steps on ``stream`` (stderr), disabled unless ``enabled`` and a terminal.

    Args:
        total: number of steps.
        label: text before the bar.
        enabled: False gives a silent bar (``--no-progress``).
        stream: where the bar is drawn.
        delay: seconds to wait before the bar is first drawn.
    """
    stream = stream if stream is not None else sys.stderr
    return tqdm(
        total=max(int(total), 0),
        desc=label or None,
        file=stream,
        disable=not (enabled and total > 0 and on_terminal(stream)),
        delay=delay,
        leave=False,
    )
