"""The effectiveness estimator and the configuration choice, in-process: synthetic residuals for the filter, the
rotor-health rules, the mixer with a damaged rotor, and short flights through the runner (no SITL processes)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fcsim.runner import run_scenario
from fcsim.scenarios import Failure, Hold, Scenario
from firmware_py.airframe import load_airframe
from firmware_py.control.attitude import Mixer
from firmware_py.effectiveness import WINDOW, EffectivenessEstimator
from firmware_py.events import EventKind
from firmware_py.failure_detector import FailureDetector
from firmware_py.motor_faults import MotorFailure
from firmware_py.rotor_health import RotorHealth, RotorStatus, four_rotor_threshold
from firmware_py.supervisor import Configuration

DT = 0.002
AIRFRAME = load_airframe("mueller2014")
D_INV = FailureDetector(AIRFRAME, DT).D_inv
ALIVE = np.ones(4, dtype=bool)
STILL = np.zeros(3)  # no rigid-body torque: nothing an inertia error could explain


def residual_stream(lam: np.ndarray, ticks: int, seed: int, thrust_n: float = 1.2) -> list[tuple[np.ndarray, ...]]:
    """(predicted, measured) per tick: rotors producing lam x thrust, with the residual's noise as it is in hover
    (white gyro noise differentiated: 0.28 N per tick, successive ticks correlated -0.5)."""
    rng = np.random.default_rng(seed)
    white = rng.normal(0.0, 0.2, size=(ticks + 1, 4))
    f = np.full(4, thrust_n)
    return [(f, lam * f + white[k + 1] - white[k]) for k in range(ticks)]


def fly_estimator(est: EffectivenessEstimator, stream) -> list[np.ndarray]:
    history = []
    for f, y in stream:
        if est.update(f, y, STILL, ALIVE):
            history.append(est.lam.copy())
    return history


def test_the_estimate_of_a_healthy_rotor_stays_steady_and_its_uncertainty_is_honest() -> None:
    est = EffectivenessEstimator(DT, D_INV)
    history = np.array(fly_estimator(est, residual_stream(np.ones(4), 5000, seed=1)))  # 10 s
    assert len(history) == 5000 // WINDOW
    assert np.abs(history - 1.0).max() < 0.02
    assert np.all(history.std(axis=0) < est.std)  # the reported sigma is not optimistic


@pytest.mark.parametrize("lam", [0.9, 0.5, 0.3, 0.0])
def test_a_step_in_effectiveness_is_followed_within_a_few_windows(lam: float) -> None:
    est = EffectivenessEstimator(DT, D_INV)
    fly_estimator(est, residual_stream(np.ones(4), 500, seed=2))
    after = np.array([1.0, 1.0, 1.0, lam])
    history = fly_estimator(est, residual_stream(after, 500, seed=3))  # 1 s after the step
    within = next(n for n, h in enumerate(history) if all(abs(h[i] - after[i]) < 0.05 for i in range(4)))
    assert within * WINDOW * DT <= 0.2, (lam, within)
    assert abs(history[-1][3] - lam) < 0.02 and abs(history[-1][0] - 1.0) < 0.02


def test_a_rotor_commanded_too_little_teaches_nothing_and_a_settled_one_stays() -> None:
    est = EffectivenessEstimator(DT, D_INV)
    fly_estimator(est, residual_stream(np.full(4, 0.5), 200, seed=4, thrust_n=0.1))
    assert np.all(est.lam == 1.0)
    est.settle(2, 0.0)
    alive = np.array([True, False, True, True])
    for f, y in residual_stream(np.ones(4), 100, seed=6):  # a lost rotor is left out, whatever it shows
        est.update(f, y, STILL, alive)
    assert est.estimate(2) == (0.0, 0.0)


def test_four_rotor_control_is_feasible_down_to_the_threshold_the_limits_give() -> None:
    lam_min = four_rotor_threshold(AIRFRAME)
    assert lam_min == pytest.approx(AIRFRAME.weight_n / (4 * 0.8 * AIRFRAME.thrust_max_n)) == pytest.approx(0.4034,
                                                                                                            abs=1e-4)
    # At lam_min the rotor's hover share takes exactly 80 % of its limit.
    assert AIRFRAME.weight_n / 4 / lam_min == pytest.approx(0.8 * AIRFRAME.thrust_max_n)


def assess_for(health: RotorHealth, lam: list[float], std: float, times: int) -> list:
    out = []
    for _ in range(times):
        out.append(health.assess(np.array(lam), np.full(4, std), ALIVE))
    return out


def test_the_configuration_choice_degraded_lost_and_a_common_error_left_alone() -> None:
    lam_min = four_rotor_threshold(AIRFRAME)
    health = RotorHealth(lam_min, WINDOW * DT)
    assert assess_for(health, [1.0, 0.99, 1.01, 1.0], 0.01, 20)[-1] == (frozenset(), frozenset())
    assert np.all(health.allocation == 1.0)  # exactly: a healthy vehicle flies as it did without the estimator
    # All four low together (a heavier vehicle): no rotor is singled out.
    assert all(r == (frozenset(), frozenset()) for r in assess_for(health, [0.8, 0.81, 0.8, 0.79], 0.01, 20))
    # Rotor 3 at 0.5: reported after REPORT_CONFIRM_S (two assessments), allocated with its relative effectiveness.
    steps = assess_for(health, [1.0, 1.0, 0.5, 1.0], 0.01, 5)
    assert steps[0] == (frozenset(), frozenset()) and steps[1] == (frozenset({3}), frozenset())
    assert health.status[2] is RotorStatus.DEGRADED and health.allocation[2] == pytest.approx(0.5)
    assert not any(lost for _, lost in steps)
    # Rotor 3 at 0.3 < lam_min: lost after LOST_CONFIRM_S (three assessments); an uncertain estimate is not enough.
    assert not any(lost for _, lost in assess_for(RotorHealth(lam_min, WINDOW * DT), [1, 1, 0.3, 1], 0.1, 10))
    steps = assess_for(health, [1.0, 1.0, 0.3, 1.0], 0.01, 3)
    assert [lost for _, lost in steps] == [frozenset(), frozenset(), frozenset({3})]


def test_the_mixer_allocates_the_thrust_a_damaged_rotor_produces() -> None:
    mixer = Mixer(AIRFRAME)
    torque = np.array([0.02, -0.01, 0.003])
    healthy = mixer.mix(4.9, torque, 0.5)
    assert np.array_equal(healthy, mixer.mix(4.9, torque, 0.5, np.ones(4)))
    lam = np.array([1.0, 1.0, 1.0, 0.5])
    damaged = mixer.mix(4.9, torque, 0.5, lam)
    assert np.allclose(lam * damaged, healthy)  # the same thrusts produced, so the same wrench
    assert damaged[3] == pytest.approx(2 * healthy[3])


def fly_partial(rotor: int, lam: float, duration_s: float = 2.5):
    scenario = Scenario("partial", "hover, a partial failure at 0.5 s", duration_s,
                        (Failure(0.5, (rotor,), False, MotorFailure.PARTIAL, lam), Hold(0.5)))
    return run_scenario(scenario, seed=3).log


def heading_deg(log) -> np.ndarray:
    qw, qx, qy, qz = (log[c] for c in ("qw", "qx", "qy", "qz"))
    return np.degrees(np.arctan2(2 * (qw * qz + qx * qy), 1 - 2 * (qy**2 + qz**2)))


def test_a_partial_loss_is_reported_estimated_and_flown_on_four_rotors_with_yaw() -> None:
    log = fly_partial(2, 0.5)
    reports = log.events_of(EventKind.ROTOR_DEGRADED)
    assert [e.rotors for e in reports] == [frozenset({2})] and reports[0].time_s - 0.5 < 0.5
    t = log["t"]
    assert abs(log["lamhat2"][np.searchsorted(t, 1.5)] - 0.5) < 0.05
    assert np.all(log["config"] == Configuration.NOMINAL) and not log.events_of(EventKind.ROTOR_LOST)
    assert np.abs(heading_deg(log)).max() < 10.0
    position = log.columns("x", "y", "z")
    assert np.linalg.norm(position[-1] - position[np.searchsorted(t, 0.5)]) < 0.1


def test_below_the_threshold_the_rotor_is_lost_and_the_relaxed_hover_flies() -> None:
    log = fly_partial(1, 0.3)
    lost = log.events_of(EventKind.ROTOR_LOST)
    assert [e.rotors for e in lost] == [frozenset({1})] and lost[0].time_s - 0.5 < 0.5
    assert log["config"][-1] == Configuration.ONE_ROTOR_LOST
    assert abs(log["lamhat1"][-1] - 0.3) < 0.05  # the estimate it was found with
    assert math.isclose(log["cmd1"][-1], 0.0)  # stopped


NOMINAL_SPEC = """
[campaign]
name = "false-alarms-short"
scenario = "cruise"
duration_s = 14.0
seed = 5
hold_s = 5.0

[axes]
scenario = ["cruise", "mission"]
rotors = ["none"]
speed_m_s = [7.0]
heading_deg = [30.0]
gust_std_m_s = [1.5]
wind_m_s = [3.0]
mass_scale = [0.8, 1.2]
inertia_scale = [0.8, 1.2]
"""


def test_nominal_flight_with_mismatch_gusts_and_hard_stops_raises_no_alarm() -> None:
    """The short version of campaigns/false_alarms.toml (benchmarks/RESULTS.md): 8 flights at 7 m/s stopped hard
    by a Hold, or around a waypoint square, in gusts, with the corners of the +-20 % mass and inertia mismatch."""
    from fcsim.campaign import expand, parse_spec
    from fcsim.campaign.flight import fly_case

    rows = [fly_case(case) for case in expand(parse_spec(NOMINAL_SPEC))]
    assert len(rows) == 8 and all(r["error"] == "" for r in rows)
    assert sum(r["false_alarms"] for r in rows) == 0 and sum(r["false_reports"] for r in rows) == 0
    assert sum(r["flight_time_s"] for r in rows) > 80.0
