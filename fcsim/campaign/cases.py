"""A campaign case: every parameter of one flight, frozen, with a stable id derived from those parameters.

A case is a plain value: the same parameters give the same `case_id` on every machine (a hash of their canonical
JSON), and flying it (fcsim.campaign.flight.fly_case) is a pure function of it, so any backend and any number of
workers give the same rows.
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import asdict, dataclass, fields

from fcsim.campaign.axes import AXES


@dataclass(frozen=True)
class Case:
    """One flight of a campaign. Units and meanings: fcsim.campaign.axes.AXES (one field per axis), plus the
    campaign-wide flight settings (duration, hold time)."""

    duration_s: float  # the flight ends by then at the latest, s
    hold_s: float  # hold after the failure this long, then land, s
    scenario: str  # the base flight (fcsim.campaign.flights.BASE_FLIGHTS)
    vehicle: str
    controller: str
    rotors: str
    failure_type: str
    effectiveness: float
    failure_time_s: float
    detection: str
    speed_m_s: float
    heading_deg: float
    climb_m_s: float
    height_m: float
    initial_tilt_deg: float
    initial_rate_rad_s: float
    wind_m_s: float
    wind_heading_deg: float
    gust_std_m_s: float
    drag_n_s_m: float
    mass_scale: float
    inertia_scale: float
    thrust_coeff_scale: float
    torque_coeff_scale: float
    motor_lag_scale: float
    cg_offset_m: float
    seed: int

    @property
    def case_id(self) -> str:
        """A stable id: the base flight's name and 12 hex digits of the SHA-256 of the case's canonical JSON."""
        text = json.dumps(asdict(self), sort_keys=True, separators=(",", ":"))
        return f"{self.scenario}-{hashlib.sha256(text.encode()).hexdigest()[:12]}"

    @property
    def upset(self) -> bool:
        """The case starts in an upset (tilted or rotating): its failure is at the first tick."""
        return self.initial_tilt_deg > 0.0 or self.initial_rate_rad_s > 0.0

    def axis_values(self) -> dict[str, object]:
        """The value of every axis (fcsim.campaign.axes.AXES order)."""
        return {axis.name: getattr(self, axis.name) for axis in AXES}

    def as_dict(self) -> dict[str, object]:
        return asdict(self)

    @classmethod
    def from_dict(cls, values: dict[str, object]) -> Case:
        return cls(**{f.name: values[f.name] for f in fields(cls)})


FLIGHT_FIELDS = ("duration_s", "hold_s")
assert tuple(f.name for f in fields(Case)) == FLIGHT_FIELDS + tuple(a.name for a in AXES), "Case fields = AXES"


def significant(value: float, digits: int = 6) -> float:
    """value rounded to `digits` significant digits (sampled values stay readable and the same on every machine)."""
    if value == 0.0 or not math.isfinite(value):
        return value
    return round(value, digits - 1 - int(math.floor(math.log10(abs(value)))))

