"""Online estimate of each rotor's effectiveness lambda_i, with its uncertainty: four scalar Kalman filters.

The failure detector (firmware_py.failure_detector) measures every tick the thrust each rotor is producing,
y_i = F_pred_i - dF_i (N): its predicted thrust (the commands through the motor lag) less the thrust the IMU's
wrench residual says is missing. A rotor of effectiveness lambda_i produces lambda_i F_pred_i, so each rotor is a
scalar linear-Gaussian model (in the spirit of the Kalman-filter effectiveness estimators for actuator faults,
e.g. Zhang & Chamseddine's two-stage Kalman filter on quadrotors):

    lambda_i(n) = lambda_i(n-1) + w,   w ~ N(0, Q)              random walk: effectiveness may change at any time
    ybar_i(n)   = Fbar_i(n) lambda_i(n) + v,   v ~ N(0, R)       means over a window of WINDOW ticks

The residual's noise is mostly the gyro's, differentiated into angular acceleration (0.28 N per rotor and tick in
hover, measured; successive ticks correlate -0.5): it cancels in a sum, so the filter takes the window's means,
whose noise R is small (the differenced noise of a window is the difference of its end values over WINDOW). The
filter keeps lambda_hat_i and its variance P_i, updated once per window (every 20 ms). An innovation too large for
the filter's own uncertainty (normalised innovation squared above JUMP_NIS: lambda changed) raises P_i to the
square of the discrepancy, so a fault is followed within a few windows while a healthy rotor's estimate stays
steady.

A window whose mean predicted thrust is below MIN_INFORMATIVE_N tells little: the filter then only predicts.
The estimate is kept within [0, LAMBDA_CEILING] (a rotor may look more effective than modelled: a heavier
airframe's weight or a faulty ESC show up so). Units: lambda and its standard deviation have none; thrusts N.
"""

from __future__ import annotations

import math

import numpy as np

from firmware_py.jit import njit

WINDOW = 10  # ticks per filter update (20 ms at 500 Hz)
R_N2 = 1.0e-3  # variance of a window's mean thrust (N^2): 0.28 N / WINDOW differenced, plus the white part
Q_PER_UPDATE = 2.0e-5  # random-walk variance of lambda per update: a time constant of about five updates
INITIAL_STD = 0.01  # the estimate's standard deviation at start (a healthy rotor, lambda_hat = 1)
JUMP_NIS = 16.0  # normalised innovation squared above which lambda has changed (4 sigma)
MIN_INFORMATIVE_N = 0.3  # below this mean predicted thrust (N) a window updates nothing
LAMBDA_CEILING = 1.5
MODEL_UNCERTAINTY = 0.25  # relative error of the inertia the filter allows for (the campaigns fly +-20 %)


@njit(cache=True)
def inertia_uncertainty(rigid_sum, D_inv, error, out):
    """Per rotor (N, in place): how much of a missing thrust an error of `error` (relative) in the whole inertia
    tensor could explain, for a rigid-body torque rigid_sum (N m, body: a sum or mean over ticks): the torque is then
    off by up to that fraction of itself, which D^-1 (its torque columns) spreads over the rotors."""
    for i in range(4):
        u = 0.0
        for j in range(3):
            u += D_inv[i, j] * rigid_sum[j]
        out[i] = error * abs(u)


@njit(cache=True)
def accumulate_tick(sums, rigid, f_pred, measured, rigid_torque):
    """Add one tick to the window's sums (rows: predicted thrust, measured thrust, -, ticks) and rigid torque."""
    for i in range(4):
        sums[0, i] += f_pred[i]
        sums[1, i] += measured[i]
        sums[3, i] += 1.0
    for j in range(3):
        rigid[j] += rigid_torque[j]


@njit(cache=True)
def _kalman_update(lam, var, sums, alive, q, r, jump_nis, min_informative, ceiling):
    """One update of the four filters, in place, from the window's sums (row 0: predicted thrust, row 1:
    measured thrust, row 2: the model's uncertainty, row 3: ticks), which it then clears. What the informative
    rotors miss alike (the median of their missing thrust: a mass or thrust-coefficient error) is no rotor's and is
    given back to each before the update."""
    h = np.zeros(4)
    y = np.zeros(4)
    u = np.zeros(4)
    informative = np.zeros(4, dtype=np.bool_)
    for i in range(4):
        n = sums[3, i]
        if n > 0:
            h[i], y[i], u[i] = sums[0, i] / n, sums[1, i] / n, sums[2, i] / n
        informative[i] = alive[i] and h[i] >= min_informative
        for row in range(4):
            sums[row, i] = 0.0
    missing = np.empty(4)
    count = 0
    for i in range(4):
        if informative[i]:
            missing[count] = h[i] - y[i]
            count += 1
    common = np.median(missing[:count]) if count >= 3 else 0.0
    for i in range(4):
        if not alive[i]:
            continue
        var[i] += q
        if not informative[i]:
            continue
        r_i = r + u[i] * u[i]
        innovation = y[i] + common - h[i] * lam[i]
        s = h[i] * h[i] * var[i] + r_i
        if innovation * innovation > jump_nis * s:
            var[i] = max(var[i], (innovation / h[i]) ** 2)
            s = h[i] * h[i] * var[i] + r_i
        gain = var[i] * h[i] / s
        lam[i] = min(max(lam[i] + gain * innovation, 0.0), ceiling)
        var[i] *= 1.0 - gain * h[i]


