"""Typed events of the flight controller: what happened (a kind), how serious it is, to which rotors, and a sentence.

Every event the flight controller reports goes out as an `Event`: the supervisor's (rotor lost, phase, healthy
again, no relaxed hover), the failure detector's, the commander's (mode changes, landed, mission finished, flight
terminated) and refused script commands. Consumers read the kind and the rotors, never the text: the runner's flight
log stores them, the SITL processes send them over the wire (firmware_py.wire EVENT frames), and the MAVLink
endpoint sends the text as STATUSTEXT with the event's severity.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import Enum, IntEnum


class Severity(IntEnum):
    """How serious an event is; the values are MAVLink's MAV_SEVERITY (0 most severe), as STATUSTEXT carries them."""

    EMERGENCY = 0
    ALERT = 1
    CRITICAL = 2
    ERROR = 3
    WARNING = 4
    NOTICE = 5
    INFO = 6
    DEBUG = 7


class EventKind(Enum):
    """What happened. The value is the kind's severity by default, then a stable code for wire frames."""

    MODE = (Severity.INFO, 1)  # the commander's flight mode changed
    LANDED = (Severity.INFO, 2)  # touchdown detected at the end of a landing
    AUTO_DISARM = (Severity.INFO, 3)  # disarmed after idling on the ground (COM_DISARM_LAND)
    MISSION_FINISHED = (Severity.INFO, 4)  # the mission's last item is done
    FLIGHT_TERMINATED = (Severity.CRITICAL, 5)  # rotors stopped at once on command
    ROTOR_LOST = (Severity.CRITICAL, 6)  # the supervisor counts `rotors` lost and flies a new configuration
    FAILURE_DETECTED = (Severity.CRITICAL, 7)  # the failure detector found `rotors` lost from the IMU
    ROTOR_HEALTHY = (Severity.INFO, 8)  # `rotors` repaired (on the ground)
    PHASE = (Severity.INFO, 9)  # spin-up or reduced-attitude phase entered after a failure
    UNCONTROLLABLE = (Severity.CRITICAL, 10)  # no controller can fly the remaining rotors: they are stopped
    COMMAND_REFUSED = (Severity.WARNING, 11)  # a scripted command the current state does not allow
    PHYSICS_LOST = (Severity.CRITICAL, 12)  # SITL: no sensor frame from the physics process for a while
    PHYSICS_BACK = (Severity.INFO, 13)  # SITL: sensor frames flow again
    ROTOR_DEGRADED = (Severity.WARNING, 14)  # `rotors` give less thrust than commanded: four rotors re-allocated

    # Members are singletons: hash by identity, in C (Enum's own __hash__ is Python code).
    __hash__ = object.__hash__

    @property
    def severity(self) -> Severity:
        return self.value[0]

    @property
    def code(self) -> int:
        """Stable small integer for wire frames."""
        return self.value[1]

    @classmethod
    def from_code(cls, code: int) -> EventKind:
        """The kind of a wire code (ValueError if none has it)."""
        try:
            return _BY_CODE[code]
        except KeyError:
            raise ValueError(f"no event kind has code {code}") from None


_BY_CODE = {kind.code: kind for kind in EventKind}


@dataclass(frozen=True)
class Event:
    """One event at sim time `time_s` (s). `rotors`: the rotors (1-4) it concerns (empty when none)."""

    time_s: float
    kind: EventKind
    text: str
    rotors: frozenset[int] = field(default_factory=frozenset)

    @property
    def severity(self) -> Severity:
        return self.kind.severity


@dataclass(frozen=True)
class Notice:
    """An event not yet stamped with a time (the commander's: its commands run between ticks)."""

    kind: EventKind
    text: str

    def at(self, time_s: float) -> Event:
        return Event(time_s, self.kind, self.text)


def rotor_mask(rotors: frozenset[int] | set[int]) -> int:
    """Bit mask of rotors 1-4 (bit 0 = rotor 1)."""
    mask = 0
    for r in rotors:
        if r not in (1, 2, 3, 4):
            raise ValueError(f"rotor must be 1..4, got {r}")
        mask |= 1 << (r - 1)
    return mask


def mask_rotors(mask: int) -> frozenset[int]:
    """The rotors (1-4) of a bit mask (bit 0 = rotor 1)."""
    return frozenset(i + 1 for i in range(4) if mask >> i & 1)
