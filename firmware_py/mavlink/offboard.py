"""Offboard setpoints: SET_POSITION_TARGET_LOCAL_NED / _GLOBAL_INT -> world-frame position and velocity;
SET_ATTITUDE_TARGET -> an AttitudeTarget (world-frame attitude and collective thrust).

type_mask bits (MAVLink POSITION_TARGET_TYPEMASK): 1, 2, 4 ignore x, y, z; 8, 16, 32 ignore vx, vy, vz;
accelerations, yaw and yaw rate are not used (yaw is given up after a failure anyway). A setpoint whose used
fields are not finite, or in a frame other than LOCAL_NED / GLOBAL(_RELATIVE_ALT)_INT, is refused, and so is an
implausible one: a position more than MAX_DISTANCE_M from home or outside MIN_HEIGHT_M..MAX_HEIGHT_M above it,
a velocity above MAX_SPEED_M_S.

SET_ATTITUDE_TARGET (PX4 semantics): q is body FRD -> NED (w, x, y, z); thrust is normalised 0..1, the fraction of
the maximum collective thrust (all four rotors at thrust_max_n, also after a rotor loss). ATTITUDE_TARGET_TYPEMASK
bits: 1, 2, 4 ignore the body roll, pitch, yaw rate; 64 ignores thrust (the hover thrust is flown); 128 ignores the
attitude (level is flown). Body rates are never used (fcsim has no offboard rate control): a target with an
attitude flies that attitude whatever its rates say, and one that ignores the attitude but not the rates (a rate
setpoint) is refused, not silently flown level. Refused too: non-finite used fields, thrust outside 0..1, a
quaternion whose norm is more than QUATERNION_NORM_TOLERANCE from 1 (a nearer one is normalised), and a type_mask
ignoring both attitude and thrust.

Position and attitude setpoints make one offboard stream. It counts as live while a setpoint arrived in the last
0.5 s of wall time (a 2 Hz stream). MAVSDK switches to OFFBOARD about a millisecond after its first setpoints, so a
rate measured over several of them would refuse it.
"""

from __future__ import annotations

import collections
import math
import time

import numpy as np

from firmware_py.commander import AttitudeTarget
from firmware_py.mavlink.geo import GLOBAL_FRAMES, Home, world_from_global
from firmware_py.mavlink.link import mavlink
from firmware_py.mavlink.telemetry import quat_ned_frd

__all__ = ["AttitudeTarget", "SetpointError", "SetpointRate", "decode_attitude_target", "decode_setpoint"]

IGNORE_POSITION = 0b111
IGNORE_VELOCITY = 0b111000
IGNORE_BODY_RATES = (mavlink.ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE
                     | mavlink.ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE
                     | mavlink.ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE)  # 1 | 2 | 4
IGNORE_THRUST = mavlink.ATTITUDE_TARGET_TYPEMASK_THROTTLE_IGNORE  # 64
IGNORE_ATTITUDE = mavlink.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE  # 128
QUATERNION_NORM_TOLERANCE = 0.05  # |q| within 1 +- this is normalised; farther from 1 it is refused
# Plausible setpoints (docs/security.md): farther, higher or faster is refused with a STATUSTEXT, as a typo.
MAX_DISTANCE_M = 1000.0  # horizontal distance from home (as DO_REPOSITION)
MIN_HEIGHT_M, MAX_HEIGHT_M = -10.0, 500.0  # height above home
MAX_SPEED_M_S = 20.0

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
    if velocity is not None and float(np.linalg.norm(velocity)) > MAX_SPEED_M_S:
        raise SetpointError(f"velocity above {MAX_SPEED_M_S:g} m/s")
    if position is not None:
        horizontal = float(np.hypot(position[0], position[1]))
        height = float(position[2] - ground_z_m)
        if horizontal > MAX_DISTANCE_M:
            raise SetpointError(f"position {horizontal:.4g} m from home (at most {MAX_DISTANCE_M:g} m)")
        if not MIN_HEIGHT_M <= height <= MAX_HEIGHT_M:
            raise SetpointError(f"height {height:.4g} m outside {MIN_HEIGHT_M:g}..{MAX_HEIGHT_M:g} m above home")
    return position, velocity


def decode_attitude_target(msg: mavlink.MAVLink_message, thrust_max_total_n: float) -> AttitudeTarget:
    """SET_ATTITUDE_TARGET -> AttitudeTarget: attitude body FLU -> world (x north, y west, z up), thrust in N
    (thrust * thrust_max_total_n, the most the four rotors give together); either is None where type_mask ignores
    it. Raises SetpointError for a target fcsim will not fly (see the module docstring)."""
    mask = msg.type_mask
    ignore_attitude = bool(mask & IGNORE_ATTITUDE)
    ignore_thrust = bool(mask & IGNORE_THRUST)
    if ignore_attitude and ignore_thrust:
        raise SetpointError("type_mask ignores both attitude and thrust")
    if ignore_attitude and mask & IGNORE_BODY_RATES != IGNORE_BODY_RATES:
        raise SetpointError("body rate setpoints are not supported (send an attitude, or ignore the rates "
                            "with type_mask bits 1, 2, 4 to fly level)")
    attitude = None if ignore_attitude else _attitude_world_flu(msg.q)
    thrust_n = None
    if not ignore_thrust:
        if not math.isfinite(msg.thrust):
            raise SetpointError("thrust is not a finite number")
        if not 0.0 <= msg.thrust <= 1.0:
            raise SetpointError(f"thrust {msg.thrust:g} outside 0..1 (a fraction of the maximum thrust)")
        thrust_n = float(msg.thrust) * thrust_max_total_n
    return AttitudeTarget(attitude, thrust_n)


def _attitude_world_flu(q_ned_frd: list[float]) -> tuple[float, float, float, float]:
    """A body FRD -> NED quaternion (w, x, y, z) as body FLU -> world, normalised. telemetry.quat_ned_frd is its
    own inverse (conjugation by a half turn about x, which is its own inverse), so it converts this way too."""
    q = np.array(q_ned_frd, dtype=float)
    if not np.all(np.isfinite(q)):
        raise SetpointError("attitude quaternion is not finite")
    norm = float(np.linalg.norm(q))
    if abs(norm - 1.0) > QUATERNION_NORM_TOLERANCE:
        raise SetpointError(f"attitude quaternion norm {norm:.3g} is not 1")
    return quat_ned_frd(q / norm)


class SetpointRate:
    """Wall-clock arrival times of valid setpoints, for the 'stream above 2 Hz' test."""

    def __init__(self) -> None:
        self._times: collections.deque[float] = collections.deque(maxlen=8)

    def mark(self) -> None:
        self._times.append(time.monotonic())

    def live(self) -> bool:
        return bool(self._times) and time.monotonic() - self._times[-1] <= 0.5
