"""Holding Ctrl-C and SIGTERM back around code they must not interrupt (standard library only: cheap to import)."""

from __future__ import annotations

import contextlib
import signal
from collections.abc import Iterator

STOPS = frozenset({signal.SIGINT, signal.SIGTERM})


@contextlib.contextmanager
def stops_held() -> Iterator[None]:
    """Block SIGINT and SIGTERM in this thread for the block; a stop that came meanwhile is delivered at its end
    (`fcsim sitl` turns both into KeyboardInterrupt, raised there, where it breaks nothing). Children started inside
    inherit the mask: lift it before spawning anything."""
    old = signal.pthread_sigmask(signal.SIG_BLOCK, STOPS)
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)
