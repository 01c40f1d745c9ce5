"""Nominal (four-rotor) attitude and rate control, and the "+" mixer.

Frames: body FLU, world z up; quaternions (w, x, y, z) body -> world. The attitude law is the geometric
one on SO(3): e_R = 1/2 vee(R_d^T R - R^T R_d), tau = I(-k_R e_R - k_w (w - w_d)) + w x I w,
with gains set from a natural frequency and damping so they scale with the airframe's inertia.
The per-tick arithmetic is compiled with numba (small-array numpy calls cost more than the math).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from firmware_py.airframe import Airframe
from firmware_py.jit import njit


@dataclass(frozen=True)
class AttitudeGains:
    natural_frequency_rad_s: float = 18.0  # roll/pitch closed-loop w_n
    damping: float = 0.8
    yaw_natural_frequency_rad_s: float = 4.0
    yaw_damping: float = 0.9
    max_tilt_rad: float = math.radians(40.0)


@njit(cache=True, aot="f8[::1], f8[::1]")
def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


@njit(cache=True, aot="f8[::1]")
def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """Body->world rotation matrix of a unit quaternion (w, x, y, z)."""
    R = np.empty((3, 3))
    quat_to_matrix_into(q, R)
    return R


@njit(cache=True, aot="f8[::1], f8[:, ::1]")
def quat_to_matrix_into(q: np.ndarray, R: np.ndarray) -> None:
    """quat_to_matrix written into R (3, 3) in place: a caller keeping one matrix makes no array per tick."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    R[0, 0] = 1 - 2 * (y * y + z * z)
    R[0, 1] = 2 * (x * y - w * z)
    R[0, 2] = 2 * (x * z + w * y)
    R[1, 0] = 2 * (x * y + w * z)
    R[1, 1] = 1 - 2 * (x * x + z * z)
    R[1, 2] = 2 * (y * z - w * x)
    R[2, 0] = 2 * (x * z - w * y)
    R[2, 1] = 2 * (y * z + w * x)
    R[2, 2] = 1 - 2 * (x * x + y * y)


def yaw_of(R: np.ndarray) -> float:
    """Heading (rad) of body x on the horizontal plane, from world x, counter-clockwise seen from above."""
    return math.atan2(R[1, 0], R[0, 0])


@njit(cache=True)
def desired_rotation(thrust_dir: np.ndarray, yaw: float) -> np.ndarray:
    """Rotation whose body z is thrust_dir (unit, world) and whose heading is yaw (rad)."""
    c = np.array([math.cos(yaw), math.sin(yaw), 0.0])
    b2 = cross(thrust_dir, c)
    n = math.sqrt(b2[0] ** 2 + b2[1] ** 2 + b2[2] ** 2)
    if n > 1e-6:
        b2 = b2 / n
    else:
        b2 = np.array([0.0, 1.0, 0.0])
    b1 = cross(b2, thrust_dir)
    R = np.empty((3, 3))
    for i in range(3):
        R[i, 0] = b1[i]
        R[i, 1] = b2[i]
        R[i, 2] = thrust_dir[i]
    return R


@njit(cache=True)
def limit_tilt(direction: np.ndarray, max_tilt_rad: float) -> np.ndarray:
    """Unit vector along direction, tilted at most max_tilt_rad from world z (and never pointing down)."""
    n = math.sqrt(direction[0] ** 2 + direction[1] ** 2 + direction[2] ** 2)
    d = direction / n
    if d[2] >= math.cos(max_tilt_rad):
        return d
    h = math.hypot(d[0], d[1])
    if h < 1e-9:
        return np.array([0.0, 0.0, 1.0])
    s = math.sin(max_tilt_rad)
    return np.array([d[0] / h * s, d[1] / h * s, math.cos(max_tilt_rad)])


@njit(cache=True)
def _attitude_torque(R, rate, R_des, inertia, k_R, k_w):
    E = R_des.T @ R - R.T @ R_des
    e_R = 0.5 * np.array([E[2, 1], E[0, 2], E[1, 0]])
    alpha = -k_R * e_R - k_w * rate
    return inertia @ alpha + cross(rate, inertia @ rate)


