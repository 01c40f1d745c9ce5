"""Mission items: MAVLink MISSION_ITEM_INT / MISSION_ITEM <-> validated items with positions in the world frame.

Supported commands (params in MAVLink units; NaN in an optional param means "vehicle default"):
  16 NAV_WAYPOINT        p1 hold time s (>= 0), p2 acceptance radius m (>= 0; 0 = default), p4 yaw deg (NaN = keep)
  19 NAV_LOITER_TIME     p1 loiter time s (required, >= 0)
  20 NAV_RETURN_TO_LAUNCH (no position)
  93 NAV_DELAY           p1 delay s (required, >= 0; -1 = by time of day, not supported) (no position: hold there);
                         MAVSDK sends a mission item's loiter time as this
  21 NAV_LAND            p4 yaw deg; global frames: lat = lon = 0 (or NaN in MISSION_ITEM) = at the current position
  22 NAV_TAKEOFF         p4 yaw deg; horizontal position optional as for NAV_LAND
  178 DO_CHANGE_SPEED    p2 speed m/s (required, >= 0, or -1 no change, -2 default) (no position)
Frames: GLOBAL (0) and GLOBAL_INT (5) altitude AMSL; GLOBAL_RELATIVE_ALT (3) and _INT (6) altitude above home;
LOCAL_NED (1) north/east/down m from home (MISSION_ITEM_INT x, y in 1e-4 m); MISSION (2) only for items without a
position (which accept any of these frames and ignore x, y, z). World frame: x north, y west, z up above home, m.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import StrEnum
from typing import NoReturn

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from firmware_py.mavlink.geo import (
    GLOBAL_FRAMES,
    Home,
    global_from_world,
    ned_from_world,
    world_from_global,
    world_from_ned,
)

MAX_DISTANCE_M = 50_000.0  # farther from home than this is a client error (e.g. lat/lon 0, 0), and the plane is poor
_POSITION_FRAMES = frozenset(GLOBAL_FRAMES) | {mavlink.MAV_FRAME_LOCAL_NED}
_FRAMES = _POSITION_FRAMES | {mavlink.MAV_FRAME_MISSION}
_INVALID_PARAM = (
    mavlink.MAV_MISSION_INVALID_PARAM1,
    mavlink.MAV_MISSION_INVALID_PARAM2,
    mavlink.MAV_MISSION_INVALID_PARAM3,
    mavlink.MAV_MISSION_INVALID_PARAM4,
    mavlink.MAV_MISSION_INVALID_PARAM5_X,
    mavlink.MAV_MISSION_INVALID_PARAM6_Y,
    mavlink.MAV_MISSION_INVALID_PARAM7,
)


class MissionKind(StrEnum):
    """What a supported mission command does."""

    WAYPOINT = "waypoint"
    LOITER_TIME = "loiter_time"
    DELAY = "delay"
    RETURN_TO_LAUNCH = "return_to_launch"
    LAND = "land"
    TAKEOFF = "takeoff"
    CHANGE_SPEED = "change_speed"


@dataclass(frozen=True)
class _Rules:
    kind: MissionKind
    positional: bool
    required: tuple[int, ...] = ()  # params (1-4) that must be numbers (NaN refused)
    nonnegative: tuple[int, ...] = ()  # params that must be >= 0 when given ...
    sentinels: tuple[float, ...] = ()  # ... unless they are one of these
    horizontal_optional: bool = False  # global lat/lon may be left unset ("at the current position")


_RULES = {
    mavlink.MAV_CMD_NAV_WAYPOINT: _Rules(MissionKind.WAYPOINT, True, nonnegative=(1, 2)),
    mavlink.MAV_CMD_NAV_LOITER_TIME: _Rules(MissionKind.LOITER_TIME, True, required=(1,), nonnegative=(1,)),
    mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH: _Rules(MissionKind.RETURN_TO_LAUNCH, False),
    mavlink.MAV_CMD_NAV_DELAY: _Rules(MissionKind.DELAY, False, required=(1,), nonnegative=(1,)),
    mavlink.MAV_CMD_NAV_LAND: _Rules(MissionKind.LAND, True, horizontal_optional=True),
    mavlink.MAV_CMD_NAV_TAKEOFF: _Rules(MissionKind.TAKEOFF, True, horizontal_optional=True),
    mavlink.MAV_CMD_DO_CHANGE_SPEED: _Rules(
        MissionKind.CHANGE_SPEED, False, required=(2,), nonnegative=(2,), sentinels=(-1.0, -2.0)
    ),
}


class MissionItemRejected(Exception):
    """An uploaded item that cannot be stored; `result` is the MAV_MISSION_RESULT for the MISSION_ACK."""

    def __init__(self, result: int, reason: str) -> None:
        super().__init__(reason)
        self.result = result


@dataclass(frozen=True)
class MissionItem:
    """One validated mission item.

    `params` are param1-4 as uploaded (MAVLink units, see the module docstring). `position` is in the world frame
    (m: x north, y west, z up above home), None for commands without one; x and y are NaN when a takeoff or landing
    has no horizontal position (use the current one). `frame` is the MAV_FRAME it was uploaded in, which downloads
    answer in.
    """

    seq: int
    command: int
    frame: int
    params: tuple[float, float, float, float]
    position: tuple[float, float, float] | None
    autocontinue: bool = True

    @property
    def kind(self) -> MissionKind:
        return _RULES[self.command].kind

    @property
    def xyz(self) -> np.ndarray | None:
        """`position` as an array (3,), world frame, m."""
        return None if self.position is None else np.array(self.position)

    @property
    def hold_time_s(self) -> float:
        """Waypoint hold / loiter time, s (0 for other kinds or when not given)."""
        timed = (MissionKind.WAYPOINT, MissionKind.LOITER_TIME, MissionKind.DELAY)
        value = self.params[0] if self.kind in timed else 0.0
        return 0.0 if math.isnan(value) else value

    @property
    def acceptance_radius_m(self) -> float:
        """Waypoint acceptance radius, m; NaN = use the vehicle default (also for other kinds)."""
        value = self.params[1] if self.kind is MissionKind.WAYPOINT else math.nan
        return value if value > 0.0 else math.nan

    @property
    def yaw_deg(self) -> float:
        """Heading to hold, deg clockwise from north (MAVLink convention); NaN = keep the current one."""
        yaw_kinds = (MissionKind.WAYPOINT, MissionKind.TAKEOFF, MissionKind.LAND)
        return self.params[3] if self.kind in yaw_kinds else math.nan

    @property
    def speed_m_s(self) -> float:
        """DO_CHANGE_SPEED target speed, m/s; -1 = no change, -2 = back to the default; NaN for other kinds."""
        return self.params[1] if self.kind is MissionKind.CHANGE_SPEED else math.nan


def item_from_message(msg: mavlink.MAVLink_message, home: Home) -> MissionItem:
    """MISSION_ITEM_INT or MISSION_ITEM -> MissionItem in the world frame of `home`; raises MissionItemRejected."""
    if msg.frame not in _FRAMES:
        raise MissionItemRejected(mavlink.MAV_MISSION_UNSUPPORTED_FRAME, f"frame {msg.frame}")
    rules = _RULES.get(msg.command)
    if rules is None:
        raise MissionItemRejected(mavlink.MAV_MISSION_UNSUPPORTED, f"command {msg.command}")
    if rules.positional and msg.frame not in _POSITION_FRAMES:
        raise MissionItemRejected(mavlink.MAV_MISSION_UNSUPPORTED_FRAME, f"frame {msg.frame} has no position")
    params = (float(msg.param1), float(msg.param2), float(msg.param3), float(msg.param4))
    for index, value in enumerate(params, start=1):
        if math.isinf(value) or (math.isnan(value) and index in rules.required):
            _reject_param(index, value)
        if index in rules.nonnegative and value < 0.0 and value not in rules.sentinels:
            _reject_param(index, value)
    position = _position(msg, home, rules.horizontal_optional) if rules.positional else None
    return MissionItem(msg.seq, msg.command, msg.frame, params, position, bool(msg.autocontinue))


def item_message(
    item: MissionItem, home: Home, target_system: int, target_component: int, current: bool, use_int: bool
) -> mavlink.MAVLink_message:
    """MissionItem -> MISSION_ITEM_INT (`use_int`) or MISSION_ITEM in the frame it was uploaded in."""
    x, y, z = _wire_position(item, home, use_int)
    cls = mavlink.MAVLink_mission_item_int_message if use_int else mavlink.MAVLink_mission_item_message
    return cls(
        target_system, target_component, item.seq, item.frame, item.command, int(current), int(item.autocontinue),
        *item.params, x, y, z, mavlink.MAV_MISSION_TYPE_MISSION,
    )  # fmt: skip


def _reject_param(index: int, value: float) -> NoReturn:
    raise MissionItemRejected(_INVALID_PARAM[index - 1], f"param{index} = {value}")


def _checked(index: int, value: float, limit: float) -> float:
    """`value` if finite and within +-`limit`, else reject param `index`."""
    if not (math.isfinite(value) and abs(value) <= limit):
        _reject_param(index, value)
    return value


def _position(msg: mavlink.MAVLink_message, home: Home, horizontal_optional: bool) -> tuple[float, float, float]:
    """World position (m) of an item with a position; raises MissionItemRejected for bad values."""
    is_int = msg.get_type() == "MISSION_ITEM_INT"
    z = _checked(7, float(msg.z), math.inf)
    unset = False
    if msg.frame == mavlink.MAV_FRAME_LOCAL_NED:
        scale = 1e-4 if is_int else 1.0
        north, east = _checked(5, msg.x * scale, MAX_DISTANCE_M), _checked(6, msg.y * scale, MAX_DISTANCE_M)
        xyz = world_from_ned((north, east, z))
    else:
        scale = 1e-7 if is_int else 1.0
        lat, lon = msg.x * scale, msg.y * scale
        unset = horizontal_optional and (lat == lon == 0.0 or (math.isnan(lat) and math.isnan(lon)))
        if unset:
            lat, lon = home.lat_deg, home.lon_deg
        xyz = world_from_global(home, _checked(5, lat, 90.0), _checked(6, lon, 180.0), z, GLOBAL_FRAMES[msg.frame])
    if unset:
        return math.nan, math.nan, float(xyz[2])
    if math.hypot(xyz[0], xyz[1]) > MAX_DISTANCE_M:
        _reject_param(5, msg.x)
    return float(xyz[0]), float(xyz[1]), float(xyz[2])


def _wire_position(item: MissionItem, home: Home, use_int: bool) -> tuple[float, float, float]:
    """MISSION_ITEM(_INT) x, y, z for `item` in its upload frame (0, 0, 0 for items without a position)."""
    if item.position is None:
        return 0, 0, 0.0
    if item.frame == mavlink.MAV_FRAME_LOCAL_NED:
        north, east, down = (float(v) for v in ned_from_world(item.position))
        return (round(north * 1e4), round(east * 1e4), down) if use_int else (north, east, down)
    unset = math.isnan(item.position[0])
    lat, lon, alt_amsl = global_from_world(home, (0.0, 0.0, item.position[2]) if unset else item.position)
    if unset:
        lat = lon = 0.0
    alt = item.position[2] if GLOBAL_FRAMES[item.frame] else alt_amsl
    return (round(lat * 1e7), round(lon * 1e7), alt) if use_int else (lat, lon, alt)
