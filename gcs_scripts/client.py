"""Shared helpers of the ground-control scripts: one pymavlink connection to one vehicle, and what scripts do
with it (commands with acknowledgements, modes, parameters, missions, failure injection, telemetry).

    from gcs_scripts.client import connect
    with connect("udpin:127.0.0.1:14540") as v:      # fcsim instance 0's API link (14540 + instance)
        v.arm(); v.takeoff(2.0); v.wait_height(2.0)
        v.inject_failure(4)                           # rotor 4 off (MAV_CMD_INJECT_FAILURE)

Frames: positions are local NED about home (north, east, down, metres), as LOCAL_POSITION_NED reports them;
`height` is -down. Times are the vehicle's (time_boot_ms, sim time) unless a name says wall.
Every wait has a timeout and raises VehicleError with a sentence saying what did not happen.
"""

# ruff: noqa: E402  (MAVLINK20 must be set before pymavlink is imported)
from __future__ import annotations

import math
import os
import struct
import time
from collections.abc import Callable
from dataclasses import dataclass

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil

from firmware_py.mavlink.geo import Home, global_from_world, world_from_ned
from firmware_py.mavlink.px4_modes import Px4Mode

M = mavutil.mavlink
EXIT_OK, EXIT_FAILED, EXIT_ERROR = 0, 1, 2  # verdict met / verdict not met / could not run (usage, link, refusal)
DEFAULT_CONNECTION = "udpin:127.0.0.1:14540"
RESULT_NAMES = {v: k for k, v in vars(M).items() if k.startswith("MAV_RESULT_") and isinstance(v, int)}


class VehicleError(RuntimeError):
    """Something the script waited for did not happen; the message says what."""


@dataclass(frozen=True)
class Sample:
    """One LOCAL_POSITION_NED sample with the newest attitude and status beside it."""

    time_s: float  # vehicle time (sim time in fcsim)
    north_m: float
    east_m: float
    down_m: float
    vn_m_s: float
    ve_m_s: float
    vd_m_s: float
    roll_rad: float
    pitch_rad: float
    yaw_rad: float
    armed: bool
    mode: str
    system_status: int

    FIELDS = ("time_s", "north_m", "east_m", "down_m", "vn_m_s", "ve_m_s", "vd_m_s", "roll_rad", "pitch_rad",
              "yaw_rad", "armed", "mode", "system_status")


def add_connection_argument(parser) -> None:
    parser.add_argument("--connect", default=DEFAULT_CONNECTION, metavar="URL",
                        help=f"pymavlink connection string (default {DEFAULT_CONNECTION}: fcsim instance 0's API "
                        "link; instance N is 14540+N)")
    parser.add_argument("--timeout", type=float, default=30.0, help="seconds to wait for the vehicle (default 30)")


def connect(url: str = DEFAULT_CONNECTION, timeout: float = 30.0, sysid: int | None = None) -> Vehicle:
    """Listen on `url` until an autopilot's HEARTBEAT arrives (from `sysid`, if given)."""
    conn = mavutil.mavlink_connection(url, source_system=255, source_component=M.MAV_COMP_ID_MISSIONPLANNER)
    vehicle = Vehicle(conn)
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        msg = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=0.5)
        vehicle._beat()
        if msg is None or msg.type == M.MAV_TYPE_GCS or msg.autopilot == M.MAV_AUTOPILOT_INVALID:
            continue
        if sysid is None or msg.get_srcSystem() == sysid:
            vehicle.sysid = msg.get_srcSystem()
            vehicle._on(msg)
            return vehicle
    conn.close()
    raise VehicleError(f"no autopilot heartbeat on {url} within {timeout:g} s (is fcsim running? right port?)")