class AttitudeController:
    """Torque demand (N m, body) for a desired thrust direction and heading."""

    def __init__(self, airframe: Airframe, gains: AttitudeGains | None = None) -> None:
        self.airframe = airframe
        self.gains = gains or AttitudeGains()
        self.inertia = np.ascontiguousarray(airframe.inertia_kg_m2, dtype=float)
        g = self.gains
        self.k_R = np.array([g.natural_frequency_rad_s**2] * 2 + [g.yaw_natural_frequency_rad_s**2])
        self.k_w = np.array(
            [2 * g.damping * g.natural_frequency_rad_s] * 2
            + [2 * g.yaw_damping * g.yaw_natural_frequency_rad_s]
        )

    def torque(self, R: np.ndarray, rate: np.ndarray, R_des: np.ndarray) -> np.ndarray:
        """Torque (N m, body) driving R toward R_des; rate in rad/s body."""
        return _attitude_torque(R, rate, R_des, self.inertia, self.k_R, self.k_w)

    def thrusts(self, R: np.ndarray, rate: np.ndarray, force: np.ndarray, yaw: float, mixer: Mixer,
                allocation: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """A nominal tick from the demanded force on: (rotor thrusts F1..F4 in N, the thrust direction flown in
        body axes). The force (N, world) is tilt-limited into the desired body z, flown at heading yaw (rad) by
        `torque`; the total thrust is the force's part along the body z of R (never negative); `mixer` allocates
        it with the rotors' effectiveness `allocation`, at body rate r. One compiled call for what limit_tilt,
        desired_rotation, torque and Mixer.mix do one after the other, with the same result to the bit; new
        arrays each call."""
        thrust, n_body = np.empty(4), np.empty(3)
        _nominal_thrusts(R, rate, force, yaw, self.inertia, self.k_R, self.k_w, self.gains.max_tilt_rad,
                         mixer.constants, allocation, thrust, n_body)
        return thrust, n_body


@njit(cache=True)
def _mix(thrust_n, tx, ty, tz, ell, kd, lo, hi, lam):
    """Rotor commands (N) for total thrust and torques, allocated on the thrust each rotor produces (lam_i times its
    command, lam_i > 0): the limits [lo, hi] of a command are [lam_i lo, lam_i hi] of thrust produced."""
    base = np.array(
        [
            thrust_n / 4 - ty / (2 * ell),
            thrust_n / 4 + tx / (2 * ell),
            thrust_n / 4 + ty / (2 * ell),
            thrust_n / 4 - tx / (2 * ell),
        ]
    )
    yaw = np.array([1.0, -1.0, 1.0, -1.0]) * tz / (4 * kd)
    scale = 1.0
    for i in range(4):
        b, y = base[i], yaw[i]
        low, high = lam[i] * lo, lam[i] * hi
        if y > 0 and b + y > high:
            scale = min(scale, max(0.0, (high - b) / y))
        elif y < 0 and b + y < low:
            scale = min(scale, max(0.0, (low - b) / y))
    out = base + scale * yaw
    for i in range(4):
        out[i] = min(max(out[i], lam[i] * lo), lam[i] * hi) / lam[i]
    return out


class Mixer:
    """Four-rotor "+" mixer: total thrust (N) and body torque (N m) -> rotor thrusts F1..F4 (N).

    tau_x = l (F2 - F4), tau_y = l (F3 - F1), tau_z = k_d (F1 - F2 + F3 - F4) - gamma r (drag compensated).
    Saturation keeps thrust and roll/pitch first and gives up yaw first. With effectiveness lam_i < 1 (a damaged
    rotor, firmware_py.rotor_health) the thrusts above are what the rotors produce, F_i = lam_i x command_i.
    """

    def __init__(self, airframe: Airframe) -> None:
        a = self.a = airframe
        self._healthy = np.ones(4)
        # Arm length (m), torque coefficient (m), a command's limits (N), yaw drag (N m s): what _mix_demand takes.
        self.constants = np.array([a.arm_length_m, a.torque_coefficient_m, a.thrust_min_n, a.thrust_max_n,
                                   a.yaw_drag_n_m_s])

    def mix(self, thrust_n: float, torque: np.ndarray, yaw_rate: float = 0.0,
            effectiveness: np.ndarray | None = None) -> np.ndarray:
        """Rotor thrusts (N) for a total thrust (N) and body torque (N m) at body yaw rate yaw_rate (rad/s)."""
        return _mix_demand(thrust_n, torque, yaw_rate, self.constants,
                           self._healthy if effectiveness is None else effectiveness)


@njit(cache=True)
def _mix_demand(thrust_n, torque, yaw_rate, constants, lam):
    """_mix of a total thrust and body torque, the yaw drag at yaw_rate compensated; constants: Mixer.constants."""
    ell, kd, lo, hi, yaw_drag = constants
    return _mix(thrust_n, torque[0], torque[1], torque[2] + yaw_drag * yaw_rate, ell, kd, lo, hi, lam)


@njit(cache=True, aot="f8[:, ::1], f8[::1], f8[::1], f8, f8[:, ::1], f8[::1], f8[::1], f8, f8[::1], f8[::1], "
                      "f8[::1], f8[::1]")
def _nominal_thrusts(R, rate, force, yaw, inertia, k_R, k_w, max_tilt_rad, mix_constants, lam, thrust, n_body):
    """AttitudeController.thrusts into `thrust` (4,) and `n_body` (3,); mix_constants: Mixer.constants."""
    direction = limit_tilt(force, max_tilt_rad)
    torque = _attitude_torque(R, rate, desired_rotation(direction, yaw), inertia, k_R, k_w)
    total = force[0] * R[0, 2] + force[1] * R[1, 2] + force[2] * R[2, 2]
    if total < 0.0:  # as max(total, 0.0): NaN stays NaN
        total = 0.0
    for i in range(3):
        n_body[i] = R[0, i] * direction[0] + R[1, i] * direction[1] + R[2, i] * direction[2]
    thrust[:] = _mix_demand(total, torque, rate[2], mix_constants, lam)
