"""Closed-loop acceptance: real in-process flights (fcsim.runner: simulator + flight controller), no stand-ins.

1. The paper's two cases (docs/scoring.md) on mueller2014 with an annunciated failure: MSE3 against the
   raw step references, rotor commands within the thrust limits; on paper_table2 too.
2. From hover at (0, 0, 2) m, the loss of any one rotor or of either opposing pair at t = 1 s: within 0.5 m of
   the hover point from t = 6 s to t = 20 s.
3. A safe landing after a failure (and a nominal one): gentle touchdown, primary axis near vertical, rotors
   stopped after the disarm, the vehicle at rest on the ground.
4. Determinism: the same scenario and seed give a bit-identical log; another seed (sensor noise) does not.
5. An uncontrollable loss (adjacent rotors) ends in a named outcome with an event saying why.

Each (scenario, controller, vehicle, seed) flies once per test run (`flights`, shared by the workers).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from fcsim import metrics
from fcsim.physics import dynamics
from fcsim.runner import RunOutcome, RunResult, run_scenario
from fcsim.scenarios import SCENARIOS, Failure, Scenario
from firmware_py.airframe import load_airframe
from firmware_py.commander import FlightMode
from firmware_py.control.hover import solve_relaxed_hover
from firmware_py.events import EventKind
from firmware_py.flight_controller import ControllerSettings, FlightController
from firmware_py.supervisor import Configuration

CONTROLLERS = ("lqi", "mpc")
HOVER_POINT = (0.0, 0.0, 2.0)

def commands(run: RunResult) -> np.ndarray:
    return run.log.columns("cmd1", "cmd2", "cmd3", "cmd4")


# --- 1. the paper's scenarios ------------------------------------------------------------------------------


def test_paper_case1_mse3_mueller2014(flights) -> None:
    mse = {c: metrics.score(flights("paper-case1", c).log).mse3 for c in CONTROLLERS}
    best, other = sorted(mse.values())
    assert best <= 0.1385, mse  # the paper's best figure (Case I LQI)
    assert other <= 0.18, mse


def test_paper_case2_mse3_mueller2014(flights) -> None:
    mse = {c: metrics.score(flights("paper-case2", c).log).mse3 for c in CONTROLLERS}
    assert max(mse.values()) <= 0.20, mse


@pytest.mark.parametrize("controller", CONTROLLERS)
@pytest.mark.parametrize("case", ["paper-case1", "paper-case2"])
def test_paper_case_flies_within_rotor_limits_mueller2014(flights, case: str, controller: str) -> None:
    run = flights(case, controller)
    assert run.outcome is RunOutcome.COMPLETED, run.outcome
    scores = metrics.score(run.log)
    assert scores.complete and scores.samples == 2501
    cmd = commands(run)
    assert np.all(np.isfinite(cmd)) and np.all(cmd >= 0.0)  # 0 = stopped, never negative
    running = cmd[cmd > 0.0]
    assert running.size > 0
    assert running.min() >= 0.2 - 1e-9 and running.max() <= 3.8 + 1e-9, (running.min(), running.max())


@pytest.mark.parametrize("controller", CONTROLLERS)
@pytest.mark.parametrize("case", ["paper-case1", "paper-case2"])
def test_paper_case_paper_table2(flights, case: str, controller: str) -> None:
    run = flights(case, controller, "paper_table2")
    assert run.outcome is RunOutcome.COMPLETED, run.outcome
    scores = metrics.score(run.log)
    assert scores.mse3 <= 0.35, scores.mse3
    airframe = load_airframe("paper_table2")
    assert scores.rotor_limits_ok(airframe.thrust_min_n, airframe.thrust_max_n), (
        scores.thrust_running_min_n, scores.thrust_running_max_n)


# --- 2. holding the hover point after a loss ------------------------------------------------------------


@pytest.mark.parametrize("controller", CONTROLLERS)
@pytest.mark.parametrize("rotors", [(1,), (2,), (3,), (4,), (1, 3), (2, 4)], ids=lambda r: "-".join(map(str, r)))
def test_holds_hover_point_after_loss(flights, rotors: tuple[int, ...], controller: str) -> None:
    name = f"hover-loss-{'-'.join(map(str, rotors))}"
    assert SCENARIOS[name].actions == (Failure(1.0, rotors),)
    run = flights(name, controller)
    assert run.outcome is RunOutcome.COMPLETED, run.outcome
    assert run.log["t"][-1] == pytest.approx(20.0)
    lost = run.log.events_of(EventKind.ROTOR_LOST)
    assert [e.rotors for e in lost] == [frozenset(rotors)], lost  # the flight controller knew them lost, once
    error = metrics.hold_error(run.log, HOVER_POINT, 6.0, 20.0)
    assert error <= 0.5, error


# --- 3. landing -----------------------------------------------------------------------------------------


def disarm_time(run: RunResult) -> float:
    times = [e.time_s for e in run.log.events if e.text == f"mode: {FlightMode.DISARMED.value}"]
    assert len(times) == 1, [(e.time_s, e.text) for e in run.log.events]
    return times[0]


def assert_landed_and_at_rest(run: RunResult) -> None:
    """LANDED, disarmed (the last mode the flight controller reported), every touchdown gentle, rotors stopped
    from the disarm on, at rest on the ground."""
    assert run.outcome is RunOutcome.LANDED, run.outcome
    assert run.log.events_of(EventKind.MODE)[-1].text == f"mode: {FlightMode.DISARMED.value}"
    assert run.touchdowns, "no touchdown recorded"
    for td in run.touchdowns:  # a drop after an early disarm would show up as a second, harder touchdown
        assert td.vertical_speed_m_s <= 0.5, run.touchdowns
    t = run.log["t"]
    off = disarm_time(run)
    assert run.touchdowns[0].time_s < off
    after = t >= off
    assert t[-1] - off >= 0.9  # the log goes on with the rotors stopped (the settle period)
    assert np.all(commands(run)[after] == 0.0)
    last = run.log.data[-1]
    airframe = load_airframe(run.vehicle)
    state = np.zeros(17)
    state[0:3] = last[1:4]
    state[6:10] = last[10:14]
    foot = dynamics.lowest_foot_height(state, dynamics.pack_params(airframe))
    assert -0.005 <= foot <= 0.0, foot  # standing on the ground (feet compress it by a fraction of a mm)
    assert abs(last[3] - airframe.leg_height_m) < 0.005, last[3]  # on its feet, not on its side
    assert np.linalg.norm(last[7:10]) < 0.01 and np.linalg.norm(last[14:17]) < 0.05  # at rest
    assert np.all(run.log.columns("F1", "F2", "F3", "F4")[-1] < 1e-3)  # the rotors have spun down


@pytest.mark.parametrize("controller", CONTROLLERS)
@pytest.mark.parametrize("case", [1, 2])
def test_safe_landing_after_failure(flights, case: int, controller: str) -> None:
    run = flights(f"land-case{case}", controller)
    assert_landed_and_at_rest(run)
    failed = (4,) if case == 1 else (2, 4)
    hover = solve_relaxed_hover(load_airframe(run.vehicle), failed, rho=ControllerSettings().rho)
    R = dynamics.rotation_matrix(np.array(run.touchdowns[0].attitude))
    axis_world = R @ hover.axis
    tilt = math.degrees(math.acos(min(1.0, float(axis_world[2]))))
    assert tilt <= 30.0, tilt


def test_nominal_takeoff_and_landing(flights) -> None:
    run = flights("takeoff-land", "lqi")
    assert "mode: taking off" in [e.text for e in run.log.events]
    assert run.log["z"].max() > 1.9
    assert_landed_and_at_rest(run)
    assert run.touchdowns[0].body_z_tilt_deg <= 5.0


# --- 4. determinism -----------------------------------------------------------------------------------------


def test_same_seed_same_log_other_seed_other_log(flights) -> None:
    first = flights("hover-loss-2-4", "lqi", seed=0)
    again = run_scenario("hover-loss-2-4", controller="lqi", seed=0)
    assert np.array_equal(first.log.data, again.log.data)
    assert [(e.time_s, e.text) for e in first.log.events] == [(e.time_s, e.text) for e in again.log.events]
    assert first.touchdowns == again.touchdowns and first.outcome is again.outcome
    other = run_scenario("hover-loss-2-4", controller="lqi", seed=1)
    assert SCENARIOS["hover-loss-2-4"].noise.enabled  # the seed drives the sensor noise
    assert first.log.data.shape == other.log.data.shape
    assert not np.array_equal(first.log.data, other.log.data)


@pytest.mark.parametrize("controller", CONTROLLERS)
def test_a_failure_resets_the_controller_prepared_for_it_and_flies_as_one_designed_then(flights, controller: str):
    """prepare() designs every failure's controller at boot (the SITL process does), a failure then resets the
    prepared one instead of designing in a real-time tick: the flight is bit-identical to one whose controller
    was designed at the failure (prepare() has flown each a few ticks: the reset leaves nothing of them)."""
    designed = flights("hover-loss-4", controller)
    seen: list[FlightController] = []
    prepared = run_scenario("hover-loss-4", controller=controller,
                            on_controller=lambda fc: (fc.prepare(), seen.append(fc)))
    assert seen[0].reduced is seen[0].library.designed[frozenset({4})]
    assert np.array_equal(prepared.log.data, designed.log.data)


# --- 5. an uncontrollable loss ----------------------------------------------------------------------------


@pytest.mark.parametrize("controller", CONTROLLERS)
@pytest.mark.parametrize("rotors", [(1, 2), (1, 2, 3)], ids=lambda r: "-".join(map(str, r)))
def test_uncontrollable_failure_ends_in_a_named_outcome(rotors: tuple[int, ...], controller: str) -> None:
    scenario = Scenario(
        name=f"adjacent-loss-{'-'.join(map(str, rotors))}",
        description="hover at (0, 0, 2) m, adjacent rotors lost at 1 s",
        duration_s=10.0,
        actions=(Failure(1.0, rotors),),
    )
    run = run_scenario(scenario, controller=controller)  # must not raise
    assert run.outcome in (RunOutcome.CRASHED, RunOutcome.LOST_CONTROL), run.outcome
    texts = [e.text for e in run.log.events]
    assert any("no relaxed hover exists" in text for text in texts), texts
    config = run.log["config"][run.log["t"] > 1.0 + 1e-9]
    assert np.all(config == int(Configuration.UNCONTROLLABLE))
