"""Thrust efficiency: how much acceleration the rotors really give per newton commanded, against the model's 1/m.

    eta = (specific force along body z, measured) / (predicted thrust / model mass)

The accelerometer measures the specific force the rotors (and drag) give the body whatever it does, so the ratio
needs no hover: in any flight it is 1 for a vehicle as modelled, 1/1.2 for one 20 % heavier than its airframe file
(or with propellers 20 % weaker than the ESCs' calibration). The predicted thrust is k_T Omega^2 from the ESC
telemetry (what the motors really do, however they follow their commands: a stuck or slow motor is no loss of
efficiency), times the effectiveness the mixer allocated a damaged rotor with (firmware_py.rotor_health: a partial
loss the mixer compensates is no loss of efficiency either). The estimate is a first-order low-pass of the
ratio (TIME_CONSTANT_S), updated in flight clear of the ground (contact forces are not the vehicle's efficiency),
also after a rotor loss once the flight controller knows of it (the lost rotor is then allocated 0; the few ticks
before a detection barely move the estimate). The flight controller divides the force it asks of
the rotors by eta (so a heavy vehicle gets the thrust it needs: PX4's hover-thrust estimator does the same job), and
the failure detector reads the measured thrust with it.
"""

from __future__ import annotations

import numpy as np

from firmware_py.airframe import Airframe
from firmware_py.jit import njit

TIME_CONSTANT_S = 0.5
LIMITS = (0.6, 1.6)  # eta is kept within (a vehicle 67 % heavier .. 37 % lighter than modelled)
MIN_THRUST_FRACTION = 0.3  # judge only while the rotors are predicted to give this share of the model's weight


@njit(cache=True)
def _allocated_esc_thrust(kt, speeds, allocation):
    """sum_i allocation_i k_T Omega_i^2 (N) of the ESC speeds (rad/s): np.dot(kt * np.square(speeds), allocation),
    to the bit (the same products, summed in np.dot's order for four elements)."""
    total = 0.0
    for i in range(4):
        total += kt * (speeds[i] * speeds[i]) * allocation[i]
    return total


# ThrustEfficiency.state, one array (a compiled caller takes the estimate and its constants in one argument): eta;
# the blend dt / (TIME_CONSTANT_S + dt); the least predicted thrust judged, N; the thrust coefficient, N s^2; the
# model's mass, kg.
VALUE, BLEND, FLOOR_N, KT, MASS_KG = range(5)


@njit(cache=True, aot="f8[::1], f8, f8[::1], f8[::1]")
def efficiency_step(state, specific_force_z_m_s2, speeds, allocation):
    """One judged tick of the estimate in `state` (ThrustEfficiency.state, in place): ESC speeds (rad/s), the
    accelerometer along body z (m/s^2), the effectiveness each rotor is allocated with."""
    total = _allocated_esc_thrust(state[KT], speeds, allocation)
    if total < state[FLOOR_N]:
        return
    ratio = specific_force_z_m_s2 * state[MASS_KG] / total
    value = state[VALUE] + state[BLEND] * (ratio - state[VALUE])
    state[VALUE] = min(max(value, LIMITS[0]), LIMITS[1])


class ThrustEfficiency:
    def __init__(self, airframe: Airframe, dt: float) -> None:
        self.airframe = airframe
        self.state = np.array([1.0, dt / (TIME_CONSTANT_S + dt), MIN_THRUST_FRACTION * airframe.weight_n,
                               airframe.thrust_coefficient_n_s2, airframe.mass_kg])

    @property
    def value(self) -> float:
        """eta: the thrust the rotors give per newton the model predicts (1 for a vehicle as modelled)."""
        return float(self.state[VALUE])

    def update(self, specific_force_z_m_s2: float, rotor_speed_rad_s: np.ndarray, allocation: np.ndarray,
               judging: bool) -> None:
        """After a tick's sensor frame (accelerometer along body z, m/s^2; ESC speeds, rad/s) and the effectiveness
        the mixer allocates each rotor with (1 for a healthy one): move the estimate toward the measured ratio
        (when judging). (A flight controller with a failure detector has it do this in its own compiled tick.)"""
        if judging:
            efficiency_step(self.state, specific_force_z_m_s2, rotor_speed_rad_s, allocation)
