"""Telemetry: the messages fcsim streams, built from a VehicleState, and the table of their rates.

Frames at this edge: NED (north, east, down) and body FRD, as MAVLink wants; the local origin is the boot position
on the ground (z = 0 standing there; it does not move when home does, at each arming); the global position is that
origin's latitude/longitude/altitude (--home) plus the offset.
time_boot_ms is sim time. Streams run on sim time, so at --speed N they come N times as often per wall second.
"""

from __future__ import annotations

import math
import struct
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from firmware_py.airframe import GRAVITY
from firmware_py.commander import FlightMode
from firmware_py.mavlink.bridge import VehicleState
from firmware_py.mavlink.geo import Home, global_from_world
from firmware_py.mavlink.link import mavlink
from firmware_py.mavlink.px4_modes import Px4Mode
from firmware_py.supervisor import Configuration

S = mavlink  # the MAVLink common dialect: S.MAV_RESULT_ACCEPTED, S.MAVLink_heartbeat_message, ...

# MAV_SYS_STATUS_SENSOR bits fcsim reports (present = enabled; healthy unless a failure clears them).
SENSORS = (S.MAV_SYS_STATUS_SENSOR_3D_GYRO | S.MAV_SYS_STATUS_SENSOR_3D_ACCEL | S.MAV_SYS_STATUS_SENSOR_3D_MAG
           | S.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE | S.MAV_SYS_STATUS_SENSOR_GPS
           | S.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL | S.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
           | S.MAV_SYS_STATUS_SENSOR_YAW_POSITION | S.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
           | S.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL | S.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
           | S.MAV_SYS_STATUS_AHRS | S.MAV_SYS_STATUS_SENSOR_BATTERY | S.MAV_SYS_STATUS_PREARM_CHECK)
LOST_WITH_A_ROTOR = S.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS | S.MAV_SYS_STATUS_SENSOR_YAW_POSITION

# Default streams: message name -> rate (Hz of sim time). HEARTBEAT is separate: 1 Hz of wall time, always.
DEFAULT_RATES_HZ: dict[str, float] = {
    "SYS_STATUS": 2.0,
    "ATTITUDE": 50.0,
    "ATTITUDE_QUATERNION": 50.0,
    "LOCAL_POSITION_NED": 30.0,
    "GLOBAL_POSITION_INT": 30.0,
    "GPS_RAW_INT": 5.0,
    "HOME_POSITION": 0.5,
    "EXTENDED_SYS_STATE": 5.0,
    "BATTERY_STATUS": 1.0,
    "SERVO_OUTPUT_RAW": 10.0,
    "ESC_STATUS": 10.0,
    "SYSTEM_TIME": 1.0,
    "VFR_HUD": 4.0,
    "MISSION_CURRENT": 1.0,
    "POSITION_TARGET_LOCAL_NED": 10.0,
    "NAMED_VALUE_FLOAT": 20.0,
}
EFFECTIVENESS_SLOT_MS = 50  # NAMED_VALUE_FLOAT names rotor (time_boot_ms // 50) % 4 + 1: each rotor at 5 Hz

PWM_MIN, PWM_MAX = 1000, 2000
BATTERY_VOLTAGE_V = 12.6  # SITL battery: full and constant


@dataclass
class TelemetryContext:
    """What a message builder needs beside the vehicle state."""

    home: Home
    mission_total: Callable[[], int]


def ned(world: np.ndarray) -> tuple[float, float, float]:
    return float(world[0]), float(-world[1]), float(-world[2])


def local_ned(state: VehicleState, world: np.ndarray) -> tuple[float, float, float]:
    """A world position as local NED (m) about the fixed local origin: where the vehicle stood at boot, on the
    ground (PX4's EKF origin). Home (where it armed) may move; this origin does not."""
    return float(world[0]), float(-world[1]), float(-(world[2] - state.ground_z_m))


def quat_ned_frd(q_world_flu: np.ndarray) -> tuple[float, float, float, float]:
    """Body FLU -> world (x north, y west, z up) quaternion as body FRD -> NED (conjugation by 180 deg about x)."""
    w, x, y, z = (float(c) for c in q_world_flu)
    return w, x, -y, -z


