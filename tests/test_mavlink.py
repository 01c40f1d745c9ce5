"""The MAVLink endpoint against a real pymavlink client over loopback: identity, streams, commands and their
acknowledgements, parameters (persistence, corrupted file), failure injection with its evidence in telemetry,
and bad input (garbage, other systems, NaN setpoints) that must not disturb anything."""

from __future__ import annotations

import json
import math
import socket
import time

import pytest
from mavlink_helpers import ACK_LIMIT_S, timed_ack

from fcsim.testing import start_sitl
from firmware_py.airframe import ROTOR_COUNT, load_airframe
from firmware_py.mavlink.px4_modes import Px4Mode
from firmware_py.mavlink.telemetry import EscStatus
from gcs_scripts.client import M, VehicleError, connect

M.mavlink_map.setdefault(EscStatus.id, EscStatus)  # pymavlink 2.4.50 predates ESC_STATUS


def test_failure_injection_flight_and_telemetry_evidence():
    with start_sitl(speed="2") as sitl, connect(sitl.pymavlink_url, sysid=sitl.sysid) as v:
        v.arm()
        v.takeoff(2.0)
        v.wait_height(2.0, 0.1, 30)
        v.wait_time(v.time_s + 2.0)
        before = v.position_ned()
        result, delay = timed_ack(v, M.MAV_CMD_INJECT_FAILURE, 101, 1, 4)
        assert result == M.MAV_RESULT_ACCEPTED and delay <= ACK_LIMIT_S
        injected_at = v.time_s
        v.wait(lambda: any("rotor 4" in t and "lost" in t for _, _, t in v.statustexts), 5.0,
               "a STATUSTEXT naming rotor 4 and the new configuration")
        v.wait_time(injected_at + 5.0)
        after = v.position_ned()
        assert math.dist(before, after) < 0.5, (before, after)
        assert v.latest["HEARTBEAT"].system_status == M.MAV_STATE_CRITICAL
        health = v.latest["SYS_STATUS"].onboard_control_sensors_health
        assert not health & M.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
        rpm = v.wait_message("ESC_STATUS", 3.0).rpm  # decoded with fcsim's definition (see the import)
        assert rpm[3] == 0 and min(rpm[:3]) > 0, rpm
        assert v.latest["SERVO_OUTPUT_RAW"].servo4_raw == 1000
        # Twice on the same rotor: accepted, nothing changes; an adjacent second rotor: denied (no hover exists).
        assert timed_ack(v, M.MAV_CMD_INJECT_FAILURE, 101, 1, 4)[0] == M.MAV_RESULT_ACCEPTED
        assert timed_ack(v, M.MAV_CMD_INJECT_FAILURE, 101, 1, 1)[0] == M.MAV_RESULT_DENIED
        v.land()
        v.wait_disarmed(60)
        v.wait(lambda: v.latest["EXTENDED_SYS_STATE"].landed_state == M.MAV_LANDED_STATE_ON_GROUND, 2.0,
               "EXTENDED_SYS_STATE to say ON_GROUND")
        assert abs(v.height_m) < 0.1


def test_parameters_survive_a_restart_and_a_corrupted_file_is_replaced(tmp_path):
    params = tmp_path / "params.json"
    with start_sitl(params_path=params) as sitl, connect(sitl.pymavlink_url, sysid=sitl.sysid) as v:
        assert v.param_set("SYS_FAILURE_EN", 0) == 0
        assert v.param_set("RTL_RETURN_ALT", 4.5) == 4.5
        v.arm()
        v.takeoff(1.0)
        v.wait_height(1.0, 0.15, 30)
        result, _ = timed_ack(v, M.MAV_CMD_INJECT_FAILURE, 101, 1, 4)
        assert result == M.MAV_RESULT_DENIED  # SYS_FAILURE_EN = 0
    assert json.loads(params.read_text())["values"] == {"SYS_FAILURE_EN": 0, "RTL_RETURN_ALT": 4.5}
    with start_sitl(params_path=params) as sitl, connect(sitl.pymavlink_url, sysid=sitl.sysid) as v:
        assert v.param_get("SYS_FAILURE_EN") == 0
        assert v.param_get("RTL_RETURN_ALT") == 4.5
    params.write_bytes(b"\x00{not json")
    with start_sitl(params_path=params) as sitl, connect(sitl.pymavlink_url, sysid=sitl.sysid) as v:
        assert v.param_get("SYS_FAILURE_EN") == 1  # the default again
        assert "parameters:" in sitl.output()
    assert list(tmp_path.glob("params.json.corrupt-*"))


