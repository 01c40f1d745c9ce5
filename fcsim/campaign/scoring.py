"""How a campaign case is judged: by where the flight ends, and by figures of the whole flight after the failure.

A case survived when it did not crash, did not lose control (leave the flight area), held within HOLD_RADIUS_M of
its hold point over the last HOLD_WINDOW_S of the hold, and landed (and disarmed) touching down at no more than
TOUCHDOWN_LIMIT_M_S. A flip (body z below the horizon) ends nothing: a vehicle that recovers survives, and the
flips are counted. World frame z up, SI units.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from fcsim.campaign.flights import FlightPlan
from fcsim.flightlog import INDEX, WorldEvent
from fcsim.runner import RunOutcome, RunResult
from firmware_py.events import EventKind
from firmware_py.motor_faults import MotorFailure

HOLD_RADIUS_M = 1.0  # survival: held within this distance of the hold point after the transient
HOLD_WINDOW_S = 2.0  # ... over the last this-long of the hold (the transient is the rest of hold_s)
TOUCHDOWN_LIMIT_M_S = 1.0  # survival: the landing's downward speed at contact at most this
LIMIT_TOLERANCE_N = 1e-6  # a command this close to a thrust limit sits at it
EFFECTIVENESS_AFTER_S = 1.0  # lambda_hat is scored this long after the failure


@dataclass(frozen=True)
class CaseScores:
    """The figures of one flown case (SI units; NaN where a figure does not exist, e.g. no touchdown)."""

    survived: bool
    outcome: str  # the run outcome's name (fcsim.runner.RunOutcome)
    max_deviation_m: float  # farthest from the hold point between the failure and the landing command
    hold_error_m: float  # farthest from the hold point over the last HOLD_WINDOW_S of the hold
    altitude_loss_m: float  # deepest below the hold point's height between the failure and the landing command
    settle_time_s: float  # from the failure until the vehicle stays within HOLD_RADIUS_M up to the landing command
    touchdown_speed_m_s: float  # downward speed at the last touchdown
    detect_latency_s: float  # failure -> the detector finding a lost rotor (NaN: announced, or never found)
    false_alarms: int  # rotors the detector declared lost that were not (at that moment)
    false_reports: int  # rotors reported degraded (a partial loss) that had no failure (at that moment)
    saturation_s: float  # time any running rotor's command sat at a thrust limit
    flips: int  # times the body z axis went below the horizon
    max_tilt_deg: float  # largest angle between body z and world z after the failure
    flight_time_s: float  # sim time flown
    four_rotors: bool  # the flight controller stayed on four-rotor control (with yaw) through the hold
    heading_change_deg: float  # largest heading change from t_f to the landing command (NaN once off four rotors)
    report_latency_s: float  # failure -> the flight controller reporting a failed rotor (lost or degraded)
    effectiveness_error: float  # largest |lambda_hat - lambda| of the failed rotors 1 s after the failure (OFF and
    #                             partial only; NaN else)


def _window(t: np.ndarray, start: float, end: float) -> np.ndarray:
    return (t >= start - 1e-9) & (t <= end + 1e-9)


def score_case(plan: FlightPlan, result: RunResult) -> CaseScores:
    """Score a flown case against its plan."""
    log = result.log
    data = log.data
    t = data[:, INDEX["t"]]
    position = data[:, [INDEX["x"], INDEX["y"], INDEX["z"]]]
    t_f, t_land = plan.failure_time_s, plan.land_time_s
    k_fail = min(int(np.searchsorted(t, t_f - 1e-9)), len(t) - 1)
    hold_point = position[k_fail]
    distance = np.linalg.norm(position - hold_point, axis=1)

    holding = _window(t, t_f, t_land)
    max_deviation = float(distance[holding].max()) if holding.any() else math.nan
    altitude_loss = float(max(0.0, (hold_point[2] - position[holding, 2]).max())) if holding.any() else math.nan
    reached_land = t[-1] >= t_land - 1e-9
    tail = _window(t, t_land - HOLD_WINDOW_S, t_land)
    hold_error = float(distance[tail].max()) if reached_land and tail.any() else math.nan
    settle = _settle_time(t[holding], distance[holding], t_f) if reached_land else math.nan

    qx, qy = data[:, INDEX["qx"]], data[:, INDEX["qy"]]
    tilt_cos = 1.0 - 2.0 * (qx**2 + qy**2)  # body z . world z
    upside_down = tilt_cos < 0.0
    flips = int(np.count_nonzero(upside_down[1:] & ~upside_down[:-1]) + int(upside_down[0]))
    after = t >= t_f - 1e-9
    max_tilt = float(np.degrees(np.arccos(np.clip(tilt_cos[after], -1.0, 1.0))).max()) if after.any() else math.nan

    touchdown = result.touchdowns[-1].vertical_speed_m_s if result.touchdowns else math.nan
    latency, false_alarms = _detection(log, plan)
    false_reports = len(_unfailed(log.events_of(EventKind.ROTOR_DEGRADED), plan, log))
    config = data[:, INDEX["config"]]
    four_rotors = bool((config[holding] == 0).all()) if holding.any() else False
    heading = np.unwrap(np.arctan2(2 * (data[:, INDEX["qw"]] * data[:, INDEX["qz"]] + qx * qy),
                                   1 - 2 * (qy**2 + data[:, INDEX["qz"]] ** 2)))
    heading_change = (float(np.degrees(np.abs(heading[holding] - heading[k_fail]).max()))
                      if four_rotors else math.nan)
    survived = (result.outcome is RunOutcome.LANDED and hold_error <= HOLD_RADIUS_M
                and touchdown <= TOUCHDOWN_LIMIT_M_S)
    dt = float(t[1] - t[0]) if len(t) > 1 else 0.0
    return CaseScores(
        survived=bool(survived), outcome=result.outcome.name, max_deviation_m=max_deviation,
        hold_error_m=hold_error, altitude_loss_m=altitude_loss, settle_time_s=settle,
        touchdown_speed_m_s=float(touchdown), detect_latency_s=latency, false_alarms=false_alarms,
        false_reports=false_reports,
        saturation_s=_saturation_ticks(data, plan) * dt, flips=flips, max_tilt_deg=max_tilt,
        flight_time_s=float(t[-1]), four_rotors=four_rotors, heading_change_deg=heading_change,
        report_latency_s=_report_latency(log, plan), effectiveness_error=_effectiveness_error(data, t, plan),
    )


def _report_latency(log, plan: FlightPlan) -> float:
    """Failure -> the first event reporting one of its rotors lost or degraded (NaN: none, or announced)."""
    if plan.announced or not plan.failed:
        return math.nan
    reports = (e for e in log.events if e.kind in (EventKind.FAILURE_DETECTED, EventKind.ROTOR_DEGRADED)
               and e.rotors & plan.failed and e.time_s >= plan.failure_time_s - 1e-9)
    first = next(reports, None)
    return first.time_s - plan.failure_time_s if first is not None else math.nan


def _effectiveness_error(data: np.ndarray, t: np.ndarray, plan: FlightPlan) -> float:
    """max |lambda_hat - lambda| over the failed rotors, EFFECTIVENESS_AFTER_S after the failure (NaN where lambda
    is not a propeller's effectiveness: motor faults, or no failure)."""
    if not plan.failed or plan.fault.kind not in (MotorFailure.OFF, MotorFailure.PARTIAL):
        return math.nan
    k = int(np.searchsorted(t, plan.failure_time_s + EFFECTIVENESS_AFTER_S - 1e-9))
    if k >= len(t):
        return math.nan
    return max(abs(float(data[k, INDEX[f"lamhat{r}"]]) - plan.fault.effectiveness) for r in plan.failed)


def _settle_time(t: np.ndarray, distance: np.ndarray, t_f: float) -> float:
    """From t_f until the distance stays within HOLD_RADIUS_M to the end of the window (NaN if it never does)."""
    if len(t) == 0 or distance[-1] > HOLD_RADIUS_M:
        return math.nan
    outside = np.nonzero(distance > HOLD_RADIUS_M)[0]
    first_inside = 0 if len(outside) == 0 else int(outside[-1]) + 1
    return float(t[first_inside] - t_f)


def _detection(log, plan: FlightPlan) -> tuple[float, int]:
    """(latency from the failure to the first detection of a lost rotor, s; number of rotors declared lost that
    were not lost at that moment)."""
    found = log.events_of(EventKind.FAILURE_DETECTED)
    lost_at = _failed_at(log)
    latency = math.nan
    for event in found:
        for rotor in event.rotors:
            since = lost_at.get(rotor)
            if since is not None and event.time_s >= since and math.isnan(latency) and not plan.announced:
                latency = event.time_s - since
    return latency, len(_unfailed(found, plan, log))


def _failed_at(log) -> dict[int, float]:
    """When each failed rotor's failure was injected (s)."""
    return {r: e.time_s for e in log.events_of(WorldEvent.FAILURE_INJECTED) for r in e.rotors}


def _unfailed(events, plan: FlightPlan, log) -> set[int]:
    """The rotors these events name that had no failure at that moment."""
    failed_at = _failed_at(log)
    return {r for e in events for r in e.rotors if failed_at.get(r) is None or e.time_s < failed_at[r]}


def _saturation_ticks(data: np.ndarray, plan: FlightPlan) -> int:
    """Log rows in which a running rotor (propeller on, commanded > 0) sat at a thrust limit of the model."""
    cmd = data[:, [INDEX[f"cmd{i}"] for i in range(1, 5)]]
    lam = data[:, [INDEX[f"lam{i}"] for i in range(1, 5)]]
    lo, hi = plan.model.thrust_min_n, plan.model.thrust_max_n
    at_limit = (cmd >= hi - LIMIT_TOLERANCE_N) | (cmd <= lo + LIMIT_TOLERANCE_N)
    running = (cmd > 0.0) & (lam > 0.0)
    return int(np.count_nonzero((at_limit & running).any(axis=1)))
