"""A small progress reporter for long runs, used as the `progress(fraction)` callback of the runner.

On a terminal it redraws one line in place (at most ~10 times a second): label, bar, percent, elapsed time
and the estimated time left. On anything else (a pipe, a log file, CI) it stays silent until `close()`, which
writes one final line, so logs are not flooded with carriage returns.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from typing import TextIO

_BAR_WIDTH = 24


def format_duration(seconds: float) -> str:
    """m:ss (or h:mm:ss) for a duration in s."""
    seconds = max(0, int(round(seconds)))
    hours, rest = divmod(seconds, 3600)
    minutes, secs = divmod(rest, 60)
    return f"{hours}:{minutes:02d}:{secs:02d}" if hours else f"{minutes}:{secs:02d}"


class ProgressBar:
    """Call with a fraction 0..1 as work advances; `close()` when done (or use it as a context manager)."""

    def __init__(
        self,
        label: str,
        stream: TextIO | None = None,
        *,
        min_interval_s: float = 0.1,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.label = label
        self.stream = stream if stream is not None else sys.stderr
        self.min_interval_s = min_interval_s
        self._clock = clock
        self._start = clock()
        self._last_draw = -float("inf")
        self._fraction = 0.0
        self._closed = False
        self._drawn_width = 0
        isatty = getattr(self.stream, "isatty", None)
        try:
            self.interactive = bool(isatty and isatty())
        except ValueError:  # a closed stream
            self.interactive = False

    @property
    def fraction(self) -> float:
        return self._fraction

    @property
    def elapsed_s(self) -> float:
        return self._clock() - self._start

    def __call__(self, fraction: float) -> None:
        """Report progress (0..1; values outside are clipped). Redraws at most every min_interval_s."""
        if self._closed:
            return
        fraction = min(1.0, max(0.0, float(fraction)))
        self._fraction = max(self._fraction, fraction)
        if not self.interactive:
            return
        now = self._clock()
        if now - self._last_draw >= self.min_interval_s or (fraction >= 1.0 and self._last_draw < now):
            self._last_draw = now
            self._draw(now)

    def line(self, now: float | None = None) -> str:
        """The status line: label, bar, percent, elapsed, ETA (or total time when done)."""
        now = self._clock() if now is None else now
        elapsed = now - self._start
        f = self._fraction
        filled = int(round(f * _BAR_WIDTH))
        bar = "#" * filled + "." * (_BAR_WIDTH - filled)
        if f >= 1.0:
            tail = f"done in {format_duration(elapsed)}"
        elif f > 0.0:
            tail = f"elapsed {format_duration(elapsed)}  ETA {format_duration(elapsed * (1.0 - f) / f)}"
        else:
            tail = f"elapsed {format_duration(elapsed)}  ETA --:--"
        return f"{self.label} [{bar}] {100.0 * f:5.1f}%  {tail}"

    def _draw(self, now: float) -> None:
        text = self.line(now)
        pad = " " * max(0, self._drawn_width - len(text))
        self.stream.write("\r" + text + pad)
        self.stream.flush()
        self._drawn_width = len(text)

    def close(self) -> None:
        """Finish: on a terminal, redraw and end the line; otherwise write the single final line."""
        if self._closed:
            return
        self._closed = True
        now = self._clock()
        if self.interactive:
            self._draw(now)
            self.stream.write("\n")
        else:
            self.stream.write(self.line(now) + "\n")
        self.stream.flush()

    def __enter__(self) -> ProgressBar:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