def send_position_setpoint(v, target: tuple[float, float, float]) -> None:
    """One SET_POSITION_TARGET_LOCAL_NED, position only (north, east, down, m)."""
    v.conn.mav.set_position_target_local_ned_send(0, v.sysid, 1, M.MAV_FRAME_LOCAL_NED, 0x0DF8, *target,
                                                  0, 0, 0, 0, 0, 0, 0, 0)


def fly_offboard_to(v, target: tuple[float, float, float], tolerance_m: float, timeout_s: float = 20.0) -> None:
    """Stream position setpoints (20 Hz) until the vehicle is within tolerance_m of target (local NED, m)."""
    deadline = time.monotonic() + timeout_s
    while math.dist(v.position_ned(), target) > tolerance_m:
        assert time.monotonic() < deadline, v.position_ned()
        send_position_setpoint(v, target)
        v.pump(0.05)


# COM_OF_LOSS_T (wall clock) in the MAVLink flights: a test process starved for 1 s (PX4's default) on a loaded
# 2-core machine would trip it while still streaming; the timing itself is unit-tested (tests/test_failsafe.py).
OFFBOARD_LOSS_S = 3.0


def test_offboard_and_its_loss_then_data_link_loss_failsafes():
    """Offboard entry needs a setpoint; losing the setpoints (COM_OF_LOSS_T, wall clock) holds position; losing
    the GCS heartbeat (COM_DL_LOSS_T, wall clock) runs NAV_DLL_ACT, here land."""
    with start_sitl(speed="2") as sitl, connect(sitl.pymavlink_url, sysid=sitl.sysid) as v:
        v.param_set("NAV_DLL_ACT", 3)  # land
        v.param_set("COM_DL_LOSS_T", 5)
        v.param_set("COM_OF_LOSS_T", OFFBOARD_LOSS_S)
        v.arm()
        v.takeoff(1.5)
        v.wait_height(1.5, 0.1, 30)
        with pytest.raises(VehicleError, match="DENIED"):
            v.set_mode(Px4Mode.OFFBOARD)  # no setpoint yet
        target = (1.0, -0.5, -1.8)  # north, east, down (m)

        send_position_setpoint(v, target)
        v.set_mode(Px4Mode.OFFBOARD)
        fly_offboard_to(v, target, 0.1)
        v.wait(lambda: v.mode == "OFFBOARD", 1.5, "HEARTBEAT (1 Hz) to show OFFBOARD")
        v.wait(lambda: v.mode == "LOITER", OFFBOARD_LOSS_S + 5.0, "the offboard-loss failsafe to hold")  # stopped
        assert any("offboard setpoints lost" in t for _, _, t in v.statustexts)
        v.heartbeats = False  # the ground station goes silent
        silent = v.last_heartbeat_s  # wall time of its last heartbeat
        v.wait(lambda: v.mode == "LAND", 10.0, "the data-link-loss failsafe to land")
        # Wall clock, at --speed 2: COM_DL_LOSS_T after the last heartbeat, seen in the vehicle's next (1 Hz) one.
        assert 5.0 <= time.monotonic() - silent <= 7.5  # 1.5 s for that heartbeat and a loaded machine
        v.wait_disarmed(60)


