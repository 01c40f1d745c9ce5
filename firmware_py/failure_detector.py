"""Rotor-failure detection from the IMU: the wrench the rotors should be producing vs the one the vehicle shows.

Each tick the detector takes every rotor's thrust from the ESC telemetry (SensorFrame.rotor_speed_rad_s: F = k_T
Omega^2, the mean of this tick's and the last tick's, over which the gyro's change is taken): what the motor really
does, however it follows its command (slow, delayed, stuck, cut out or random), so a motor fault is never mistaken
for a lost propeller; a motor whose telemetry thrust stays below CUT_FRACTION of what its commands ask for (through
the airframe's motor lag) over the window has cut out (an intermittent motor, a loose connector) and is reported
lost too, to be stopped. It measures the wrench actually acting on the body from the gyro (angular acceleration,
with the rigid-body and propeller-gyroscopic terms and yaw drag added back) and the accelerometer (thrust
along body z). Both are 4-vectors (roll, pitch, yaw torque in N m, thrust in N); the four-rotor mixing matrix
D maps rotor thrusts onto them, so the thrust each rotor is missing is dF = D^-1 (W_predicted - W_measured).
A rotor is reported lost when, summed over the last WINDOW_S, its missing thrust exceeds LOST_FRACTION of its
predicted thrust (and that prediction is at least MIN_THRUST_N_FRACTION of thrust_max on average; the measured
thrust read with the flight controller's thrust efficiency, which takes mass and thrust-coefficient errors out) plus
what an INERTIA_ERROR of the rigid body's torque could put there (an aggressive manoeuvre with a wrong inertia).
A sum, not a low-passed value: the residual's noise is mostly the gyro's, differentiated, and cancels in a sum
(a window's noise is that of its two ends), so a rotor commanded little is judged as surely as one commanded
much. Only while flying and off the ground (contact forces are not modelled); rotors known lost are left out of
the prediction. Body frame FLU, SI units.

The same residual feeds the effectiveness estimator (firmware_py.effectiveness): the thrust each rotor is
producing, F_pred - dF, measured every judged tick. LOST_FRACTION is high enough that a partial loss the vehicle can
still fly on four rotors (lambda >= 0.4) never trips this fast path: the estimator and rotor_health judge those.
"""

from __future__ import annotations

import math

import numpy as np

from firmware_py.airframe import Airframe
from firmware_py.control.thrust_efficiency import VALUE, ThrustEfficiency, efficiency_step
from firmware_py.effectiveness import (
    RIGID_ROW,
    EffectivenessEstimator,
    accumulate_tick,
    inertia_uncertainty,
    tick_accumulated,
)
from firmware_py.jit import njit

LOST_FRACTION = 0.8  # missing thrust / predicted thrust, over the window, above which a rotor is lost
CUT_FRACTION = 0.2  # ESC thrust / commanded thrust, over the window, below which a motor has cut out
INERTIA_ERROR = 0.15  # relative inertia error the lost-propeller test allows for (measured: enough for +-20 %)
MIN_THRUST_N_FRACTION = 0.08  # of thrust_max: a rotor must be commanded this much on average to be judged
WINDOW_S = 0.016  # the window the sums run over


