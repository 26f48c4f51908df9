"""Checks on a file a program will write to, made before the work that would fill it: a
file in a folder that does not exist, or a CSV of other columns that rows would be
appended to, is told at start with the flag that named it, not as a traceback after an
evaluation has run (and its result been lost)."""

from __future__ import annotations

import csv
from collections.abc import Sequence
from pathlib import Path


def unwritable(path: str | Path, flag: str, columns: Sequence[str] | None = None) -> str | None:
    """What is wrong with writing (appending rows of ``columns`` to) ``path``, named by
    ``flag``, in words with the fix; None when nothing is."""
    path = Path(path)
    folder = path.parent
    if not folder.is_dir():
        return f"{flag} {path}: the folder {folder} does not exist: make it, or give another path"
    if path.is_dir():
        return f"{flag} {path} is a folder: give a file's path"
    if columns is None or not path.is_file() or path.stat().st_size == 0:
        return None
    try:
        with open(path, newline="") as f:
            header = next(csv.reader(f), [])
    except (OSError, UnicodeDecodeError) as e:
        return f"{flag} {path}: cannot be read ({e}): give another file"
    if header != list(columns):
        return (
            f"{flag} {path} holds other columns ({', '.join(header) or 'none'}) than the "
            f"{', '.join(columns)} it would be appended: give a new file, or this run's own"
        )
    return None
