"""Commander: arming, flight modes and the position setpoint they produce; landed detection and auto-disarm.

Works on sim time (the sensor frames' clock), never on the wall clock. World frame z up, metres.
In OFFBOARD mode the setpoint is either a position and/or velocity (flown by the position loop) or an
AttitudeTarget (which replaces the position loop's output); the newest one sent decides which.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import Enum

import numpy as np

from firmware_py.events import EventKind, Notice
from firmware_py.navigator import Navigator, NavItem, NavKind, distance_m, return_legs


class FlightMode(Enum):
    """What the vehicle is doing (the value is the sentence shown to users)."""

    DISARMED = "disarmed, rotors stopped"
    IDLE = "armed on the ground, rotors idling"
    TAKEOFF = "taking off"
    HOLD = "holding position"
    GOTO = "flying to a position"
    LAND = "landing"
    OFFBOARD = "following offboard setpoints"
    MISSION = "flying the mission"
    RETURN = "returning to launch"

    # Members are singletons compared by identity: hash them so too, in C. Enum's own __hash__ is Python code,
    # and the per-tick `flying` and `code` look a mode up three times a tick.
    __hash__ = object.__hash__

    @property
    def code(self) -> int:
        """Stable small integer for wire frames and logs."""
        return _MODE_CODES[self]

    @classmethod
    def from_code(cls, code: int) -> FlightMode:
        return _MODES[code]


_MODES = list(FlightMode)
_MODE_CODES = {mode: i for i, mode in enumerate(_MODES)}


class CommandRefused(Exception):
    """A command that the current state does not allow; the message says why."""


class LandedState(Enum):
    """MAVLink EXTENDED_SYS_STATE landed_state, as the commander sees it."""

    ON_GROUND = 1
    IN_AIR = 2
    TAKEOFF = 3
    LANDING = 4


@dataclass(frozen=True)
class AttitudeTarget:
    """An offboard attitude setpoint: the thrust direction, heading and collective thrust to fly, instead of the
    position loop's output (PX4's SET_ATTITUDE_TARGET; body rates are not part of it).

    The flight controller flies the force thrust_n * (body z of `attitude`, world): on four rotors the nominal
    attitude controller tracks `attitude`'s tilt and heading; after a rotor loss the reduced-attitude controller
    tracks its body z only (yaw is given up). Both limit the tilt as they do for the position loop.
    """

    # Unit quaternion (w, x, y, z), body FLU -> world (x north, y west, z up), the convention of
    # SensorFrame.attitude. None: keep level (body z up) at the heading the position loop flies.
    attitude: tuple[float, float, float, float] | None
    # Collective thrust along body z (N, >= 0). None: the hover thrust, the vehicle's weight (not tilt-compensated:
    # at a tilt theta its vertical part is weight * cos(theta), so a tilted target sinks slowly).
    thrust_n: float | None

    def __post_init__(self) -> None:
        if self.attitude is not None:
            if len(self.attitude) != 4 or not all(math.isfinite(c) for c in self.attitude):
                raise ValueError(f"attitude must be 4 finite numbers (w, x, y, z), got {self.attitude!r}")
            if abs(math.sqrt(sum(c * c for c in self.attitude)) - 1.0) > 1e-6:
                raise ValueError(f"attitude must be a unit quaternion, got {self.attitude!r}")
        if self.thrust_n is not None and not (math.isfinite(self.thrust_n) and self.thrust_n >= 0.0):
            raise ValueError(f"thrust_n must be a finite number >= 0 N, got {self.thrust_n!r}")


_MISSION_FINISHED = Notice(EventKind.MISSION_FINISHED, "mission finished")

_FLYING = frozenset(FlightMode[name] for name in ("TAKEOFF", "HOLD", "GOTO", "LAND", "OFFBOARD", "MISSION", "RETURN"))


@dataclass(frozen=True)
class CommanderSettings:
    takeoff_speed_m_s: float = 1.0
    land_speed_m_s: float = 0.5
    land_slow_speed_m_s: float = 0.3  # last part of the descent
    land_slow_height_m: float = 0.6  # below this height above ground, descend slowly
    landed_height_m: float = 0.15  # feet-to-ground margin for the landed check (m above resting height)
    # The landed check must hold this long. Short: after a failure the spinning vehicle cannot stand on its feet
    # with the rotors running (ground contact upsets the reduced attitude and it hops off within ~0.1 s).
    landed_time_s: float = 0.05
    arrival_radius_m: float = 0.1


@dataclass
class Commander:
    """Flight-mode state machine. `ground_z_m` is the resting height of the centre of mass on the ground."""

    ground_z_m: float
    settings: CommanderSettings = field(default_factory=CommanderSettings)
    mode: FlightMode = FlightMode.DISARMED
    target: np.ndarray = field(default_factory=lambda: np.zeros(3))
    velocity_ff: np.ndarray = field(default_factory=lambda: np.zeros(3))
    _landed_since: float | None = None
    messages: list[Notice] = field(default_factory=list)  # events for the flight controller to stamp and forward
    navigator: Navigator | None = None  # MISSION and RETURN: the items being flown
    landing: bool = False  # descending to land (LAND, or the last leg of a mission or a return)
    offboard_position: np.ndarray | None = None  # OFFBOARD setpoint (m, world); None: velocity only
    offboard_velocity: np.ndarray | None = None  # OFFBOARD velocity setpoint / feed-forward (m/s, world)
    offboard_attitude_target: AttitudeTarget | None = None  # OFFBOARD attitude setpoint; replaces the two above
    home: np.ndarray = field(default_factory=lambda: np.zeros(3))  # where the vehicle armed (m, world)
    reached: list[int] = field(default_factory=list)  # mission items (seq) reached; the reader clears it
    # After a landing: None = disarm at touchdown; > 0 = idle on the ground this long, then disarm (PX4's
    # COM_DISARM_LAND); <= 0 = stay armed until told. A vehicle flying on fewer rotors always stops at touchdown:
    # spinning about its thrust axis it cannot stand on its feet with rotors running.
    disarm_after_landing_s: float | None = None
    cruise_speed_m_s: float | None = None  # missions and returns fly at most this fast horizontally (m/s)
    goto_speed_m_s: float | None = None
    stop_rotors_at_touchdown: bool = False
    _idle_since: float | None = None
    _return_seq: int = -1  # the mission's RTL item being flown by a return navigator
    return_height_m: float = 2.0  # RETURN flies at least this high above the ground (m)

    @property
    def armed(self) -> bool:
        return self.mode is not FlightMode.DISARMED

    @property
    def flying(self) -> bool:
        return self.mode in _FLYING

    @property
    def attitude_target(self) -> AttitudeTarget | None:
        """The attitude setpoint the flight controller flies now instead of the position loop's output: the
        offboard one, in OFFBOARD mode only; None otherwise (the position loop flies `target`)."""
        return self.offboard_attitude_target if self.mode is FlightMode.OFFBOARD else None

    @property
    def landed_state(self) -> LandedState:
        if not self.flying:
            return LandedState.ON_GROUND
        if self.mode is FlightMode.TAKEOFF:
            return LandedState.TAKEOFF
        return LandedState.LANDING if self.landing else LandedState.IN_AIR

    def _set_mode(self, mode: FlightMode) -> None:
        if mode is not self.mode:
            self.mode = mode
            self.messages.append(Notice(EventKind.MODE, f"mode: {mode.value}"))
        self.landing = mode is FlightMode.LAND
        if mode is not FlightMode.IDLE:
            self._idle_since = None
        if mode not in (FlightMode.MISSION, FlightMode.RETURN):
            self.navigator = None

    # --- commands ---------------------------------------------------------------------------------------
    def arm(self, position: np.ndarray) -> None:
        if self.armed:
            return
        if position[2] > self.ground_z_m + self.settings.landed_height_m:
            raise CommandRefused("cannot arm: not on the ground")
        self.target = position.copy()
        self.home = position.copy()
        self._set_mode(FlightMode.IDLE)

    def disarm(self, force: bool = False) -> None:
        if self.flying and not force:
            raise CommandRefused("cannot disarm in flight (use force to stop the rotors)")
        self._set_mode(FlightMode.DISARMED)

    def start_in_flight(self, position: np.ndarray) -> None:
        """Begin armed and holding position (scenarios that start in hover)."""
        self.target = position.copy()
        self._set_mode(FlightMode.HOLD)

    def takeoff(self, position: np.ndarray, altitude_m: float) -> None:
        if self.mode is FlightMode.DISARMED:
            raise CommandRefused("cannot take off: disarmed")
        if self.flying:
            raise CommandRefused("cannot take off: already flying")
        if not np.isfinite(altitude_m) or altitude_m <= 0:
            raise CommandRefused(f"cannot take off: bad altitude {altitude_m}")
        self.target = np.array([position[0], position[1], self.ground_z_m + altitude_m])
        self._set_mode(FlightMode.TAKEOFF)

    def goto(self, target: np.ndarray, speed_m_s: float | None = None) -> None:
        """Fly to target (m, world); speed_m_s caps the horizontal speed (None: the vehicle's own limit)."""
        if not self.flying or self.mode is FlightMode.LAND:
            raise CommandRefused("cannot go to a position: not flying")
        if not np.all(np.isfinite(target)):
            raise CommandRefused("cannot go to a position: not a finite position")
        self.target = np.array(target, dtype=float)
        self._set_mode(FlightMode.GOTO)
        self.goto_speed_m_s = speed_m_s

    def speed_limit_m_s(self) -> float | None:
        """The cap on the horizontal speed now (m/s): a reposition's own speed; on a mission or a return, the
        mission's DO_CHANGE_SPEED or else cruise_speed_m_s; None: the position loop's own limit."""
        if self.mode is FlightMode.GOTO:
            return self.goto_speed_m_s
        if self.mode in (FlightMode.MISSION, FlightMode.RETURN) and self.navigator is not None:
            return self.navigator.cruise_speed_m_s or self.cruise_speed_m_s
        return None

    def hold(self, position: np.ndarray) -> None:
        if not self.flying:
            raise CommandRefused("cannot hold: not flying")
        self.target = position.copy()
        self._set_mode(FlightMode.HOLD)

    def land(self) -> None:
        if not self.flying:
            raise CommandRefused("cannot land: not flying")
        self._set_mode(FlightMode.LAND)

    def terminate(self) -> None:
        """Flight termination: rotors stopped at once, wherever the vehicle is."""
        self.messages.append(Notice(EventKind.FLIGHT_TERMINATED, "flight terminated: rotors stopped"))
        self._set_mode(FlightMode.DISARMED)

    def offboard(self, position: np.ndarray, setpoint: np.ndarray | None, velocity: np.ndarray | None) -> None:
        """Follow offboard setpoints (position and/or velocity, world frame); from the ground, armed, too."""
        self._check_offboard()
        if setpoint is None and velocity is None:
            raise CommandRefused("cannot enter offboard: no setpoint received")
        self.set_offboard_setpoint(setpoint, velocity)
        self._enter_offboard(position)

    def offboard_attitude(self, position: np.ndarray, target: AttitudeTarget) -> None:
        """Follow an offboard attitude target (replacing the position loop's output); from the ground, armed, too."""
        self._check_offboard()
        self.set_offboard_attitude(target)
        self._enter_offboard(position)

    def _check_offboard(self) -> None:
        if not self.armed:
            raise CommandRefused("cannot enter offboard: disarmed")

    def _enter_offboard(self, position: np.ndarray) -> None:
        self.target = position.copy()
        self._set_mode(FlightMode.OFFBOARD)

    def set_offboard_setpoint(self, setpoint: np.ndarray | None, velocity: np.ndarray | None) -> None:
        """New offboard position (m, world) and/or velocity (m/s, world); the position loop flies them (an
        attitude target flown until now is dropped)."""
        if setpoint is not None and setpoint[2] < self.ground_z_m:
            setpoint = np.array([setpoint[0], setpoint[1], self.ground_z_m])  # not below the ground
        self.offboard_position = None if setpoint is None else np.array(setpoint, dtype=float)
        self.offboard_velocity = None if velocity is None else np.array(velocity, dtype=float)
        self.offboard_attitude_target = None

    def set_offboard_attitude(self, target: AttitudeTarget) -> None:
        """New offboard attitude target; it replaces the position loop's output (position and velocity setpoints
        are dropped: while it is flown, `target` follows the vehicle)."""
        self.offboard_attitude_target = target
        self.offboard_position = None
        self.offboard_velocity = None

    def start_mission(self, items: tuple[NavItem, ...], position: np.ndarray, takeoff_height_m: float,
                      start: int = 0) -> None:
        """Fly `items` from index `start`; on the ground (armed) a take-off to the first height comes first."""
        if not self.armed:
            raise CommandRefused("cannot start the mission: disarmed")
        if start >= len(items):
            raise CommandRefused("cannot start the mission: no mission items left (upload a mission)")
        if not self.flying:
            first = next((i.position for i in items[start:] if i.position is not None), None)
            height = first[2] if first is not None and first[2] > self.ground_z_m + 0.3 else (
                self.ground_z_m + takeoff_height_m)
            if items[start].kind is not NavKind.TAKEOFF:
                items = (*items[:start], NavItem(NavKind.TAKEOFF, (0.0, 0.0, height)), *items[start:])
        self.target = position.copy()
        self._set_mode(FlightMode.MISSION)
        self.navigator = Navigator(items, self.settings.arrival_radius_m, start, self.reached)
        self._return_seq = -1

    def return_to_launch(self, position: np.ndarray) -> None:
        """Climb to return_height_m above the ground (if lower), fly over home, land."""
        if not self.flying:
            raise CommandRefused("cannot return: not flying")
        self.target = position.copy()
        self._set_mode(FlightMode.RETURN)
        self.navigator = self._return_navigator(position)

    def _return_navigator(self, position: np.ndarray) -> Navigator:
        legs = return_legs(position, self.home, self.ground_z_m + self.return_height_m)
        return Navigator(legs, self.settings.arrival_radius_m, reached=self.reached)

    def _landed(self, time_s: float) -> None:
        self.messages.append(Notice(EventKind.LANDED, "landed"))
        if self.navigator is not None and self.mode is FlightMode.MISSION:
            self.navigator.complete_current()  # the land item is done
            self.messages.append(_MISSION_FINISHED)
        elif self._return_seq >= 0:
            self.reached.append(self._return_seq)  # the mission's RTL item is done
            self.messages.append(_MISSION_FINISHED)
        self._return_seq = -1
        wait = self.disarm_after_landing_s
        if wait is None or self.stop_rotors_at_touchdown:
            self._set_mode(FlightMode.DISARMED)
            return
        self._set_mode(FlightMode.IDLE)
        self._idle_since = time_s if wait > 0 else None

    # --- per tick ---------------------------------------------------------------------------------------
    def update(self, time_s: float, dt: float, position: np.ndarray, velocity: np.ndarray) -> None:
        """Advance the mode machine one tick: arrival, landing descent, landed detection."""
        s = self.settings
        self.velocity_ff.fill(0.0)
        if self.mode is FlightMode.IDLE:
            wait = self.disarm_after_landing_s
            if self._idle_since is not None and wait is not None and wait > 0 and time_s - self._idle_since >= wait:
                self.messages.append(Notice(EventKind.AUTO_DISARM, "auto-disarm after landing"))
                self._set_mode(FlightMode.DISARMED)
        elif self.mode is FlightMode.TAKEOFF:
            if abs(position[2] - self.target[2]) < s.arrival_radius_m:
                self._set_mode(FlightMode.HOLD)
        elif self.mode is FlightMode.GOTO:
            if distance_m(position, self.target) < s.arrival_radius_m:
                self._set_mode(FlightMode.HOLD)
        elif self.mode is FlightMode.OFFBOARD:
            if self.offboard_position is not None:
                self.target = self.offboard_position.copy()
            else:
                self.target = position.copy()
            if self.offboard_velocity is not None:
                self.velocity_ff[:] = self.offboard_velocity
        elif self.navigator is not None and not self.landing:
            self._navigate(time_s, position)
        if self.landing:
            self._descend(time_s, position, velocity)

    def _navigate(self, time_s: float, position: np.ndarray) -> None:
        leg = self.navigator.update(time_s, position)
        if leg.action == "goto":
            self.target = leg.target
        elif leg.action == "land":
            self.target = leg.target
            self.landing = True
        elif leg.action == "return":
            self._return_seq = self.navigator.current_seq
            self.navigator = self._return_navigator(position)
        else:
            self.messages.append(_MISSION_FINISHED)
            self._set_mode(FlightMode.HOLD)
            self.target = leg.target

    def _descend(self, time_s: float, position: np.ndarray, velocity: np.ndarray) -> None:
        s = self.settings
        height = position[2] - self.ground_z_m
        speed = s.land_slow_speed_m_s if height < s.land_slow_height_m else s.land_speed_m_s
        # Descend at a steady speed: the position loop tracks a velocity, its z error held at zero.
        self.target[2] = position[2]
        self.velocity_ff[2] = -speed
        low = height < s.landed_height_m
        # Descent arrested and not climbing either (a vehicle bouncing off the ground has not landed).
        stopped = abs(velocity[2]) < 0.5 * s.land_slow_speed_m_s
        if low and stopped:
            if self._landed_since is None:
                self._landed_since = time_s
            # A vehicle that stops its rotors at touchdown (flying on fewer rotors) lands the moment its descent is
            # arrested: spinning, it hops off the ground within ~0.1 s, and landing at the top of the hop would drop
            # it from there (seen in campaigns: 1.1-1.5 m/s touchdowns).
            dwell = 0.0 if self.stop_rotors_at_touchdown else s.landed_time_s
            if time_s - self._landed_since >= dwell:
                self._landed(time_s)
        else:
            self._landed_since = None
