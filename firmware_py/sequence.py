"""Which sensor frames the flight controller takes: only the one the lockstep is waiting for, whoever sent it.

Independent of zenoh's authentication (firmware_py.zenoh_auth), a frame whose sequence number the loop does not
expect is rejected, never adopted: one frame far ahead must not make the loop ignore every real frame after it.

Lockstep: the physics publishes tick k until it has the answer to k, then k + 1, so the only frames that make
sense are k + 1 (a new tick) and k again (a re-request: the same answer again). The physics never starts over
under a running flight controller (the launcher stops an instance whose physics ended), so a frame 0 later on is
rejected too: adopting it would lock the real frames out.
Real time: the physics publishes one frame a period on the wall clock, so a frame is taken if it is newer than
the last and not ahead of where the wall clock since the first frame says the physics can be (REALTIME_AHEAD_TICKS
of slack for a physics whose clock started a little earlier).
"""

from __future__ import annotations

from enum import Enum

REALTIME_AHEAD_TICKS = 50  # 0.1 s at the 2 ms period


class Verdict(Enum):
    NEW = "new"  # a tick to step: answer it
    REPEAT = "repeat"  # the tick answered last: send the same answer again
    STALE = "stale"  # older than the last: ignore it (a late duplicate)
    REJECTED = "rejected"  # a sequence the loop cannot be at: count it, ignore it


class LockstepSequence:
    """The lockstep's expectation: next() says what to do with a frame of sequence `seq`; the loop calls
    stepped(seq) once it has answered a NEW frame."""

    def __init__(self) -> None:
        self.last = -1  # the sequence answered last; -1: none yet

    def verdict(self, seq: int) -> Verdict:
        if seq == self.last:
            return Verdict.REPEAT
        if seq == self.last + 1:
            return Verdict.NEW
        if seq < self.last:
            return Verdict.STALE
        return Verdict.REJECTED

    def stepped(self, seq: int) -> None:
        self.last = seq


class RealtimeSequence:
    """Real time: take(seq, now_s) says whether a frame is the newest plausible one (now_s: monotonic wall s)."""

    def __init__(self, period_s: float) -> None:
        self.period_s = period_s
        self.last = -1
        self._origin: tuple[int, float] | None = None  # (first sequence taken, wall s it was taken)

    def verdict(self, seq: int, now_s: float) -> Verdict:
        if seq <= self.last:
            return Verdict.STALE
        if self._origin is not None:
            first, since = self._origin
            if seq > first + (now_s - since) / self.period_s + REALTIME_AHEAD_TICKS:
                return Verdict.REJECTED
        elif seq > REALTIME_AHEAD_TICKS:  # the physics' first frame is its tick 0's
            return Verdict.REJECTED
        return Verdict.NEW

    def stepped(self, seq: int, now_s: float) -> None:
        self.last = seq
        if self._origin is None:
            self._origin = (seq, now_s)
