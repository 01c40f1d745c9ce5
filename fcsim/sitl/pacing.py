"""Pacing of lockstep time against the wall clock: --speed 1 (real time), N (N x faster), max (unpaced)."""

from __future__ import annotations

import math
import time


def parse_speed(text: str) -> float:
    """`max` -> inf; a positive number otherwise. Raises ValueError with a clear message."""
    if text.strip().lower() == "max":
        return math.inf
    try:
        value = float(text)
    except ValueError:
        raise ValueError(f"speed must be a positive number or 'max', got {text!r}") from None
    if not math.isfinite(value) or value <= 0:
        raise ValueError(f"speed must be a positive number or 'max', got {text!r}")
    return value


class Pacer:
    """Sleeps so that sim time advances at `speed` x the wall clock (monotonic); inf never sleeps."""

    def __init__(self, speed: float) -> None:
        self.speed = speed
        self._start = time.monotonic()

    def wait_until(self, sim_time_s: float) -> None:
        if math.isinf(self.speed):
            return
        delay = self._start + sim_time_s / self.speed - time.monotonic()
        if delay > 0:
            time.sleep(delay)