def test_offboard_attitude_target_then_position_setpoints_then_its_loss():
    """SET_ATTITUDE_TARGET: a refused one says why; a stream enters OFFBOARD, and 5 deg nose down at hover thrust
    flies north; position setpoints take over and stop the vehicle; an attitude stream that stops is a setpoint
    loss (COM_OF_LOSS_T)."""
    airframe = load_airframe("mueller2014")
    hover = airframe.weight_n / (ROTOR_COUNT * airframe.thrust_max_n)  # normalised thrust
    nose_down = [math.cos(math.radians(-2.5)), 0.0, math.sin(math.radians(-2.5)), 0.0]  # pitch -5 deg, FRD/NED
    with start_sitl(speed="2") as sitl, connect(sitl.pymavlink_url, sysid=sitl.sysid) as v:
        v.param_set("COM_OF_LOSS_T", OFFBOARD_LOSS_S)
        v.arm()
        v.takeoff(1.5)
        v.wait_height(1.5, 0.1, 30)
        v.wait(lambda: v.mode != "TAKEOFF", 30.0, "the take-off to end")  # OFFBOARD is entered from a hold

        def attitude(q: list[float], thrust: float = hover) -> None:
            v.conn.mav.set_attitude_target_send(0, v.sysid, 1, 0b111, q, 0, 0, 0, thrust)  # body rates ignored

        def stream(send, seconds: float, also=lambda: True) -> None:
            """send() at about 20 Hz for `seconds` of vehicle time, and on until also() (at most 10 s of wall clock)."""
            until, give_up = v.time_s + seconds, time.monotonic() + 10.0
            while (v.time_s < until or not also()) and time.monotonic() < give_up:
                send()
                v.pump(0.05)

        attitude([2.0, 0.0, 0.0, 0.0])
        v.wait(lambda: any("attitude refused" in t for _, _, t in v.statustexts), 3.0,
               "a STATUSTEXT refusing the quaternion of norm 2")
        attitude(nose_down)
        v.set_mode(Px4Mode.OFFBOARD)
        # 2 s of vehicle time is 1 s of wall clock at speed 2: stream on until the next HEARTBEAT (1 Hz of wall clock)
        # has told the mode, or the one sent before the switch may be the last one read.
        stream(lambda: attitude(nose_down), 2.0, also=lambda: v.mode == "OFFBOARD")
        assert v.mode == "OFFBOARD", v.statustexts
        assert v.latest["LOCAL_POSITION_NED"].vx > 0.8, v.latest["LOCAL_POSITION_NED"]  # g tan 5 deg for 2 s: 1.7
        north, east, down = v.position_ned()
        fly_offboard_to(v, (north + 1.0, east, down), 0.15)
        assert v.mode == "OFFBOARD"
        stream(lambda: attitude([1.0, 0.0, 0.0, 0.0]), 0.5)  # level at hover thrust, then silence
        v.wait(lambda: v.mode == "LOITER", OFFBOARD_LOSS_S + 5.0, "the offboard-loss failsafe to hold")
        assert any("offboard setpoints lost" in t for _, _, t in v.statustexts)


# The tests of the module's instance on the ground (conftest.ground_sitl) last: it starts at the first of them and
# stops with the module, so it does not idle through the tests above, which start instances of their own or none.
def test_identity_and_heartbeat(vehicle, ground_sitl):
    # Until the flight controller's first tick reaches the endpoint the heartbeat says BOOT, as PX4's does while it
    # starts (on a loaded machine a freshly started instance shows it for a beat); then STANDBY on the ground.
    vehicle.wait(lambda: vehicle.latest["HEARTBEAT"].system_status != M.MAV_STATE_BOOT, 30.0, "a heartbeat past BOOT")
    hb = vehicle.latest["HEARTBEAT"]
    assert vehicle.sysid == ground_sitl.sysid
    assert hb.get_srcComponent() == 1
    assert (hb.type, hb.autopilot) == (M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_PX4)
    assert hb.base_mode & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED and not vehicle.armed
    assert hb.system_status == M.MAV_STATE_STANDBY
    assert (hb.custom_mode >> 16) & 0xFF == 4  # PX4 AUTO main mode (Hold) on the ground


def test_default_streams_and_rates(vehicle):
    vehicle.wait_message("LOCAL_POSITION_NED", 5.0)
    counts: dict[str, int] = {}
    vehicle.on_message = lambda m: counts.__setitem__(m.get_type(), counts.get(m.get_type(), 0) + 1)
    start = vehicle.time_s
    vehicle.wait(lambda: vehicle.time_s - start >= 2.0, 10.0, "2 s of vehicle time")
    vehicle.on_message = None
    span = vehicle.time_s - start
    for name, least_hz in (("ATTITUDE", 20), ("ATTITUDE_QUATERNION", 20), ("LOCAL_POSITION_NED", 10),
                           ("GLOBAL_POSITION_INT", 10), ("GPS_RAW_INT", 4), ("SYS_STATUS", 1),
                           ("EXTENDED_SYS_STATE", 1), ("SERVO_OUTPUT_RAW", 1), ("VFR_HUD", 1)):
        assert counts.get(name, 0) / span >= least_hz * 0.9, (name, counts.get(name, 0), span)
    for name in ("HEARTBEAT", "HOME_POSITION", "BATTERY_STATUS", "SYSTEM_TIME", "MISSION_CURRENT"):
        assert counts.get(name, 0) >= 1 or name in vehicle.latest, name
    gps = vehicle.latest["GPS_RAW_INT"]
    assert gps.fix_type == 3
    sys_status = vehicle.latest["SYS_STATUS"]
    needed = M.MAV_SYS_STATUS_SENSOR_3D_GYRO | M.MAV_SYS_STATUS_SENSOR_3D_ACCEL | M.MAV_SYS_STATUS_SENSOR_GPS
    assert sys_status.onboard_control_sensors_health & needed == needed
    assert sys_status.onboard_control_sensors_health & M.MAV_SYS_STATUS_PREARM_CHECK  # armable on the ground
    assert vehicle.latest["EXTENDED_SYS_STATE"].landed_state == M.MAV_LANDED_STATE_ON_GROUND