@njit(cache=True)
def _missing_thrust(rate, prev_rate, specific_force, f_pred, alive, J, D, D_inv, k, out, rigid):
    """dF (N per rotor) into `out`: D^-1 (predicted wrench - measured wrench); into `rigid` (N m, body) the rigid
    body's part of the measured torque, J alpha + w x J w (what an inertia error would scale). k: the airframe
    constants (tick s, propeller inertia kg m^2, thrust coefficient N s^2, yaw drag N m s, mass kg)."""
    dt, ipzz, kt, gamma, mass = k[0], k[1], k[2], k[3], k[4]
    alpha = (rate - prev_rate) / dt
    w = 0.5 * (rate + prev_rate)
    omega_sum = 0.0
    for i in range(4):
        if alive[i]:
            s = -1.0 if i % 2 == 0 else 1.0
            omega_sum += s * math.sqrt(max(f_pred[i], 0.0) / kt)
    h = J @ w
    rigid[:] = J @ alpha + np.cross(w, h)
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
def _judge(ring, cursor, raw, f_pred, f_cmd, rigid, alive, D_inv, floor):
    """Put this tick's missing thrust `raw`, thrust `f_pred` (ESC telemetry) and commanded thrust `f_cmd` (N) into
    the ring of the last ticks (ring[0]: missing, ring[1]: thrust, ring[2]: commanded, ring[3, :, 0:3]: the rigid
    body's torque `rigid`, N m; cursor[0]: the slot to write,
    cursor[1]: ticks written, at most the ring's length). Returns a bit mask of the rotors whose window says lost
    (bit i: rotor i + 1): a propeller lost (bits 0-3) or a motor cut out (bits 4-7)."""
    n = ring.shape[1]
    slot = cursor[0]
    found = 0
    for i in range(4):
        ring[0, slot, i] = raw[i] if alive[i] else 0.0
        ring[1, slot, i] = f_pred[i] if alive[i] else 0.0
        ring[2, slot, i] = f_cmd[i] if alive[i] else 0.0
        ring[3, slot, i] = rigid[i] if i < 3 else 0.0
    cursor[0] = (slot + 1) % n
    cursor[1] = min(cursor[1] + 1, n)
    if cursor[1] < n:
        return 0
    missing = np.zeros(4)
    predicted = np.zeros(4)
    commanded = np.zeros(4)
    rigid_sum = np.zeros(3)
    for i in range(4):
        for j in range(n):
            missing[i] += ring[0, j, i]
            predicted[i] += ring[1, j, i]
            commanded[i] += ring[2, j, i]
            if i < 3:
                rigid_sum[i] += ring[3, j, i]
        if alive[i] and commanded[i] > n * floor and predicted[i] < CUT_FRACTION * commanded[i]:
            found |= 1 << (i + 4)
    # No common part is taken out: a mass or thrust-coefficient error is the thrust efficiency's (the measured thrust
    # is read with it), and any estimate of a part all rotors miss alike hides an opposing pair lost together (a
    # median takes half of it) or doubles a yaw-torque error (an order statistic).
    uncertain = np.zeros(4)
    inertia_uncertainty(rigid_sum, D_inv, INERTIA_ERROR, uncertain)
    judged = np.zeros(4, dtype=np.bool_)
    for i in range(4):
        judged[i] = alive[i] and predicted[i] > n * floor
    for i in range(4):
        if judged[i] and missing[i] > LOST_FRACTION * predicted[i] + uncertain[i]:
            found |= 1 << i
    return found


@njit(cache=True, aot="f8[::1], f8[::1], f8, f8, f8")
def _follow_command(f_cmd, thrust_cmd_n, lo, hi, lag):
    """The thrusts the commands ask for (N, in place) after one tick of the airframe's motor lag, as ESCs apply a
    command: within [lo, hi], and 0 for a rotor commanded to stop."""
    for i in range(4):
        c = thrust_cmd_n[i]
        cmd = min(max(c, lo), hi) if c > 0.0 else 0.0
        f_cmd[i] = lag * f_cmd[i] + (1.0 - lag) * cmd


@njit(cache=True)
def _rotor_thrust(f_pred, speeds, prev_speeds, kt):
    """Each rotor's thrust over the last tick (N, in place) from the ESC speeds (rad/s) at its two ends; then
    prev_speeds takes this tick's."""
    for i in range(4):
        f_pred[i] = 0.5 * kt * (speeds[i] * speeds[i] + prev_speeds[i] * prev_speeds[i])
        prev_speeds[i] = speeds[i]


@njit(cache=True)
def _residual_step(rate, prev_rate, specific_force, f_pred, f_cmd, alive, J, D, D_inv, k, raw, rigid, measured,
                   ring, cursor, floor):
    """One judged tick: the missing thrust and its uncertainty (_missing_thrust), the window (_judge), the thrust
    each rotor produced (`measured`: its thrust less what it misses), then `prev_rate` takes this tick's gyro.
    Returns _judge's bit mask."""
    _missing_thrust(rate, prev_rate, specific_force, f_pred, alive, J, D, D_inv, k, raw, rigid)
    found = _judge(ring, cursor, raw, f_pred, f_cmd, rigid, alive, D_inv, floor)
    for i in range(4):
        measured[i] = f_pred[i] - raw[i]
    prev_rate[:] = rate
    return found


@njit(cache=True)
def _judged_tick(speeds, prev_speeds, kt, rate, prev_rate, specific_force, f_pred, f_cmd, alive, J, D, D_inv, k, raw,
                 rigid, measured, ring, cursor, floor, sums, rigid_sums):
    """A judged tick's arithmetic: _rotor_thrust, _residual_step, then the estimator's accumulate_tick into its window
    sums `sums` and `rigid_sums`. Returns _judge's bit mask."""
    _rotor_thrust(f_pred, speeds, prev_speeds, kt)
    found = _residual_step(rate, prev_rate, specific_force, f_pred, f_cmd, alive, J, D, D_inv, k, raw, rigid, measured,
                           ring, cursor, floor)
    accumulate_tick(sums, rigid_sums, f_pred, measured, rigid)
    return found