def euler(q: tuple[float, float, float, float]) -> tuple[float, float, float]:
    """Roll, pitch, yaw (rad, ZYX) of a body FRD -> NED quaternion."""
    w, x, y, z = q
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return roll, pitch, yaw


def frd(rate_flu: np.ndarray) -> tuple[float, float, float]:
    return float(rate_flu[0]), float(-rate_flu[1]), float(-rate_flu[2])


def boot_ms(state: VehicleState) -> int:
    return int(state.time_s * 1e3) & 0xFFFFFFFF


def system_status(state: VehicleState) -> int:
    if state.configuration is Configuration.UNCONTROLLABLE:
        return S.MAV_STATE_EMERGENCY
    if state.failed_rotors:
        return S.MAV_STATE_CRITICAL
    return S.MAV_STATE_ACTIVE if state.actuators.flying else S.MAV_STATE_STANDBY


def heartbeat(state: VehicleState | None, ctx: TelemetryContext) -> S.MAVLink_message:
    base = S.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    if state is None:  # before the first tick
        return S.MAVLink_heartbeat_message(S.MAV_TYPE_QUADROTOR, S.MAV_AUTOPILOT_PX4, base,
                                           Px4Mode.LOITER.custom_mode, S.MAV_STATE_BOOT, 3)
    mode = state.px4_mode
    if state.armed:
        base |= S.MAV_MODE_FLAG_SAFETY_ARMED
    base |= S.MAV_MODE_FLAG_STABILIZE_ENABLED | S.MAV_MODE_FLAG_GUIDED_ENABLED
    if mode in (Px4Mode.MISSION, Px4Mode.TAKEOFF, Px4Mode.LOITER, Px4Mode.RTL, Px4Mode.LAND):
        base |= S.MAV_MODE_FLAG_AUTO_ENABLED
    return S.MAVLink_heartbeat_message(S.MAV_TYPE_QUADROTOR, S.MAV_AUTOPILOT_PX4, base, mode.custom_mode,
                                       system_status(state), 3)


def sys_status(state: VehicleState, ctx: TelemetryContext) -> S.MAVLink_message:
    health = SENSORS
    if state.failed_rotors:
        health &= ~LOST_WITH_A_ROTOR
    if not state.prearm_ok:
        health &= ~S.MAV_SYS_STATUS_PREARM_CHECK
    return S.MAVLink_sys_status_message(SENSORS, SENSORS, health, 200, int(BATTERY_VOLTAGE_V * 1000), -1, 100,
                                        0, 0, 0, 0, 0, 0)


def attitude(state: VehicleState, ctx: TelemetryContext) -> S.MAVLink_message:
    roll, pitch, yaw = euler(quat_ned_frd(state.sensor.attitude))
    p, q, r = frd(state.sensor.angular_rate_rad_s)
    return S.MAVLink_attitude_message(boot_ms(state), roll, pitch, yaw, p, q, r)


def attitude_quaternion(state: VehicleState, ctx: TelemetryContext) -> S.MAVLink_message:
    q = quat_ned_frd(state.sensor.attitude)
    p, qq, r = frd(state.sensor.angular_rate_rad_s)
    return S.MAVLink_attitude_quaternion_message(boot_ms(state), *q, p, qq, r, [0.0, 0.0, 0.0, 0.0])


def local_position_ned(state: VehicleState, ctx: TelemetryContext) -> S.MAVLink_message:
    x, y, z = local_ned(state, state.sensor.position_m)
    vx, vy, vz = ned(state.sensor.velocity_m_s)
    return S.MAVLink_local_position_ned_message(boot_ms(state), x, y, z, vx, vy, vz)


def _global(state: VehicleState, ctx: TelemetryContext, position_m: np.ndarray | None = None
            ) -> tuple[int, int, int, int]:
    """(lat 1e-7 deg, lon 1e-7 deg, alt mm AMSL, height mm above the ground) of position_m (world m; default the
    estimate)."""
    rel = (state.sensor.position_m if position_m is None else position_m) - np.array([0.0, 0.0, state.ground_z_m])
    lat, lon, alt = global_from_world(ctx.home, rel)
    return int(round(lat * 1e7)), int(round(lon * 1e7)), int(round(alt * 1e3)), int(round(rel[2] * 1e3))


