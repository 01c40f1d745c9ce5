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

import argparse
import math
import os
import struct
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

os.environ.setdefault("MAVLINK20", "1")
import numpy as np
from pymavlink import mavutil

from firmware_py.mavlink.geo import Home, global_from_world, world_from_ned
from firmware_py.mavlink.px4_modes import Px4Mode

M = mavutil.mavlink
EXIT_OK, EXIT_FAILED, EXIT_ERROR = 0, 1, 2  # verdict met / verdict not met / could not run (usage, link, refusal)
DEFAULT_CONNECTION = "udpin:127.0.0.1:14540"
RESULT_NAMES = {v: k for k, v in vars(M).items() if k.startswith("MAV_RESULT_") and isinstance(v, int)}


class VehicleError(RuntimeError):
    """Something the script waited for did not happen; the message says what."""


class CommandRefused(VehicleError):
    """The vehicle answered a command with something other than MAV_RESULT_ACCEPTED."""

    def __init__(self, message: str, result: int) -> None:
        super().__init__(message)
        self.result = result
        self.result_name = RESULT_NAMES.get(result, str(result))


@dataclass(frozen=True)
class StatusText:
    """A STATUSTEXT as it arrived: vehicle time (s, the newest LOCAL_POSITION_NED's), wall time (monotonic s)."""

    time_s: float
    wall_s: float
    severity: int  # MAV_SEVERITY (0 emergency .. 7 debug)
    text: str


@dataclass(frozen=True)
class MissionItem:
    """One MISSION_ITEM_INT to upload: command (MAV_CMD), frame (MAV_FRAME), params 1-4, x/y (degE7 for global
    frames), z (m; relative to home in GLOBAL_RELATIVE_ALT_INT)."""

    command: int
    frame: int = M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
    params: tuple[float, float, float, float] = (0.0, 0.0, 0.0, math.nan)
    x: int = 0
    y: int = 0
    z: float = 0.0
    autocontinue: bool = True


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


def progress(text: str) -> None:
    """A progress line for the user (stderr; stdout carries the results)."""
    print(text, file=sys.stderr, flush=True)


def run_main(main: Callable[[argparse.Namespace], int], parser: argparse.ArgumentParser,
             argv: Sequence[str] | None = None) -> int:
    """Parse arguments (argparse exits 2 on bad ones) and run `main`; a VehicleError (no heartbeat, command
    refused, timeout) is printed as `error: ...` on stderr and gives EXIT_ERROR, Ctrl-C gives EXIT_ERROR too."""
    args = parser.parse_args(argv)
    try:
        return main(args)
    except VehicleError as exc:
        print(f"error: {exc}", file=sys.stderr, flush=True)
        return EXIT_ERROR
    except KeyboardInterrupt:
        print("error: interrupted", file=sys.stderr, flush=True)
        return EXIT_ERROR


def rotor_argument(text: str) -> int:
    """argparse type: a rotor number 1-4 (the paper's numbering) or 0 = all."""
    try:
        rotor = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"rotor must be a number 0-4, got {text!r}") from None
    if not 0 <= rotor <= 4:
        raise argparse.ArgumentTypeError(f"rotor must be 1-4 (or 0 = all), got {rotor}")
    return rotor


def bounded_float(low: float, high: float) -> Callable[[str], float]:
    """argparse type: a number within [low, high] (units as the option says)."""

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
        if not low <= value <= high:
            raise argparse.ArgumentTypeError(f"{value:g} is outside {low:g}..{high:g}")
        return value

    return parse


def host_port(text: str) -> tuple[str, int]:
    """HOST:PORT on the command line (an argparse type)."""
    host, _, port = text.rpartition(":")
    if not host or not port.isdigit():
        raise argparse.ArgumentTypeError(f"expected HOST:PORT, got {text!r}")
    return host, int(port)


def add_connection_argument(parser) -> None:
    parser.add_argument("--connect", default=DEFAULT_CONNECTION, metavar="URL",
                        help=f"pymavlink connection string (default {DEFAULT_CONNECTION}: fcsim instance 0's API "
                        "link; instance N is 14540+N)")
    parser.add_argument("--timeout", type=float, default=30.0, help="seconds to wait for the vehicle (default 30)")
    add_signing_argument(parser)


def add_signing_argument(parser) -> None:
    parser.add_argument("--signing-key", type=signing_key_file, metavar="FILE",
                        help="sign with this MAVLink 2 key (the vehicle's --signing-key file: 64 hex digits or a "
                        "passphrase)")


