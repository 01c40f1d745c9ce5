"""Frames exchanged between the physics process and the flight controller.

World frame W: x north, y west, z up (gravity -g e3). Body frame B: FLU, origin at the centre of mass.
Quaternions are (w, x, y, z), body -> world. MAVLink's NED/FRD appear only at the MAVLink edge
(both are W/B rotated by 180 degrees about x).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

CONTROL_RATE_HZ = 500  # the flight controller's loop: one sensor frame in, one actuator frame out per tick


@dataclass
class SensorFrame:
    """What the flight controller sees at one tick (noisy, as from an EKF and IMU)."""

    seq: int  # tick counter
    time_s: float  # sim time, s
    position_m: np.ndarray  # (3,) m, world
    velocity_m_s: np.ndarray  # (3,) m/s, world
    attitude: np.ndarray  # (4,) quaternion (w, x, y, z), body -> world
    angular_rate_rad_s: np.ndarray  # (3,) rad/s, body (gyro)
    specific_force_m_s2: np.ndarray  # (3,) m/s^2, body (accelerometer)
    rotor_speed_rad_s: np.ndarray  # (4,) rad/s, |Omega_i| from ESC telemetry


@dataclass(frozen=True)
class TruthFrame:
    """The simulator's true state at one tick, without sensor noise: for logs, tests and ground-truth telemetry
    (MAVLink HIL_STATE_QUATERNION), never for control. Same frames and units as SensorFrame.

    Frozen: the fields cannot be rebound; the arrays themselves stay ordinary (writable) numpy arrays.
    """

    seq: int  # tick counter of the SensorFrame of the same tick
    time_s: float  # sim time, s
    position_m: np.ndarray  # (3,) m, world (x north, y west, z up), centre of mass
    velocity_m_s: np.ndarray  # (3,) m/s, world
    attitude: np.ndarray  # (4,) unit quaternion (w, x, y, z), body FLU -> world
    angular_rate_rad_s: np.ndarray  # (3,) rad/s, body FLU
    specific_force_m_s2: np.ndarray  # (3,) m/s^2, body FLU: what a perfect accelerometer reads (+g on z at rest)
    rotor_speed_rad_s: np.ndarray  # (4,) rad/s, |Omega_i| of rotors 1..4


@dataclass
class ActuatorFrame:
    """The flight controller's rotor commands for one tick, with the status a simulator logs beside them."""

    seq: int  # answers the SensorFrame with this seq
    thrust_cmd_n: np.ndarray = field(default_factory=lambda: np.zeros(4))  # (4,) N per rotor; 0 = stopped
    armed: bool = False
    flying: bool = False  # in a flight mode (taking off, holding, flying to, landing)
    mode: int = 0  # firmware_py.commander.FlightMode code
    configuration: int = 0  # firmware_py.supervisor.Configuration value
    n_body: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, 1.0]))  # desired thrust dir, body
    n_bar: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, 1.0]))  # equilibrium axis, body
    # lambda_hat: each rotor's estimated effectiveness (firmware_py.effectiveness), 0 for a rotor known lost
    effectiveness: np.ndarray = field(default_factory=lambda: np.ones(4))
