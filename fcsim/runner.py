"""In-process batch runner: the simulator and the flight controller in one loop, one scenario per call.

Per controller tick: sensor frame -> flight controller -> actuator frame -> physics for one tick.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, replace
from enum import Enum
from typing import TYPE_CHECKING

import numpy as np

from fcsim.flightlog import FlightLog, WorldEvent
from fcsim.physics.simulator import Simulator, Touchdown
from fcsim.scenarios import SCENARIOS, Failure, Goto, Scenario, Takeoff, controller_commands
from firmware_py.airframe import Airframe, load_airframe
from firmware_py.events import Event
from firmware_py.frames import CONTROL_RATE_HZ, ActuatorFrame
from firmware_py.jit import njit
from firmware_py.motor_faults import MotorFailure

if TYPE_CHECKING:  # ScenarioWorld (the physics process's world) needs no flight controller: run_scenario imports it
    from firmware_py.control.reduced_attitude import ControllerLibrary
    from firmware_py.flight_controller import ControllerSettings, FlightController


class RunOutcome(Enum):
    """How a run ended (the value is the sentence)."""

    COMPLETED = "the scenario ran to its end"
    LANDED = "the vehicle landed and disarmed"
    CRASHED = "the vehicle hit the ground while flying"
    LOST_CONTROL = "the vehicle lost control (it left the flight area)"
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


class ScenarioWorld:
    """The simulator's side of a scripted flight: the physics-side actions on the timeline (propeller
    failures), the position reference for scoring, the flight log, and how the run ends.

    The in-process runner and the SITL physics process both drive a flight through this class, and the flight
    controller's side through a firmware_py.script.CommandScript (fcsim.scenarios.controller_commands), in the
    same order per tick, so both give the same trajectory.
    """

    def __init__(self, scenario: Scenario, airframe: Airframe, seed: int, controller: str) -> None:
        self.scenario = scenario
        self.airframe = airframe
        self.sim = Simulator(airframe, seed=seed, wind=scenario.wind, noise=scenario.noise)
        self.reference = np.zeros(3)
        if scenario.start_position is None:
            self.sim.place_on_ground()
            self.reference[:] = self.sim.state[0:3]
        else:
            self.sim.place_in_flight(scenario.start_position, scenario.start_velocity, scenario.start_attitude,
                                     scenario.start_rate)
            self.reference[:] = scenario.start_position
        self.log = FlightLog(metadata={"scenario": scenario.name, "vehicle": airframe.name,
                                       "controller": controller, "seed": seed, "description": scenario.description})
        if math.isfinite(scenario.duration_s):  # a row a tick (at most 2^16 reserved: a long run grows as ever)
            self.log.reserve(min(int(round(scenario.duration_s / CONTROL_PERIOD_S)) + 1, 1 << 16))
        self._pending = sorted(scenario.actions, key=lambda a: a.time_s)
        self._flown = False
        self._disarmed_at: float | None = None
        self.outcome = RunOutcome.COMPLETED
        self._reported: RunOutcome | None = None  # until_stopped: the last verdict logged (each change once)
        self.record = True  # keep the flight log (a service running for days sets this False)

    def before_tick(self, t: float) -> None:
        """Apply the timeline's physics-side actions due at sim time t (s), before the sensor frame."""
        while self._pending and self._pending[0].time_s <= t + 1e-9:
            action = self._pending.pop(0)
            if isinstance(action, Failure):
                fault = action.fault
                for r in action.rotors:
                    self.sim.set_fault(r, fault)
                what = "" if fault.kind is MotorFailure.OFF else f" {fault.describe()}"  # OFF: as ever
                self.log.add_event(t, f"failure injected: rotor(s) {', '.join(map(str, action.rotors))}{what}",
                                   WorldEvent.FAILURE_INJECTED, frozenset(action.rotors))
            elif isinstance(action, Goto):
                self.reference = np.array(action.position, dtype=float)
            elif isinstance(action, Takeoff):
                self.reference = np.array([self.reference[0], self.reference[1],
                                           self.airframe.leg_height_m + action.altitude_m])

    def add_controller_events(self, events: Iterable[Event]) -> None:
        """Log the flight controller's events (kind, text, rotors) as they come."""
        for ev in events:
            self.log.add_event(ev.time_s, ev.text, ev.kind, ev.rotors)

    def after_tick(self, t: float, act: ActuatorFrame, last: bool) -> bool:
        """Log the tick, decide whether the run ends; if not, advance the physics by one controller period.
        Returns True when the run is over."""
        sim = self.sim
        if self.record:
            checks = log_row_and_checks(self.log.next_row(), t, sim.state, self.reference, sim.effectiveness,
                                        sim.airframe.thrust_scale, act.thrust_cmd_n, act.n_body, act.n_bar,
                                        act.configuration, act.effectiveness)
        else:
            checks = state_checks(sim.state)
        self._flown = self._flown or act.flying
        verdict = _verdict(sim, act, self.scenario, self._flown, checks)
        if verdict is RunOutcome.LANDED:
            # Keep simulating (rotors stopped) for the settle period: the log then shows the vehicle coming to
            # rest, and a drop after an early disarm still shows up as a touchdown (or a crash).
            self._disarmed_at = t if self._disarmed_at is None else self._disarmed_at
            if t - self._disarmed_at < self.scenario.settle_s - 1e-9 and not last:
                verdict = None
        if verdict is not None and self.scenario.until_stopped and verdict is not RunOutcome.DIVERGED:
            if verdict is not self._reported:
                self.log.add_event(t, f"{verdict.name.lower()}: {verdict.value} (the simulation goes on)",
                                   WorldEvent.OUTCOME)
            self._reported = verdict
            verdict = None
        if verdict is not None:
            self.outcome = verdict
            return True
        if last:
            return True
        self.sim.advance(act.thrust_cmd_n, CONTROL_PERIOD_S)
        return False


