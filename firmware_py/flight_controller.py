"""The flight controller's core: a plain object, `step(sensor_frame) -> actuator_frame`, plus commands.

Cascade per tick (default 500 Hz): commander (mode, setpoint) -> position loop (desired acceleration) ->
  nominal: attitude + rate control -> mixer           (four rotors)
  failure: reduced-attitude control (LQI or MPC)     (relaxed hover, yaw given up), after a spin-up phase
An offboard attitude target (commander.attitude_target) replaces the position loop: the desired force is its
thrust along its body z axis, and the nominal controller flies its heading.
A tick is answer(sensor) -> actuator frame, then after_answer(): the failure detector's judgement of the tick,
which a loop does after sending the command (a rotor found lost changes the controllers from the next tick on).
The same object is driven by the in-process runner and the SITL flight-controller process (whose MAVLink endpoint
calls its command API between ticks). It reports what happens as typed events (firmware_py.events) in `events`.
It sees only sensor frames and commands, never the simulator's state.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from firmware_py.airframe import GRAVITY, ROTOR_COUNT, Airframe
from firmware_py.commander import AttitudeTarget, Commander, CommanderSettings, FlightMode
from firmware_py.control.attitude import (
    AttitudeController,
    AttitudeGains,
    Mixer,
    quat_to_matrix,
    quat_to_matrix_into,
    yaw_of,
)
from firmware_py.control.hover import HoverError
from firmware_py.control.phase import Phase
from firmware_py.control.position import PositionController, PositionGains
from firmware_py.control.reduced_attitude import ControllerLibrary, ReducedAttitudeController
from firmware_py.control.thrust_efficiency import ThrustEfficiency
from firmware_py.effectiveness import WINDOW
from firmware_py.events import Event, EventKind
from firmware_py.failure_detector import FailureDetector
from firmware_py.frames import CONTROL_RATE_HZ, ActuatorFrame, SensorFrame
from firmware_py.navigator import NavItem
from firmware_py.rotor_health import RotorHealth, RotorStatus, four_rotor_threshold
from firmware_py.supervisor import Configuration, Supervisor, configuration_for

UNCONTROLLABLE = Configuration.UNCONTROLLABLE


@dataclass(frozen=True)
class ControllerSettings:
    """Everything tunable about the flight controller (SI units)."""

    rate_hz: int = CONTROL_RATE_HZ
    reduced_attitude: str = "lqi"  # "lqi" or "mpc"
    rho: float = 0.5  # Case I thrust ratio of the rotor opposite the lost one
    nominal_position: PositionGains = field(default_factory=PositionGains)
    # After a failure: w_n = 3 rad/s, and the acceleration limits the relaxed hover leaves room for.
    failure_position: PositionGains = field(
        default_factory=lambda: PositionGains(
            natural_frequency_rad_s=3.0,
            damping=0.8,
            integral_gain=0.5,
            max_horizontal_accel_m_s2=7.0,
            max_up_accel_m_s2=5.0,
            max_down_accel_m_s2=7.0,
        )
    )
    attitude: AttitudeGains = field(default_factory=AttitudeGains)
    commander: CommanderSettings = field(default_factory=CommanderSettings)
    max_failure_tilt_rad: float = math.radians(35.0)
    detect_failures: bool = True  # find rotor failures from the IMU (firmware_py.failure_detector)
    detection_min_height_m: float = 0.3  # judge only this far above the ground (contact forces look like faults)
    # A rotor whose relative effectiveness is confidently below this is treated as lost (relaxed hover, the rotor
    # stopped); None: where four-rotor control with yaw stops being feasible (rotor_health.four_rotor_threshold).
    # Lower values keep a damaged rotor in use on four rotors, giving up yaw as the mixer must ("use it").
    lost_below: float | None = None


class FlightController:
    """Plain-object flight controller for one quadrotor."""

    def __init__(self, airframe: Airframe, settings: ControllerSettings | None = None,
                 library: ControllerLibrary | None = None) -> None:
        """library: the reduced-attitude controllers to fly failures with (designed on first use); flights in a row
        with the same airframe and settings may share one (fcsim's campaigns do). Default: a library of its own."""
        self.airframe = airframe
        self.settings = s = settings or ControllerSettings()
        if s.reduced_attitude not in ("lqi", "mpc"):
            raise ValueError(f"reduced_attitude must be 'lqi' or 'mpc', got {s.reduced_attitude!r}")
        self.dt = 1.0 / s.rate_hz
        self.commander = Commander(ground_z_m=airframe.leg_height_m, settings=s.commander)
        self.supervisor = Supervisor()
        self.position = PositionController(s.nominal_position)
        self.attitude = AttitudeController(airframe, s.attitude)
        self.mixer = Mixer(airframe)
        self.reduced = None  # the ReducedAttitudeController of the active failure configuration
        if library is not None and (library.airframe is not airframe or library.settings != s):
            raise ValueError("the controller library was designed for another airframe or other settings")
        self.library = library or ControllerLibrary(airframe, s, self.dt)
        self._scheduled: tuple[object, object] = (None, None)  # (operating point, position gains) last scheduled
        self.time_s = 0.0
        self.yaw_setpoint = 0.0
        self.last_position = np.zeros(3)
        self.last_command = np.zeros(4)
        # Telemetry for logs: desired thrust direction in body axes and the equilibrium axis.
        self.n_body = np.array([0.0, 0.0, 1.0])
        self.n_bar = np.array([0.0, 0.0, 1.0])
        self.events: list[Event] = []  # reported since the driver last took them (it clears the list)
        self.detector = FailureDetector(airframe, self.dt) if s.detect_failures else None
        self.efficiency = ThrustEfficiency(airframe, self.dt)  # thrust the rotors give / what the model expects
        lost_below = four_rotor_threshold(airframe) if s.lost_below is None else s.lost_below
        self.health = RotorHealth(lost_below, self.dt * WINDOW)
        self._judged: SensorFrame | None = None  # the last answer's sensor frame, for after_answer's detector
        self._scheduled_rate: float | None = None  # the last answer's spin rate (rad/s), for its schedule
        self._R = np.eye(3)  # the body -> world rotation of the tick being answered (filled in place)

    def prepare(self) -> None:
        """Design the reduced-attitude controllers of every survivable failure now (boot time) and keep them, so a
        failure in flight costs no design time (the relaxed hover and its linearisation took 2-3 ms, more than a
        real-time tick has): a failure then resets its prepared controller. In-process runs may skip this."""
        designed = self.library.design_all()  # from firmware_py.control.design_cache at most boots
        self._warm_up_flight()
        hover_force = np.array([0.0, 0.0, self.airframe.weight_n])
        for ctrl in designed:
            # Run the compiled per-tick code once per phase, so the first tick after a failure loads nothing.
            for phase in (Phase.SPIN_UP, Phase.REDUCED, Phase.REDUCED):
                ctrl.step(np.eye(3), np.zeros(3), hover_force, phase)

    def _reduced_controller(self, failed: frozenset[int]) -> ReducedAttitudeController:
        """The reduced-attitude controller of a failure case from the library, reset: as just built (HoverError if
        the case has none)."""
        return self.library.get(failed)

    def _warm_up_flight(self) -> None:
        """Fly a throwaway copy of this controller for a few ticks (disarmed, take-off, hover long enough to close the
        effectiveness estimator's windows, a rotor lost), so every compiled function of the nominal path and of the
        failure detector is loaded, or on a cold cache compiled, now: a compile in flight would stall the loop (and
        the MAVLink thread with it) for seconds, and the physics would report the flight controller lost
        (tests/test_warm_up.py checks that a flight compiles nothing more)."""
        twin = FlightController(self.airframe, self.settings, library=self.library)  # resets what it takes
        speeds = np.full(4, self.airframe.rotor_speed(self.airframe.weight_n / 4))
        heights = (self.commander.ground_z_m,) * 2 + (2.0,) * (2 * WINDOW + 3)  # a tick disarmed first
        for k, z in enumerate(heights):
            frame = SensorFrame(k, self.dt * k, np.array([0.0, 0.0, z]), np.zeros(3),
                                np.array([1.0, 0.0, 0.0, 0.0]), np.zeros(3), np.array([0.0, 0.0, GRAVITY]), speeds)
            if k == 1:
                twin.last_position = frame.position_m
                twin.arm()
                twin.takeoff(1.0)
            elif k == 2:
                twin.start_in_flight(frame.position_m)
            elif k == len(heights) - 2:
                twin.report_failure({4})
            twin.step(frame)

    # --- command API ------------------------------------------------------------------------------------
    def arm(self) -> None:
        self.commander.arm(self.last_position)
        self.yaw_setpoint = 0.0

    def disarm(self, force: bool = False) -> None:
        self.commander.disarm(force)

    def start_in_flight(self, position: np.ndarray) -> None:
        self.last_position = np.asarray(position, dtype=float)
        self.commander.start_in_flight(self.last_position)

    def takeoff(self, altitude_m: float) -> None:
        self.commander.takeoff(self.last_position, altitude_m)

    def goto(self, position: np.ndarray, speed_m_s: float | None = None) -> None:
        self.commander.goto(np.asarray(position, dtype=float), speed_m_s)

    def hold(self) -> None:
        self.commander.hold(self.last_position)

    def land(self) -> None:
        self.commander.land()

    def terminate(self) -> None:
        self.commander.terminate()

    def return_to_launch(self) -> None:
        self.commander.return_to_launch(self.last_position)

    def start_mission(self, items: tuple[NavItem, ...], takeoff_height_m: float, start: int = 0) -> None:
        self.commander.start_mission(items, self.last_position, takeoff_height_m, start)

    def offboard(self, setpoint: np.ndarray | None, velocity: np.ndarray | None) -> None:
        self.commander.offboard(self.last_position, setpoint, velocity)

    def offboard_attitude(self, target: AttitudeTarget) -> None:
        """Enter OFFBOARD flying an attitude target instead of the position loop (update it with
        commander.set_offboard_attitude; a position or velocity setpoint returns to the position loop)."""
        self.commander.offboard_attitude(self.last_position, target)

    def report_failure(self, rotors: set[int] | frozenset[int]) -> None:
        """A propeller loss is known to the supervisor (annunciated, as the paper assumes): effectiveness 0."""
        if self.detector is not None:
            for r in set(rotors) - self.supervisor.failed:
                self.detector.estimator.settle(r, 0.0)
        self._lose(frozenset(rotors))

    def _lose(self, rotors: frozenset[int]) -> None:
        """Rotors the supervisor counts lost from now on (it reconfigures if that changes the configuration)."""
        if self.supervisor.report_failure(rotors, self.time_s):
            self._reconfigure()

    def clear_failures(self, rotors: set[int]) -> None:
        """Rotors repaired (on the ground): the supervisor marks them healthy; back on four rotors, the nominal
        controllers and gains fly again."""
        self.supervisor.clear(rotors, self.time_s)
        if self.supervisor.configuration is Configuration.NOMINAL:
            self.reduced = None
            self.position.set_gains(self.settings.nominal_position)
            self.n_bar = np.array([0.0, 0.0, 1.0])
            self.health.reset()
            if self.detector is not None:
                self.detector.repaired()
        self._drain_messages()

    @property
    def effectiveness_estimate(self) -> np.ndarray:
        """lambda_hat of rotors 1-4 (firmware_py.effectiveness; without a detector 1, and 0 for a rotor known lost).
        A rotor announced lost has 0; one found lost keeps the estimate it was found with (0 for a propeller found
        lost before the estimator reported it degraded)."""
        if self.detector is None:
            return np.array([0.0 if (i + 1) in self.supervisor.failed else 1.0 for i in range(ROTOR_COUNT)])
        return self.detector.estimator.lam

    @property
    def configuration(self) -> Configuration:
        return self.supervisor.configuration

    @property
    def mode(self) -> FlightMode:
        return self.commander.mode

    # --- the loop -----------------------------------------------------------------------------------------
    def step(self, sensor: SensorFrame) -> ActuatorFrame:
        """One whole tick: answer(sensor), then after_answer()."""
        act = self.answer(sensor)
        self.after_answer()
        return act

    def answer(self, sensor: SensorFrame) -> ActuatorFrame:
        """The actuator frame for a sensor frame: all the work its command needs. A loop sends it, then calls
        after_answer() before the next answer (a lockstep loop while the physics integrates)."""
        self.time_s = sensor.time_s
        pos, vel = sensor.position_m, sensor.velocity_m_s
        self.last_position = pos
        self._judged = None
        self._scheduled_rate = None
        cmdr = self.commander
        cmdr.stop_rotors_at_touchdown = self.supervisor.configuration is not Configuration.NOMINAL
        cmdr.update(sensor.time_s, self.dt, pos, vel)
        self._drain_messages()
        if not cmdr.flying and self.detector is not None:
            self.detector.reset()
        if cmdr.mode is FlightMode.DISARMED:
            return self._output(sensor.seq, np.zeros(4), armed=False)
        if cmdr.mode is FlightMode.IDLE:
            self.position.reset()
            return self._output(sensor.seq, np.full(4, self.airframe.thrust_min_n), armed=True)

        self._judged = sensor
        R = self._R  # this tick's attitude; the controllers read it within the tick and keep none of it
        quat_to_matrix_into(sensor.attitude, R)
        attitude_target = cmdr.attitude_target
        if attitude_target is None:
            self.position.limit_speed(cmdr.speed_limit_m_s())
            mass = self.airframe.mass_kg / self.efficiency.value  # the mass the rotors' thrust really carries
            force = self.position.force(pos, vel, cmdr.target, self.dt, mass, cmdr.velocity_ff)
            yaw = self.yaw_setpoint
        else:  # the position loop rests (its integrator kept) while an attitude target is flown
            force, yaw = self._attitude_target_force(attitude_target)
        config = self.supervisor.configuration
        if config is Configuration.NOMINAL:
            thrust = self._nominal(R, sensor.angular_rate_rad_s, force, yaw)
        elif config is Configuration.UNCONTROLLABLE:
            thrust = np.zeros(4)
        else:
            self.supervisor.update_spin(sensor.angular_rate_rad_s[2], sensor.time_s)
            self._drain_messages()
            self._scheduled_rate = abs(float(sensor.angular_rate_rad_s[2]))
            thrust = self.reduced.step(R, sensor.angular_rate_rad_s, force, self.supervisor.phase)
            self.n_body = self.reduced.n_body
        return self._output(sensor.seq, thrust, armed=True)

    def after_answer(self) -> None:
        """The last answer's follow-up, which its command does not wait for: the position loop's schedule for the
        spin rate of that tick (it sets the next tick's gains), the thrust-efficiency estimate from that tick's
        accelerometer, then the failure detector's judgement of that tick's IMU and ESC telemetry (a rotor found
        lost reconfigures the controllers from the next tick on; events go to `events` as ever), and the command
        it predicts the rotors from."""
        if self._scheduled_rate is not None:
            self._schedule_position_loop(self._scheduled_rate)
            self._scheduled_rate = None
        sensor, self._judged = self._judged, None
        det = self.detector
        if sensor is not None:
            clear = sensor.position_m[2] > self.commander.ground_z_m + self.settings.detection_min_height_m
            # Also after a failure, once known: the lost rotors are then stopped and the ratio is the
            # vehicle's again (the few ticks before a detection barely move a 0.5 s estimate).
            flown = self.supervisor.configuration is not Configuration.UNCONTROLLABLE
            judging = clear and flown
            if det is None:
                self.efficiency.update(float(sensor.specific_force_m_s2[2]), sensor.rotor_speed_rad_s,
                                       self.health.allocation, judging)
            else:  # the detector moves the efficiency estimate and takes the command in its own compiled tick
                self._detect(sensor, judging)
        elif det is not None:
            det.command(self.last_command)

    def _detect(self, sensor: SensorFrame, judging: bool) -> None:
        """The failure detector's judgement of a tick's sensor frame; judging: flown (not UNCONTROLLABLE) and
        clear of the ground (detection_min_height_m above it), as after_answer found."""
        sup = self.supervisor
        det = self.detector
        found = det.update(sensor.angular_rate_rad_s, sensor.specific_force_m_s2, sensor.rotor_speed_rad_s, sup.failed,
                           judging, self.efficiency, self.health.allocation, self.last_command)
        # A loss that leaves no relaxed hover is never declared: it would stop the rotors, a certain crash (what looks
        # like it, on a rotor next to a lost one, is the reduced-attitude flight's own transient).
        if found:
            found = frozenset(r for r in found if configuration_for(sup.failed | {r}) is not UNCONTROLLABLE)
        if found:
            for r in sorted(found):
                how = "motor cut out (ESC telemetry)" if r in det.cut_out else "propeller lost (IMU wrench residual)"
                self.events.append(Event(self.time_s, EventKind.FAILURE_DETECTED,
                                         f"failure detected: rotor {r} {how}", frozenset({r})))
                # The fast path finds lost propellers, lambda = 0; unless the estimator has measured it already.
                if r not in det.cut_out and self.health.status[r - 1] is not RotorStatus.DEGRADED:
                    det.estimator.settle(r, 0.0)
            self._lose(found)
        if not det.judged or sup.configuration is not Configuration.NOMINAL:
            return
        est = det.estimator
        degraded, lost = self.health.assess(est.lam, est.std, det.alive)
        for r in sorted(degraded):
            lam, std = est.estimate(r)
            self.events.append(Event(self.time_s, EventKind.ROTOR_DEGRADED,
                                     f"rotor {r} partial loss: effectiveness {lam:.2f} +- {std:.2f}; four rotors "
                                     "re-allocated (yaw kept)", frozenset({r})))
        if lost:
            text = ", ".join(f"{r} (effectiveness {est.estimate(r)[0]:.2f})" for r in sorted(lost))
            self.events.append(Event(self.time_s, EventKind.FAILURE_DETECTED,
                                     f"failure detected: rotor {text}, below the {self.health.lambda_min:.2f} "
                                     "four-rotor control needs", lost))
            self._lose(lost)

    def _attitude_target_force(self, target: AttitudeTarget) -> tuple[np.ndarray, float]:
        """(force N world, heading rad) that fly an attitude target: thrust along the target's body z; its heading
        (body x, counter-clockwise from north), with which desired_rotation rebuilds the target's full attitude.
        Thrust None is the weight; attitude None is level at yaw_setpoint. A thrust below the least the four
        running rotors give (4 thrust_min_n) is flown as that least, which also keeps the direction defined."""
        a = self.airframe
        thrust = a.weight_n if target.thrust_n is None else max(target.thrust_n, ROTOR_COUNT * a.thrust_min_n)
        if target.attitude is None:
            return np.array([0.0, 0.0, thrust]), self.yaw_setpoint
        R_target = quat_to_matrix(np.array(target.attitude))
        return thrust * R_target[:, 2], yaw_of(R_target)

    def _nominal(self, R: np.ndarray, rate: np.ndarray, force: np.ndarray, yaw: float) -> np.ndarray:
        """Rotor thrusts (N) on four rotors for a desired force (N, world) and heading (rad)."""
        thrust, self.n_body = self.attitude.thrusts(R, rate, force, yaw, self.mixer, self.health.allocation)
        return thrust

    def _schedule_position_loop(self, spin_rate: float) -> None:
        """Keep the position loop slower than the reduced-attitude loop at the current spin rate. The frequency
        follows the nearest operating point of the schedule: nothing to do while that point and the position
        loop's gains are the ones of the last tick."""
        point = self.reduced.flight.nearest(spin_rate)
        if point is self._scheduled[0] and self.position.gains is self._scheduled[1]:
            return
        ceiling = self.settings.failure_position.natural_frequency_rad_s
        w_n = round(self.reduced.outer_loop_frequency(spin_rate, ceiling), 2)
        if w_n != self.position.gains.natural_frequency_rad_s:
            self.position.set_gains(replace(self.settings.failure_position, natural_frequency_rad_s=w_n))
        self._scheduled = (point, self.position.gains)

    def _reconfigure(self) -> None:
        config = self.supervisor.configuration
        failed = self.supervisor.failed
        if config in (Configuration.ONE_ROTOR_LOST, Configuration.TWO_OPPOSING_LOST):
            try:
                self.reduced = self._reduced_controller(failed)
            except HoverError as exc:
                self.supervisor.give_up(f"no relaxed hover for this airframe: {exc}", self.time_s)
                self._drain_messages()
                return
            self.reduced.prime(self.last_command)
            self.supervisor.spin_up_rate_rad_s = self.reduced.switch_on_rate_rad_s
            self.n_bar = self.reduced.hover.axis.copy()
            self.position.set_gains(self.settings.failure_position)
        self._drain_messages()

    def _drain_messages(self) -> None:
        if not (self.commander.messages or self.supervisor.events):
            return
        for notice in self.commander.messages:
            self.events.append(notice.at(self.time_s))
        self.commander.messages.clear()
        self.events.extend(self.supervisor.events)
        self.supervisor.events.clear()

    def _output(self, seq: int, thrust: np.ndarray, armed: bool) -> ActuatorFrame:
        self.last_command = thrust
        det = self.detector
        estimate = det.estimator.lam if det is not None else self.effectiveness_estimate  # as the property
        cmdr = self.commander
        return ActuatorFrame(seq, thrust, armed, cmdr.flying, cmdr.mode.code, int(self.supervisor.configuration),
                             self.n_body, self.n_bar, estimate.copy())
