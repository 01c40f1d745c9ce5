"""Uploaded mission items (MAVLink's view, heights above home) -> the navigator's items (world frame)."""

from __future__ import annotations

import math

from firmware_py.mavlink.mission_items import MissionItem, MissionKind
from firmware_py.navigator import NavItem, NavKind

_KINDS = {
    MissionKind.WAYPOINT: NavKind.WAYPOINT,
    MissionKind.LOITER_TIME: NavKind.LOITER,
    MissionKind.DELAY: NavKind.LOITER,  # no position: hold where the vehicle is
    MissionKind.RETURN_TO_LAUNCH: NavKind.RETURN,
    MissionKind.LAND: NavKind.LAND,
    MissionKind.TAKEOFF: NavKind.TAKEOFF,
    MissionKind.CHANGE_SPEED: NavKind.SPEED,
}


def nav_items(items: tuple[MissionItem, ...], ground_z_m: float) -> tuple[NavItem, ...]:
    """World positions: z is the centre-of-mass height, ground_z_m + the height above home the item gives.
    A takeoff or landing without a horizontal position happens where the vehicle is."""
    out = []
    for item in items:
        kind = _KINDS[item.kind]
        position = None
        if item.position is not None:
            x, y, z = item.position
            if math.isnan(x) or math.isnan(y):
                if kind is NavKind.TAKEOFF:
                    position = (0.0, 0.0, z + ground_z_m)  # the navigator keeps x, y for a takeoff
            else:
                position = (x, y, z + ground_z_m)
        radius = item.acceptance_radius_m
        speed = item.speed_m_s if kind is NavKind.SPEED else 0.0
        out.append(NavItem(kind, position, hold_s=item.hold_time_s, radius_m=0.0 if math.isnan(radius) else radius,
                           speed_m_s=speed if speed > 0 else 0.0, seq=item.seq))
    return tuple(out)
