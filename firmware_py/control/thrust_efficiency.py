"""Thrust efficiency: how much acceleration the rotors really give per newton commanded, against the model's 1/m.

    eta = (specific force along body z, measured) / (predicted thrust / model mass)

The accelerometer measures the specific force the rotors (and drag) give the body whatever it does, so the ratio
needs no hover: in any flight it is 1 for a vehicle as modelled, 1/1.2 for one 20 % heavier than its airframe file
(or with propellers 20 % weaker than the ESCs' calibration). The predicted thrust follows the commands through the
model's motor lag, clipped to the thrust limits as the ESCs clip them. The estimate is a first-order low-pass of the
ratio (TIME_CONSTANT_S), updated in flight clear of the ground (contact forces are not the vehicle's efficiency),
also after a rotor loss once the flight controller knows of it (the lost rotor is then commanded to 0; the few
ticks before a detection barely move the estimate). The flight controller divides the force it asks of
the rotors by eta (so a heavy vehicle gets the thrust it needs: PX4's hover-thrust estimator does the same job), and
the failure detector reads the measured thrust with it.
"""

from __future__ import annotations

import math

import numpy as np

from firmware_py.airframe import Airframe

TIME_CONSTANT_S = 0.5
LIMITS = (0.6, 1.6)  # eta is kept within (a vehicle 67 % heavier .. 37 % lighter than modelled)
MIN_THRUST_FRACTION = 0.3  # judge only while the rotors are predicted to give this share of the model's weight


class ThrustEfficiency:
    def __init__(self, airframe: Airframe, dt: float) -> None:
        self.airframe = airframe
        self.value = 1.0
        self._lag = math.exp(-dt / airframe.motor_time_constant_s)
        self._blend = dt / (TIME_CONSTANT_S + dt)
        self._predicted = np.zeros(4)  # the thrust each rotor is predicted to give now, N
        self._floor_n = MIN_THRUST_FRACTION * airframe.weight_n

    def reset(self) -> None:
        """Forget the predicted thrusts (on the ground); the estimate itself is kept for the next flight."""
        self._predicted[:] = 0.0

    def update(self, specific_force_z_m_s2: float, judging: bool) -> None:
        """After a tick's sensor frame: move the estimate toward the measured ratio (when judging)."""
        total = float(self._predicted.sum())
        if not judging or total < self._floor_n:
            return
        ratio = specific_force_z_m_s2 * self.airframe.mass_kg / total
        value = self.value + self._blend * (ratio - self.value)
        self.value = min(max(value, LIMITS[0]), LIMITS[1])

    def command(self, thrust_cmd_n: np.ndarray) -> None:
        """The command sent this tick (N per rotor): the predicted thrusts follow it through the motor lag."""
        a = self.airframe
        for i in range(4):
            c = float(thrust_cmd_n[i])
            target = min(max(c, a.thrust_min_n), a.thrust_max_n) if c > 0.0 else 0.0
            self._predicted[i] = self._lag * self._predicted[i] + (1.0 - self._lag) * target
