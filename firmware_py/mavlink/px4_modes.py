"""PX4 flight modes as MAVLink carries them: HEARTBEAT custom_mode = main_mode << 16 | sub_mode << 24.

fcsim's commander modes map onto the PX4 modes clients know (MAVSDK's flight_mode, MAVProxy's mode names).
Reduced-attitude flight after a rotor loss has no mode of its own: the vehicle keeps flying the mode the user
chose (hold, mission, land, ...), and the failure shows in HEARTBEAT system_status (CRITICAL), SYS_STATUS
health and STATUSTEXT, so a client's mode logic keeps working through a failure.
"""

from __future__ import annotations

from enum import Enum

from firmware_py.commander import FlightMode

MAIN_MANUAL, MAIN_ALTCTL, MAIN_POSCTL, MAIN_AUTO, MAIN_ACRO, MAIN_OFFBOARD, MAIN_STABILIZED = 1, 2, 3, 4, 5, 6, 7
SUB_AUTO_READY, SUB_AUTO_TAKEOFF, SUB_AUTO_LOITER, SUB_AUTO_MISSION, SUB_AUTO_RTL, SUB_AUTO_LAND = 1, 2, 3, 4, 5, 6


class Px4Mode(Enum):
    """The PX4 modes fcsim reports and accepts; value = (main mode, sub mode)."""

    POSCTL = (MAIN_POSCTL, 0)
    OFFBOARD = (MAIN_OFFBOARD, 0)
    TAKEOFF = (MAIN_AUTO, SUB_AUTO_TAKEOFF)
    LOITER = (MAIN_AUTO, SUB_AUTO_LOITER)  # "Hold" in QGroundControl and MAVSDK
    MISSION = (MAIN_AUTO, SUB_AUTO_MISSION)
    RTL = (MAIN_AUTO, SUB_AUTO_RTL)
    LAND = (MAIN_AUTO, SUB_AUTO_LAND)

    @property
    def custom_mode(self) -> int:
        main, sub = self.value
        return main << 16 | sub << 24

    @classmethod
    def from_custom_mode(cls, custom_mode: int) -> Px4Mode | None:
        main, sub = (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF
        if main in (MAIN_MANUAL, MAIN_ALTCTL, MAIN_STABILIZED, MAIN_POSCTL):
            return cls.POSCTL  # no sticks in SITL: every manual-ish mode holds position
        if main == MAIN_AUTO and sub == SUB_AUTO_READY:
            return cls.LOITER
        for mode in cls:
            if mode.value == (main, sub if main == MAIN_AUTO else 0):
                return mode
        return None


_FLYING_MODE = {
    FlightMode.TAKEOFF: Px4Mode.TAKEOFF,
    FlightMode.HOLD: Px4Mode.LOITER,
    FlightMode.GOTO: Px4Mode.LOITER,  # PX4 flies DO_REPOSITION in Hold
    FlightMode.LAND: Px4Mode.LAND,
    FlightMode.OFFBOARD: Px4Mode.OFFBOARD,
    FlightMode.MISSION: Px4Mode.MISSION,
    FlightMode.RETURN: Px4Mode.RTL,
}


def reported_mode(mode: FlightMode, selected: Px4Mode) -> Px4Mode:
    """The PX4 mode to report: the commander's when flying; on the ground, the one the user last selected.
    A vehicle holding position in POSCTL (the user's choice) stays POSCTL."""
    flying = _FLYING_MODE.get(mode)
    if flying is None:
        return selected
    if flying is Px4Mode.LOITER and selected is Px4Mode.POSCTL:
        return Px4Mode.POSCTL
    return flying
