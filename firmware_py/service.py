"""What the SITL processes share: run a lockstep or real-time loop until SIGTERM/SIGINT, then finish."""

from __future__ import annotations

import ctypes
import faulthandler
import gc
import os
import resource
import signal
import time
from collections import Counter, deque
from collections.abc import Callable
from typing import Protocol, TypeVar

from firmware_py import wire

T = TypeVar("T")


FIRST_REASONS = 5  # rejections logged one by one with their reason; after these, a summary every SUMMARY_EVERY_S
SUMMARY_EVERY_S = 10.0  # wall s


class FrameGate:
    """Decodes inbound frames: a bad one is counted and never raised or half-read. Logging is bounded: the first
    FIRST_REASONS rejections are logged with their reason, later ones are counted by what was rejected and summed
    up in one line every SUMMARY_EVERY_S of wall time (and by flush(), at exit), so a flood of garbage costs a few
    lines, not one per frame."""

    def __init__(self, log: Callable[[str], None]) -> None:
        self.log = log
        self.rejected = 0
        self._unlogged: Counter[str] = Counter()  # rejections since the last line, by what
        self._summary_due = 0.0

    def decode(self, decoder: Callable[[bytes], T], payload: bytes, what: str) -> T | None:
        try:
            return decoder(payload)
        except wire.WireError as exc:
            self.reject(what, str(exc))
            return None

    def reject(self, what: str, reason: str) -> None:
        """Count one rejected frame (`what`: sensor, actuator, fault...) and log it within the bounds above."""
        self.rejected += 1
        if self.rejected <= FIRST_REASONS:
            self.log(f"rejected {what} frame: {reason}")
            if self.rejected == FIRST_REASONS:
                self.log(f"(further rejected frames are counted and summed up every {SUMMARY_EVERY_S:g} s)")
            self._summary_due = time.monotonic() + SUMMARY_EVERY_S
            return
        self._unlogged[what] += 1
        if time.monotonic() >= self._summary_due:
            self.flush()

    def flush(self) -> None:
        """Log the rejections not logged yet, as one line."""
        if self._unlogged:
            counts = ", ".join(f"{what} {n}" for what, n in self._unlogged.most_common())
            self.log(f"rejected {sum(self._unlogged.values())} more frames ({counts}); {self.rejected} in all")
            self._unlogged.clear()
        self._summary_due = time.monotonic() + SUMMARY_EVERY_S


class ServiceProcess(Protocol):
    stop: bool

    def run_lockstep(self) -> int: ...

    def run_realtime(self) -> int: ...

    def finish(self) -> None: ...


# The cyclic collector looks at the young objects every this many container allocations (CPython's default: 700,
# a collection every few ticks here). Reference counting frees a tick's objects as it goes, so a collection finds
# almost nothing; what it costs is mostly its fixed overhead.
YOUNG_COLLECTION_EVERY = 50_000


def settle_memory() -> None:
    """At the end of start-up: freeze what exists (never collected: no long collector pauses in the loop) and
    collect the young generation every YOUNG_COLLECTION_EVERY allocations instead of every 700."""
    gc.freeze()
    _, older, oldest = gc.get_threshold()
    gc.set_threshold(YOUNG_COLLECTION_EVERY, older, oldest)


TIMING_SAMPLES = 1 << 17  # per-tick timings a process keeps for its exit statistics: the last 262 s at 500 Hz


def timing_samples() -> deque[float]:
    """A bounded store of per-tick timings (s), the newest TIMING_SAMPLES: an instance may run for days, and a list
    would grow by 500 floats (16 kB) a second of sim time in each process, 1.4 GB a day."""
    return deque(maxlen=TIMING_SAMPLES)


REALTIME_PRIORITY = 10  # SCHED_FIFO priority of a real-time loop's thread (1..99; low: the kernel's come first)


def real_time_priority() -> str:
    """Give the calling thread (the fixed-rate loop, not the MAVLink thread) SCHED_FIFO if allowed, so a busy
    machine delays its wake-ups less. Returns a sentence for the log; without the privilege nothing changes."""
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(REALTIME_PRIORITY))
    except (OSError, AttributeError) as exc:
        return f"real-time scheduling not available ({exc}); the loop runs at normal priority"
    return f"loop thread at real-time priority (SCHED_FIFO {REALTIME_PRIORITY})"


def host_steal_s() -> float | None:
    """CPU time (s, all CPUs) the hypervisor has so far given to others while this virtual machine wanted it
    ("steal" in /proc/stat), or None where the kernel does not say. On the 2-core virtual machines of
    2026-12-20 a real-time loop's deadline overruns came in bursts, each in a second with steal."""
    try:
        with open("/proc/stat") as f:
            fields = f.readline().split()
        return int(fields[8]) / os.sysconf("SC_CLK_TCK") if fields[0] == "cpu" else None
    except (OSError, IndexError, ValueError):
        return None


try:
    _LIBC: ctypes.CDLL | None = ctypes.CDLL(None, use_errno=True)
except OSError:
    _LIBC = None


MCL_CURRENT, MCL_FUTURE, MCL_ONFAULT = 1, 2, 4  # <sys/mman.h>
CAP_IPC_LOCK = 14  # <linux/capability.h>: mlock without RLIMIT_MEMLOCK


def has_capability(bit: int) -> bool:
    """Whether this process's effective capabilities (/proc/self/status CapEff) include `bit`."""
    try:
        with open("/proc/self/status") as f:
            line = next(ln for ln in f if ln.startswith("CapEff:"))
    except (OSError, StopIteration):
        return False
    return bool(int(line.split()[1], 16) >> bit & 1)


def lock_memory() -> str:
    """Keep the pages this process has touched, and will touch, in RAM (mlockall with MCL_ONFAULT). These machines
    page out memory a process has not used for a while (DAMON reclaim, action pageout: code, libraries, page
    cache), and the page faults that then read a slow shared disk stalled processes for seconds: a real-time loop
    at its first rotor failure, an endpoint at its first parameter save. Done only with an unlimited
    RLIMIT_MEMLOCK or CAP_IPC_LOCK (root; a container may grant either): under a limit, later allocations would
    fail instead. Returns a sentence for the log."""
    soft, _ = resource.getrlimit(resource.RLIMIT_MEMLOCK)
    if soft != resource.RLIM_INFINITY and not has_capability(CAP_IPC_LOCK):
        return f"memory not locked (RLIMIT_MEMLOCK is {soft} bytes): pages not used for a while may be paged out"
    if _LIBC is None or not hasattr(_LIBC, "mlockall"):
        return "memory not locked (no mlockall here)"
    if _LIBC.mlockall(MCL_CURRENT | MCL_FUTURE | MCL_ONFAULT) != 0:
        return f"memory not locked ({os.strerror(ctypes.get_errno())})"
    return "memory locked (mlockall): its pages are never paged out"


def serve(proc: ServiceProcess, mode: str, banner: str, log: Callable[[str], None]) -> int:
    """SIGTERM and SIGINT end the loop at the next tick; the process always finishes (logs, statistics)."""

    def on_signal(signum: int, _frame) -> None:
        proc.stop = True

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    faulthandler.register(signal.SIGUSR1)  # `kill -USR1 <pid>` prints every thread's stack (a hung process)
    log(banner)
    log(lock_memory())
    if mode == "realtime":
        log(real_time_priority())
    code = proc.run_lockstep() if mode == "lockstep" else proc.run_realtime()
    proc.finish()
    return code
