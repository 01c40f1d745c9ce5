"""Supervisor: each rotor's status, the controller configuration it implies, and the spin-up phase.

Every change is a typed event (firmware_py.events.Event) that the flight controller forwards to its logs, the
SITL wire and MAVLink STATUSTEXT.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import IntEnum

from firmware_py.control.phase import Phase
from firmware_py.events import Event, EventKind


class Configuration(IntEnum):
    """Which controller flies the vehicle (the value is logged in the `config` column)."""

    NOMINAL = 0  # four rotors, full attitude control
    ONE_ROTOR_LOST = 1  # relaxed hover on three rotors, yaw given up
    TWO_OPPOSING_LOST = 2  # relaxed hover on two opposing rotors
    UNCONTROLLABLE = 3  # no relaxed hover exists (adjacent rotors, three or more lost): rotors stopped

    @property
    def sentence(self) -> str:
        return {
            Configuration.NOMINAL: "nominal flight on four rotors",
            Configuration.ONE_ROTOR_LOST: "reduced-attitude flight on three rotors (yaw given up)",
            Configuration.TWO_OPPOSING_LOST: "reduced-attitude flight on two opposing rotors (yaw given up)",
            Configuration.UNCONTROLLABLE: "no relaxed hover exists for the remaining rotors",
        }[self]


def configuration_for(failed: frozenset[int]) -> Configuration:
    """The configuration that flies with the given set of lost rotors (1-based)."""
    if not failed:
        return Configuration.NOMINAL
    if len(failed) == 1:
        return Configuration.ONE_ROTOR_LOST
    if failed in (frozenset({1, 3}), frozenset({2, 4})):
        return Configuration.TWO_OPPOSING_LOST
    return Configuration.UNCONTROLLABLE


@dataclass
class Supervisor:
    """Tracks lambda_i (1 healthy, 0 lost) per rotor and the active configuration and phase."""

    spin_up_rate_rad_s: float = 10.0  # |r| at which reduced-attitude control takes over
    effectiveness: list[float] = field(default_factory=lambda: [1.0, 1.0, 1.0, 1.0])
    configuration: Configuration = Configuration.NOMINAL
    phase: Phase = Phase.NOMINAL
    events: list[Event] = field(default_factory=list)
    _failed: tuple[tuple[float, ...], frozenset[int]] = field(default=((), frozenset()), repr=False, compare=False)

    @property
    def failed(self) -> frozenset[int]:
        """Rotors (1-based) whose effectiveness is 0: looked up per tick, built again only after a change."""
        key = tuple(self.effectiveness)
        if key != self._failed[0]:
            self._failed = (key, frozenset(i + 1 for i, lam in enumerate(key) if lam <= 0.0))
        return self._failed[1]

    def report_failure(self, rotors: frozenset[int], time_s: float) -> bool:
        """A rotor loss is known (annunciated, or detected). Returns True if the configuration changed."""
        new = self.failed | rotors
        if new == self.failed:
            return False
        for r in sorted(rotors - self.failed):
            self.effectiveness[r - 1] = 0.0
        config = configuration_for(new)
        names = ", ".join(str(r) for r in sorted(new))
        self.configuration = config
        self.phase = Phase.NOMINAL if config is Configuration.NOMINAL else Phase.SPIN_UP
        if config is Configuration.UNCONTROLLABLE:
            self.phase = Phase.NOMINAL
        self.events.append(Event(time_s, EventKind.ROTOR_LOST, f"rotor {names} lost: {config.sentence}", new))
        if self.phase is Phase.SPIN_UP:
            self.events.append(Event(time_s, EventKind.PHASE, f"phase: {Phase.SPIN_UP.value}"))
        return True

    def clear(self, rotors: set[int], time_s: float) -> None:
        """Rotors repaired (on the ground): healthy again; the configuration follows what is still lost."""
        fixed = self.failed & rotors
        if not fixed:
            return
        for r in fixed:
            self.effectiveness[r - 1] = 1.0
        self.configuration = configuration_for(self.failed)
        self.phase = Phase.NOMINAL if self.configuration is Configuration.NOMINAL else self.phase
        names = ", ".join(map(str, sorted(fixed)))
        self.events.append(Event(time_s, EventKind.ROTOR_HEALTHY, f"rotor {names} healthy again", frozenset(fixed)))

    def give_up(self, reason: str, time_s: float) -> None:
        """No controller can fly the remaining rotors: stop them (the configuration says why)."""
        self.configuration = Configuration.UNCONTROLLABLE
        self.phase = Phase.NOMINAL
        self.events.append(Event(time_s, EventKind.UNCONTROLLABLE, f"{Configuration.UNCONTROLLABLE.sentence}: {reason}",
                                 self.failed))

    def update_spin(self, yaw_rate_rad_s: float, time_s: float) -> None:
        """Leave the spin-up phase once the body spins fast enough."""
        if self.phase is Phase.SPIN_UP and abs(yaw_rate_rad_s) >= self.spin_up_rate_rad_s:
            self.phase = Phase.REDUCED
            self.events.append(
                Event(time_s, EventKind.PHASE, f"phase: {Phase.REDUCED.value} (|r| = {abs(yaw_rate_rad_s):.1f} rad/s)")
            )
