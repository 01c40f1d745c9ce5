"""In-process batch runner: the simulator and the flight controller in one loop, one scenario per call.

Per controller tick: sensor frame -> flight controller -> actuator frame -> physics for one tick.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from enum import Enum

import numpy as np

from fcsim.flightlog import COLUMNS, FlightLog
from fcsim.physics.simulator import Simulator, Touchdown
from fcsim.scenarios import SCENARIOS, Arm, Failure, Goto, Land, Scenario, Takeoff
from firmware_py.airframe import Airframe, load_airframe
from firmware_py.commander import CommandRefused, FlightMode
from firmware_py.flight_controller import ControllerSettings, FlightController


class RunOutcome(Enum):
    """How a run ended (the value is the sentence)."""

    COMPLETED = "the scenario ran to its end"
    LANDED = "the vehicle landed and disarmed"
    CRASHED = "the vehicle hit the ground while flying"
    LOST_CONTROL = "the vehicle lost control (flipped over or left the flight area)"
    DIVERGED = "the simulation produced non-finite numbers"


@dataclass
class RunResult:
    scenario: str
    vehicle: str
    controller: str
    seed: int
    log: FlightLog
    touchdowns: list[Touchdown]
    outcome: RunOutcome
    wall_time_s: float


CRASH_SPEED_M_S = 2.0
FLIGHT_AREA_M = 50.0


def run_scenario(
    name: str | Scenario,
    *,
    controller: str = "lqi",
    vehicle: str | Airframe = "mueller2014",
    seed: int = 0,
    progress: Callable[[float], None] | None = None,
    settings: ControllerSettings | None = None,
    model_airframe: Airframe | None = None,
    on_controller: Callable[[FlightController], None] | None = None,
) -> RunResult:
    """Fly one scenario in-process. model_airframe: what the controller believes (default: the true vehicle).

    on_controller: called once with the FlightController right after it is created, before the first tick
    (lets benchmarks and tests inspect it after the run, e.g. the MPC solve times of `fc.reduced`).
    """
    scenario = SCENARIOS[name] if isinstance(name, str) else name
    airframe = load_airframe(vehicle) if isinstance(vehicle, str) else vehicle
    settings = replace(settings or ControllerSettings(), reduced_attitude=controller)
    sim = Simulator(airframe, seed=seed, wind=scenario.wind, noise=scenario.noise)
    fc = FlightController(model_airframe or airframe, settings)
    if on_controller is not None:
        on_controller(fc)
    reference = np.zeros(3)
    if scenario.start_position is None:
        sim.place_on_ground()
        reference[:] = sim.state[0:3]
    else:
        sim.place_in_hover(scenario.start_position)
        fc.start_in_flight(np.array(scenario.start_position))
        reference[:] = scenario.start_position
    log = FlightLog(
        metadata={
            "scenario": scenario.name,
            "vehicle": airframe.name,
            "controller": controller,
            "seed": seed,
            "description": scenario.description,
        }
    )
    dt = fc.dt
    ticks = int(round(scenario.duration_s / dt))
    pending = sorted(scenario.actions, key=lambda a: a.time_s)
    outcome = RunOutcome.COMPLETED
    started = time.perf_counter()
    row = np.zeros(len(COLUMNS))
    flown = False
    disarmed_at: float | None = None  # when the landed vehicle disarmed (the settle period runs from there)
    for k in range(ticks + 1):
        t = k * dt
        while pending and pending[0].time_s <= t + 1e-9:
            action = pending.pop(0)
            reference = _apply(action, fc, sim, reference, log, t)
        sensor = sim.sensor_frame(k)
        act = fc.step(sensor)
        for when, text in fc.events:
            log.add_event(when, text)
        fc.events.clear()
        _fill_row(row, t, sim, reference, act.thrust_cmd_n, fc)
        log.append(row)
        if progress is not None and k % 500 == 0:
            progress(k / ticks)
        flown = flown or fc.commander.flying
        verdict = _verdict(sim, fc, scenario, flown)
        if verdict is RunOutcome.LANDED:
            # Keep simulating (rotors stopped) for the settle period: the log then shows the vehicle coming to
            # rest, and a drop after an early disarm still shows up as a touchdown (or a crash).
            disarmed_at = t if disarmed_at is None else disarmed_at
            if t - disarmed_at < scenario.settle_s - 1e-9 and k < ticks:
                verdict = None
        if verdict is not None:
            outcome = verdict
            break
        if k < ticks:
            sim.advance(act.thrust_cmd_n, dt)
    if progress is not None:
        progress(1.0)
    return RunResult(
        scenario.name,
        airframe.name,
        controller,
        seed,
        log,
        list(sim.touchdowns),
        outcome,
        time.perf_counter() - started,
    )


def _apply(
    action, fc: FlightController, sim: Simulator, reference: np.ndarray, log: FlightLog, t: float
) -> np.ndarray:
    try:
        if isinstance(action, Failure):
            for r in action.rotors:
                sim.set_effectiveness(r, 0.0)
            log.add_event(t, f"failure injected: rotor(s) {', '.join(map(str, action.rotors))}")
            if action.annunciated:
                fc.report_failure(set(action.rotors))
        elif isinstance(action, Goto):
            fc.goto(np.array(action.position))
            reference = np.array(action.position, dtype=float)
        elif isinstance(action, Takeoff):
            fc.takeoff(action.altitude_m)
            reference = np.array([reference[0], reference[1], fc.commander.target[2]])
        elif isinstance(action, Land):
            fc.land()
        elif isinstance(action, Arm):
            fc.arm()
    except CommandRefused as exc:
        log.add_event(t, f"command refused: {exc}")
    return reference


def _fill_row(
    row: np.ndarray, t: float, sim: Simulator, ref: np.ndarray, cmd: np.ndarray, fc: FlightController
) -> None:
    s = sim.state
    row[0] = t
    row[1:4] = s[0:3]
    row[4:7] = ref
    row[7:10] = s[3:6]
    row[10:14] = s[6:10]
    row[14:17] = s[10:13]
    row[17:21] = sim.rotor_thrust_n()
    row[21:25] = cmd
    row[25:29] = sim.effectiveness
    row[29:32] = fc.n_body
    row[32:35] = fc.n_bar
    row[35] = int(fc.configuration)


_FLIPPED_COS = math.cos(math.radians(100))


def _verdict(sim: Simulator, fc: FlightController, scenario: Scenario, flown: bool) -> RunOutcome | None:
    """How the run ends at this tick, if it does."""
    s = sim.state
    total = float(s.sum())
    if not math.isfinite(total):
        return RunOutcome.DIVERGED
    if max(abs(s[0]), abs(s[1]), abs(s[2])) > FLIGHT_AREA_M:
        return RunOutcome.LOST_CONTROL
    if sim.touchdowns and sim.touchdowns[-1].vertical_speed_m_s > CRASH_SPEED_M_S:
        return RunOutcome.CRASHED
    if flown and scenario.end_when_disarmed and fc.commander.mode is FlightMode.DISARMED:
        return RunOutcome.LANDED
    tilt_cos = 1 - 2 * (s[7] ** 2 + s[8] ** 2)  # body z . world z
    if fc.commander.flying and tilt_cos < _FLIPPED_COS:
        return RunOutcome.LOST_CONTROL
    return None
