"""Score a flight from MAVLink telemetry alone, the way fcsim.metrics scores an in-process flight.

The telemetry (LOCAL_POSITION_NED samples: vehicle time in s, local NED position in m) and a step reference
(a list of (time s, NED point m) steps, each held until the next) become an fcsim.flightlog.FlightLog in fcsim's
world frame (x north, y west, z up; firmware_py.mavlink.geo.world_from_ned), and fcsim.metrics.score does the rest:
it samples at 100 Hz, interpolating the measured position linearly between telemetry rows and holding the
reference, so the figures mean exactly what they mean for the in-process runner. Per-axis MSEs are therefore
x = north, y = west (the sign does not change a square), z = up.

A row is inserted at each step instant (position interpolated), so the sample falling on a step sees the new
reference, as it does in the in-process log.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from fcsim.flightlog import COLUMNS, INDEX, FlightLog
from fcsim.metrics import Scores, hold_error, score
from firmware_py.mavlink.geo import world_from_ned

Step = tuple[float, Sequence[float]]  # (vehicle time s, NED point m) from which the reference holds the point


def reference_at(times_s: np.ndarray, steps: Sequence[Step]) -> np.ndarray:
    """The step reference (NED, m) at each time (s): the last step at or before it (the first step before that)."""
    steps = sorted(steps, key=lambda s: s[0])
    when = np.array([s[0] for s in steps])
    points = np.array([np.asarray(s[1], dtype=float) for s in steps])
    k = np.clip(np.searchsorted(when, np.asarray(times_s, dtype=float) + 1e-9, side="right") - 1, 0, len(steps) - 1)
    return points[k]


def telemetry_log(times_s: Sequence[float], ned_m: np.ndarray, steps: Sequence[Step]) -> FlightLog:
    """A FlightLog (world frame) of telemetry samples with the step reference in x_ref, y_ref, z_ref.

    times_s (n,) vehicle time in s, ned_m (n, 3) local NED position in m; repeated or out-of-order timestamps
    are dropped (the first kept)."""
    t = np.asarray(times_s, dtype=float)
    ned = np.asarray(ned_m, dtype=float).reshape(-1, 3)
    t, first = np.unique(t, return_index=True)
    ned = ned[first]
    if t.size == 0:
        raise ValueError("no telemetry samples")
    extra = np.array([s[0] for s in steps if t[0] < s[0] < t[-1] and not np.any(np.abs(t - s[0]) < 1e-6)])
    if extra.size:
        inserted = np.column_stack([np.interp(extra, t, ned[:, i]) for i in range(3)])
        t = np.concatenate([t, extra])
        ned = np.vstack([ned, inserted])
        order = np.argsort(t, kind="stable")
        t, ned = t[order], ned[order]
    log = FlightLog(metadata={"source": "MAVLink LOCAL_POSITION_NED"})
    row = np.zeros(len(COLUMNS))
    pos = [INDEX[c] for c in ("x", "y", "z")]
    ref = [INDEX[c] for c in ("x_ref", "y_ref", "z_ref")]
    world, world_ref = world_from_ned(ned), world_from_ned(reference_at(t, steps))
    for k in range(t.size):
        row[INDEX["t"]] = t[k]
        row[pos] = world[k]
        row[ref] = world_ref[k]
        log.append(row)
    return log


def score_telemetry(times_s: Sequence[float], ned_m: np.ndarray, steps: Sequence[Step], t_start: float,
                    t_end: float, rate_hz: float = 100.0) -> Scores:
    """fcsim.metrics.score of the telemetry against the step reference over t_start..t_end (vehicle s)."""
    return score(telemetry_log(times_s, ned_m, steps), t_start, t_end, rate_hz)


def max_deviation(times_s: Sequence[float], ned_m: np.ndarray, point_ned: Sequence[float], t_from: float,
                  t_to: float) -> float:
    """Largest distance (m) of the telemetry position from point_ned (local NED, m) over t_from..t_to (s)."""
    log = telemetry_log(times_s, ned_m, [(t_from, point_ned)])
    return hold_error(log, world_from_ned(point_ned), t_from, t_to)
