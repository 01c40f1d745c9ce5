"""Motor failure types: what can go wrong with one rotor, as data shared by the physics, the wire and MAVLink.

The kinds and their codes are PX4's FAILURE_TYPE of MAV_CMD_INJECT_FAILURE (unit 101, motor); each kind has one
parameter, `value`, in SI units:

  OK            0  the fault is cleared: the rotor works again                       value unused
  OFF           1  propeller lost: effectiveness lambda = 0                            value unused
  STUCK         2  the motor holds the thrust (speed) it had when the fault came       value unused
  GARBAGE       3  the motor gets a random command within its limits every tick        value unused
  PARTIAL       4  (PX4 "WRONG") thrust and reaction torque scaled by lambda = value   lambda in [0, 1]
  SLOW          5  the motor's time constant multiplied by value                       factor >= 1
  DELAYED       6  the command reaches the motor value seconds late                    s, >= 0
  INTERMITTENT  7  the motor cuts out for random intervals of mean value seconds       s, > 0

The physics (fcsim.physics.faults) implements them; a flight controller only ever sees their effect on the IMU.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import IntEnum


class MotorFailure(IntEnum):
    """A motor's failure type; the value is PX4's FAILURE_TYPE code."""

    OK = 0
    OFF = 1
    STUCK = 2
    GARBAGE = 3
    PARTIAL = 4  # PX4's FAILURE_TYPE_WRONG
    SLOW = 5
    DELAYED = 6
    INTERMITTENT = 7

    @property
    def label(self) -> str:
        return self.name.lower()


# What `value` means for each kind, with its default (the PX4-style SIM_MOT_* parameters' defaults) and its range.
@dataclass(frozen=True)
class FailureParameter:
    meaning: str
    unit: str
    default: float
    low: float
    high: float


PARAMETERS: dict[MotorFailure, FailureParameter] = {
    MotorFailure.PARTIAL: FailureParameter("effectiveness", "", 0.5, 0.0, 1.0),
    MotorFailure.SLOW: FailureParameter("time-constant factor", "x", 4.0, 1.0, 100.0),
    MotorFailure.DELAYED: FailureParameter("delay", "s", 0.05, 0.0, 2.0),
    MotorFailure.INTERMITTENT: FailureParameter("mean cut-out", "s", 0.1, 0.002, 10.0),
}

INTERMITTENT_RUN_MEAN_S = 0.5  # mean time an intermittent motor runs between two cut-outs (exponential)


@dataclass(frozen=True)
class RotorFault:
    """One rotor's fault: its kind and its parameter (PARAMETERS; NaN takes the default; 0 for kinds without one).
    ValueError if out of range."""

    kind: MotorFailure
    value: float = math.nan

    def __post_init__(self) -> None:
        kind = MotorFailure(self.kind)
        object.__setattr__(self, "kind", kind)
        spec = PARAMETERS.get(kind)
        if spec is None:  # no parameter: 0 (so that equal faults compare equal)
            object.__setattr__(self, "value", 0.0)
            return
        value = spec.default if math.isnan(self.value) else float(self.value)
        if not spec.low <= value <= spec.high:
            unit = f" {spec.unit}" if spec.unit else ""
            raise ValueError(f"{kind.label} {spec.meaning} must be within {spec.low:g}..{spec.high:g}{unit}, got "
                             f"{value:g}")
        object.__setattr__(self, "value", value)

    @property
    def effectiveness(self) -> float:
        """The propeller effectiveness lambda the fault leaves (1 for faults of the motor, not the propeller)."""
        if self.kind is MotorFailure.OFF:
            return 0.0
        return self.value if self.kind is MotorFailure.PARTIAL else 1.0

    def describe(self) -> str:
        """E.g. "partial (effectiveness 0.5)", "delayed (delay 50 ms)", "off"."""
        spec = PARAMETERS.get(self.kind)
        if spec is None:
            return self.kind.label
        if spec.unit == "s":
            return f"{self.kind.label} ({spec.meaning} {self.value * 1e3:g} ms)"
        return f"{self.kind.label} ({spec.meaning} {self.value:g}{spec.unit})"


def parse_failure(name: str) -> MotorFailure:
    """The kind named (case-insensitive; "wrong" is PX4's name of PARTIAL); ValueError naming the choices."""
    key = name.strip().upper()
    key = "PARTIAL" if key == "WRONG" else key
    try:
        return MotorFailure[key]
    except KeyError:
        choices = ", ".join(k.label for k in MotorFailure)
        raise ValueError(f"unknown motor failure type {name!r} (one of {choices})") from None