def test_every_listed_command_is_acknowledged_in_time(vehicle):
    nan = math.nan
    commands = [
        (M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION),
        (M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_HOME_POSITION),
        (M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE),
        (M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, 1),
        (M.MAV_CMD_GET_HOME_POSITION,),
        (M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_HIGHRES_IMU, 100000),
        (M.MAV_CMD_GET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ATTITUDE),
        (M.MAV_CMD_DO_SET_MODE, 1, 4, 3),
        (M.MAV_CMD_DO_CHANGE_SPEED, 1, 2.0, -1),
        (M.MAV_CMD_NAV_TAKEOFF, nan, nan, nan, nan, nan, nan, nan),  # disarmed: denied, but answered
        (M.MAV_CMD_NAV_LAND,),
        (M.MAV_CMD_NAV_RETURN_TO_LAUNCH,),
        (M.MAV_CMD_MISSION_START, 0, 0),
        (M.MAV_CMD_INJECT_FAILURE, 101, 1, 4),  # on the ground: denied, but answered
        (M.MAV_CMD_DO_FLIGHTTERMINATION, 0),
        (M.MAV_CMD_COMPONENT_ARM_DISARM, 0),
    ]
    for command, *params in commands:
        result, delay = timed_ack(vehicle, command, *params)
        assert delay <= ACK_LIMIT_S, (command, delay)
        assert result in (M.MAV_RESULT_ACCEPTED, M.MAV_RESULT_DENIED), (command, result)
    assert vehicle.latest["AUTOPILOT_VERSION"].capabilities & M.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    imu = vehicle.wait_message("HIGHRES_IMU", 2.0)  # asked for at 10 Hz above; standing on the ground, FRD:
    assert imu.zacc == pytest.approx(-9.81, abs=0.5) and abs(imu.xacc) < 0.5  # specific force, -g on z as PX4
    assert vehicle.latest["MESSAGE_INTERVAL"].interval_us == 20000  # ATTITUDE at 50 Hz
    for unknown in (31000, M.MAV_CMD_DO_SET_SERVO, M.MAV_CMD_PREFLIGHT_CALIBRATION):
        result, delay = timed_ack(vehicle, unknown, 1, 2, 3)
        assert result == M.MAV_RESULT_UNSUPPORTED and delay <= ACK_LIMIT_S
    # Injection on the ground is refused with a reason; an unknown failure unit is unsupported.
    assert timed_ack(vehicle, M.MAV_CMD_INJECT_FAILURE, 101, 1, 4)[0] == M.MAV_RESULT_DENIED
    assert timed_ack(vehicle, M.MAV_CMD_INJECT_FAILURE, 3, 1, 1)[0] == M.MAV_RESULT_UNSUPPORTED


def test_ground_truth_on_request(vehicle):
    """HIL_STATE_QUATERNION is the physics' truth (no sensor noise): standing level on the ground at home."""
    result, delay = timed_ack(vehicle, M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_HIL_STATE_QUATERNION)
    assert result == M.MAV_RESULT_ACCEPTED and delay <= ACK_LIMIT_S
    truth = vehicle.latest["HIL_STATE_QUATERNION"]  # (sent before the ACK)
    estimate = vehicle.wait_message("GLOBAL_POSITION_INT", 2.0)
    assert abs(truth.lat - estimate.lat) < 100 and abs(truth.lon - estimate.lon) < 100  # 1e-7 deg: about 1 m
    assert truth.attitude_quaternion[0] == pytest.approx(1.0, abs=1e-6)  # level, facing north: no noise
    assert (truth.xacc, truth.yacc, truth.zacc) == (0, 0, -1000)  # mG, FRD: the specific force of standing
    assert (truth.vx, truth.vy, truth.vz) == (0, 0, 0)


