"""Holding Ctrl-C and SIGTERM back around code they must not interrupt, and taking the terminal's Ctrl-C from a
parent such as make (standard library only: cheap to import)."""

from __future__ import annotations

import contextlib
import os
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


@contextlib.contextmanager
def terminal_foreground() -> Iterator[None]:
    """For the block, lead a process group of its own in the foreground of the controlling terminal, when this
    process runs there under another program (`make sitl`): a Ctrl-C then reaches this process and the children it
    starts, and not make, which dies of it (exit status 130) even after the service stopped cleanly. The terminal
    goes back to the group it came from at the end. Ctrl-Z is ignored meanwhile, by the children too: it would stop
    this group alone, and make, and the shell with it, would wait for ever. Nothing changes without a terminal, in
    the background, or when this process leads its group already (started by a shell, or in a container)."""
    try:
        tty = os.open("/dev/tty", os.O_RDWR | os.O_CLOEXEC)
    except OSError:  # no controlling terminal
        yield
        return
    try:
        group = os.getpgrp()
        if group == os.getpid() or os.tcgetpgrp(tty) != group:
            yield
            return
        os.setpgid(0, 0)
        _set_foreground(tty, os.getpid())
        suspend = signal.signal(signal.SIGTSTP, signal.SIG_IGN)  # an ignored signal stays ignored across exec
        try:
            yield
        finally:
            signal.signal(signal.SIGTSTP, suspend)
            with contextlib.suppress(OSError):  # the parent's group has gone
                _set_foreground(tty, group)
    finally:
        os.close(tty)


def _set_foreground(tty: int, group: int) -> None:
    """tcsetpgrp from what may be a background group, which the terminal would otherwise stop with SIGTTOU."""
    old = signal.signal(signal.SIGTTOU, signal.SIG_IGN)
    try:
        os.tcsetpgrp(tty, group)
    finally:
        signal.signal(signal.SIGTTOU, old)