class Vehicle:
    def __init__(self, conn) -> None:
        self.conn = conn
        self.sysid = 0
        self.latest: dict[str, object] = {}
        self.statustexts: list[tuple[float, int, str]] = []  # (wall time, severity, text)
        self.samples: list[Sample] | None = None  # set to [] to record LOCAL_POSITION_NED samples
        self.on_message: Callable[[object], None] | None = None
        self._last_beat = 0.0

    def __enter__(self) -> Vehicle:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        self.conn.close()

    # --- receiving ----------------------------------------------------------------------------------------
    def pump(self, timeout: float = 0.05) -> None:
        """Read what has arrived (waiting up to `timeout` s for the first message); 1 Hz GCS heartbeat out."""
        self._beat()
        msg = self.conn.recv_match(blocking=True, timeout=timeout)
        while msg is not None:
            self._on(msg)
            msg = self.conn.recv_match(blocking=False)

    def _beat(self) -> None:
        now = time.monotonic()
        if now - self._last_beat >= 1.0:
            self._last_beat = now
            self.conn.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, M.MAV_STATE_ACTIVE)

    def _on(self, msg) -> None:
        if self.sysid and msg.get_srcSystem() != self.sysid:
            return
        kind = msg.get_type()
        self.latest[kind] = msg
        if kind == "STATUSTEXT":
            self.statustexts.append((time.monotonic(), msg.severity, msg.text))
        elif kind == "LOCAL_POSITION_NED" and self.samples is not None:
            att, hb = self.latest.get("ATTITUDE"), self.latest.get("HEARTBEAT")
            self.samples.append(Sample(msg.time_boot_ms / 1e3, msg.x, msg.y, msg.z, msg.vx, msg.vy, msg.vz,
                                       att.roll if att else math.nan, att.pitch if att else math.nan,
                                       att.yaw if att else math.nan, self.armed, self.mode,
                                       hb.system_status if hb else -1))
        if self.on_message is not None:
            self.on_message(msg)

    def wait(self, predicate: Callable[[], bool], timeout: float, what: str) -> None:
        deadline = time.monotonic() + timeout
        while not predicate():
            if time.monotonic() > deadline:
                raise VehicleError(f"timed out after {timeout:g} s waiting for {what}")
            self.pump()

    def wait_message(self, kind: str, timeout: float = 5.0, condition: Callable[[object], bool] = lambda m: True):
        got: list = []

        def hook(msg) -> None:
            if msg.get_type() == kind and condition(msg):
                got.append(msg)

        self.on_message = hook
        try:
            self.wait(lambda: bool(got), timeout, kind)
        finally:
            self.on_message = None
        return got[0]

    # --- state ----------------------------------------------------------------------------------------------
    @property
    def armed(self) -> bool:
        hb = self.latest.get("HEARTBEAT")
        return bool(hb and hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)

    @property
    def mode(self) -> str:
        hb = self.latest.get("HEARTBEAT")
        mode = Px4Mode.from_custom_mode(hb.custom_mode) if hb else None
        return mode.name if mode else "UNKNOWN"

    @property
    def time_s(self) -> float:
        lp = self.latest.get("LOCAL_POSITION_NED")
        return lp.time_boot_ms / 1e3 if lp else 0.0

    def position_ned(self) -> tuple[float, float, float]:
        lp = self.latest.get("LOCAL_POSITION_NED")
        if lp is None:
            raise VehicleError("no LOCAL_POSITION_NED received yet")
        return lp.x, lp.y, lp.z

    @property
    def height_m(self) -> float:
        return -self.position_ned()[2]

    def home(self) -> Home:
        hp = self.latest.get("HOME_POSITION") or self.wait_message("HOME_POSITION", 5.0)
        return Home(hp.latitude / 1e7, hp.longitude / 1e7, hp.altitude / 1e3)

    # --- commands -------------------------------------------------------------------------------------------
    def command(self, command: int, *params: float, timeout: float = 1.0, retries: int = 3,
                check: bool = True) -> int:
        """COMMAND_LONG with up to `retries` retransmissions (confirmation counts up); the MAV_RESULT."""
        p = list(params) + [0.0] * (7 - len(params))
        for confirmation in range(retries + 1):
            self.conn.mav.command_long_send(self.sysid, 1, command, confirmation, *p)
            try:
                ack = self.wait_message("COMMAND_ACK", timeout, lambda m: m.command == command)
            except VehicleError:
                continue
            if check and ack.result != M.MAV_RESULT_ACCEPTED:
                raise VehicleError(f"command {command} refused: {RESULT_NAMES.get(ack.result, ack.result)}"
                                   f"{self._last_text()}")
            return ack.result
        raise VehicleError(f"command {command}: no COMMAND_ACK after {retries + 1} tries")

    def command_int(self, command: int, frame: int, params: tuple[float, float, float, float], x: int, y: int,
                    z: float, timeout: float = 1.0, check: bool = True) -> int:
        self.conn.mav.command_int_send(self.sysid, 1, frame, command, 0, 0, *params, x, y, z)
        ack = self.wait_message("COMMAND_ACK", timeout, lambda m: m.command == command)
        if check and ack.result != M.MAV_RESULT_ACCEPTED:
            raise VehicleError(f"command {command} refused: {RESULT_NAMES.get(ack.result, ack.result)}"
                               f"{self._last_text()}")
        return ack.result

    def _last_text(self) -> str:
        recent = [t for w, _, t in self.statustexts if time.monotonic() - w < 2.0]
        return f" ({recent[-1]})" if recent else ""

    def set_mode(self, mode: Px4Mode) -> None:
        main, sub = mode.value
        self.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, main, sub)

    def arm(self) -> None:
        self.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        self.wait(lambda: self.armed, 5.0, "the vehicle to report armed")

    def disarm(self, force: bool = False) -> None:
        self.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 21196 if force else 0)

    def takeoff(self, height_m: float) -> None:
        """Take off to height_m above home (NaN: the vehicle's MIS_TAKEOFF_ALT)."""
        self.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, height_m)

    def land(self) -> None:
        self.command(M.MAV_CMD_NAV_LAND, 0, 0, 0, math.nan, math.nan, math.nan, math.nan)

    def goto_ned(self, north_m: float, east_m: float, down_m: float) -> None:
        """DO_REPOSITION (COMMAND_INT, global frame, altitude relative to home) to a local NED point."""
        lat, lon, _ = global_from_world(self.home(), world_from_ned([north_m, east_m, 0.0]))
        self.command_int(M.MAV_CMD_DO_REPOSITION, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                         (-1.0, M.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE, 0.0, math.nan),
                         int(round(lat * 1e7)), int(round(lon * 1e7)), -down_m)

    def inject_failure(self, rotor: int, off: bool = True) -> None:
        """Rotor 1-4 off (or back on): MAV_CMD_INJECT_FAILURE, unit motor, instance = rotor (0 = all)."""
        self.command(M.MAV_CMD_INJECT_FAILURE, M.FAILURE_UNIT_SYSTEM_MOTOR,
                     M.FAILURE_TYPE_OFF if off else M.FAILURE_TYPE_OK, rotor)

    def set_message_rate(self, message_id: int, rate_hz: float) -> None:
        self.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, message_id, 1e6 / rate_hz)

    def wait_height(self, height_m: float, tolerance_m: float = 0.1, timeout: float = 30.0) -> None:
        self.wait(lambda: "LOCAL_POSITION_NED" in self.latest and abs(self.height_m - height_m) < tolerance_m,
                  timeout, f"a height of {height_m:g} m")

    def wait_disarmed(self, timeout: float = 60.0) -> None:
        self.wait(lambda: not self.armed, timeout, "the vehicle to land and disarm")

    def wait_time(self, time_s: float, timeout: float = 120.0) -> None:
        """Until the vehicle's clock (sim time) reaches time_s."""
        self.wait(lambda: self.time_s >= time_s, timeout, f"vehicle time {time_s:.2f} s")

    # --- parameters -----------------------------------------------------------------------------------------
    def param_get(self, name: str, timeout: float = 2.0) -> float:
        self.conn.mav.param_request_read_send(self.sysid, 1, name.encode(), -1)
        msg = self.wait_message("PARAM_VALUE", timeout, lambda m: m.param_id == name)
        return _param_number(msg)

    def param_set(self, name: str, value: float, timeout: float = 2.0) -> float:
        """Set and return the value the vehicle echoes (INT32 parameters are sent bytewise, as PX4 expects)."""
        self.conn.mav.param_request_read_send(self.sysid, 1, name.encode(), -1)
        kind = self.wait_message("PARAM_VALUE", timeout, lambda m: m.param_id == name).param_type
        wire = _int_bytes(int(value)) if kind == M.MAV_PARAM_TYPE_INT32 else float(value)
        self.conn.mav.param_set_send(self.sysid, 1, name.encode(), wire, kind)
        echo = self.wait_message("PARAM_VALUE", timeout, lambda m: m.param_id == name)
        return _param_number(echo)


def _int_bytes(value: int) -> float:
    return struct.unpack("<f", struct.pack("<i", value))[0]


def _param_number(msg) -> float:
    if msg.param_type == M.MAV_PARAM_TYPE_INT32:
        return float(struct.unpack("<i", struct.pack("<f", msg.param_value))[0])
    return float(msg.param_value)
