"""Seeded units of work over spawned worker processes (the protocol runner, the dataset).

Each unit of work is a pure function of its item, so results do not depend on how many
workers compute them; they are yielded in item order for the driver to write.
"""

from __future__ import annotations

import multiprocessing
import signal
from collections.abc import Callable, Iterable, Iterator
from typing import Any

import numpy as np


def unit_seed(seed: int, index: int) -> int:
    """The seed of work unit ``index``: independent streams from one base seed."""
    return int(np.random.SeedSequence([seed, index]).generate_state(1)[0])


def _pool_init(initializer: Callable[..., None], initargs: tuple) -> None:
    # Ctrl-C is the driver's to handle: it stops the pool with what was written intact.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    initializer(*initargs)


def ordered_map(
    initializer: Callable[..., None],
    initargs: tuple,
    function: Callable[[Any], Any],
    items: Iterable[Any],
    workers: int,
    finalizer: Callable[[], None] | None = None,
) -> Iterator[Any]:
    """Yield ``function(item)`` for every item, in order, from ``workers`` processes.

    Args:
        initializer: Builds the per-process state (a simulator, a planner) once per worker.
        initargs: Its arguments (picklable).
        function: The unit of work; it reads the state ``initializer`` built.
        items: Work items, in the order their results are wanted.
        workers: Worker processes; 1 runs everything in this process.
        finalizer: With one worker, called at the end to release the state.
    """
    if workers == 1:
        initializer(*initargs)
        try:
            for item in items:
                yield function(item)
        finally:
            if finalizer is not None:
                finalizer()
        return
    context = multiprocessing.get_context("spawn")
    with context.Pool(workers, _pool_init, (initializer, initargs)) as pool:
        try:
            yield from pool.imap(function, items)
        except BaseException:
            pool.terminate()
            raise
