"""Writing result files so that an interrupted write never leaves a half-written file."""

from __future__ import annotations

import sys
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path

if sys.platform != "win32":
    import fcntl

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


@contextmanager
def held_alone(path: Path, busy: Callable[[], Exception]) -> Iterator[None]:
    """Hold an exclusive advisory lock on ``path`` (created if absent) for the block.

    It keeps two processes of one machine from writing the same output at once (two
    experiments that share a run or a table): the second is refused at once instead of
    waiting or interleaving its writes with the first's. The lock goes with the process,
    so a killed writer leaves none behind; the file stays, empty or as written. POSIX
    only: on Windows nothing is locked.

    Args:
        path: The file to lock; the lock is taken without truncating it.
        busy: Builds the exception raised when another process holds the lock.

    Raises:
        The ``busy`` type: another open file of ``path`` holds the lock.
    """
    path = Path(path)
    with open(path, "a") as handle:
        if sys.platform != "win32":
            try:
                fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                raise busy() from None
        yield


def write_text_atomically(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` through a scratch file (see :func:`replaced_on_success`)."""
    with replaced_on_success(path) as partial:
        partial.write_text(text)


def prepare_folder(
    out: Path,
    *,
    marker: str,
    owned: Sequence[str],
    what: str,
    resume: bool,
    overwrite: bool,
    error: Callable[[str], Exception],
) -> bool:
    """Create an output folder, or reopen one for ``--resume`` or ``--overwrite``.

    The one policy of every command that writes a folder (runs, ceilings, datasets): a
    folder already holding ``marker`` is refused unless one of the flags says what to do;
    ``overwrite`` deletes the files the command owns (``owned``, names or glob patterns)
    and nothing else.

    Args:
        out: The folder.
        marker: The file whose presence means the folder holds ``what``.
        owned: The command's files in it, deleted by ``overwrite``.
        what: What the folder holds, for messages ("run", "dataset", "ceiling").
        resume: Continue what the folder holds.
        overwrite: Replace what the folder holds.
        error: Builds the exception raised for a refused folder (the command's own type).

    Returns:
        True when there is something to resume (``resume`` and the marker exists).

    Raises:
        The ``error`` type: ``out`` is a file, or it holds ``what`` and neither flag is given.
    """
    if resume and overwrite:
        raise error("--resume and --overwrite exclude each other")
    if out.exists() and not out.is_dir():
        raise error(f"{out} is a file, not a {what} folder")
    present = (out / marker).exists()
    if present and not (resume or overwrite):
        raise error(
            f"{out} already holds a {what}: pass --resume to continue it or --overwrite to "
            "replace it"
        )
    if overwrite and out.is_dir():
        for pattern in owned:
            for path in out.glob(pattern):
                path.unlink()
    out.mkdir(parents=True, exist_ok=True)
    return resume and present
