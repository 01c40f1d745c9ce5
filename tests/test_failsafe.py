"""Failsafes and pre-arm checks in-process, on a fake clock (firmware_py/failsafe.py): milliseconds, not the
seconds of wall clock a MAVLink flight waits (test_mavlink keeps one such flight for the MAVLink path)."""

from __future__ import annotations

import numpy as np
import pytest

from firmware_py.airframe import load_airframe
from firmware_py.commander import FlightMode
from firmware_py.failsafe import (
    DATA_LINK_ACTIONS,
    FailsafeAction,
    Failsafes,
    FailsafeSettings,
    LinkLoss,
    carry_out,
    prearm_reason,
)
from firmware_py.flight_controller import FlightController

SETTINGS = FailsafeSettings(data_link_timeout_s=10.0, data_link_action=FailsafeAction.LAND, offboard_timeout_s=1.0,
                            offboard_action=FailsafeAction.HOLD)


class Clock:
    def __init__(self) -> None:
        self.now = 100.0

    def __call__(self) -> float:
        return self.now


def test_a_silent_ground_station_triggers_the_data_link_action_once_per_loss() -> None:
    clock = Clock()
    failsafes = Failsafes(clock)
    check = lambda heartbeat: failsafes.check(FlightMode.HOLD, True, SETTINGS, heartbeat, None)  # noqa: E731
    assert check(None) == []  # never heard one: nothing to lose
    assert check(95.0) == []
    clock.now = 105.001
    assert [(t.loss, t.action) for t in check(95.0)] == [(LinkLoss.DATA_LINK, FailsafeAction.LAND)]
    clock.now = 200.0
    assert check(95.0) == []  # once per loss
    assert check(199.0) == []  # heard again: re-armed
    clock.now = 210.5
    assert len(check(199.0)) == 1
    assert failsafes.check(FlightMode.IDLE, False, SETTINGS, 0.0, None) == []  # not flying: no action


def test_offboard_setpoints_lost_trigger_once_per_offboard_entry() -> None:
    clock = Clock()
    failsafes = Failsafes(clock)
    check = lambda mode, last: failsafes.check(mode, True, SETTINGS, None, last)  # noqa: E731
    assert check(FlightMode.OFFBOARD, 99.5) == []
    clock.now = 101.0
    triggers = check(FlightMode.OFFBOARD, 99.5)
    assert [(t.loss, t.action) for t in triggers] == [(LinkLoss.OFFBOARD, FailsafeAction.HOLD)]
    assert triggers[0].text == "Failsafe: offboard setpoints lost: hold"
    assert check(FlightMode.OFFBOARD, 99.5) == []
    failsafes.offboard_entered()
    assert len(check(FlightMode.OFFBOARD, None)) == 1  # no setpoint at all since entering
    assert check(FlightMode.HOLD, None) == []


def test_the_parameter_codes_are_px4s() -> None:
    assert DATA_LINK_ACTIONS == {1: FailsafeAction.HOLD, 2: FailsafeAction.RETURN, 3: FailsafeAction.LAND,
                                 5: FailsafeAction.TERMINATE}


@pytest.fixture
def flying() -> FlightController:
    fc = FlightController(load_airframe("mueller2014"))
    fc.start_in_flight(np.array([1.0, 2.0, 3.0]))
    return fc


@pytest.mark.parametrize(("action", "mode"), [(FailsafeAction.HOLD, FlightMode.HOLD),
                                               (FailsafeAction.RETURN, FlightMode.RETURN),
                                               (FailsafeAction.LAND, FlightMode.LAND),
                                               (FailsafeAction.TERMINATE, FlightMode.DISARMED)])
def test_each_action_is_carried_out(flying: FlightController, action: FailsafeAction, mode: FlightMode) -> None:
    assert carry_out(flying, action, return_height_m=5.0)
    assert flying.mode is mode
    if action is FailsafeAction.RETURN:
        assert flying.commander.return_height_m == 5.0


def test_an_action_the_state_refuses_is_not_carried_out() -> None:
    fc = FlightController(load_airframe("mueller2014"))  # on the ground, disarmed
    assert not carry_out(fc, FailsafeAction.HOLD, 5.0)
    assert fc.mode is FlightMode.DISARMED


def test_prearm_checks() -> None:
    fc = FlightController(load_airframe("mueller2014"))
    fc.last_position = np.array([0.0, 0.0, fc.commander.ground_z_m])
    assert prearm_reason(fc) == ""
    fc.last_position = np.array([0.0, 0.0, fc.commander.ground_z_m + 1.0])
    assert prearm_reason(fc) == "not on the ground"
    fc.report_failure({3})
    assert prearm_reason(fc) == "rotor 3 failed (clear it with INJECT_FAILURE type OK)"
