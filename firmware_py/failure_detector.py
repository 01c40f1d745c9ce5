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
def _missing_thrust(rate, prev_rate, specific_force, f_pred, alive, J, D, D_inv, k, out):
    """dF (N per rotor) into `out`: D^-1 (predicted wrench - measured wrench). k: the airframe constants
    (tick s, propeller inertia kg m^2, thrust coefficient N s^2, yaw drag N m s, mass kg)."""
    dt, ipzz, kt, gamma, mass = k[0], k[1], k[2], k[3], k[4]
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


@njit(cache=True)
def _judge(missing, evidence_s, raw, f_pred, alive, blend, floor, dt):
    """Low-pass the missing thrust `raw` into `missing` and count how long each rotor has looked lost
    (`evidence_s`, s), both in place. Returns a bit mask of the rotors confirmed lost (bit i: rotor i + 1)."""
    found = 0
    for i in range(4):
        missing[i] += blend * (raw[i] - missing[i])
        failing = alive[i] and f_pred[i] > floor and missing[i] > LOST_FRACTION * f_pred[i]
        evidence_s[i] = evidence_s[i] + dt if failing else 0.0
        if evidence_s[i] >= CONFIRM_S - 1e-9:
            found |= 1 << i
    return found


@njit(cache=True)
def _follow_command(f_pred, thrust_cmd_n, lo, hi, lag):
    """Predicted thrusts (N, in place) after one tick of motor lag toward the command, as ESCs apply it:
    within [lo, hi], and 0 for a rotor commanded to stop."""
    for i in range(4):
        c = thrust_cmd_n[i]
        cmd = min(max(c, lo), hi) if c > 0.0 else 0.0
        f_pred[i] = lag * f_pred[i] + (1.0 - lag) * cmd


@njit(cache=True)
def _residual_step(rate, prev_rate, specific_force, f_pred, alive, J, D, D_inv, k, raw, missing, evidence_s, blend,
                   floor):
    """One judged tick: the missing thrust (_missing_thrust), its evidence (_judge), then `prev_rate` takes this
    tick's gyro. Returns _judge's bit mask."""
    _missing_thrust(rate, prev_rate, specific_force, f_pred, alive, J, D, D_inv, k, raw)
    found = _judge(missing, evidence_s, raw, f_pred, alive, blend, floor, k[0])
    prev_rate[:] = rate
    return found


_NONE_FOUND: frozenset[int] = frozenset()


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
        self._prev_rate = np.zeros(3)  # the previous tick's gyro, rad/s (valid when _have_prev)
        self._have_prev = False
        self._evidence_s = np.zeros(4)
        self._blend = dt / (FILTER_TIME_S + dt)
        self._constants = np.array([dt, a.propeller_inertia_zz_kg_m2, a.thrust_coefficient_n_s2, a.yaw_drag_n_m_s,
                                    a.mass_kg])
        self._floor_n = MIN_THRUST_N_FRACTION * a.thrust_max_n
        self._known_lost: frozenset[int] = frozenset()
        self._alive = np.ones(4, dtype=bool)

    def _alive_mask(self, known_lost: frozenset[int]) -> np.ndarray:
        """Rotors still believed to carry a propeller, as the residual wants them (rebuilt only on a change)."""
        if known_lost != self._known_lost:
            self._known_lost = known_lost
            self._alive = np.array([(i + 1) not in known_lost for i in range(4)])
        return self._alive

    def set_thrust_efficiency(self, efficiency: float) -> None:
        """The flight controller's estimate of the thrust the rotors give per newton commanded, against the model
        (firmware_py.control.thrust_efficiency): the measured thrust is read as mass / efficiency times the
        specific force, so a vehicle heavier than its model shows no missing thrust."""
        self._constants[4] = self.a.mass_kg / efficiency

    def reset(self) -> None:
        self._have_prev = False
        self.missing[:] = 0.0
        self._evidence_s[:] = 0.0

    def update(self, rate: np.ndarray, specific_force: np.ndarray, known_lost: frozenset[int],
               judging: bool) -> frozenset[int]:
        """After a tick's sensor frame, before its command: rotors (1-based) newly found lost."""
        found = 0
        if judging and self._have_prev:
            found = _residual_step(rate, self._prev_rate, specific_force, self.f_pred, self._alive_mask(known_lost),
                                   self.J, self.D, self.D_inv, self._constants, self._raw, self.missing,
                                   self._evidence_s, self._blend, self._floor_n)
        else:
            if not judging:
                self.missing[:] = 0.0
                self._evidence_s[:] = 0.0
            self._prev_rate[:] = rate
        self._have_prev = True
        return frozenset(i + 1 for i in range(4) if found >> i & 1) if found else _NONE_FOUND

    def command(self, thrust_cmd_n: np.ndarray) -> None:
        """The command sent this tick: the predicted thrusts follow it through the motor lag over the next tick."""
        a = self.a
        _follow_command(self.f_pred, thrust_cmd_n, a.thrust_min_n, a.thrust_max_n, self.lag)
