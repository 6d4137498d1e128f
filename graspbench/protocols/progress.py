"""Progress of a protocol run: a bar on a terminal, a line every so often elsewhere."""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from typing import TextIO

from tqdm import tqdm

LOG_INTERVAL_S = 30.0
"""When the output is not a terminal (a log, CI, ``| tee``), a progress line this often."""


class Progress:
    """Counts finished units and shows the running success (and removal) rate.

    On a terminal it draws a tqdm bar; otherwise it writes one plain line at the first
    update, then at least every LOG_INTERVAL_S seconds of wall-clock time, and at the end.

    Args:
        total: Units in the run.
        done: Units finished before (a resumed run).
        unit: What a unit is called (``trial``, ``round``).
        label: The run's name in each line.
        stream: Where to write (default: standard error).
        enabled: False shows nothing.
        clock: Seconds, monotonic (a test passes its own).
        interval_s: Seconds between lines when not on a terminal.
    """

    def __init__(
        self,
        total: int,
        done: int = 0,
        unit: str = "unit",
        label: str = "",
        stream: TextIO | None = None,
        enabled: bool = True,
        clock: Callable[[], float] = time.monotonic,
        interval_s: float = LOG_INTERVAL_S,
    ) -> None:
        self.total, self.done, self.unit, self.label = total, done, unit, label
        self.stream = stream if stream is not None else sys.stderr
        self.enabled, self.clock, self.interval_s = enabled, clock, interval_s
        self.attempts = self.successes = self.placed = 0
        self._start = clock()
        self._last_line: float | None = None
        self._last_done = done
        self._bar = None
        if enabled and getattr(self.stream, "isatty", lambda: False)():
            self._bar = tqdm(total=total, initial=done, unit=unit, desc=label, file=self.stream)

    def rates(self) -> str:
        """The running rates of the units finished in this session."""
        if not self.attempts:
            return "no attempt yet"
        text = f"success {100 * self.successes / self.attempts:.1f} %"
        if self.placed:
            text += f", removal {100 * self.successes / self.placed:.1f} %"
        return text

    def update(self, attempts: int, successes: int, placed: int = 0) -> None:
        """One more unit finished, with its attempts, successes and (clutter) objects placed."""
        self.done += 1
        self.attempts += attempts
        self.successes += successes
        self.placed += placed
        if not self.enabled:
            return
        if self._bar is not None:
            self._bar.set_postfix_str(self.rates(), refresh=False)
            self._bar.update(1)
            return
        now = self.clock()
        if self._last_line is None or now - self._last_line >= self.interval_s:
            self._line(now)

    def _line(self, now: float) -> None:
        self._last_line, self._last_done = now, self.done
        elapsed = now - self._start
        print(
            f"{self.label}: {self.done}/{self.total} {self.unit}s, {self.rates()}, "
            f"{elapsed:.0f} s elapsed",
            file=self.stream,
            flush=True,
        )

    def close(self) -> None:
        """Finish the bar, or write the last line."""
        if self._bar is not None:
            self._bar.close()
        elif self.enabled and self._last_done != self.done:
            self._line(self.clock())