CONTROL_PERIOD_S = 1.0 / CONTROL_RATE_HZ  # s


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
    library: ControllerLibrary | None = None,
) -> RunResult:
    """Fly one scenario in-process. model_airframe: what the controller believes (default: the true vehicle).
    library: reduced-attitude controllers designed for model_airframe and these settings, shared between runs
    (fcsim.campaign's workers keep one per vehicle and controller); default: designed for this run.

    on_controller: called once with the FlightController right after it is created, before the first tick
    (lets benchmarks and tests inspect it after the run, e.g. the MPC solve times of `fc.reduced`).
    """
    from firmware_py.flight_controller import ControllerSettings, FlightController
    from firmware_py.script import CommandScript

    scenario = SCENARIOS[name] if isinstance(name, str) else name
    airframe = load_airframe(vehicle) if isinstance(vehicle, str) else vehicle
    settings = replace(settings or ControllerSettings(), reduced_attitude=controller)
    if abs(1.0 / settings.rate_hz - CONTROL_PERIOD_S) > 1e-12:
        raise ValueError(f"the runner steps the physics at {1 / CONTROL_PERIOD_S:g} Hz")
    world = ScenarioWorld(scenario, airframe, seed, controller)
    fc = FlightController(model_airframe or airframe, settings, library)
    if on_controller is not None:
        on_controller(fc)
    script = CommandScript(controller_commands(scenario))
    ticks = int(round(scenario.duration_s / CONTROL_PERIOD_S))
    started = time.perf_counter()
    for k in range(ticks + 1):
        t = k * CONTROL_PERIOD_S
        world.before_tick(t)
        script.apply_due(fc, t)
        act = fc.answer(world.sim.sensor_frame(k))
        # The events of the last tick's follow-up and of this answer, as the SITL physics collects them with it.
        if fc.events:
            world.add_controller_events(fc.events)
            fc.events.clear()
        if progress is not None and k % 500 == 0:
            progress(k / ticks)
        if world.after_tick(t, act, last=k == ticks):
            break
        fc.after_answer()
    if progress is not None:
        progress(1.0)
    return RunResult(scenario.name, airframe.name, controller, seed, world.log, list(world.sim.touchdowns),
                     world.outcome, time.perf_counter() - started)