def _heading_cdeg(state: VehicleState) -> int:
    yaw = euler(quat_ned_frd(state.sensor.attitude))[2]
    return int(round(math.degrees(yaw) % 360.0 * 100)) % 36000


def global_position_int(state: VehicleState, ctx: TelemetryContext) -> S.MAVLink_message:
    lat, lon, alt, rel = _global(state, ctx)
    vx, vy, vz = ned(state.sensor.velocity_m_s)
    return S.MAVLink_global_position_int_message(boot_ms(state), lat, lon, alt, rel, int(vx * 100), int(vy * 100),
                                                 int(vz * 100), _heading_cdeg(state))


def gps_raw_int(state: VehicleState, ctx: TelemetryContext) -> S.MAVLink_message:
    lat, lon, alt, _ = _global(state, ctx)
    v = state.sensor.velocity_m_s
    ground_speed = math.hypot(v[0], v[1])
    cog = int(round(math.degrees(math.atan2(-v[1], v[0])) % 360.0 * 100)) % 36000
    return S.MAVLink_gps_raw_int_message(int(state.time_s * 1e6), S.GPS_FIX_TYPE_3D_FIX, lat, lon, alt, 80, 120,
                                         int(ground_speed * 100), cog, 12)


def home_position(state: VehicleState, ctx: TelemetryContext) -> S.MAVLink_message:
    lat, lon, alt = global_from_world(ctx.home, state.home - np.array([0.0, 0.0, state.ground_z_m]))
    x, y, z = local_ned(state, state.home)
    return S.MAVLink_home_position_message(int(round(lat * 1e7)), int(round(lon * 1e7)), int(round(alt * 1e3)),
                                           x, y, z, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, int(state.time_s * 1e6))


def extended_sys_state(state: VehicleState, ctx: TelemetryContext) -> S.MAVLink_message:
    return S.MAVLink_extended_sys_state_message(S.MAV_VTOL_STATE_UNDEFINED, state.landed_state.value)


def battery_status(state: VehicleState, ctx: TelemetryContext) -> S.MAVLink_message:
    cells = [4200, 4200, 4200] + [65535] * 7
    return S.MAVLink_battery_status_message(0, S.MAV_BATTERY_FUNCTION_ALL, S.MAV_BATTERY_TYPE_LIPO, 2500, cells,
                                            -1, -1, -1, 100)


def pwm(state: VehicleState) -> list[int]:
    """Rotor commands as PWM: 1000 stopped .. 2000 at the airframe's thrust limit (linear in thrust)."""
    out = []
    for f in state.actuators.thrust_cmd_n:
        out.append(int(round(PWM_MIN + (PWM_MAX - PWM_MIN) * min(max(float(f) / state.thrust_max_n, 0.0), 1.0))))
    return out


def servo_output_raw(state: VehicleState, ctx: TelemetryContext) -> S.MAVLink_message:
    p = pwm(state) if state.armed else [PWM_MIN] * 4
    return S.MAVLink_servo_output_raw_message(int(state.time_s * 1e6) & 0xFFFFFFFF, 0, *p, 0, 0, 0, 0)


def actuator_output_status(state: VehicleState, ctx: TelemetryContext) -> S.MAVLink_message:
    values = [float(f) / state.thrust_max_n for f in state.actuators.thrust_cmd_n] + [0.0] * 28
    return S.MAVLink_actuator_output_status_message(int(state.time_s * 1e6), 4, values)


def esc_status(state: VehicleState, ctx: TelemetryContext) -> S.MAVLink_message:
    rpm = [0 if (i + 1) in state.failed_rotors else int(w * 60 / (2 * math.pi))
           for i, w in enumerate(state.sensor.rotor_speed_rad_s)]
    current = [0.0 if (i + 1) in state.failed_rotors else 1.5 * float(f)
               for i, f in enumerate(state.actuators.thrust_cmd_n)]
    return EscStatus(0, int(state.time_s * 1e6), rpm, [BATTERY_VOLTAGE_V] * 4, current)


