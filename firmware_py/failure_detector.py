"""Rotor-failure detection from the IMU: the wrench the rotors should be producing vs the one the vehicle shows.

Each tick the detector predicts every rotor's thrust from the commands (the same first-order motor lag the
airframe states), and measures the wrench actually acting on the body from the gyro (angular acceleration,
with the rigid-body and propeller-gyroscopic terms and yaw drag added back) and the accelerometer (thrust
along body z). Both are 4-vectors (roll, pitch, yaw torque in N m, thrust in N); the four-rotor mixing matrix
D maps rotor thrusts onto them, so the thrust each rotor is missing is dF = D^-1 (W_predicted - W_measured).
A rotor whose low-passed missing thrust exceeds LOST_FRACTION of its predicted thrust for CONFIRM_S is
reported lost. Only while flying and off the ground (contact forces are not modelled); rotors known lost are
left out of the prediction. Body frame FLU, SI units.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from firmware_py.airframe import Airframe

LOST_FRACTION = 0.5  # missing thrust / predicted thrust above which a rotor counts as failing
MIN_THRUST_N_FRACTION = 0.15  # of thrust_max: a rotor must be commanded this much to be judged
FILTER_TIME_S = 0.008  # low-pass time constant of the missing-thrust estimate
CONFIRM_S = 0.02  # how long the evidence must hold


@njit(cache=True)
def _missing_thrust(rate, prev_rate, specific_force, f_pred, alive, dt, J, D, D_inv, ipzz, kt, gamma, mass, out):
    """dF (N per rotor) into `out`: D^-1 (predicted wrench - measured wrench)."""
    alpha = (rate - prev_rate) / dt
    w = 0.5 * (rate + prev_rate)
    omega_sum = 0.0
    for i in range(4):
        if alive[i]:
            s = -1.0 if i % 2 == 0 else 1.0
            omega_sum += s * math.sqrt(max(f_pred[i], 0.0) / kt)
    h = J @ w
    h[2] += ipzz * omega_sum
    gyro = np.cross(w, h)
    torque = J @ alpha + gyro
    torque[2] += gamma * w[2]
    measured = np.empty(4)
    measured[0:3] = torque
    measured[3] = mass * specific_force[2]
    l_pred = np.empty(4)
    for i in range(4):
        l_pred[i] = f_pred[i] if alive[i] else 0.0
    predicted_wrench = D @ l_pred
    out[:] = D_inv @ (predicted_wrench - measured)


class FailureDetector:
    def __init__(self, airframe: Airframe, dt: float) -> None:
        a = airframe
        l, kd = a.arm_length_m, a.torque_coefficient_m
        D = np.array([[0.0, l, 0.0, -l], [-l, 0.0, l, 0.0], [kd, -kd, kd, -kd], [1.0, 1.0, 1.0, 1.0]])
        self.D = D
        self.D_inv = np.linalg.inv(D)
        self.J = np.ascontiguousarray(a.inertia_kg_m2, dtype=float)
        self.a = a
        self.dt = dt
        self.lag = math.exp(-dt / a.motor_time_constant_s)
        self.f_pred = np.zeros(4)
        self.missing = np.zeros(4)  # low-passed dF, N
        self._raw = np.zeros(4)
        self._prev_rate: np.ndarray | None = None
        self._evidence_s = np.zeros(4)
        self._blend = dt / (FILTER_TIME_S + dt)
        self._known_lost: frozenset[int] = frozenset()
        self._alive = np.ones(4, dtype=bool)

    def _alive_mask(self, known_lost: frozenset[int]) -> np.ndarray:
        """Rotors still believed to carry a propeller, as the residual wants them (rebuilt only on a change)."""
        if known_lost != self._known_lost:
            self._known_lost = known_lost
            self._alive = np.array([(i + 1) not in known_lost for i in range(4)])
        return self._alive

    def reset(self) -> None:
        self._prev_rate = None
        self.missing[:] = 0.0
        self._evidence_s[:] = 0.0

    def update(self, rate: np.ndarray, specific_force: np.ndarray, known_lost: frozenset[int],
               judging: bool) -> frozenset[int]:
        """After a tick's sensor frame, before its command: rotors (1-based) newly found lost."""
        found: set[int] = set()
        if judging and self._prev_rate is not None:
            alive = self._alive_mask(known_lost)
            _missing_thrust(rate, self._prev_rate, specific_force, self.f_pred, alive, self.dt, self.J, self.D,
                            self.D_inv,
                            self.a.propeller_inertia_zz_kg_m2, self.a.thrust_coefficient_n_s2, self.a.yaw_drag_n_m_s,
                            self.a.mass_kg, self._raw)
            self.missing += self._blend * (self._raw - self.missing)
            floor = MIN_THRUST_N_FRACTION * self.a.thrust_max_n
            for i in range(4):
                failing = (alive[i] and self.f_pred[i] > floor
                           and self.missing[i] > LOST_FRACTION * self.f_pred[i])
                self._evidence_s[i] = self._evidence_s[i] + self.dt if failing else 0.0
                if self._evidence_s[i] >= CONFIRM_S - 1e-9:
                    found.add(i + 1)
        elif not judging:
            self.missing[:] = 0.0
            self._evidence_s[:] = 0.0
        self._prev_rate = rate.copy()
        return frozenset(found)

    def command(self, thrust_cmd_n: np.ndarray) -> None:
        """The command sent this tick: the predicted thrusts follow it through the motor lag over the next tick."""
        a = self.a
        cmd = np.where(thrust_cmd_n > 0.0, np.clip(thrust_cmd_n, a.thrust_min_n, a.thrust_max_n), 0.0)  # as ESCs
        self.f_pred = self.lag * self.f_pred + (1.0 - self.lag) * cmd
