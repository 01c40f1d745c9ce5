"""Flying a vehicle that is not the one the flight controller believes in: the thrust-efficiency estimate finds a
heavier or lighter vehicle, a light one still lands gently after a rotor loss, and the reduced-attitude gains
(designed for 1.5 x the airframe's motor lag) hold a rotor loss with slower motors. In-process flights, a few
seconds each."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from fcsim.runner import RunOutcome, run_scenario
from fcsim.scenarios import SCENARIOS, Failure, Scenario
from firmware_py.airframe import load_airframe
from firmware_py.control.thrust_efficiency import ThrustEfficiency
from firmware_py.flight_controller import FlightController

MODEL = load_airframe("mueller2014")


HOVER = Scenario("hover", "hover at (0, 0, 2) m for 3 s", 3.0, ())


def fly(scenario: str | Scenario, plant_changes: dict, controller: str = "lqi"):
    seen: list[FlightController] = []
    scenario = SCENARIOS[scenario] if isinstance(scenario, str) else scenario
    run = run_scenario(scenario, controller=controller, vehicle=MODEL.with_changes(**plant_changes),
                       model_airframe=MODEL, on_controller=seen.append)
    return run, seen[0]


@pytest.mark.parametrize(("mass", "thrust_scale"), [(0.6, 1.0), (0.42, 1.0), (0.5, 0.9)])
def test_the_thrust_efficiency_is_found_in_flight(mass: float, thrust_scale: float) -> None:
    """Hovering 3 s: eta converges to (thrust scale) x (model mass / true mass); the altitude is held."""
    run, fc = fly(HOVER, {"mass_kg": mass, "thrust_scale": thrust_scale})
    assert fc.efficiency.value == pytest.approx(thrust_scale * MODEL.mass_kg / mass, rel=0.01)
    assert abs(run.log["z"][-1] - 2.0) < 0.05


def test_the_estimate_holds_still_on_the_ground_and_is_bounded() -> None:
    eta = ThrustEfficiency(MODEL, 0.002)
    healthy = np.ones(4)
    eta.update(50.0, speeds(1.0), healthy, judging=False)  # contact forces: not judged
    assert eta.value == 1.0
    for _ in range(5000):
        eta.update(100.0, speeds(3.8), healthy, judging=True)
    assert eta.value == 1.6


def speeds(thrust_n: float) -> np.ndarray:
    """ESC speeds (rad/s) of four rotors giving thrust_n each."""
    return np.full(4, np.sqrt(thrust_n / MODEL.thrust_coefficient_n_s2))


def test_a_partial_loss_the_mixer_compensates_is_no_loss_of_efficiency() -> None:
    """Rotor 4 at lambda 0.5, allocated with 0.5 and commanded twice as much: the thrust it gives is what the mixer
    expects, eta stays 1."""
    eta = ThrustEfficiency(MODEL, 0.002)
    hover = MODEL.weight_n / 4
    rotors = speeds(hover)
    rotors[3] = np.sqrt(2 * hover / MODEL.thrust_coefficient_n_s2)
    for _ in range(2000):
        eta.update(MODEL.weight_n / MODEL.mass_kg, rotors, np.array([1.0, 1.0, 1.0, 0.5]), judging=True)
    assert eta.value == pytest.approx(1.0, abs=1e-3)


@pytest.mark.parametrize("case", [1, 2])
def test_a_light_vehicle_lands_gently_after_a_rotor_loss(case: int) -> None:
    """20 % lighter than modelled: without the estimate it hung above the ground (its integrator could not take
    the surplus) and, declared landed at the top of a hop, dropped at 1.1-1.5 m/s."""
    run, _ = fly(f"land-case{case}", {"mass_kg": 0.4})
    assert run.outcome is RunOutcome.LANDED
    assert run.touchdowns and max(t.vertical_speed_m_s for t in run.touchdowns) <= 0.5, run.touchdowns


@pytest.mark.parametrize("controller", ["lqi", "mpc"])
def test_a_rotor_loss_is_held_with_slower_motors(controller: str) -> None:
    """Rotor 4 lost in hover, found by the detector, with 26 ms motors on a 15 ms airframe and 10 % more mass:
    with gains designed for the airframe's own lag this crashed within a second, for both controllers."""
    detected = replace(SCENARIOS["hover-loss-4"], actions=(Failure(1.0, (4,), annunciated=False),))
    run, _ = fly(detected, {"motor_time_constant_s": 1.75 * MODEL.motor_time_constant_s, "mass_kg": 0.55},
                 controller=controller)
    assert run.outcome is RunOutcome.COMPLETED
    from fcsim import metrics

    assert metrics.hold_error(run.log, (0.0, 0.0, 2.0), 8.0, 20.0) < 0.3
