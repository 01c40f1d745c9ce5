"""COMMAND_LONG / COMMAND_INT, endpoint side: decode, answer what needs no flight controller, post the rest.

Every command gets a COMMAND_ACK: commands the control loop must carry out are answered when it has
(between two ticks, ~2 ms at --speed 1), or TEMPORARILY_REJECTED if the loop has not taken them within
ACK_DEADLINE_S (e.g. the physics process stopped). A retry (same sender, command and parameters, confirmation
> 0) while the first is pending is not executed twice; after it was answered, the same answer is sent again.
NaN parameters mean "default". Unknown commands get UNSUPPORTED.

Failure injection (MAV_CMD_INJECT_FAILURE, 420): param1 = 101 (motor), param2 = PX4's failure type: 0 OK
(clear), 1 OFF, 2 STUCK, 3 GARBAGE, 4 WRONG (partial: SIM_MOT_EFF), 5 SLOW (SIM_MOT_SLOW), 6 DELAYED (SIM_MOT_DELAY),
7 INTERMITTENT (SIM_MOT_INT) (firmware_py.motor_faults), param3 = rotor 1-4 (the paper's numbering, = PX4 motor
instance), 0 = all, NaN: param4 is a bitmask (bit 0 = rotor 1). Answers: SYS_FAILURE_EN = 0 -> DENIED; other units
(sensors, GPS, battery, ...) or types -> UNSUPPORTED; on the ground or disarmed -> DENIED (a failure is injected in
flight; clearing is allowed anywhere); a rotor already off -> ACCEPTED, nothing changes; OFF for a combination that
leaves no relaxed hover (adjacent rotors, three or four) -> DENIED.
"""

from __future__ import annotations

import math
import queue
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from firmware_py.mavlink.bridge import Bridge, Request
from firmware_py.mavlink.geo import GLOBAL_FRAMES, Home, world_from_global
from firmware_py.mavlink.link import Address, Link, mavlink
from firmware_py.mavlink.px4_modes import Px4Mode
from firmware_py.motor_faults import MotorFailure

S = mavlink
ACK_DEADLINE_S = 0.4
ANSWER_CACHE_S = 3.0
FORCE_MAGIC = 21196
MOTOR_UNIT = 101
FAILURE_TYPES = tuple(float(k) for k in MotorFailure)  # every PX4 FAILURE_TYPE (0-7) is simulated for motors


@dataclass(frozen=True)
class Command:
    command: int
    params: tuple[float, ...]  # param1..param7 (COMMAND_INT: x, y as degrees, z as given)
    frame: int
    sender: tuple[int, int]  # (sysid, compid)
    confirmation: int


def decode(msg: mavlink.MAVLink_message) -> Command:
    if msg.get_type() == "COMMAND_INT":
        x = msg.x / 1e7 if msg.frame in GLOBAL_FRAMES else msg.x / 1e4
        y = msg.y / 1e7 if msg.frame in GLOBAL_FRAMES else msg.y / 1e4
        p = (msg.param1, msg.param2, msg.param3, msg.param4, x, y, msg.z)
        return Command(msg.command, tuple(float(v) for v in p), msg.frame,
                       (msg.get_srcSystem(), msg.get_srcComponent()), 0)
    p = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7)
    return Command(msg.command, tuple(float(v) for v in p), S.MAV_FRAME_GLOBAL,
                   (msg.get_srcSystem(), msg.get_srcComponent()), msg.confirmation)


def motor_instances(p3: float, p4: float) -> tuple[int, ...] | None:
    """Rotors (1-4) a failure-injection command names, or None if it names none that exist."""
    if math.isnan(p3):
        mask = int(p4) if math.isfinite(p4) else 0
        rotors = tuple(i + 1 for i in range(4) if mask >> i & 1)
    elif p3 == 0:
        rotors = (1, 2, 3, 4)
    elif p3 in (1, 2, 3, 4):
        rotors = (int(p3),)
    else:
        return None
    return rotors or None


