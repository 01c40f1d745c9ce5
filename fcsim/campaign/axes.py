"""The axes a campaign can sweep: one parameter of a flight each, with its unit, its default and its valid values.

Every axis is data (`Axis`), so the spec parser, the case builder, the results table's columns and the
documentation (docs/campaigns.md) all read the same table, `AXES`. Frames: world x north, y west, z up; compass
headings in degrees clockwise from north (0 north, 90 east).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum

from firmware_py.motor_faults import MotorFailure
from firmware_py.supervisor import Configuration, configuration_for

FAILURE_TYPES = tuple(k.label for k in MotorFailure if k is not MotorFailure.OK)


class ValueKind(Enum):
    """What an axis holds."""

    TEXT = str  # one of a set of names (or a preset / file path for `vehicle`)
    NUMBER = float  # a real number in the axis's unit; lists or {min, max} ranges
    INTEGER = int  # a whole number; lists or {min, max} ranges


@dataclass(frozen=True)
class Axis:
    name: str
    kind: ValueKind
    unit: str  # "" for names and pure numbers
    default: object  # the value a case takes when the spec does not name the axis (None: the base flight's own)
    description: str
    low: float = -math.inf  # NUMBER / INTEGER: the valid interval, both ends included
    high: float = math.inf
    choices: tuple[str, ...] = ()  # TEXT: the valid names (empty: checked by `check_text`)

    def check(self, value: object) -> object:
        """`value` as this axis holds it (float for NUMBER, int for INTEGER, str for TEXT); ValueError saying why
        not."""
        if self.kind is ValueKind.TEXT:
            if not isinstance(value, str):
                raise ValueError(f"expected a string, got {value!r}")
            if self.choices and value not in self.choices:
                raise ValueError(f"expected one of {', '.join(self.choices)}, got {value!r}")
            return check_text(self.name, value)
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ValueError(f"expected a number ({self.unit or 'no unit'}), got {value!r}")
        if self.kind is ValueKind.INTEGER and value != int(value):
            raise ValueError(f"expected a whole number, got {value!r}")
        number = float(value)
        if not math.isfinite(number) or not self.low <= number <= self.high:
            raise ValueError(f"{value!r} is outside {self.low:g}..{self.high:g} {self.unit}".rstrip())
        return int(number) if self.kind is ValueKind.INTEGER else number


def parse_rotors(text: str) -> frozenset[int]:
    """The rotors of a `rotors` value: "none" (a nominal flight), "4", "2,4" (rotors 1-4)."""
    if text.strip() == "none":
        return frozenset()
    try:
        rotors = [int(part) for part in text.split(",")]
    except ValueError:
        raise ValueError(f"expected 'none' or rotor numbers 1-4 separated by commas, got {text!r}") from None
    if not rotors or any(r not in (1, 2, 3, 4) for r in rotors) or len(set(rotors)) != len(rotors):
        raise ValueError(f"expected 'none' or distinct rotor numbers 1-4 separated by commas, got {text!r}")
    return frozenset(rotors)


def rotors_text(rotors: frozenset[int]) -> str:
    """The canonical `rotors` value of a rotor set: "none", "4", "2,4"."""
    return ",".join(map(str, sorted(rotors))) if rotors else "none"


def check_text(name: str, value: str) -> str:
    """Axis-specific checks of a TEXT value; returns its canonical form."""
    if name == "rotors":
        rotors = parse_rotors(value)
        if configuration_for(rotors) is Configuration.UNCONTROLLABLE:
            raise ValueError(f"rotors {value!r}: no relaxed hover exists without them (only one rotor or an "
                             "opposing pair, 1,3 or 2,4, can be lost)")
        return rotors_text(rotors)
    return value


_T, _N, _I = ValueKind.TEXT, ValueKind.NUMBER, ValueKind.INTEGER

AXES: tuple[Axis, ...] = (
    Axis("scenario", _T, "", None, "the base flight (default: [campaign] scenario): several sweep flight phases; "
         "a case keeps the defaults of the flight-state axes its base flight does not take"),
    Axis("vehicle", _T, "", "mueller2014", "airframe preset (fcsim scenario --vehicle) or path of an airframe .toml: "
         "the vehicle the flight controller believes in; the *_scale and cg_offset_m axes make the flown one differ"),
    Axis("controller", _T, "", "lqi", "reduced-attitude controller after a failure", choices=("lqi", "mpc")),
    Axis("rotors", _T, "", None, "rotors lost at the failure: \"4\", \"2,4\", or \"none\" for a nominal flight "
         "(default: the base flight's own; \"4\" for the generic base flights)"),
    Axis("failure_type", _T, "", "off", "what happens to the rotors of `rotors` at the failure (firmware_py."
         "motor_faults, docs/model.md): off (propeller lost), partial (effectiveness below), stuck, slow (time "
         "constant x4), delayed (50 ms), intermittent (cut-outs of 100 ms mean) or garbage", choices=FAILURE_TYPES),
    Axis("effectiveness", _N, "", 0.5, "a partial failure's effectiveness lambda (thrust and reaction torque "
         "scaled); other failure types ignore it", 0.0, 1.0),
    Axis("failure_time_s", _N, "s", None, "time of the failure after the case starts (default: the base flight's "
         "own); with an upset the failure is at the first tick (0)", 0.0, 600.0),
    Axis("detection", _T, "", "detected", "how the flight controller learns of the failure: detected from the IMU "
         "(as fcsim's MAVLink default FD_ANNOUNCE = 0) or announced at once (the paper's assumption)",
         choices=("detected", "announced")),
    Axis("speed_m_s", _N, "m/s", None, "horizontal speed at the failure (default 0; cruise 5)", 0.0, 20.0),
    Axis("heading_deg", _N, "deg", 0.0, "direction of travel, compass heading (0 north, 90 east)", -360.0, 360.0),
    Axis("climb_m_s", _N, "m/s", None, "vertical speed at the failure, negative descending (default 0; climb +1, "
         "descent -1)", -5.0, 5.0),
    Axis("height_m", _N, "m", 2.0, "height of the centre of mass above the ground at the failure (takeoff: the "
         "height it climbs to; landing and mission: the height they start from)", 0.3, 40.0),
    Axis("initial_tilt_deg", _N, "deg", 0.0, "upset: the body tilted this far from level when the case starts, about "
         "a horizontal axis drawn from the case's seed; the failure is then at the first tick", 0.0, 180.0),
    Axis("initial_rate_rad_s", _N, "rad/s", 0.0, "upset: body rate magnitude when the case starts, about an axis "
         "drawn from the case's seed; the failure is then at the first tick", 0.0, 30.0),
    Axis("wind_m_s", _N, "m/s", 0.0, "mean wind speed", 0.0, 20.0),
    Axis("wind_heading_deg", _N, "deg", 0.0, "compass heading the wind comes from (0: from the north)", -360.0, 360.0),
    Axis("gust_std_m_s", _N, "m/s", 0.0, "standard deviation of each gust component (Gauss-Markov, 1 s time "
         "constant)", 0.0, 10.0),
    Axis("drag_n_s_m", _N, "N s/m", 0.1, "linear drag on the air-relative velocity (wind acts through it; 0.1: 0.5 N "
         "at 5 m/s)", 0.0, 5.0),
    Axis("mass_scale", _N, "", 1.0, "true mass / the flight controller's", 0.5, 2.0),
    Axis("inertia_scale", _N, "", 1.0, "true inertia tensor / the flight controller's", 0.5, 2.0),
    Axis("thrust_coeff_scale", _N, "", 1.0, "thrust produced / thrust commanded (k_T against the ESC calibration; "
         "limits and reaction torque scale with it)", 0.5, 2.0),
    Axis("torque_coeff_scale", _N, "", 1.0, "true reaction-torque coefficient k_d / the flight controller's",
         0.5, 2.0),
    Axis("motor_lag_scale", _N, "", 1.0, "true motor time constant / the flight controller's (15 ms for "
         "mueller2014: 2 gives 30 ms)", 0.2, 5.0),
    Axis("cg_offset_m", _N, "m", 0.0, "centre of mass ahead of the rotors' centre, along body x toward rotor 1 "
         "(at most a quarter of the arm)", -0.1, 0.1),
    Axis("seed", _I, "", None, "seed of the sensor noise, the gusts and the upset's axes (default: the campaign's "
         "seed)", 0, 2**63 - 1),
)

AXIS = {axis.name: axis for axis in AXES}
