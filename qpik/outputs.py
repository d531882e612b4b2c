"""Output paths checked before anything runs: a run that cannot write its results does not start.

Every file a command will write (``--save`` and its sidecar, ``--json``, ``--plot``, ``--html``) and
every output folder (``--out``) is checked first: a file's folder must exist and take new files, the
file must not be a folder, a figure needs an extension matplotlib writes, and no two outputs may be
the same file. The checks write nothing that stays (the folder's test file is removed at once).
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Iterable
from pathlib import Path

from qpik.exceptions import InputError

#: the figure formats matplotlib's Agg backend writes
FIGURE_SUFFIXES = (".png", ".pdf", ".svg", ".svgz", ".jpg", ".jpeg", ".eps", ".ps", ".tif", ".tiff", ".webp")


def _writable_folder(folder: Path, what: str, target: Path) -> None:
    if not folder.is_dir():
        raise InputError(f"{what} {str(target)!r}: folder {str(folder)!r} does not exist")
    try:
        with tempfile.TemporaryFile(dir=folder):
            pass
    except OSError as err:
        raise InputError(f"{what} {str(target)!r}: cannot write in folder {str(folder)!r} ({err.strerror})") from None


def check_output_file(path: str | Path, what: str, suffixes: Iterable[str] | None = None) -> Path:
    """Check that the file ``path`` can be written; returns it.

    Args:
        path: the file.
        what: the option that names it (for the message), e.g. ``--json``.
        suffixes: the extensions allowed (lower case, with the dot); None allows any.

    Raises:
        InputError: a folder, an extension not allowed, a missing or read-only folder, or a file that
            exists and cannot be replaced.
    """
    if not str(path).strip():
        raise InputError(f"{what} is empty; expected a file name")
    target = Path(path)
    if suffixes is not None:
        allowed = tuple(suffixes)
        if target.suffix.lower() not in allowed:
            raise InputError(
                f"{what} {str(target)!r}: unknown file type {target.suffix or '(none)'!r}; "
                f"expected {', '.join(allowed)}"
            )
    if target.is_dir():
        raise InputError(f"{what} {str(target)!r} is a folder; expected a file name")
    if target.exists() and not os.access(target, os.W_OK):
        raise InputError(f"{what} {str(target)!r} exists and cannot be replaced")
    _writable_folder(target.parent if str(target.parent) else Path("."), what, target)
    return target


def check_output_folder(path: str | Path, what: str = "--out") -> Path:
    """Check that the folder ``path`` exists and takes files, or can be created; returns it.

    Raises:
        InputError: a file of that name, or no writable folder to create it in.
    """
    target = Path(path)
    if target.exists():
        if not target.is_dir():
            raise InputError(f"{what} {str(target)!r} is a file; expected a folder")
        _writable_folder(target, what, target)
        return target
    ancestor = target.parent
    while not ancestor.exists() and ancestor != ancestor.parent:
        ancestor = ancestor.parent
    if ancestor.exists() and not ancestor.is_dir():
        raise InputError(f"{what} {str(target)!r}: {str(ancestor)!r} is a file, not a folder")
    _writable_folder(ancestor, what, target)
    return target


def check_distinct(paths: Iterable[tuple[str, Path]]) -> None:
    """Refuse two outputs that are the same file (``(option, path)`` pairs).

    Raises:
        InputError: two options name one file.
    """
    seen: dict[Path, str] = {}
    for what, path in paths:
        key = Path(os.path.abspath(path))
        if key in seen:
            raise InputError(f"{seen[key]} and {what} both name {str(path)!r}: give each output its own file")
        seen[key] = what
