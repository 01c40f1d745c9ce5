"""Fuzzed zenoh frames for an instance's keys (issue 18): what a buggy or hostile peer *with* the instance's
credentials could send, to check that every process rejects it and flies on.

Each frame is a real frame of the key's kind, then broken: random bytes, a wrong magic, version or kind, a cut or
padded body, NaN, infinities and extremes in its numbers, a sequence number far from the lockstep's, a rotor or
effectiveness out of range, an event whose length field lies, or a payload far larger than any frame. None is a
frame a process should obey (no valid FAULT, no answer with the sequence the physics waits for).
"""

from __future__ import annotations

import math
import random
import struct
from collections.abc import Iterator

import numpy as np

from firmware_py import wire
from firmware_py.events import Event, EventKind
from firmware_py.frames import ActuatorFrame
from firmware_py.motor_faults import MotorFailure, RotorFault

# Keys each stand-in may publish (zenoh_auth.PUBLISHES): as the physics towards the flight controller, as the
# flight controller towards the physics.
TOWARDS_FC = ("sensors", "truth", "faults")
TOWARDS_PHYSICS = ("actuators", "faults", "events")
EXTREMES = (math.nan, math.inf, -math.inf, 1e308, -1e308, 0.0, 5e-324)
FAR = 10**6  # sequence numbers at least this far from the lockstep's


def _readings(rng: random.Random) -> np.ndarray:
    values = np.array([rng.uniform(-10, 10) for _ in range(wire.READINGS_SIZE)])
    values[6:10] = (1.0, 0.0, 0.0, 0.0)
    return values


def _valid(topic: str, rng: random.Random, seq: int) -> bytes:
    if topic in ("sensors", "truth"):
        kind = wire.Kind.SENSORS if topic == "sensors" else wire.Kind.TRUTH
        return wire.encode_readings(kind, seq, seq * 0.002, _readings(rng))
    if topic == "actuators":
        frame = ActuatorFrame(seq, np.array([rng.uniform(0, 4) for _ in range(4)]), True, True)
        return wire.encode_actuators(frame, seq * 0.002)
    if topic == "faults":
        failure = rng.choice(list(MotorFailure))
        value = rng.random() if failure is MotorFailure.PARTIAL else math.nan  # nan: the type's default
        return wire.encode_fault(wire.FaultCommand(rng.randint(1, 4), RotorFault(failure, value)))
    kind = rng.choice(list(EventKind))
    rotors = frozenset(r for r in (1, 2, 3, 4) if rng.random() < 0.3)
    return wire.encode_event(Event(rng.uniform(0, 100), kind, "fuzz " * rng.randint(0, 20), rotors))


class FrameFuzzer:
    """Broken frames for the keys, reproducible from `seed`; `near` gives the sequence number the lockstep is near
    (e.g. from MAVLink's time_boot_ms), so that a mutated sequence is kept FAR from it."""

    def __init__(self, seed: int = 0) -> None:
        self.rng = random.Random(seed)

    def _seq(self, near: int) -> int:
        rng = self.rng
        offset = rng.choice((FAR, 10 * FAR, 2**40)) + rng.randrange(1000)
        return near + offset if rng.random() < 0.7 or near < offset else near - offset

    def frame(self, topic: str, near: int) -> bytes:
        rng = self.rng
        good = bytearray(_valid(topic, rng, self._seq(near)))
        how = rng.randrange(10)
        if how == 0:
            return rng.randbytes(rng.randint(0, 300))
        if how == 1:  # a wrong magic, version or kind
            at = rng.choice((0, 4, 6))
            good[at] ^= 1 + rng.randrange(255)
            return bytes(good)
        if how == 2:  # cut short or padded
            cut = rng.randrange(len(good))
            return bytes(good[:cut]) if rng.random() < 0.5 else bytes(good) + b"\0" * rng.randint(1, 64)
        if how == 3:
            return rng.randbytes(rng.randint(70_000, 200_000))  # far larger than any frame
        if topic == "faults":  # rotor, failure type or parameter out of range
            rotor, kind, value = rng.choice((
                (rng.choice((0, 5, 255)), int(MotorFailure.PARTIAL), rng.random()),
                (rng.randint(1, 4), rng.choice((8, 99, 255)), 0.5),
                (rng.randint(1, 4), int(MotorFailure.PARTIAL), rng.choice((math.nan, -0.1, 1.5, math.inf)))))
            return wire.encode_fault_fields(rotor, kind, value, True)
        if topic == "events":  # the length field lies
            return bytes(good[:24]) + struct.pack("<H", rng.randint(0, 65535)) + bytes(good[26:])
        if how < 7 and len(good) >= 32:  # a non-finite or extreme number in the body
            at = 24 + 8 * rng.randrange((len(good) - 24) // 8)
            good[at:at + 8] = struct.pack("<d", rng.choice(EXTREMES[:3]))
            return bytes(good)
        return bytes(good)  # whole, with a sequence number far from the lockstep's

    def frames(self, topics: tuple[str, ...], near: int) -> Iterator[tuple[str, bytes]]:
        while True:
            topic = self.rng.choice(topics)
            yield topic, self.frame(topic, near)
