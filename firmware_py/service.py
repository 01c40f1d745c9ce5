"""What the SITL processes share: run a lockstep or real-time loop until SIGTERM/SIGINT, then finish."""

from __future__ import annotations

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


def serve(proc: ServiceProcess, mode: str, banner: str, log: Callable[[str], None]) -> int:
    """SIGTERM and SIGINT end the loop at the next tick; the process always finishes (logs, statistics)."""

    def on_signal(signum: int, _frame) -> None:
        proc.stop = True

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    log(banner)
    code = proc.run_lockstep() if mode == "lockstep" else proc.run_realtime()
    proc.finish()
    return code