def named_value_float(state: VehicleState, ctx: TelemetryContext) -> S.MAVLink_message:
    """The flight controller's estimate of one rotor's effectiveness, "LAMHAT1" .. "LAMHAT4" in turn: the rotor is
    (time_boot_ms // EFFECTIVENESS_SLOT_MS) % 4 + 1, so at the default 20 Hz each rotor's comes at 5 Hz."""
    ms = boot_ms(state)
    rotor = (ms // EFFECTIVENESS_SLOT_MS) % 4 + 1
    return S.MAVLink_named_value_float_message(ms, f"LAMHAT{rotor}".encode(), state.effectiveness[rotor - 1])


def system_time(state: VehicleState, ctx: TelemetryContext) -> S.MAVLink_message:
    return S.MAVLink_system_time_message(int(time.time() * 1e6), boot_ms(state))


def vfr_hud(state: VehicleState, ctx: TelemetryContext) -> S.MAVLink_message:
    v = state.sensor.velocity_m_s
    speed = math.hypot(v[0], v[1])
    throttle = int(100 * float(np.mean(state.actuators.thrust_cmd_n)) / state.thrust_max_n)
    height = float(state.sensor.position_m[2] - state.ground_z_m)
    return S.MAVLink_vfr_hud_message(speed, speed, _heading_cdeg(state) // 100, throttle, height, float(v[2]))


def mission_current(state: VehicleState, ctx: TelemetryContext) -> S.MAVLink_message:
    total = ctx.mission_total()
    if total == 0:
        mission_state = S.MISSION_STATE_NO_MISSION
    elif state.mode is FlightMode.MISSION:
        mission_state = S.MISSION_STATE_ACTIVE
    elif state.mission_seq >= total:
        mission_state = S.MISSION_STATE_COMPLETE
    else:
        mission_state = S.MISSION_STATE_NOT_STARTED if state.mission_seq <= 0 else S.MISSION_STATE_PAUSED
    seq = max(0, min(state.mission_seq, total))
    mode = 1 if state.mode is FlightMode.MISSION else 0
    return S.MAVLink_mission_current_message(seq, total or 0xFFFF, mission_state, mode)  # empty: UINT16_MAX (PX4)


def position_target_local_ned(state: VehicleState, ctx: TelemetryContext) -> S.MAVLink_message:
    x, y, z = local_ned(state, state.target)
    return S.MAVLink_position_target_local_ned_message(boot_ms(state), S.MAV_FRAME_LOCAL_NED, 0x0DF8, x, y, z,
                                                       0, 0, 0, 0, 0, 0, 0, 0)


def highres_imu(state: VehicleState, ctx: TelemetryContext) -> S.MAVLink_message:
    ax, ay, az = frd(state.sensor.specific_force_m_s2)
    p, q, r = frd(state.sensor.angular_rate_rad_s)
    # The accelerometer reads specific force (+g up at rest, FLU); in FRD that is about -g on z, as PX4 reports.
    return S.MAVLink_highres_imu_message(int(state.time_s * 1e6), ax, ay, az, p, q, r, 0.2, 0.0, 0.4,
                                         1013.25, 0.0, 0.0, 25.0, 0x1FFF, 0)


def hil_state_quaternion(state: VehicleState, ctx: TelemetryContext) -> S.MAVLink_message | None:
    """Ground truth from the physics process (no sensor noise), as PX4 SITL streams it from its simulator; None
    until a TRUTH frame has come. Accelerations in mG (specific force, FRD: about -1000 on z at rest)."""
    truth = state.truth
    if truth is None:
        return None
    p, q, r = frd(truth.angular_rate_rad_s)
    lat, lon, alt, _ = _global(state, ctx, truth.position_m)
    vx, vy, vz = (_int16(100 * v) for v in ned(truth.velocity_m_s))
    # mG: thousandths of the simulated world's g (MAVLink means standard gravity, 9.80665: 0.03 % apart).
    ax, ay, az = (_int16(v * 1000 / GRAVITY) for v in frd(truth.specific_force_m_s2))
    speed = min(int(round(100 * float(np.linalg.norm(truth.velocity_m_s)))), 65535)
    return S.MAVLink_hil_state_quaternion_message(int(truth.time_s * 1e6), list(quat_ned_frd(truth.attitude)), p, q,
                                                  r, lat, lon, alt, vx, vy, vz, speed, speed, ax, ay, az)


def _int16(x: float) -> int:
    return max(-32768, min(32767, int(round(x))))


BUILDERS: dict[str, Callable[[VehicleState, TelemetryContext], S.MAVLink_message | None]] = {
    "SYS_STATUS": sys_status,
    "ATTITUDE": attitude,
    "ATTITUDE_QUATERNION": attitude_quaternion,
    "LOCAL_POSITION_NED": local_position_ned,
    "GLOBAL_POSITION_INT": global_position_int,
    "GPS_RAW_INT": gps_raw_int,
    "HOME_POSITION": home_position,
    "EXTENDED_SYS_STATE": extended_sys_state,
    "BATTERY_STATUS": battery_status,
    "SERVO_OUTPUT_RAW": servo_output_raw,
    "ACTUATOR_OUTPUT_STATUS": actuator_output_status,
    "ESC_STATUS": esc_status,
    "NAMED_VALUE_FLOAT": named_value_float,
    "SYSTEM_TIME": system_time,
    "VFR_HUD": vfr_hud,
    "MISSION_CURRENT": mission_current,
    "POSITION_TARGET_LOCAL_NED": position_target_local_ned,
    "HIGHRES_IMU": highres_imu,
    "HIL_STATE_QUATERNION": hil_state_quaternion,
}


class EscStatus(S.MAVLink_message):
    """ESC_STATUS (291): pymavlink 2.4.50's common dialect predates it, so it is defined here from common.xml
    (fields in wire order: time_usec uint64, rpm int32[4], voltage float[4], current float[4], index uint8), as
    mavgen generates it. A pymavlink client decodes it after `dialect.mavlink_map[291] = EscStatus`."""

    id = 291
    msgname = "ESC_STATUS"
    fieldnames = ["index", "time_usec", "rpm", "voltage", "current"]
    ordered_fieldnames = ["time_usec", "rpm", "voltage", "current", "index"]
    fieldtypes = ["uint8_t", "uint64_t", "int32_t", "float", "float"]
    fielddisplays_by_name: dict[str, str] = {}
    fieldenums_by_name: dict[str, str] = {}
    fieldunits_by_name = {"time_usec": "us", "rpm": "rpm", "voltage": "V", "current": "A"}
    native_format = bytearray(b"<QiffB")
    orders = [4, 0, 1, 2, 3]
    lengths = [1, 4, 4, 4, 1]
    array_lengths = [0, 4, 4, 4, 0]
    crc_extra = 10
    unpacker = struct.Struct("<Q4i4f4fB")
    instance_field = None
    instance_offset = -1

    def __init__(self, index: int, time_usec: int, rpm: list[int], voltage: list[float], current: list[float]):
        S.MAVLink_message.__init__(self, EscStatus.id, EscStatus.msgname)
        self._fieldnames = EscStatus.fieldnames
        self._instance_field = None
        self._instance_offset = -1
        self.index, self.time_usec, self.rpm, self.voltage, self.current = index, time_usec, rpm, voltage, current

    def pack(self, mav, force_mavlink1: bool = False) -> bytes:
        return self._pack(mav, self.crc_extra, self.unpacker.pack(self.time_usec, *self.rpm, *self.voltage,
                                                                   *self.current, self.index),
                          force_mavlink1=force_mavlink1)


MESSAGE_IDS: dict[str, int] = {name: getattr(S, f"MAVLINK_MSG_ID_{name}", 0) for name in BUILDERS}
MESSAGE_IDS["ESC_STATUS"] = EscStatus.id
NAMES_BY_ID: dict[int, str] = {v: k for k, v in MESSAGE_IDS.items()}
