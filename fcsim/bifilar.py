"""Moment of inertia from a bifilar (two-wire) torsional pendulum measurement.

The vehicle hangs level from two parallel vertical wires of length l_w, attached symmetrically about the
axis being measured, a distance d apart. Twisted by a small angle theta about that (vertical) axis, each
wire carries m g / 2 and leans by (d/2) theta / l_w, so its horizontal pull, acting at the lever arm d/2,
gives the restoring torque

    tau = -2 (m g / 2) ((d/2) theta / l_w) (d/2) = -(m g d^2 / (4 l_w)) theta.

Hence I theta'' = -(m g d^2 / (4 l_w)) theta, the period is T = 2 pi sqrt(4 I l_w / (m g d^2)), and

    I = m g d^2 T^2 / (16 pi^2 l_w)                                   (docs/model.md: Eq 33 corrected)

The paper prints I = m g d^2 T^2 / (4 pi^2 l_w), 4x larger: that form holds only when d is the distance
from the axis to each wire (half the separation), not the separation between the wires.

The paper's measured values (Table 2 vehicle): roll/pitch 0.0094 kg m^2, yaw 0.0175 kg m^2; its CAD model
gives 0.0085 and 0.0151 kg m^2.

Units: SI throughout (kg, m, s, kg m^2).
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Iterable

from firmware_py.airframe import GRAVITY

# The paper's figures for its own quadrotor (kg m^2): bifilar measurement and CAD estimate.
PAPER_MEASURED_KG_M2 = {"roll_pitch": 0.0094, "yaw": 0.0175}
PAPER_CAD_KG_M2 = {"roll_pitch": 0.0085, "yaw": 0.0151}


def positive_finite(name: str, value: object) -> float:
    """value as a float, or ValueError unless it is a positive finite real number."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ValueError(f"{name} must be a number, got {value!r}")
    if not math.isfinite(value) or value <= 0:
        raise ValueError(f"{name} must be positive and finite, got {value!r}")
    return float(value)  # type: ignore[arg-type]


def bifilar_inertia(
    mass_kg: float,
    wire_separation_m: float,
    wire_length_m: float,
    period_s: float,
    g: float = GRAVITY,
) -> float:
    """Moment of inertia (kg m^2) about the vertical axis midway between the wires.

    mass_kg: suspended mass (kg); wire_separation_m: distance d between the two wires (m);
    wire_length_m: l_w (m); period_s: small-amplitude torsional period T (s); g: gravity (m/s^2).
    Returns m g d^2 T^2 / (16 pi^2 l_w). Raises ValueError for non-positive or non-finite inputs.
    """
    m = positive_finite("mass_kg", mass_kg)
    d = positive_finite("wire_separation_m", wire_separation_m)
    lw = positive_finite("wire_length_m", wire_length_m)
    T = positive_finite("period_s", period_s)
    g = positive_finite("g", g)
    return m * g * d * d * T * T / (16.0 * math.pi**2 * lw)


def paper_printed_inertia(
    mass_kg: float,
    wire_separation_m: float,
    wire_length_m: float,
    period_s: float,
    g: float = GRAVITY,
) -> float:
    """The paper's printed Eq 33, m g d^2 T^2 / (4 pi^2 l_w) with d the wire separation (kg m^2).

    4x the correct value; kept only for comparison with the paper.
    """
    return 4.0 * bifilar_inertia(mass_kg, wire_separation_m, wire_length_m, period_s, g)


def bifilar_period(
    inertia_kg_m2: float,
    mass_kg: float,
    wire_separation_m: float,
    wire_length_m: float,
    g: float = GRAVITY,
) -> float:
    """Small-amplitude period (s) of a bifilar pendulum: the inverse of `bifilar_inertia`."""
    inertia = positive_finite("inertia_kg_m2", inertia_kg_m2)
    m = positive_finite("mass_kg", mass_kg)
    d = positive_finite("wire_separation_m", wire_separation_m)
    lw = positive_finite("wire_length_m", wire_length_m)
    g = positive_finite("g", g)
    return 4.0 * math.pi * math.sqrt(inertia * lw / (m * g)) / d


def period_from_count(oscillations: float, duration_s: float) -> float:
    """Mean period (s) from timing a number of full oscillations over duration_s seconds.

    Timing many oscillations averages out the reaction time of starting and stopping the watch.
    """
    n = positive_finite("oscillations", oscillations)
    t = positive_finite("duration_s", duration_s)
    return t / n


def mean_period(periods_s: Iterable[float]) -> float:
    """Mean of several period measurements (s); each must be positive and finite."""
    values = [positive_finite(f"period #{i + 1}", p) for i, p in enumerate(periods_s)]
    if not values:
        raise ValueError("need at least one period measurement")
    return math.fsum(values) / len(values)