class CommandRouter:
    """Owned by the endpoint thread. `answer_local(cmd)` -> (result, text) | None for commands it answers itself
    (message requests and intervals), given by the endpoint."""

    def __init__(self, bridge: Bridge, home: Callable[[], Home], ground_z: Callable[[], float],
                 answer_local: Callable[[Command, Link, Address], tuple[int, str] | None],
                 offboard_ready: Callable[[], bool]) -> None:
        self.bridge = bridge
        self.home = home
        self.ground_z = ground_z
        self.answer_local = answer_local
        self.offboard_ready = offboard_ready
        self._pending: dict[tuple, tuple[Request, Link, Address, Command]] = {}
        self._answered: dict[tuple, tuple[float, int]] = {}
        self._acks: queue.SimpleQueue[tuple[tuple, int]] = queue.SimpleQueue()  # filled by the control loop

    # --- incoming -------------------------------------------------------------------------------------------
    def handle(self, msg: mavlink.MAVLink_message, link: Link, addr: Address) -> None:
        cmd = decode(msg)
        key = (addr, cmd.command, cmd.params)
        if key in self._pending:
            return  # a retry of a command still being carried out: its answer will come
        done = self._answered.get(key)
        if done is not None and cmd.confirmation > 0 and time.monotonic() - done[0] < ANSWER_CACHE_S:
            self._ack(link, addr, cmd, done[1])
            return
        local = self.answer_local(cmd, link, addr)
        if local is not None:
            self._finish(key, link, addr, cmd, local[0])
            return
        request = self._request(cmd)
        if isinstance(request, int):
            self._finish(key, link, addr, cmd, request)
            return
        request.posted_wall_s = time.monotonic()

        def reply(result: int, text: str, key=key) -> None:
            # Called by the control loop: only queue the answer, the endpoint thread sends it.
            self._acks.put((key, result))

        request.reply = reply
        self._pending[key] = (request, link, addr, cmd)
        self.bridge.post(request)

    def _request(self, cmd: Command) -> Request | int:
        """The Request for the control loop, or a MAV_RESULT to answer at once."""
        c, p = cmd.command, cmd.params
        if c == S.MAV_CMD_COMPONENT_ARM_DISARM:
            force = int(p[1]) == FORCE_MAGIC if math.isfinite(p[1]) else False
            if p[0] == 1:
                return Request("arm", (force,))
            if p[0] == 0:
                return Request("disarm", (force,))
            return S.MAV_RESULT_DENIED
        if c == S.MAV_CMD_DO_SET_MODE:
            if not math.isfinite(p[1]):
                return S.MAV_RESULT_DENIED
            mode = Px4Mode.from_custom_mode(int(p[1]) << 16 | (int(p[2]) if math.isfinite(p[2]) else 0) << 24)
            if mode is None:
                return S.MAV_RESULT_UNSUPPORTED
            if mode is Px4Mode.OFFBOARD and not self.offboard_ready():
                self.bridge.events.put((S.MAV_SEVERITY_WARNING,
                                        "Offboard denied: no setpoint stream above 2 Hz (send setpoints first)"))
                return S.MAV_RESULT_DENIED
            return Request("set_mode", (mode,))
        if c == S.MAV_CMD_NAV_TAKEOFF:
            return Request("takeoff", (self._height(p[6]),))
        if c in (S.MAV_CMD_NAV_LAND, S.MAV_CMD_DO_LAND_START):  # MAVProxy's `land` sends DO_LAND_START
            return Request("land")
        if c == S.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            return Request("return")
        if c == S.MAV_CMD_DO_REPOSITION:
            return self._reposition(cmd)
        if c == S.MAV_CMD_DO_CHANGE_SPEED:
            if not (math.isfinite(p[1]) and 0 < p[1] <= 20):
                return S.MAV_RESULT_DENIED
            return Request("change_speed", (p[1],))
        if c == S.MAV_CMD_DO_FLIGHTTERMINATION:
            return Request("terminate") if p[0] > 0.5 else S.MAV_RESULT_ACCEPTED
        if c == S.MAV_CMD_MISSION_START:
            first = int(p[0]) if math.isfinite(p[0]) and p[0] >= 0 else 0
            return Request("mission_start", (first,))
        if c == S.MAV_CMD_INJECT_FAILURE:
            if p[0] != MOTOR_UNIT or p[1] not in FAILURE_TYPES:
                return S.MAV_RESULT_UNSUPPORTED
            rotors = motor_instances(p[2], p[3])
            if rotors is None:
                return S.MAV_RESULT_DENIED
            return Request("inject", (rotors, MotorFailure(int(p[1]))))
        return S.MAV_RESULT_UNSUPPORTED

    def _height(self, altitude: float) -> float:
        """NAV_TAKEOFF param7: NaN = MIS_TAKEOFF_ALT; above home's altitude it is read as AMSL (PX4), below as a
        height above home (what `takeoff 2` in MAVProxy means)."""
        if not math.isfinite(altitude):
            return math.nan
        home_alt = self.home().alt_m_amsl
        return altitude - home_alt if altitude > home_alt else altitude

    def _reposition(self, cmd: Command) -> Request | int:
        p = cmd.params
        lat, lon, alt = p[4], p[5], p[6]
        if cmd.frame not in GLOBAL_FRAMES:
            return S.MAV_RESULT_UNSUPPORTED
        if any(math.isinf(v) for v in (lat, lon, alt)):
            return S.MAV_RESULT_DENIED
        relative = GLOBAL_FRAMES[cmd.frame]
        known = math.isfinite(lat) and math.isfinite(lon)
        target = np.full(3, math.nan)
        if known:
            if not (-90 <= lat <= 90 and -180 <= lon <= 180):
                return S.MAV_RESULT_DENIED
            target = world_from_global(self.home(), lat, lon, 0.0, True)
        if math.isfinite(alt):
            target[2] = (alt if relative else alt - self.home().alt_m_amsl) + self.ground_z()
        else:
            target[2] = math.nan
        if known and float(np.hypot(target[0], target[1])) > 1000.0:
            return S.MAV_RESULT_DENIED  # more than 1 km from home: a typo, not a flight plan
        speed = p[0] if math.isfinite(p[0]) and 0 < p[0] <= 20 else None  # param1: ground speed, -1 = default
        return Request("reposition", (target, speed))

    # --- answers ----------------------------------------------------------------------------------------
    def _finish(self, key: tuple, link: Link, addr: Address, cmd: Command, result: int) -> None:
        self._answered[key] = (time.monotonic(), result)
        self._ack(link, addr, cmd, result)

    def _ack(self, link: Link, addr: Address, cmd: Command, result: int) -> None:
        link.send(S.MAVLink_command_ack_message(cmd.command, result, 0, 0, cmd.sender[0], cmd.sender[1]), addr)

    @property
    def pending(self) -> bool:
        """Whether a command waits for the control loop's answer (or its ACK_DEADLINE_S)."""
        return bool(self._pending)

    def flush(self) -> None:
        """Send the answers the control loop gave, and give up on requests it has not taken in time."""
        while not self._acks.empty():
            key, result = self._acks.get_nowait()
            pending = self._pending.pop(key, None)
            if pending is not None:
                _, link, addr, cmd = pending
                self._finish(key, link, addr, cmd, result)
        now = time.monotonic()
        for key, (request, link, addr, cmd) in list(self._pending.items()):
            if now - request.posted_wall_s > ACK_DEADLINE_S:
                request.reply = None  # if the loop takes it later, nobody is told twice
                request.verb = "expired"
                del self._pending[key]
                self._ack(link, addr, cmd, S.MAV_RESULT_TEMPORARILY_REJECTED)
        if len(self._answered) > 256:
            self._answered = {k: v for k, v in self._answered.items() if now - v[0] < ANSWER_CACHE_S}