# FailureDetector's floats, one array (one argument for its compiled tick), in this order: its per-tick vectors
# (7, 4): F_PRED.. below, 3-vectors in the first three columns; its constants (CONSTANTS: _missing_thrust's five,
# then MODEL_MASS..); the inertia J (3, 3), the mixing matrix D (4, 4) and its inverse.
F_PRED, F_CMD, PREV_SPEEDS, RAW, RIGID, PREV_RATE, MEASURED = range(7)
# _missing_thrust's constants: tick s, propeller inertia kg m^2, thrust coefficient N s^2, yaw drag N m s, the mass the
# measured thrust is read with (MASS_READ, kg); then the model's mass (kg), the judged-thrust floor (N), the motor
# lag over a tick and a running rotor's thrust range (N).
KT, MASS_READ, MODEL_MASS, FLOOR_N, LAG, THRUST_MIN, THRUST_MAX = 2, 4, 5, 6, 7, 8, 9
VECTORS, CONSTANTS, INERTIA, MIXING, MIXING_INV = (0, 28), (28, 38), (38, 47), (47, 63), (63, 79)
STATE_SIZE = 79
# _detector_tick's flags (bits of one int)
JUDGING, HAVE_PREVIOUS, FOLLOW_COMMAND, MOVE_EFFICIENCY = 1, 2, 4, 8


def state_views(state):
    """The vectors, constants, J, D and D^-1 in a FailureDetector's state array (views; compiled as _state_views)."""
    v = state[VECTORS[0]:VECTORS[1]].reshape((7, 4))
    k = state[CONSTANTS[0]:CONSTANTS[1]]
    J = state[INERTIA[0]:INERTIA[1]].reshape((3, 3))
    D = state[MIXING[0]:MIXING[1]].reshape((4, 4))
    D_inv = state[MIXING_INV[0]:MIXING_INV[1]].reshape((4, 4))
    return v, k, J, D, D_inv


_state_views = njit(cache=True)(state_views)


@njit(cache=True, aot="i8, f8[::1], f8[::1], f8[::1], f8[::1], f8[::1], f8[::1], f8[::1], f8[:, :, ::1], i8[::1], "
                      "b1[::1], f8[:, ::1], f8[:, ::1]")
def _detector_tick(flags, rate, specific_force, speeds, command, allocation, efficiency, state, ring, cursor, alive,
                   window, estimate):
    """FailureDetector.update's arithmetic in one compiled call, in the order the flight controller's tick had it:
    the thrust efficiency's step (MOVE_EFFICIENCY: thrust_efficiency.efficiency_step on `efficiency`), the mass the
    measured thrust is read with, the judged tick (JUDGING and HAVE_PREVIOUS: _judged_tick and the estimator's
    tick_accumulated on its window and estimate) or only the ESC thrust, then (FOLLOW_COMMAND) the command `command`
    through the motor lag. Returns (_judge's bit mask, whether the estimates moved)."""
    v, k, J, D, D_inv = _state_views(state)
    judging = flags & JUDGING != 0
    if flags & MOVE_EFFICIENCY:
        efficiency_step(efficiency, specific_force[2], speeds, allocation)
    k[MASS_READ] = k[MODEL_MASS] / efficiency[VALUE]
    found = 0
    judged = False
    if judging and flags & HAVE_PREVIOUS:
        found = _judged_tick(speeds, v[PREV_SPEEDS], k[KT], rate, v[PREV_RATE, :3], specific_force, v[F_PRED],
                             v[F_CMD], alive, J, D, D_inv, k, v[RAW], v[RIGID, :3], v[MEASURED], ring, cursor,
                             k[FLOOR_N], window[0:4], window[RIGID_ROW, 0:3])
        judged = tick_accumulated(window, estimate, D_inv, alive)
    else:
        _rotor_thrust(v[F_PRED], speeds, v[PREV_SPEEDS], k[KT])
        if not judging:
            cursor[:] = 0
        v[PREV_RATE, :3] = rate
    if flags & FOLLOW_COMMAND:
        _follow_command(v[F_CMD], command, k[THRUST_MIN], k[THRUST_MAX], k[LAG])
    return found, judged


_NONE_FOUND: frozenset[int] = frozenset()
_ALL_HEALTHY = np.ones(4)  # the allocation of an update given no thrust efficiency to move (never read)