def test_parameters_list_read_set_and_refusals(vehicle):
    got: dict[str, object] = {}
    vehicle.on_message = lambda m: got.__setitem__(m.param_id, m) if m.get_type() == "PARAM_VALUE" else None
    vehicle.conn.mav.param_request_list_send(vehicle.sysid, 1)
    vehicle.wait(lambda: got and len(got) == next(iter(got.values())).param_count, 5.0, "the parameter list")
    vehicle.on_message = None
    assert {"SYS_FAILURE_EN", "MIS_TAKEOFF_ALT", "RTL_RETURN_ALT", "MPC_XY_CRUISE", "COM_DISARM_LAND",
            "NAV_DLL_ACT", "COM_OF_LOSS_T"} <= set(got)
    assert sorted(m.param_index for m in got.values()) == list(range(len(got)))
    assert got["SYS_FAILURE_EN"].param_type == M.MAV_PARAM_TYPE_INT32
    assert vehicle.param_set("MIS_TAKEOFF_ALT", 3.25) == 3.25
    assert vehicle.param_get("MIS_TAKEOFF_ALT") == 3.25
    assert vehicle.param_set("COM_DL_LOSS_T", 12) == 12  # INT32, bytewise
    # Refused values leave the parameter as it was and say why.
    for bad in (math.nan, math.inf, 1e6):
        assert vehicle.param_set("MIS_TAKEOFF_ALT", bad) == 3.25
    assert any("MIS_TAKEOFF_ALT" in text for _, _, text in vehicle.statustexts)
    vehicle.param_set("MIS_TAKEOFF_ALT", 2.0)
    vehicle.param_set("COM_DL_LOSS_T", 10)


def test_bad_input_is_dropped_and_counted(vehicle, ground_sitl):
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    target = ("127.0.0.1", 14580 + ground_sitl.instance)
    valid = vehicle.conn.mav.command_long_encode(vehicle.sysid, 1, M.MAV_CMD_REQUEST_MESSAGE, 0,
                                                 M.MAVLINK_MSG_ID_AUTOPILOT_VERSION, 0, 0, 0, 0, 0, 0)
    frame = valid.pack(vehicle.conn.mav)
    bad_crc = frame[:-2] + bytes([frame[-2] ^ 0xFF, frame[-1]])
    other = vehicle.conn.mav.command_long_encode(99, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
    for payload in (b"\x00" * 10, b"\xfd" + bytes(range(255)), bad_crc, frame[: len(frame) // 2],
                    b"\xfe\x09garbage", other.pack(vehicle.conn.mav)):
        for _ in range(50):
            sock.sendto(payload, target)
    sock.close()
    # Still answering, still streaming, not armed by the other system's command.
    result, delay = timed_ack(vehicle, M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    assert result == M.MAV_RESULT_ACCEPTED and delay <= ACK_LIMIT_S
    vehicle.pump(0.5)
    assert not vehicle.armed
    # NaN / inf setpoints are refused with a STATUSTEXT, not followed.
    vehicle.conn.mav.set_position_target_local_ned_send(0, vehicle.sysid, 1, M.MAV_FRAME_LOCAL_NED, 0x0DF8,
                                                        math.nan, 0, -2, 0, 0, 0, 0, 0, 0, 0, 0)
    vehicle.wait(lambda: any("setpoint refused" in t for _, _, t in vehicle.statustexts), 3.0,
                 "a STATUSTEXT refusing the NaN setpoint")


def test_ping_and_timesync_are_answered(vehicle):
    vehicle.conn.mav.ping_send(123456, 7, 0, 0)
    pong = vehicle.wait_message("PING", 2.0, lambda m: m.seq == 7)
    assert pong.time_usec == 123456 and pong.target_system == 255
    vehicle.conn.mav.timesync_send(0, 987654321)
    sync = vehicle.wait_message("TIMESYNC", 2.0, lambda m: m.ts1 == 987654321)
    assert sync.tc1 > 0