def signing_key_file(text: str) -> bytes:
    """--signing-key FILE: the key in it (argparse error with the reason)."""
    from pathlib import Path

    from firmware_py.mavlink.signing import read_key_file

    try:
        return read_key_file(Path(text))
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def connect(url: str = DEFAULT_CONNECTION, timeout: float = 30.0, sysid: int | None = None,
            signing_key: bytes | None = None) -> Vehicle:
    """Listen on `url` until an autopilot's HEARTBEAT arrives (from `sysid`, if given); with `signing_key`, every
    message is signed with it and only messages signed with it are read.

    Raises VehicleError for a connection string pymavlink cannot open (unknown host, bad port, no such device)
    and when no heartbeat arrives within `timeout` s (wall)."""
    try:
        conn = mavutil.mavlink_connection(url, source_system=255, source_component=M.MAV_COMP_ID_MISSIONPLANNER)
    except Exception as exc:  # pymavlink raises ValueError, OSError, serial errors ... for bad strings
        raise VehicleError(f"cannot open connection {url!r}: {exc} (expected e.g. udpin:127.0.0.1:14540, "
                           "udpout:HOST:PORT, tcp:HOST:PORT)") from exc
    if signing_key is not None:
        conn.setup_signing(signing_key, sign_outgoing=True)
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
        self.texts: list[StatusText] = []  # the same STATUSTEXTs with the vehicle time
        self._chunks: dict[int, list[str]] = {}  # STATUSTEXT id -> chunks so far
        self.samples: list[Sample] | None = None  # set to [] to record LOCAL_POSITION_NED samples
        self.on_message: Callable[[object], None] | None = None  # the script's own hook, called on every message
        self._waiters: list[Callable[[object], None]] = []  # wait_message's hooks (leave on_message alone)
        self.last_heartbeat_s = 0.0  # wall time (monotonic s) of the last GCS heartbeat sent
        self.heartbeats = True  # False: send none (a ground station gone silent, for data-link-loss tests)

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
        if self.heartbeats and now - self.last_heartbeat_s >= 1.0:
            self.last_heartbeat_s = now
            self.conn.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, M.MAV_STATE_ACTIVE)

    def _on(self, msg) -> None:
        if self.sysid and msg.get_srcSystem() != self.sysid:
            return
        kind = msg.get_type()
        self.latest[kind] = msg
        if kind == "STATUSTEXT":
            self._statustext(msg)
        elif kind == "LOCAL_POSITION_NED" and self.samples is not None:
            att, hb = self.latest.get("ATTITUDE"), self.latest.get("HEARTBEAT")
            self.samples.append(Sample(msg.time_boot_ms / 1e3, msg.x, msg.y, msg.z, msg.vx, msg.vy, msg.vz,
                                       att.roll if att else math.nan, att.pitch if att else math.nan,
                                       att.yaw if att else math.nan, self.armed, self.mode,
                                       hb.system_status if hb else -1))
        for waiter in list(self._waiters):
            waiter(msg)
        if self.on_message is not None:
            self.on_message(msg)

    def _statustext(self, msg) -> None:
        """Log a STATUSTEXT; MAVLink 2 chunks (same id != 0, chunk_seq counting up) are joined first: a chunk
        shorter than the 50-character field ends the text."""
        ident = getattr(msg, "id", 0)
        if ident:
            self._chunks.setdefault(ident, []).append(msg.text)
            if len(msg.text) == 50:
                return
            text = "".join(self._chunks.pop(ident))
        else:
            text = msg.text
        now = time.monotonic()
        self.statustexts.append((now, msg.severity, text))
        self.texts.append(StatusText(self.time_s, now, msg.severity, text))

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

        self._waiters.append(hook)
        try:
            self.wait(lambda: bool(got), timeout, kind)
        finally:
            self._waiters.remove(hook)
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
            if check:
                self._check(command, ack.result)
            return ack.result
        raise VehicleError(f"command {command}: no COMMAND_ACK after {retries + 1} tries")

    def command_int(self, command: int, frame: int, params: tuple[float, float, float, float], x: int, y: int,
                    z: float, timeout: float = 1.0, check: bool = True) -> int:
        self.conn.mav.command_int_send(self.sysid, 1, frame, command, 0, 0, *params, x, y, z)
        ack = self.wait_message("COMMAND_ACK", timeout, lambda m: m.command == command)
        if check:
            self._check(command, ack.result)
        return ack.result

    def _check(self, command: int, result: int) -> None:
        if result != M.MAV_RESULT_ACCEPTED:
            raise CommandRefused(f"command {command} refused: {RESULT_NAMES.get(result, result)}{self._last_text()}",
                                 result)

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
        hp = self.latest.get("HOME_POSITION") or self.wait_message("HOME_POSITION", 5.0)
        # Local NED's origin stays where the vehicle booted; home moves to where it armed (its local x, y).
        home = Home(hp.latitude / 1e7, hp.longitude / 1e7, hp.altitude / 1e3)
        lat, lon, _ = global_from_world(home, world_from_ned([north_m - hp.x, east_m - hp.y, 0.0]))
        self.command_int(M.MAV_CMD_DO_REPOSITION, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                         (-1.0, M.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE, 0.0, math.nan),
                         int(round(lat * 1e7)), int(round(lon * 1e7)), -down_m)

    def inject_failure(self, rotor: int | Sequence[int], off: bool = True, check: bool = True,
                       failure_type: int | None = None) -> int:
        """Rotor(s) off (or back on): MAV_CMD_INJECT_FAILURE, unit motor. One rotor 1-4 (0 = all) goes in param3
        (instance, as MAVSDK sends it); several go as a bitmask in param4 (bit 0 = rotor 1) with param3 NaN.
        failure_type: any other PX4 FAILURE_TYPE (M.FAILURE_TYPE_STUCK, ...) instead of OFF / OK.
        Returns the MAV_RESULT (raises CommandRefused unless accepted, when `check`)."""
        kind = failure_type if failure_type is not None else M.FAILURE_TYPE_OFF if off else M.FAILURE_TYPE_OK
        rotors = [rotor] if isinstance(rotor, int) else list(rotor)
        if len(rotors) == 1:
            return self.command(M.MAV_CMD_INJECT_FAILURE, M.FAILURE_UNIT_SYSTEM_MOTOR, kind, rotors[0],
                                check=check)
        mask = sum(1 << (r - 1) for r in rotors)
        return self.command(M.MAV_CMD_INJECT_FAILURE, M.FAILURE_UNIT_SYSTEM_MOTOR, kind, math.nan, mask,
                            check=check)

    def set_message_rate(self, message_id: int, rate_hz: float) -> None:
        self.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, message_id, 1e6 / rate_hz)

    def request_position_rate(self, rate_hz: float = 100.0) -> None:
        """LOCAL_POSITION_NED and ATTITUDE at rate_hz (Hz, vehicle time) via SET_MESSAGE_INTERVAL."""
        self.set_message_rate(M.MAVLINK_MSG_ID_LOCAL_POSITION_NED, rate_hz)
        self.set_message_rate(M.MAVLINK_MSG_ID_ATTITUDE, rate_hz)

    def wait_settled(self, point_ned: Sequence[float], tolerance_m: float = 0.05, speed_m_s: float = 0.05,
                     hold_s: float = 3.0, timeout: float = 60.0) -> None:
        """Until the vehicle has stayed within tolerance_m (m) of point_ned (local NED, m) moving slower than
        speed_m_s (m/s) for hold_s seconds of vehicle time."""
        target = np.asarray(point_ned, dtype=float)
        since: list[float] = []

        def settled() -> bool:
            lp = self.latest.get("LOCAL_POSITION_NED")
            if lp is None:
                return False
            near = (np.linalg.norm(np.array([lp.x, lp.y, lp.z]) - target) < tolerance_m
                    and math.sqrt(lp.vx**2 + lp.vy**2 + lp.vz**2) < speed_m_s)
            if not near:
                since.clear()
                return False
            since[:] = since or [self.time_s]
            return self.time_s - since[0] >= hold_s

        self.wait(settled, timeout, f"the vehicle to hold within {tolerance_m:g} m of {tuple(target.round(2))} "
                  f"for {hold_s:g} s")

    def wait_height(self, height_m: float, tolerance_m: float = 0.1, timeout: float = 30.0) -> None:
        self.wait(lambda: "LOCAL_POSITION_NED" in self.latest and abs(self.height_m - height_m) < tolerance_m,
                  timeout, f"a height of {height_m:g} m")

    def wait_disarmed(self, timeout: float = 60.0) -> None:
        self.wait(lambda: not self.armed, timeout, "the vehicle to land and disarm")

    def wait_time(self, time_s: float, timeout: float = 120.0) -> None:
        """Until the vehicle's clock (sim time) reaches time_s."""
        self.wait(lambda: self.time_s >= time_s, timeout, f"vehicle time {time_s:.2f} s")

    # --- missions -------------------------------------------------------------------------------------------
    def global_item(self, command: int, north_m: float, east_m: float, height_m: float,
                    params: tuple[float, float, float, float] = (0.0, 0.0, 0.0, math.nan)) -> MissionItem:
        """A MissionItem at a local NED point (north, east in m about home; height in m above home), in frame
        GLOBAL_RELATIVE_ALT_INT."""
        hp = self.latest.get("HOME_POSITION") or self.wait_message("HOME_POSITION", 5.0)
        # Local NED's origin stays where the vehicle booted; home moves to where it armed (its local x, y).
        home = Home(hp.latitude / 1e7, hp.longitude / 1e7, hp.altitude / 1e3)
        lat, lon, _ = global_from_world(home, world_from_ned([north_m - hp.x, east_m - hp.y, 0.0]))
        return MissionItem(command, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, params, int(round(lat * 1e7)),
                           int(round(lon * 1e7)), height_m)

    def upload_mission(self, items: Sequence[MissionItem], timeout: float = 5.0) -> None:
        """Upload a mission (MISSION_COUNT, then a MISSION_ITEM_INT per MISSION_REQUEST_INT, until MISSION_ACK).
        Raises VehicleError if the vehicle rejects it (the ACK's MAV_MISSION_RESULT named) or goes quiet."""
        names = {v: k for k, v in vars(M).items() if k.startswith("MAV_MISSION_") and isinstance(v, int)}
        got: list = []

        def hook(msg) -> None:
            if msg.get_type() in ("MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK") and (
                    getattr(msg, "mission_type", 0) == M.MAV_MISSION_TYPE_MISSION):
                got.append(msg)

        self._waiters.append(hook)
        try:
            self.conn.mav.mission_count_send(self.sysid, 1, len(items), M.MAV_MISSION_TYPE_MISSION)
            while True:
                self.wait(lambda: bool(got), timeout, "the vehicle's MISSION_REQUEST_INT or MISSION_ACK (upload)")
                msg = got.pop(0)
                if msg.get_type() == "MISSION_ACK":
                    if msg.type != M.MAV_MISSION_ACCEPTED:
                        raise VehicleError(f"mission upload refused: {names.get(msg.type, msg.type)}"
                                           f"{self._last_text()}")
                    return
                if not 0 <= msg.seq < len(items):
                    raise VehicleError(f"mission upload: the vehicle asked for item {msg.seq} of {len(items)}")
                it = items[msg.seq]
                self.conn.mav.mission_item_int_send(self.sysid, 1, msg.seq, it.frame, it.command, int(msg.seq == 0),
                                                    int(it.autocontinue), *it.params, it.x, it.y, it.z,
                                                    M.MAV_MISSION_TYPE_MISSION)
        finally:
            self._waiters.remove(hook)

    # --- parameters -----------------------------------------------------------------------------------------
    def _param_request(self, send: Callable[[], None], name: str, timeout: float, retries: int):
        """Send (and resend up to `retries` times, `timeout` s apart) until a PARAM_VALUE named `name` arrives."""
        for _ in range(retries + 1):
            send()
            try:
                return self.wait_message("PARAM_VALUE", timeout, lambda m: m.param_id == name)
            except VehicleError:
                continue
        raise VehicleError(f"no PARAM_VALUE for {name} after {retries + 1} tries {timeout:g} s apart")

    def param_get(self, name: str, timeout: float = 1.0, retries: int = 2) -> float:
        msg = self._param_request(lambda: self.conn.mav.param_request_read_send(self.sysid, 1, name.encode(), -1),
                                  name, timeout, retries)
        return _param_number(msg)

    def param_set(self, name: str, value: float, timeout: float = 1.0, retries: int = 2) -> float:
        """Set and return the value the vehicle echoes (INT32 parameters are sent bytewise, as PX4 expects)."""
        kind = self._param_request(lambda: self.conn.mav.param_request_read_send(self.sysid, 1, name.encode(), -1),
                                   name, timeout, retries).param_type
        wire = _int_bytes(int(value)) if kind == M.MAV_PARAM_TYPE_INT32 else float(value)
        echo = self._param_request(lambda: self.conn.mav.param_set_send(self.sysid, 1, name.encode(), wire, kind),
                                   name, timeout, retries)
        return _param_number(echo)


def _int_bytes(value: int) -> float:
    return struct.unpack("<f", struct.pack("<i", value))[0]


def _param_number(msg) -> float:
    if msg.param_type == M.MAV_PARAM_TYPE_INT32:
        return float(struct.unpack("<i", struct.pack("<f", msg.param_value))[0])
    return float(msg.param_value)
