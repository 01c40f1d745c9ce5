"""What the SITL processes share: run a lockstep or real-time loop until SIGTERM/SIGINT, then finish."""

from __future__ import annotations

import faulthandler
import os
import signal
from collections.abc import Callable
from typing import Protocol, TypeVar

from firmware_py import wire

T = TypeVar("T")


class FrameGate:
    """Decodes inbound frames: a bad one is counted and logged with its reason, never raised or half-read."""

    def __init__(self, log: Callable[[str], None]) -> None:
        self.log = log
        self.rejected = 0

    def decode(self, decoder: Callable[[bytes], T], payload: bytes, what: str) -> T | None:
        try:
            return decoder(payload)
        except wire.WireError as exc:
            self.rejected += 1
            self.log(f"rejected {what} frame: {exc}")
            return None


class ServiceProcess(Protocol):
    stop: bool

    def run_lockstep(self) -> int: ...

    def run_realtime(self) -> int: ...

    def finish(self) -> None: ...


REALTIME_PRIORITY = 10  # SCHED_FIFO priority of a real-time loop's thread (1..99; low: the kernel's come first)


def real_time_priority() -> str:
    """Give the calling thread (the fixed-rate loop, not the MAVLink thread) SCHED_FIFO if allowed, so a busy
    machine delays its wake-ups less. Returns a sentence for the log; without the privilege nothing changes."""
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(REALTIME_PRIORITY))
    except (OSError, AttributeError) as exc:
        return f"real-time scheduling not available ({exc}); the loop runs at normal priority"
    return f"loop thread at real-time priority (SCHED_FIFO {REALTIME_PRIORITY})"


def serve(proc: ServiceProcess, mode: str, banner: str, log: Callable[[str], None]) -> int:
    """SIGTERM and SIGINT end the loop at the next tick; the process always finishes (logs, statistics)."""

    def on_signal(signum: int, _frame) -> None:
        proc.stop = True

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    faulthandler.register(signal.SIGUSR1)  # `kill -USR1 <pid>` prints every thread's stack (a hung process)
    log(banner)
    if mode == "realtime":
        log(real_time_priority())
    code = proc.run_lockstep() if mode == "lockstep" else proc.run_realtime()
    proc.finish()
    return code