@njit(cache=True)
def fill_log_row(row: np.ndarray, t: float, state: np.ndarray, ref: np.ndarray, lam: np.ndarray,
                 thrust_scale: float, cmd: np.ndarray, n_body: np.ndarray, n_bar: np.ndarray, configuration: int,
                 lam_hat: np.ndarray) -> None:
    """Write one flight-log row (fcsim.flightlog.COLUMNS) in place: time t (s), the simulator state (layout of
    fcsim.physics.dynamics), the position reference ref (m, world), propeller effectiveness lam, the airframe's
    thrust scale, and the actuator frame's thrust commands cmd (N), n_body, n_bar (body), configuration code and
    estimated effectiveness lam_hat."""
    row[0] = t
    row[1:4] = state[0:3]
    row[4:7] = ref
    row[7:17] = state[3:13]  # velocity, attitude, body rates
    for i in range(4):
        row[17 + i] = state[13 + i] * lam[i] * thrust_scale  # thrust produced (Simulator.rotor_thrust_n)
    row[21:25] = cmd
    row[25:29] = lam
    row[29:32] = n_body
    row[32:35] = n_bar
    row[35] = configuration
    row[36:40] = lam_hat


@njit(cache=True, aot="f8[::1], f8, f8[::1], f8[::1], f8[::1], f8, f8[::1], f8[::1], f8[::1], i8, f8[::1]")
def log_row_and_checks(row: np.ndarray, t: float, state: np.ndarray, ref: np.ndarray, lam: np.ndarray,
                       thrust_scale: float, cmd: np.ndarray, n_body: np.ndarray, n_bar: np.ndarray,
                       configuration: int, lam_hat: np.ndarray) -> tuple[bool, bool]:
    """fill_log_row, then state_checks of the same state, in one compiled call (a tick's log row and verdict)."""
    fill_log_row(row, t, state, ref, lam, thrust_scale, cmd, n_body, n_bar, configuration, lam_hat)
    return state_checks(state)


@njit(cache=True, aot="f8[::1]")
def state_checks(s: np.ndarray) -> tuple[bool, bool]:
    """(diverged, outside the flight area) of a simulator state (layout of fcsim.physics.dynamics).

    Diverged: the sum of the state is not finite; summed in numpy's order for 17 elements (8 pairwise
    accumulators, then the last), so that it overflows exactly when `s.sum()` does.
    Outside: a position coordinate beyond FLIGHT_AREA_M. (An attitude ends no run: a vehicle that flips over and
    recovers has not crashed; one that does not recover ends on the ground.)
    """
    r0, r1, r2, r3 = s[0] + s[8], s[1] + s[9], s[2] + s[10], s[3] + s[11]
    r4, r5, r6, r7 = s[4] + s[12], s[5] + s[13], s[6] + s[14], s[7] + s[15]
    total = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7)) + s[16]
    outside = max(abs(s[0]), abs(s[1]), abs(s[2])) > FLIGHT_AREA_M
    return not math.isfinite(total), outside


def _verdict(sim: Simulator, act: ActuatorFrame, scenario: Scenario, flown: bool,
             checks: tuple[bool, bool]) -> RunOutcome | None:
    """How the run ends at this tick, if it does; checks: state_checks(sim.state)."""
    diverged, outside = checks
    if diverged:
        return RunOutcome.DIVERGED
    if outside:
        return RunOutcome.LOST_CONTROL
    if sim.touchdowns and sim.touchdowns[-1].vertical_speed_m_s > CRASH_SPEED_M_S:
        return RunOutcome.CRASHED
    if flown and scenario.end_when_disarmed and not act.armed:
        return RunOutcome.LANDED
    return None
