"""The control-loop side of the MAVLink endpoint: executes Requests on the FlightController between ticks, feeds
the failsafes (firmware_py.failsafe decides) and carries out what they trigger, and publishes the VehicleState
telemetry is built from.

Runs in the flight-controller process's main thread, on sim time. Timeouts on what a ground station sends
(data-link loss, offboard setpoint loss) are measured in wall-clock seconds, because the ground station runs on
the wall clock whatever --speed says: at --speed 10, COM_DL_LOSS_T = 10 s still means 10 s without a GCS
heartbeat on the operator's watch (100 s of sim time).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from firmware_py.commander import AttitudeTarget, CommandRefused, FlightMode
from firmware_py.events import EventKind, Severity
from firmware_py.failsafe import (
    DATA_LINK_ACTIONS,
    OFFBOARD_LOSS_ACTIONS,
    FailsafeAction,
    Failsafes,
    FailsafeSettings,
    LinkLoss,
    carry_out,
    prearm_reason,
)
from firmware_py.flight_controller import FlightController
from firmware_py.frames import ActuatorFrame, SensorFrame, TruthFrame
from firmware_py.mavlink.bridge import Bridge, VehicleState
from firmware_py.mavlink.link import mavlink
from firmware_py.mavlink.params import ParamStore
from firmware_py.mavlink.px4_modes import Px4Mode, reported_mode
from firmware_py.motor_faults import MotorFailure, RotorFault
from firmware_py.supervisor import Configuration, configuration_for

S = mavlink  # the MAVLink common dialect: S.MAV_RESULT_ACCEPTED, S.MAVLink_heartbeat_message, ...

SendFault = Callable[[int, RotorFault, bool], None]  # (rotor 1-4, its fault, announce to the supervisor)

# The parameter of each motor failure type that has one, and its unit in SI (RotorFault.value).
FAILURE_PARAMETERS = {MotorFailure.PARTIAL: ("SIM_MOT_EFF", 1.0), MotorFailure.SLOW: ("SIM_MOT_SLOW", 1.0),
                      MotorFailure.DELAYED: ("SIM_MOT_DELAY", 1e-3), MotorFailure.INTERMITTENT: ("SIM_MOT_INT", 1e-3)}


class Autopilot:
    def __init__(self, fc: FlightController, params: ParamStore, bridge: Bridge, send_fault: SendFault) -> None:
        self.fc = fc
        self.params = params
        self.bridge = bridge
        self.send_fault = send_fault
        self.watch = bridge.watch
        self.selected = Px4Mode.LOITER  # the mode a vehicle on the ground shows (and starts in, if armed)
        self.mission_items: tuple = ()  # NavItems of the uploaded mission (uploaded to the endpoint, relayed)
        self.injected: dict[int, RotorFault] = {}  # rotors the physics has been given a fault, and the fault
        self.cruise_speed_m_s: float | None = None  # DO_CHANGE_SPEED (until restart); None: MPC_XY_CRUISE
        self.mission_seq = 0  # MAVLink seq of the mission item being (or last) flown; len(mission) when done
        self.failsafes = Failsafes()  # on the wall clock: a ground station's silences are measured there
        self._settings_version = -1  # ParamStore.version the settings below were read at (-1: not yet)
        self._settings = self._failsafe_settings()
        self._cruise_param_m_s = float(self.params.get("MPC_XY_CRUISE"))

    # --- between ticks ----------------------------------------------------------------------------------
    def service(self) -> None:
        c = self.fc.commander
        if self._settings_version != self.params.version:  # read the parameters again only after a change
            self._settings_version = self.params.version
            self._settings = self._failsafe_settings()
            self._cruise_param_m_s = float(self.params.get("MPC_XY_CRUISE"))
            c.disarm_after_landing_s = float(self.params.get("COM_DISARM_LAND"))
        c.cruise_speed_m_s = self.cruise_speed_m_s or self._cruise_param_m_s
        for req in self.bridge.take_requests():
            result, text = self.execute(req.verb, *req.args)
            if text:
                self.bridge.events.put((S.MAV_SEVERITY_WARNING if result else S.MAV_SEVERITY_INFO, text))
            if req.reply is not None:
                req.reply(result, text)
        self._failsafes()

    def execute(self, verb: str, *args) -> tuple[int, str]:
        """Carry out one request (a Request's verb and arguments) now: (MAV_RESULT, text for a STATUSTEXT or "");
        a command the flight controller's state refuses is DENIED with its reason."""
        try:
            return getattr(self, f"_do_{verb}")(*args)
        except CommandRefused as exc:
            return S.MAV_RESULT_DENIED, str(exc)

    def publish(self, sensor: SensorFrame, act: ActuatorFrame, truth: TruthFrame | None = None) -> None:
        """After a tick: mission items reached and events for the endpoint, and the VehicleState when the bridge
        wants one (truth: the physics' newest ground truth, for HIL_STATE_QUATERNION)."""
        fc, c = self.fc, self.fc.commander
        mission_seq = self._mission_progress()  # every tick: it watches this tick's events
        if self.bridge.wants_state(sensor.time_s):
            reason = prearm_reason(self.fc, self.injected)
            self.bridge.state = VehicleState(
                sensor=sensor, actuators=act, mode=c.mode, landed_state=c.landed_state,
                configuration=fc.configuration, phase=fc.supervisor.phase, failed_rotors=fc.supervisor.failed,
                home=c.home, ground_z_m=c.ground_z_m, target=c.target.copy(), mission_seq=mission_seq,
                prearm_ok=not reason, prearm_reason=reason, thrust_max_n=fc.airframe.thrust_max_n,
                px4_mode=reported_mode(c.mode, self.selected), truth=truth,
                effectiveness=tuple(float(x) for x in act.effectiveness), effectiveness_std=self._effectiveness_std())
        for seq in c.reached:
            self.bridge.reached.put(seq)
        c.reached.clear()
        for event in fc.events:
            self.bridge.events.put((int(event.severity), event.text))

    def _effectiveness_std(self) -> tuple[float, ...]:
        det = self.fc.detector
        return tuple(float(x) for x in det.estimator.std) if det is not None else (0.0,) * 4

    def set_mission(self, items: tuple) -> None:
        """A new mission was uploaded (to the endpoint process): progress starts over."""
        self.mission_items = items
        self.mission_seq = 0

    def _mission_progress(self) -> int:
        c = self.fc.commander
        nav = c.navigator
        if c.mode is FlightMode.MISSION and nav is not None:
            if nav.finished:
                self.mission_seq = len(self.mission_items)
            else:
                seq = nav.items[nav.index].seq
                self.mission_seq = seq if seq >= 0 else self.mission_seq
        elif self.mission_seq < len(self.mission_items) and any(
                e.kind is EventKind.MISSION_FINISHED for e in self.fc.events):
            self.mission_seq = len(self.mission_items)
        return self.mission_seq

    # --- requests: each returns (MAV_RESULT, text) ------------------------------------------------------
    def _do_arm(self, force: bool) -> tuple[int, str]:
        if self.fc.commander.armed:
            return S.MAV_RESULT_ACCEPTED, ""
        reason = prearm_reason(self.fc, self.injected)
        if reason and not force:
            return S.MAV_RESULT_DENIED, f"Arming denied: {reason}"
        self.fc.arm()
        if self.selected is Px4Mode.TAKEOFF:
            self.fc.takeoff(self._takeoff_height(math.nan))
        elif self.selected is Px4Mode.MISSION:
            self._do_mission_start(0)
        return S.MAV_RESULT_ACCEPTED, ""

    def _do_disarm(self, force: bool) -> tuple[int, str]:
        if not self.fc.commander.armed:
            return S.MAV_RESULT_ACCEPTED, ""
        if self.fc.commander.flying and not force:
            return S.MAV_RESULT_DENIED, "Disarming denied: flying (use force, param2 = 21196)"
        self.fc.disarm(force=True)
        return S.MAV_RESULT_ACCEPTED, ""

    def _takeoff_height(self, altitude_m: float) -> float:
        return float(self.params.get("MIS_TAKEOFF_ALT")) if not math.isfinite(altitude_m) else altitude_m

    def _do_takeoff(self, altitude_m: float) -> tuple[int, str]:
        c = self.fc.commander
        if not c.armed:
            return S.MAV_RESULT_DENIED, "Takeoff denied: disarmed (arm first)"
        if c.flying:
            return S.MAV_RESULT_DENIED, "Takeoff denied: already flying"
        height = self._takeoff_height(altitude_m)
        if not 0.1 <= height <= 100.0:
            return S.MAV_RESULT_DENIED, f"Takeoff denied: altitude {height:g} m out of range (0.1..100)"
        self.fc.takeoff(height)
        return S.MAV_RESULT_ACCEPTED, ""

    def _do_land(self) -> tuple[int, str]:
        if not self.fc.commander.flying:
            self.selected = Px4Mode.LAND
            return S.MAV_RESULT_ACCEPTED, ""
        self.fc.land()
        return S.MAV_RESULT_ACCEPTED, ""

    def _do_return(self) -> tuple[int, str]:
        if not self.fc.commander.flying:
            return S.MAV_RESULT_DENIED, "Return denied: not flying"
        self.fc.commander.return_height_m = float(self.params.get("RTL_RETURN_ALT"))
        self.fc.return_to_launch()
        return S.MAV_RESULT_ACCEPTED, ""

    def _do_hold(self) -> tuple[int, str]:
        if self.fc.commander.flying:
            self.fc.hold()
        return S.MAV_RESULT_ACCEPTED, ""

    def _do_change_speed(self, speed_m_s: float) -> tuple[int, str]:
        self.cruise_speed_m_s = speed_m_s
        return S.MAV_RESULT_ACCEPTED, ""

    def _do_reposition(self, target: np.ndarray, speed_m_s: float | None) -> tuple[int, str]:
        """target: world m; NaN components keep the present setpoint's (DO_REPOSITION's "unchanged");
        speed_m_s: the ground speed asked for (None: as fast as the position loop flies a step)."""
        c = self.fc.commander
        if not c.flying or c.landing:
            return S.MAV_RESULT_DENIED, "Reposition denied: not flying"
        goal = np.where(np.isfinite(target), target, c.target)
        goal[2] = max(goal[2], c.ground_z_m + 0.1)
        self.fc.goto(goal, speed_m_s)
        return S.MAV_RESULT_ACCEPTED, ""

    def _do_set_mode(self, mode: Px4Mode) -> tuple[int, str]:
        c = self.fc.commander
        if mode is Px4Mode.OFFBOARD:
            return self._do_offboard()
        if not c.flying:
            if mode is Px4Mode.RTL:
                return S.MAV_RESULT_DENIED, "Return denied: not flying"
            if mode is Px4Mode.MISSION and c.armed:
                return self._do_mission_start(0)
            if mode is Px4Mode.TAKEOFF and c.armed:
                self.selected = mode
                return self._do_takeoff(math.nan)
            self.selected = mode
            return S.MAV_RESULT_ACCEPTED, ""
        self.selected = mode if mode in (Px4Mode.POSCTL, Px4Mode.LOITER) else self.selected
        if mode in (Px4Mode.POSCTL, Px4Mode.LOITER):
            return self._do_hold()
        if mode is Px4Mode.LAND:
            return self._do_land()
        if mode is Px4Mode.RTL:
            return self._do_return()
        if mode is Px4Mode.MISSION:
            return self._do_mission_start(-1)
        if mode is Px4Mode.TAKEOFF:
            return S.MAV_RESULT_ACCEPTED, ""  # already in the air: nothing to do
        return S.MAV_RESULT_UNSUPPORTED, f"mode {mode.name} is not supported"

    def _do_mission_start(self, first: int) -> tuple[int, str]:
        """first: item index to start from (-1: where the mission was, or 0)."""
        items = self.mission_items
        if not items:
            return S.MAV_RESULT_DENIED, "Mission denied: no mission uploaded"
        start = first if first >= 0 else (self.mission_seq if self.mission_seq < len(items) else 0)
        self.fc.start_mission(items, self._takeoff_height(math.nan), start)
        self.mission_seq = start
        self.selected = Px4Mode.MISSION
        return S.MAV_RESULT_ACCEPTED, ""

    def _do_mission_set_current(self, seq: int) -> tuple[int, str]:
        """MISSION_SET_CURRENT: the mission goes on from item seq (at once, if it is being flown)."""
        self.mission_seq = seq
        if self.fc.commander.mode is FlightMode.MISSION:
            return self._do_mission_start(seq)
        return S.MAV_RESULT_ACCEPTED, ""

    def _do_offboard(self) -> tuple[int, str]:
        sp = self._offboard_setpoint
        if sp is None:
            return S.MAV_RESULT_DENIED, "Offboard denied: no setpoint stream (send setpoints above 2 Hz first)"
        if isinstance(sp, AttitudeTarget):
            self.fc.offboard_attitude(sp)
        else:
            self.fc.offboard(*sp)
        self.failsafes.offboard_entered()
        return S.MAV_RESULT_ACCEPTED, ""

    # The newest offboard setpoint, position/velocity or attitude (the one OFFBOARD starts with); None once lost.
    _offboard_setpoint: tuple[np.ndarray | None, np.ndarray | None] | AttitudeTarget | None = None

    def _do_setpoint(self, position: np.ndarray | None, velocity: np.ndarray | None) -> tuple[int, str]:
        self._offboard_setpoint = (position, velocity)
        if self.fc.commander.mode is FlightMode.OFFBOARD:
            self.fc.commander.set_offboard_setpoint(position, velocity)
        return S.MAV_RESULT_ACCEPTED, ""

    def _do_attitude_setpoint(self, target: AttitudeTarget) -> tuple[int, str]:
        """SET_ATTITUDE_TARGET: like _do_setpoint, an offboard setpoint (for entering OFFBOARD and for
        COM_OF_LOSS_T); in OFFBOARD it replaces the position loop until a position or velocity setpoint comes."""
        self._offboard_setpoint = target
        if self.fc.commander.mode is FlightMode.OFFBOARD:
            self.fc.commander.set_offboard_attitude(target)
        return S.MAV_RESULT_ACCEPTED, ""

    def _do_terminate(self) -> tuple[int, str]:
        self.fc.terminate()
        return S.MAV_RESULT_ACCEPTED, "Flight termination: rotors stopped"

    def _do_inject(self, rotors: tuple[int, ...], kind: MotorFailure) -> tuple[int, str]:
        """Give rotors a fault in the physics, or clear it (OK); see the rules in the commands module."""
        if int(self.params.get("SYS_FAILURE_EN")) == 0:
            return S.MAV_RESULT_DENIED, "Failure injection denied: SYS_FAILURE_EN is 0"
        names = ", ".join(map(str, rotors))
        if kind is MotorFailure.OK:
            for r in rotors:
                self.send_fault(r, RotorFault(MotorFailure.OK), False)
                self.injected.pop(r, None)
            if not self.fc.commander.flying:
                self.fc.clear_failures(set(rotors))
            return S.MAV_RESULT_ACCEPTED, f"Failure cleared: rotor {names} working again"
        if not self.fc.commander.flying:
            return S.MAV_RESULT_DENIED, "Failure injection denied: the vehicle is not flying"
        fault = self._fault(kind)
        new = [r for r in rotors if self.injected.get(r) != fault]
        if not new:
            return S.MAV_RESULT_ACCEPTED, f"Failure injection: rotor {names} already {fault.describe()}"
        if kind is MotorFailure.OFF:
            off = {r for r, f in self.injected.items() if f.kind is MotorFailure.OFF}
            after = frozenset(off | set(new) | self.fc.supervisor.failed)
            if configuration_for(after) is Configuration.UNCONTROLLABLE:
                lost = ", ".join(map(str, sorted(after)))
                return S.MAV_RESULT_DENIED, f"Failure injection denied: without rotors {lost} no relaxed hover exists"
        announce = kind is MotorFailure.OFF and int(self.params.get("FD_ANNOUNCE")) == 1
        for r in sorted(new):
            self.send_fault(r, fault, announce)
            self.injected[r] = fault
        how = "announced to the supervisor" if announce else "the supervisor must detect it"
        return S.MAV_RESULT_ACCEPTED, f"Failure injected: rotor {', '.join(map(str, sorted(new)))} " \
                                      f"{fault.describe()} ({how})"

    def _fault(self, kind: MotorFailure) -> RotorFault:
        """The fault of a failure type, with its parameter from SIM_MOT_* (SI units: ms parameters in seconds)."""
        name, unit = FAILURE_PARAMETERS.get(kind, ("", 0.0))
        return RotorFault(kind, float(self.params.get(name)) * unit if name else math.nan)

    # --- failsafes (decided in firmware_py.failsafe, on the wall clock) ------------------------------------------
    def _failsafe_settings(self) -> FailsafeSettings:
        p = self.params
        return FailsafeSettings(
            data_link_timeout_s=float(p.get("COM_DL_LOSS_T")),
            data_link_action=DATA_LINK_ACTIONS.get(int(p.get("NAV_DLL_ACT"))),
            offboard_timeout_s=float(p.get("COM_OF_LOSS_T")),
            offboard_action=OFFBOARD_LOSS_ACTIONS.get(int(p.get("COM_OBL_RC_ACT")), FailsafeAction.HOLD),
        )

    def _failsafes(self) -> None:
        c = self.fc.commander
        triggers = self.failsafes.check(c.mode, c.flying, self._settings,
                                        self.watch.last_gcs_heartbeat_wall_s, self.watch.last_setpoint_wall_s)
        for trigger in triggers:
            if trigger.loss is LinkLoss.OFFBOARD:
                self._offboard_setpoint = None  # entering OFFBOARD again needs a fresh setpoint
            if carry_out(self.fc, trigger.action, float(self.params.get("RTL_RETURN_ALT"))):
                self.bridge.events.put((int(Severity.CRITICAL), trigger.text))
