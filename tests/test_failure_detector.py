"""The failure detector on its own (firmware_py/failure_detector.py), fed by the simulator's IMU and ESC telemetry: a
lost rotor, or an opposing pair, is found within 30 ms (a window of sums, WINDOW_S, after the loss), nominal flight
with sensor noise raises nothing, a rotor known lost is left out, and what it cannot see (a rotor commanded too
little to be judged) is not reported."""

from __future__ import annotations

import numpy as np
import pytest

from fcsim.physics.environment import TYPICAL_NOISE
from fcsim.physics.simulator import Simulator
from firmware_py.airframe import load_airframe
from firmware_py.failure_detector import MIN_THRUST_N_FRACTION, WINDOW_S, FailureDetector

AIRFRAME = load_airframe("mueller2014")
DT = 0.002


def fly_open_loop(commands: np.ndarray, lost: tuple[int, ...] = (), known: frozenset[int] = frozenset(),
                  seconds: float = 0.2, seed: int = 0, settle_s: float = 0.0) -> list[tuple[float, frozenset[int]]]:
    """Hover, hold `commands` (N) for settle_s (the motors follow them; nothing judged), then with `lost` rotors'
    propellers gone: what the detector reports, with the time (s since the loss) of each report."""
    sim = Simulator(AIRFRAME, seed=seed, noise=TYPICAL_NOISE)
    sim.place_in_hover((0.0, 0.0, 5.0))
    detector = FailureDetector(AIRFRAME, DT)
    for _ in range(200):  # the prediction settles on the hover command
        detector.command(commands)
    settle = int(round(settle_s / DT))
    reports = []
    for k in range(settle + int(round(seconds / DT))):
        if k == settle:
            for rotor in lost:
                sim.set_effectiveness(rotor, 0.0)
        frame = sim.sensor_frame(k)
        found = detector.update(frame.angular_rate_rad_s, frame.specific_force_m_s2, frame.rotor_speed_rad_s,
                                 known, judging=k >= settle)
        if found:
            reports.append((round(sim.time_s - settle_s, 6), found))
        detector.command(commands)
        sim.advance(commands, DT)
    return reports


HOVER = np.full(4, AIRFRAME.weight_n / 4)


@pytest.mark.parametrize("rotor", [1, 2, 3, 4])
def test_a_lost_rotor_is_found_within_30_ms(rotor: int) -> None:
    reports = fly_open_loop(HOVER, lost=(rotor,))
    assert reports and reports[0][1] == frozenset({rotor}), reports
    assert WINDOW_S <= reports[0][0] <= 0.030


def test_an_opposing_pair_is_found_together() -> None:
    reports = fly_open_loop(HOVER, lost=(2, 4))
    assert reports[0][1] == frozenset({2, 4}) and reports[0][0] <= 0.030, reports


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_nominal_flight_with_sensor_noise_raises_nothing(seed: int) -> None:
    assert fly_open_loop(HOVER, seconds=1.0, seed=seed) == []


def test_a_rotor_known_lost_is_left_out() -> None:
    """Rotor 4 already counted lost (commanded 0): losing nothing else reports nothing, losing rotor 2 reports 2."""
    commands = HOVER.copy()
    commands[3] = 0.0
    known = frozenset({4})
    assert fly_open_loop(commands, lost=(4,), known=known, seconds=0.1) == []
    reports = fly_open_loop(commands, lost=(4, 2), known=known, seconds=0.1)
    assert reports and reports[0][1] == frozenset({2}), reports


def test_a_rotor_commanded_below_its_floor_is_not_judged() -> None:
    """A rotor commanded under MIN_THRUST_N_FRACTION of its maximum gives too little to judge: its loss is not
    reported (docs/controllers.md, failure detector)."""
    commands = HOVER.copy()
    commands[0] = 0.9 * MIN_THRUST_N_FRACTION * AIRFRAME.thrust_max_n
    assert fly_open_loop(commands, lost=(1,), seconds=0.1, settle_s=0.06) == []
