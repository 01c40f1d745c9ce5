"""Failsafes and pre-arm checks: what the vehicle does when its ground station falls silent, and when it may arm.

The decisions live here, with the commander, on a clock that is injected (the wall clock in the SITL process, a
fake one in tests): a ground station runs on the wall clock whatever the simulation's speed, so its silences are
measured there. The MAVLink layer only translates: it feeds the times it heard the ground station and the
parameters (COM_DL_LOSS_T and NAV_DLL_ACT for the data link, COM_OF_LOSS_T and COM_OBL_RC_ACT for offboard
setpoints) and carries out and announces the action that comes back.

- Data-link loss: flying, and no GCS heartbeat for data_link_timeout_s after at least one was heard: the action,
  once per loss (a heartbeat re-arms it).
- Offboard loss: in OFFBOARD and no setpoint for offboard_timeout_s: the action, once per OFFBOARD entry.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Collection
from dataclasses import dataclass
from enum import Enum

from firmware_py.commander import CommandRefused, FlightMode
from firmware_py.flight_controller import FlightController


class FailsafeAction(Enum):
    """What a failsafe makes the vehicle do (the value is the word its STATUSTEXT uses)."""

    HOLD = "hold"
    RETURN = "return"
    LAND = "land"
    TERMINATE = "terminate"


class LinkLoss(Enum):
    """What fell silent (the value is the sentence)."""

    DATA_LINK = "data link lost"
    OFFBOARD = "offboard setpoints lost"


# PX4's parameter codes -> actions fcsim carries out (a code not listed: no action).
DATA_LINK_ACTIONS = {1: FailsafeAction.HOLD, 2: FailsafeAction.RETURN, 3: FailsafeAction.LAND,
                     5: FailsafeAction.TERMINATE}  # NAV_DLL_ACT
OFFBOARD_LOSS_ACTIONS = {0: FailsafeAction.HOLD, 3: FailsafeAction.RETURN, 4: FailsafeAction.LAND,
                         5: FailsafeAction.HOLD, 6: FailsafeAction.TERMINATE}  # COM_OBL_RC_ACT


@dataclass(frozen=True)
class FailsafeSettings:
    data_link_timeout_s: float  # COM_DL_LOSS_T, s
    data_link_action: FailsafeAction | None  # NAV_DLL_ACT; None: none
    offboard_timeout_s: float  # COM_OF_LOSS_T, s
    offboard_action: FailsafeAction  # COM_OBL_RC_ACT


@dataclass(frozen=True)
class Trigger:
    loss: LinkLoss
    action: FailsafeAction

    @property
    def text(self) -> str:
        return f"Failsafe: {self.loss.value}: {self.action.value}"


class Failsafes:
    """The link-loss failsafes of one vehicle. `check` once a tick returns what has just triggered."""

    def __init__(self, clock: Callable[[], float] = time.monotonic) -> None:
        self.clock = clock
        self._data_link_triggered = False
        self._offboard_triggered = False

    def offboard_entered(self) -> None:
        """OFFBOARD was (re-)entered: its loss may trigger again."""
        self._offboard_triggered = False

    def check(self, mode: FlightMode, flying: bool, settings: FailsafeSettings, last_heartbeat_s: float | None,
              last_setpoint_s: float | None) -> list[Trigger]:
        """The failsafes that trigger now. Times are the clock's (s); None: never heard."""
        now = self.clock()
        triggers = []
        action = settings.data_link_action
        if action is not None and last_heartbeat_s is not None and flying:
            lost = now - last_heartbeat_s > settings.data_link_timeout_s
            if lost and not self._data_link_triggered:
                triggers.append(Trigger(LinkLoss.DATA_LINK, action))
            self._data_link_triggered = lost
        silent = last_setpoint_s is None or now - last_setpoint_s > settings.offboard_timeout_s
        if mode is FlightMode.OFFBOARD and not self._offboard_triggered and silent:
            self._offboard_triggered = True
            triggers.append(Trigger(LinkLoss.OFFBOARD, settings.offboard_action))
        return triggers


def carry_out(fc: FlightController, action: FailsafeAction, return_height_m: float) -> bool:
    """Make the flight controller do a failsafe's action; False if its state refuses it (e.g. not flying)."""
    c = fc.commander
    try:
        if action is FailsafeAction.HOLD:
            fc.hold()
        elif action is FailsafeAction.RETURN:
            c.return_height_m = return_height_m
            fc.return_to_launch()
        elif action is FailsafeAction.LAND:
            if not c.landing:
                fc.land()
        else:
            fc.terminate()
    except CommandRefused:
        return False
    return True


def prearm_reason(fc: FlightController, injected: Collection[int] = ()) -> str:
    """Why arming would be refused now ("" when it would succeed): a rotor counted lost or given a fault
    (`injected`; both cleared on the ground with INJECT_FAILURE type OK), or not on the ground."""
    if fc.supervisor.failed or injected:
        rotors = ", ".join(map(str, sorted(fc.supervisor.failed | set(injected))))
        return f"rotor {rotors} failed (clear it with INJECT_FAILURE type OK)"
    if fc.last_position[2] > fc.commander.ground_z_m + fc.commander.settings.landed_height_m:
        return "not on the ground"
    return ""
