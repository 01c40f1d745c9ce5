"""Position loop: position error -> desired acceleration (world, z up), paper Eq 19-20.

Small errors: a PID whose closed loop is the second-order specification
    d_dd + 2 zeta w_n d_d + w_n^2 d = 0        (paper Eq 19)
Large errors: the proportional part follows an acceleration-limited square-root profile (the ArduPilot
"sqrt controller"), so big reference steps are flown close to time-optimally without saturating into
overshoot. The desired thrust direction is then n_des ∝ a_des + g e3 (Eq 20, corrected for z up).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from firmware_py.airframe import GRAVITY
from firmware_py.jit import njit

_ZERO3 = np.zeros(3)


@dataclass(frozen=True)
class PositionGains:
    natural_frequency_rad_s: float = 2.0  # w_n of the small-error second-order response
    damping: float = 0.8  # zeta
    integral_gain: float = 0.5  # k_i, 1/s^3: a_i = k_i * integral of the position error
    max_horizontal_accel_m_s2: float = 5.0
    max_up_accel_m_s2: float = 4.0
    max_down_accel_m_s2: float = 5.0
    profile_accel_fraction: float = 0.7  # share of the limit the sqrt profile plans with
    integral_limit_m_s2: float = 1.0  # most acceleration the integrator may ask for
    integral_zone_m: float = 0.3  # integrate an axis only while its error is smaller than this
    max_speed_m_s: float = 5.0


@njit(cache=True)
def sqrt_profile(error: float, gain: float, accel: float) -> float:
    """Velocity demand (m/s) for a position error (m): linear near zero, sqrt(2 a |e|) far away."""
    linear_limit = accel / (gain * gain)
    if abs(error) <= linear_limit:
        return gain * error
    return math.copysign(math.sqrt(2.0 * accel * (abs(error) - 0.5 * linear_limit)), error)


@njit(cache=True)
def _acceleration(pos, vel, target, vff, integral, dt, kp, kv, p):
    """Desired acceleration (m/s^2, world); updates `integral` in place. p: packed PositionGains limits."""
    a_h, a_up, a_down, frac, ki, i_lim, i_zone, v_max = p[0], p[1], p[2], p[3], p[4], p[5], p[6], p[7]
    ex, ey, ez = target[0] - pos[0], target[1] - pos[1], target[2] - pos[2]
    v_cmd = np.zeros(3)
    dist = math.hypot(ex, ey)
    if dist > 1e-9:
        speed = min(sqrt_profile(dist, kp, a_h * frac), v_max)
        v_cmd[0] = speed * ex / dist
        v_cmd[1] = speed * ey / dist
    vert = (a_up if ez < 0 else a_down) * frac
    v_cmd[2] = max(-v_max, min(v_max, sqrt_profile(ez, kp, vert)))
    err = (ex, ey, ez)
    for i in range(3):
        if abs(err[i]) < i_zone:
            integral[i] = max(-i_lim, min(i_lim, integral[i] + ki * err[i] * dt))
    accel = np.empty(3)
    for i in range(3):
        accel[i] = kv * (v_cmd[i] + vff[i] - vel[i]) + integral[i]
    h = math.hypot(accel[0], accel[1])
    if h > a_h:
        accel[0] *= a_h / h
        accel[1] *= a_h / h
    accel[2] = min(max(accel[2], -a_down), a_up)
    return accel


class PositionController:
    """Second-order-spec PID with acceleration-limited shaping. World frame, z up, SI units."""

    def __init__(self, gains: PositionGains) -> None:
        self.set_gains(gains)
        self.integral = np.zeros(3)

    def set_gains(self, gains: PositionGains) -> None:
        self.gains = gains
        self._packed = np.array([
            gains.max_horizontal_accel_m_s2, gains.max_up_accel_m_s2, gains.max_down_accel_m_s2,
            gains.profile_accel_fraction, gains.integral_gain, gains.integral_limit_m_s2, gains.integral_zone_m,
            gains.max_speed_m_s,
        ])
        # Cascade: v_cmd = kp e, a = kv (v_cmd - v)  ->  w_n^2 = kp kv, 2 zeta w_n = kv.
        self.kv = 2.0 * gains.damping * gains.natural_frequency_rad_s
        self.kp = gains.natural_frequency_rad_s / (2.0 * gains.damping)

    def limit_speed(self, speed_m_s: float | None) -> None:
        """Cap the commanded speed at speed_m_s (m/s) until changed; None: the gains' max_speed_m_s."""
        limit = self.gains.max_speed_m_s if speed_m_s is None else min(speed_m_s, self.gains.max_speed_m_s)
        self._packed[7] = limit

    def reset(self) -> None:
        self.integral[:] = 0.0

    def force(self, position: np.ndarray, velocity: np.ndarray, target: np.ndarray, dt: float, mass_kg: float,
              velocity_ff: np.ndarray | None = None) -> np.ndarray:
        """Force (N, world) the rotors must produce on average, m (a + g e3), for the desired acceleration a
        (m/s^2, world) toward target (m), with velocity (m/s) and a velocity feed-forward; the integral advances."""
        vff = _ZERO3 if velocity_ff is None else velocity_ff
        out = np.empty(3)  # filled by the compiled call (cheaper than an array handed back from it)
        _force(position, velocity, target, vff, self.integral, dt, self.kp, self.kv, self._packed, mass_kg, out)
        return out


@njit(cache=True)
def thrust_vector(accel_world: np.ndarray, mass_kg: float) -> np.ndarray:
    """Force the rotors must produce on average (N, world) for a desired acceleration: m (a + g e3)."""
    f = accel_world * mass_kg
    f[2] += mass_kg * GRAVITY
    return f


@njit(cache=True, aot="f8[::1], f8[::1], f8[::1], f8[::1], f8[::1], f8, f8, f8, f8[::1], f8, f8[::1]")
def _force(pos, vel, target, vff, integral, dt, kp, kv, p, mass_kg, out):
    """thrust_vector of _acceleration into `out` (3,), in one compiled call."""
    out[:] = thrust_vector(_acceleration(pos, vel, target, vff, integral, dt, kp, kv, p), mass_kg)
