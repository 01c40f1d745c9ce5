"""Offboard setpoints: SET_POSITION_TARGET_LOCAL_NED / _GLOBAL_INT -> world-frame position and velocity.

type_mask bits (MAVLink POSITION_TARGET_TYPEMASK): 1, 2, 4 ignore x, y, z; 8, 16, 32 ignore vx, vy, vz;
accelerations, yaw and yaw rate are not used (yaw is given up after a failure anyway). A setpoint whose used
fields are not finite, or in a frame other than LOCAL_NED / GLOBAL(_RELATIVE_ALT)_INT, is refused.
The stream counts as live while a setpoint arrived in the last 0.5 s of wall time (a 2 Hz stream). MAVSDK switches
to OFFBOARD about a millisecond after its first setpoints, so a rate measured over several of them would refuse it.
"""

from __future__ import annotations

import collections
import math
import time

import numpy as np

from firmware_py.mavlink.geo import GLOBAL_FRAMES, Home, world_from_global
from firmware_py.mavlink.link import mavlink

IGNORE_POSITION = 0b111
IGNORE_VELOCITY = 0b111000

Setpoint = tuple[np.ndarray | None, np.ndarray | None]


class SetpointError(ValueError):
    pass


def decode_setpoint(msg: mavlink.MAVLink_message, home: Home, ground_z_m: float) -> Setpoint:
    """(position m, velocity m/s), world frame; either may be None (ignored by type_mask)."""
    mask = msg.type_mask
    if msg.get_type() == "SET_POSITION_TARGET_LOCAL_NED":
        if msg.coordinate_frame != mavlink.MAV_FRAME_LOCAL_NED:
            raise SetpointError(f"frame {msg.coordinate_frame} not supported (use MAV_FRAME_LOCAL_NED)")
        ned = (msg.x, msg.y, msg.z)
        position = None if mask & IGNORE_POSITION == IGNORE_POSITION else np.array(
            [ned[0], -ned[1], ground_z_m - ned[2]])  # local NED about the fixed origin (see telemetry.local_ned)
    else:
        relative = GLOBAL_FRAMES.get(msg.coordinate_frame)
        if relative is None:
            raise SetpointError(f"frame {msg.coordinate_frame} not supported (use GLOBAL_INT or GLOBAL_RELATIVE_INT)")
        position = None
        if mask & IGNORE_POSITION != IGNORE_POSITION:
            if not math.isfinite(msg.alt):
                raise SetpointError("altitude is not a finite number")
            position = world_from_global(home, msg.lat_int / 1e7, msg.lon_int / 1e7, msg.alt, relative)
            position[2] += ground_z_m
    velocity = None if mask & IGNORE_VELOCITY == IGNORE_VELOCITY else np.array([msg.vx, -msg.vy, -msg.vz])
    for name, v in (("position", position), ("velocity", velocity)):
        if v is not None and not np.all(np.isfinite(v)):
            raise SetpointError(f"{name} is not finite")
    if position is None and velocity is None:
        raise SetpointError("type_mask ignores both position and velocity")
    if velocity is not None and float(np.linalg.norm(velocity)) > 20.0:
        raise SetpointError("velocity above 20 m/s")
    return position, velocity


class SetpointRate:
    """Wall-clock arrival times of valid setpoints, for the 'stream above 2 Hz' test."""

    def __init__(self) -> None:
        self._times: collections.deque[float] = collections.deque(maxlen=8)

    def mark(self) -> None:
        self._times.append(time.monotonic())

    def live(self) -> bool:
        return bool(self._times) and time.monotonic() - self._times[-1] <= 0.5
