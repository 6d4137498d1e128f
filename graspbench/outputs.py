"""Writing result files so that an interrupted write never leaves a half-written file."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

PARTIAL_SUFFIX = ".tmp"
"""Appended to a file's name while it is being written."""


@contextmanager
def replaced_on_success(path: Path, suffix: str = PARTIAL_SUFFIX) -> Iterator[Path]:
    """A scratch path beside ``path`` that replaces ``path`` when the block ends normally.

    If the block raises, ``path`` keeps its old content (or stays absent) and the scratch
    file is left for inspection; the next write replaces it.

    Args:
        path: The file to write.
        suffix: Added to the file name for the scratch file.
    """
    path = Path(path)
    partial = path.with_name(path.name + suffix)
    yield partial
    partial.replace(path)


def write_text_atomically(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` through a scratch file (see :func:`replaced_on_success`)."""
    with replaced_on_success(path) as partial:
        partial.write_text(text)