# EffectivenessEstimator's window, one (6, 4) array: rows 0-3 the sums _kalman_update takes (predicted thrust,
# measured thrust, the model's uncertainty, ticks, per rotor), row 4 the summed rigid-body torque (N m, body; columns
# 0-2) and the ticks counted (column 3), row 5 the inertia uncertainty of the window's torque (N per rotor).
RIGID_ROW, TICKS = 4, (4, 3)
UNCERTAINTY_ROW = 5


@njit(cache=True)
def tick_accumulated(window, estimate, d_inv, alive):
    """The rest of a judged tick after accumulate_tick added it to the window's sums, on an estimator's window and
    estimate ((2, 4): lambda_hat, variance) arrays, in place: count the tick and, if it closes the window, update the
    filters. Returns whether the estimates moved."""
    window[TICKS] += 1.0
    if window[TICKS] < WINDOW:
        return False
    sums, rigid, uncertainty = window[0:4], window[RIGID_ROW, 0:3], window[UNCERTAINTY_ROW]
    inertia_uncertainty(rigid, d_inv, MODEL_UNCERTAINTY, uncertainty)
    sums[2, :] = uncertainty  # of the window's sum: the mean's, summed as the other rows are
    rigid[:] = 0.0
    window[TICKS] = 0.0
    _kalman_update(estimate[0], estimate[1], sums, alive, Q_PER_UPDATE, R_N2, JUMP_NIS, MIN_INFORMATIVE_N,
                   LAMBDA_CEILING)
    return True


class EffectivenessEstimator:
    """lambda_hat (4,) and std (4,) of rotors 1-4; `update` once per judged tick."""

    def __init__(self, dt: float, d_inv: np.ndarray) -> None:
        """dt: the tick (s); d_inv: the inverse of the four-rotor mixing matrix (rotor thrusts from roll, pitch, yaw
        torque and thrust), through which an inertia error's torque reaches the rotors."""
        self.dt = dt
        self.estimate_array = np.empty((2, 4))  # lambda_hat, variance: `lam` and `var` are its rows
        self.lam, self.var = self.estimate_array
        self.lam[:] = 1.0
        self.var[:] = INITIAL_STD**2
        self.window = np.zeros((6, 4))  # this window's sums, rigid torque, ticks and uncertainty (RIGID_ROW..)
        self._sums = self.window[0:4]
        self._rigid = self.window[RIGID_ROW, 0:3]
        self._d_inv = d_inv

    def reset(self) -> None:
        """Every rotor healthy again, as at start (a repaired vehicle)."""
        self.lam[:] = 1.0
        self.var[:] = INITIAL_STD**2
        self._sums[:] = 0.0
        self.window[TICKS] = 0.0

    @property
    def std(self) -> np.ndarray:
        return np.sqrt(self.var)

    def update(self, f_pred: np.ndarray, measured: np.ndarray, rigid_torque: np.ndarray, alive: np.ndarray) -> bool:
        """One judged tick: predicted thrusts f_pred (N), the thrusts the residual measured (N), the rigid body's
        torque J alpha + w x J w (N m, body: an inertia error of MODEL_UNCERTAINTY of the window's mean, through
        D^-1, adds its square to R), rotors still carrying a propeller (a rotor no longer flown keeps its
        estimate). Returns whether the estimates moved (the tick closed a window)."""
        accumulate_tick(self._sums, self._rigid, f_pred, measured, rigid_torque)
        return tick_accumulated(self.window, self.estimate_array, self._d_inv, alive)

    def settle(self, rotor: int, value: float) -> None:
        """Rotor 1..4's effectiveness is known (an announced loss: 0), for certain. A rotor no longer flown keeps
        its estimate from then on (nothing updates it)."""
        self.lam[rotor - 1] = value
        self.var[rotor - 1] = 0.0

    def estimate(self, rotor: int) -> tuple[float, float]:
        """(lambda_hat, standard deviation) of rotor 1..4."""
        i = rotor - 1
        return float(self.lam[i]), math.sqrt(float(self.var[i]))