class FailureDetector:
    def __init__(self, airframe: Airframe, dt: float) -> None:
        a = airframe
        l, kd = a.arm_length_m, a.torque_coefficient_m
        D = np.array([[0.0, l, 0.0, -l], [-l, 0.0, l, 0.0], [kd, -kd, kd, -kd], [1.0, 1.0, 1.0, 1.0]])
        self._state = np.zeros(STATE_SIZE)  # vectors, constants, J, D, D^-1: the views below
        v, self._constants, self.J, self.D, self.D_inv = state_views(self._state)
        self.D[:] = D
        self.D_inv[:] = np.linalg.inv(D)
        self.J[:] = a.inertia_kg_m2
        self._constants[:] = (dt, a.propeller_inertia_zz_kg_m2, a.thrust_coefficient_n_s2, a.yaw_drag_n_m_s, a.mass_kg,
                              a.mass_kg, MIN_THRUST_N_FRACTION * a.thrust_max_n,
                              math.exp(-dt / a.motor_time_constant_s), a.thrust_min_n, a.thrust_max_n)
        self.a = a
        self.dt = dt
        self.f_pred = v[F_PRED]  # each rotor's thrust over the last tick, from the ESC telemetry, N
        self.f_cmd = v[F_CMD]  # the thrust the commands ask for, through the airframe's motor lag, N
        self._have_prev = False  # whether the state holds the last tick's ESC speeds and gyro (PREV_SPEEDS, PREV_RATE)
        self._ring = np.zeros((4, max(1, int(round(WINDOW_S / dt))), 4))  # the window's dF and F_pred, N
        self._cursor = np.zeros(2, dtype=np.int64)  # next slot, ticks in the window
        # The thrust efficiency the measured thrust is read with when `update` is given none to move (a
        # ThrustEfficiency.state that only set_thrust_efficiency changes).
        self._efficiency = np.array([1.0, 0.0, math.inf, a.thrust_coefficient_n_s2, a.mass_kg])
        self._known_lost: frozenset[int] = frozenset()
        self._alive = np.ones(4, dtype=bool)
        self.estimator = EffectivenessEstimator(dt, self.D_inv)
        self.judged = False  # whether the last update moved the effectiveness estimates
        self.cut_out: frozenset[int] = frozenset()  # of the rotors the last update found lost: motors cut out

    def set_thrust_efficiency(self, efficiency: float) -> None:
        """The thrust the rotors give per newton commanded, against the model (firmware_py.control.thrust_efficiency),
        for the updates given no estimate to move: the measured thrust is read as mass / efficiency times the
        specific force, so a vehicle heavier than its model shows no missing thrust."""
        self._efficiency[VALUE] = efficiency

    @property
    def alive(self) -> np.ndarray:
        """Rotors (bool, index 0 = rotor 1) the last update counted as carrying a propeller."""
        return self._alive

    def reset(self) -> None:
        """Forget the evidence (on the ground, or repaired); the effectiveness estimates are kept until
        `repaired`."""
        self._have_prev = False
        self._cursor[:] = 0

    def update(self, rate: np.ndarray, specific_force: np.ndarray, rotor_speed: np.ndarray,
               known_lost: frozenset[int], judging: bool, efficiency: ThrustEfficiency | None = None,
               allocation: np.ndarray | None = None, command: np.ndarray | None = None) -> frozenset[int]:
        """After a tick's sensor frame (gyro rad/s, accelerometer m/s^2, ESC speeds rad/s): rotors (1-based)
        newly found lost.

        A flight controller's tick hands over its thrust efficiency too, moved first (when judging) with the
        effectiveness each rotor is allocated with (`allocation`), and the command it sent this tick (see
        `command`): all of it in one compiled call."""
        if known_lost != self._known_lost:  # the rotors still believed to carry a propeller, rebuilt on a change
            self._known_lost = known_lost
            self._alive = np.array([(i + 1) not in known_lost for i in range(4)])
        flags = (judging * JUDGING | self._have_prev * HAVE_PREVIOUS | (command is not None) * FOLLOW_COMMAND
                 | (judging and efficiency is not None) * MOVE_EFFICIENCY)
        est = self.estimator
        found, self.judged = _detector_tick(
            flags, rate, specific_force, rotor_speed, self.f_cmd if command is None else command,
            _ALL_HEALTHY if allocation is None else allocation,
            self._efficiency if efficiency is None else efficiency.state, self._state, self._ring, self._cursor,
            self._alive, est.window, est.estimate_array)
        self._have_prev = True
        if not found:
            return _NONE_FOUND
        self.cut_out = frozenset(i + 1 for i in range(4) if found >> (i + 4) & 1)
        return frozenset(i + 1 for i in range(4) if (found | found >> 4) >> i & 1)

    def repaired(self) -> None:
        """Every rotor healthy again: the estimates start over."""
        self.reset()
        self._known_lost = frozenset()
        self._alive = np.ones(4, dtype=bool)
        self.estimator.reset()

    def command(self, thrust_cmd_n: np.ndarray) -> None:
        """The command sent this tick: the commanded thrusts follow it through the motor lag over the next tick."""
        k = self._constants
        _follow_command(self.f_cmd, thrust_cmd_n, k[THRUST_MIN], k[THRUST_MAX], k[LAG])
