"""Helpers the MAVLink test modules share."""

from __future__ import annotations

import time

from gcs_scripts.client import Vehicle

ACK_LIMIT_S = 0.5  # every command must be acknowledged this fast (wall clock, --speed 1)


def timed_ack(v: Vehicle, command: int, *params: float) -> tuple[int, float]:
    """Send COMMAND_LONG once; (MAV_RESULT, seconds until its COMMAND_ACK)."""
    p = list(params) + [0.0] * (7 - len(params))
    sent = time.monotonic()
    v.conn.mav.command_long_send(v.sysid, 1, command, 0, *p)
    ack = v.wait_message("COMMAND_ACK", 2.0, lambda m: m.command == command)
    return ack.result, time.monotonic() - sent
