"""SET_ATTITUDE_TARGET offboard control: decoding (NED/FRD -> world/FLU, type_mask, refusals), the commander's and
the autopilot's handling, and in-process closed-loop flights (fcsim.runner.ScenarioWorld + FlightController, no
SITL processes) on four rotors and after a rotor loss."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import pytest

from fcsim.flightlog import FlightLog
from fcsim.runner import CONTROL_PERIOD_S, RunOutcome, ScenarioWorld
from fcsim.scenarios import Failure, Scenario, controller_commands
from firmware_py.airframe import ROTOR_COUNT, load_airframe
from firmware_py.commander import AttitudeTarget, FlightMode
from firmware_py.control.attitude import quat_to_matrix, yaw_of
from firmware_py.flight_controller import FlightController
from firmware_py.mavlink.autopilot import Autopilot
from firmware_py.mavlink.bridge import Bridge
from firmware_py.mavlink.link import mavlink
from firmware_py.mavlink.offboard import SetpointError, decode_attitude_target
from firmware_py.mavlink.params import ParamStore
from firmware_py.script import CommandScript

VEHICLE = "mueller2014"
AIRFRAME = load_airframe(VEHICLE)
THRUST_MAX_N = ROTOR_COUNT * AIRFRAME.thrust_max_n
HOVER = AIRFRAME.weight_n / THRUST_MAX_N  # normalised hover thrust (about 0.32)
IGNORE_RATES, IGNORE_THRUST, IGNORE_ATTITUDE = 0b111, 64, 128


def ned_quaternion(roll_deg: float = 0.0, pitch_deg: float = 0.0, yaw_deg: float = 0.0) -> list[float]:
    """Body FRD -> NED quaternion (w, x, y, z) of ZYX Euler angles, as a MAVLink client computes it."""
    r, p, y = (math.radians(a) / 2 for a in (roll_deg, pitch_deg, yaw_deg))
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    return [cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy]


def message(q: list[float] | None = None, thrust: float = HOVER, mask: int = IGNORE_RATES,
            rates: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> mavlink.MAVLink_message:
    """A SET_ATTITUDE_TARGET as it arrives: packed and parsed again (q and thrust become float32)."""
    q = ned_quaternion() if q is None else q
    msg = mavlink.MAVLink_set_attitude_target_message(0, 1, 1, mask, q, *rates, thrust)
    sender = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
    return mavlink.MAVLink(None).decode(bytearray(msg.pack(sender)))


def decoded_matrix(target: AttitudeTarget) -> np.ndarray:
    """Body FLU -> world rotation matrix of a decoded target."""
    return quat_to_matrix(np.array(target.attitude))


# --- decoding -----------------------------------------------------------------------------------------------


def test_level_yaw_90_east_is_body_x_east_body_z_up() -> None:
    target = decode_attitude_target(message(ned_quaternion(yaw_deg=90.0), thrust=0.5), THRUST_MAX_N)
    R = decoded_matrix(target)
    np.testing.assert_allclose(R[:, 0], [0.0, -1.0, 0.0], atol=1e-6)  # forward = east = -y (world y is west)
    np.testing.assert_allclose(R[:, 2], [0.0, 0.0, 1.0], atol=1e-6)  # level: thrust axis up
    assert yaw_of(R) == pytest.approx(-math.pi / 2, abs=1e-6)  # counter-clockwise from north: east is -90 deg
    assert target.thrust_n == pytest.approx(0.5 * THRUST_MAX_N, rel=1e-6)


def test_identity_is_level_facing_north() -> None:
    R = decoded_matrix(decode_attitude_target(message([1.0, 0.0, 0.0, 0.0]), THRUST_MAX_N))
    np.testing.assert_allclose(R, np.eye(3), atol=1e-12)


@pytest.mark.parametrize(("euler", "thrust_axis"), [
    ((0.0, -5.0, 0.0), (math.sin(math.radians(5)), 0.0, math.cos(math.radians(5)))),  # nose down: toward north
    ((10.0, 0.0, 0.0), (0.0, -math.sin(math.radians(10)), math.cos(math.radians(10)))),  # right roll: east
    ((0.0, -5.0, 90.0), (0.0, -math.sin(math.radians(5)), math.cos(math.radians(5)))),  # facing east, nose down
])
def test_tilt_turns_the_thrust_axis_the_way_ned_says(euler: tuple[float, float, float],
                                                     thrust_axis: tuple[float, float, float]) -> None:
    R = decoded_matrix(decode_attitude_target(message(ned_quaternion(*euler)), THRUST_MAX_N))
    np.testing.assert_allclose(R[:, 2], thrust_axis, atol=1e-6)


def test_decoding_inverts_the_telemetry_conversion() -> None:
    from firmware_py.mavlink.telemetry import euler, quat_ned_frd

    q_ned = ned_quaternion(12.0, -7.0, 135.0)
    target = decode_attitude_target(message(q_ned), THRUST_MAX_N)
    back = quat_ned_frd(np.array(target.attitude))  # what ATTITUDE_QUATERNION would report flying it
    np.testing.assert_allclose(back, q_ned, atol=1e-6)
    np.testing.assert_allclose(np.degrees(euler(back)), (12.0, -7.0, 135.0), atol=1e-4)


def test_a_nearly_unit_quaternion_is_normalised() -> None:
    target = decode_attitude_target(message([1.02, 0.0, 0.0, 0.0]), THRUST_MAX_N)
    assert target.attitude == pytest.approx((1.0, 0.0, 0.0, 0.0))


def test_masks_ignore_thrust_or_attitude_and_never_use_rates() -> None:
    no_thrust = decode_attitude_target(message(thrust=math.nan, mask=IGNORE_RATES | IGNORE_THRUST), THRUST_MAX_N)
    assert no_thrust.thrust_n is None and no_thrust.attitude is not None
    level = decode_attitude_target(message([0.0, 0.0, 0.0, 0.0], mask=IGNORE_RATES | IGNORE_ATTITUDE), THRUST_MAX_N)
    assert level.attitude is None and level.thrust_n == pytest.approx(AIRFRAME.weight_n, rel=1e-6)
    # Rates not ignored beside an attitude: the attitude is flown, the rates are not used.
    with_rates = decode_attitude_target(message(mask=0, rates=(1.0, math.nan, 3.0)), THRUST_MAX_N)
    assert with_rates == decode_attitude_target(message(), THRUST_MAX_N)


@pytest.mark.parametrize(("msg", "reason"), [
    (message(mask=IGNORE_RATES | IGNORE_THRUST | IGNORE_ATTITUDE), "ignores both attitude and thrust"),
    (message(mask=IGNORE_ATTITUDE), "body rate setpoints are not supported"),
    (message(thrust=1.5), "outside 0..1"),
    (message(thrust=-0.1), "outside 0..1"),
    (message(thrust=math.nan), "thrust is not a finite number"),
    (message([math.inf, 0.0, 0.0, 0.0]), "quaternion is not finite"),
    (message([0.0, 0.0, 0.0, 0.0]), "norm 0 is not 1"),
    (message([2.0, 0.0, 0.0, 0.0]), "norm 2 is not 1"),
], ids=["both-ignored", "rate-control", "thrust-high", "thrust-negative", "thrust-nan", "q-inf", "q-zero", "q-2"])
def test_refusals_say_why(msg: mavlink.MAVLink_message, reason: str) -> None:
    with pytest.raises(SetpointError, match=reason):
        decode_attitude_target(msg, THRUST_MAX_N)


def test_attitude_target_checks_its_own_invariants() -> None:
    with pytest.raises(ValueError, match="unit quaternion"):
        AttitudeTarget((1.0, 1.0, 0.0, 0.0), 1.0)
    with pytest.raises(ValueError, match="thrust_n"):
        AttitudeTarget(None, -1.0)


# --- commander and autopilot ---------------------------------------------------------------------------------

LEVEL_HOVER = AttitudeTarget((1.0, 0.0, 0.0, 0.0), AIRFRAME.weight_n)


def flying_controller() -> FlightController:
    fc = FlightController(AIRFRAME)
    fc.start_in_flight(np.array([0.0, 0.0, 2.0]))
    return fc


def test_attitude_target_is_flown_in_offboard_only_and_a_position_setpoint_takes_over() -> None:
    fc = flying_controller()
    c = fc.commander
    fc.offboard_attitude(LEVEL_HOVER)
    assert c.mode is FlightMode.OFFBOARD and c.attitude_target is LEVEL_HOVER
    c.set_offboard_setpoint(np.array([1.0, 0.0, 2.0]), None)  # back to the position loop
    assert c.attitude_target is None and c.offboard_position is not None
    c.set_offboard_attitude(LEVEL_HOVER)  # and to the attitude target again
    assert c.attitude_target is LEVEL_HOVER and c.offboard_position is None and c.offboard_velocity is None
    fc.hold()
    assert c.attitude_target is None  # any other mode flies the position loop


def test_autopilot_enters_offboard_on_an_attitude_stream_and_loses_it() -> None:
    fc = flying_controller()
    params = ParamStore()
    autopilot = Autopilot(fc, params, Bridge(), send_fault=lambda rotor, value, announce: None)
    assert autopilot.execute("attitude_setpoint", LEVEL_HOVER)[0] == mavlink.MAV_RESULT_ACCEPTED
    assert fc.mode is FlightMode.HOLD  # a setpoint alone does not switch modes
    assert autopilot.execute("offboard")[0] == mavlink.MAV_RESULT_ACCEPTED
    assert fc.commander.attitude_target is LEVEL_HOVER
    tilted = AttitudeTarget((math.cos(0.05), 0.0, math.sin(0.05), 0.0), None)
    autopilot.execute("attitude_setpoint", tilted)
    assert fc.commander.attitude_target is tilted
    autopilot.watch.last_setpoint_wall_s = -1e9  # the stream stopped long ago (COM_OF_LOSS_T)
    autopilot.service()
    assert fc.mode is FlightMode.HOLD
    assert autopilot.execute("offboard")[0] == mavlink.MAV_RESULT_DENIED  # the lost stream does not count any more


# --- closed loop, in-process ----------------------------------------------------------------------------------


Command = Callable[[FlightController], None]


def fly(duration_s: float, commands: dict[float, Command],
        failure: tuple[int, ...] = ()) -> tuple[FlightLog, FlightController, RunOutcome]:
    """From hover at (0, 0, 2) m (rotors `failure` lost, annunciated, at 1 s), run each command(fc) at its time
    (s, before that tick's step), as the MAVLink autopilot does between ticks."""
    due = {int(round(t / CONTROL_PERIOD_S)): command for t, command in commands.items()}
    scenario = Scenario(name="offboard-attitude", description="hover at (0, 0, 2) m, an offboard attitude target",
                        duration_s=duration_s, actions=(Failure(1.0, failure),) if failure else ())
    world = ScenarioWorld(scenario, AIRFRAME, seed=0, controller="lqi")
    fc = FlightController(AIRFRAME)
    script = CommandScript(controller_commands(scenario))
    ticks = int(round(duration_s / CONTROL_PERIOD_S))
    for k in range(ticks + 1):
        t = k * CONTROL_PERIOD_S
        world.before_tick(t)
        script.apply_due(fc, t)
        if k in due:
            due[k](fc)
        if world.after_tick(t, fc.step(world.sim.sensor_frame(k)), last=k == ticks):
            break
    return world.log, fc, world.outcome


def tilted_north(degrees: float, thrust: float | None = HOVER) -> AttitudeTarget:
    mask = IGNORE_RATES | (IGNORE_THRUST if thrust is None else 0)
    msg = message(ned_quaternion(pitch_deg=-degrees), math.nan if thrust is None else thrust, mask)
    return decode_attitude_target(msg, THRUST_MAX_N)


def window(log: FlightLog, start_s: float, end_s: float) -> np.ndarray:
    t = log["t"]
    return (t >= start_s - 1e-9) & (t <= end_s + 1e-9)


def test_tilted_5_deg_north_at_hover_thrust_accelerates_north() -> None:
    log, fc, outcome = fly(4.0, {1.0: lambda fc: fc.offboard_attitude(tilted_north(5.0))})
    assert outcome is RunOutcome.COMPLETED and fc.mode is FlightMode.OFFBOARD
    end = log.data[-1]
    vx, vy, x, z = end[7], end[8], end[1], end[3]
    # g tan 5 deg = 0.86 m/s^2 for 3 s: 2.6 m/s, less the time the tilt takes to build up.
    assert 2.0 < vx < 2.8, vx
    assert abs(vy) < 0.3, vy
    assert x > 2.5, x
    assert abs(z - 2.0) < 0.25, z  # weight * cos 5 deg: a slow sink, no more
    tilt = log["n_x"][window(log, 2.0, 4.0)]  # desired thrust direction in body axes: level again once tracked
    assert np.all(np.abs(tilt) < 0.02), np.abs(tilt).max()


def test_level_target_at_hover_thrust_holds_altitude_and_turns_to_its_heading() -> None:
    target = decode_attitude_target(message(ned_quaternion(yaw_deg=90.0)), THRUST_MAX_N)  # facing east
    log, fc, outcome = fly(5.0, {1.0: lambda fc: fc.offboard_attitude(target)})
    assert outcome is RunOutcome.COMPLETED
    after = window(log, 1.0, 5.0)
    assert np.abs(log["z"][after] - 2.0).max() < 0.15
    assert np.hypot(log["vx"][after], log["vy"][after]).max() < 0.3
    R = quat_to_matrix(log.data[-1, 10:14].copy())
    assert math.degrees(yaw_of(R)) == pytest.approx(-90.0, abs=3.0)


def test_ignored_thrust_flies_the_hover_thrust() -> None:
    log, _, outcome = fly(3.0, {1.0: lambda fc: fc.offboard_attitude(tilted_north(0.0, thrust=None))})
    assert outcome is RunOutcome.COMPLETED
    assert np.abs(log["z"][window(log, 1.0, 3.0)] - 2.0).max() < 0.15


def test_a_velocity_setpoint_afterwards_brings_the_position_loop_back() -> None:
    log, fc, outcome = fly(7.0, {1.0: lambda fc: fc.offboard_attitude(tilted_north(5.0)),
                                 3.0: lambda fc: fc.commander.set_offboard_setpoint(None, np.zeros(3))})
    assert outcome is RunOutcome.COMPLETED and fc.mode is FlightMode.OFFBOARD
    assert log.data[window(log, 3.0, 3.0)][0, 7] > 1.2  # flying north when the velocity setpoint came
    end = log.data[-1]
    assert np.linalg.norm(end[7:10]) < 0.1, end[7:10]  # stopped by the position loop
    assert abs(end[3] - 2.0) < 0.25, end[3]


def test_zero_thrust_flies_the_rotors_at_their_least_thrust() -> None:
    log, _, _ = fly(0.3, {0.1: lambda fc: fc.offboard_attitude(tilted_north(5.0, thrust=0.0))})
    cmd = log.columns("cmd1", "cmd2", "cmd3", "cmd4")[window(log, 0.1, 0.3)]
    assert np.all(np.isfinite(cmd))
    total = cmd.sum(axis=1)  # the least, plus what tilting needs above it (the mixer clamps at thrust_min_n)
    assert np.all(total >= ROTOR_COUNT * AIRFRAME.thrust_min_n - 1e-9) and total.max() < 0.3 * AIRFRAME.weight_n


def test_after_a_rotor_loss_the_thrust_direction_is_tracked_north() -> None:
    log, fc, outcome = fly(10.0, {7.0: lambda fc: fc.offboard_attitude(tilted_north(5.0))}, failure=(4,))
    assert outcome is RunOutcome.COMPLETED and fc.supervisor.failed == frozenset({4})
    before, end = log.data[window(log, 6.9, 7.0)][-1], log.data[-1]
    assert abs(before[7]) < 0.3 and abs(before[8]) < 0.3  # holding before the target
    dv = end[7:10] - before[7:10]
    assert 1.5 < dv[0] < 3.2, dv  # 0.86 m/s^2 for 3 s, spinning
    assert abs(dv[1]) < 0.6, dv
    assert abs(end[3] - 2.0) < 0.4, end[3]
