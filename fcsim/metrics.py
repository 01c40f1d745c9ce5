"""Scoring a flight the way the paper's scenario is scored (docs/scoring.md).

The log is recorded at the controller rate (500 Hz); the score samples it at exactly `rate_hz` (100 Hz) on
t_start <= t <= t_end (0..25 s: 2501 samples) and compares the true position with the raw step references
(columns x_ref, y_ref, z_ref):

    MSE3 = mean_k |p_ref(t_k) - p(t_k)|^2   [m^2],   RMSE3 = sqrt(MSE3)   [m]

It also compares the position with the response of a second-order prototype (natural frequency w_n, damping
zeta) to the same reference signal, the ideal an outer loop designed to that spec would fly. The prototype is
evaluated exactly: the reference is piecewise constant between log rows, so the response is the sum of
analytic step responses, one per change of the reference.

For a perfect second-order response the integral of the squared error per m^2 of step is
(1 + 4 zeta^2) / (4 zeta w_n) s (`prototype_step_cost`). The paper's two steps (2 m in x, 1.5 m in z:
6.25 m^2) over 25 s therefore cost 6.25 (1 + 4 zeta^2) / (4 zeta w_n) / 25 m^2 of MSE3: 0.278 / 0.139 /
0.093 at w_n = 1 / 2 / 3 rad/s with zeta = 0.8 (0.264 / 0.132 / 0.088 with zeta = 0.7).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass

import numpy as np

from fcsim.flightlog import COLUMNS, INDEX, FlightLog

# The outer loop's design spec that the prototype stands for. w_n = 2 rad/s with zeta = 0.8 costs 0.139 m^2
# of MSE3 on the paper's steps, next to the paper's best figure (Case I LQI, 0.1385).
DEFAULT_NATURAL_FREQUENCY_RAD_S = 2.0
DEFAULT_DAMPING = 0.8

POSITION = ("x", "y", "z")
REFERENCE = ("x_ref", "y_ref", "z_ref")
COMMANDS = ("cmd1", "cmd2", "cmd3", "cmd4")

# Columns that hold a value from one tick to the next (commands, references, modes): between log rows they
# are taken from the earlier row, never interpolated. The rest (the measured state) interpolate linearly.
_HELD_COLUMNS = frozenset(
    REFERENCE + COMMANDS + ("lam1", "lam2", "lam3", "lam4", "nbar_x", "nbar_y", "nbar_z", "config")
)
_HELD_MASK = np.array([name in _HELD_COLUMNS for name in COLUMNS])

# A log row this close to a sample instant (s) is that instant (float round-off of k * dt).
_TIME_TOLERANCE_S = 1e-6


@dataclass(frozen=True)
class Scores:
    """A flight's scores (SI units). NaN where a figure is undefined (e.g. no rotor ever commanded)."""

    mse3: float  # mean |p_ref - p|^2 over the samples, m^2
    mse_x: float  # m^2
    mse_y: float  # m^2
    mse_z: float  # m^2
    rmse3: float  # sqrt(mse3), m
    mse3_vs_prototype: float  # mean |p_proto - p|^2: error against the ideal second-order response, m^2
    rmse3_vs_prototype: float  # m
    mse3_prototype: float  # mean |p_ref - p_proto|^2: the score a perfect prototype response would get, m^2
    max_position_error_m: float  # max |p_ref - p| over every log row in the window, m
    thrust_running_min_n: float  # least thrust command of a rotor commanded to run (cmd > 0), N
    thrust_running_max_n: float  # most thrust command of any rotor, N
    samples: int  # number of samples scored (2501 for a complete 0..25 s flight at 100 Hz)
    complete: bool  # the log covers every sample instant of the window
    t_start: float  # s
    t_end: float  # s
    rate_hz: float  # Hz
    natural_frequency_rad_s: float  # prototype w_n, rad/s
    damping: float  # prototype zeta

    def rotor_limits_ok(self, thrust_min: float, thrust_max: float, tol: float = 1e-6) -> bool:
        """True when every running rotor's command stayed within [thrust_min, thrust_max] N (tol in N)."""
        low_ok = math.isnan(self.thrust_running_min_n) or self.thrust_running_min_n >= thrust_min - tol
        high_ok = math.isnan(self.thrust_running_max_n) or self.thrust_running_max_n <= thrust_max + tol
        return bool(low_ok and high_ok)

    def as_dict(self) -> dict[str, float | int | bool | None]:
        """Plain JSON-ready values (NaN becomes None)."""
        out: dict[str, float | int | bool | None] = {}
        for key, value in asdict(self).items():
            if isinstance(value, float) and math.isnan(value):
                out[key] = None
            else:
                out[key] = value
        return out


# --- the second-order prototype ------------------------------------------------------------------------


def prototype_step_cost(natural_frequency: float, damping: float) -> float:
    """Integral over t >= 0 of the squared error (1 - s(t))^2 of the unit step response s of
    w_n^2 / (s^2 + 2 zeta w_n s + w_n^2): (1 + 4 zeta^2) / (4 zeta w_n), in s (m^2 s per m^2 of step)."""
    _check_prototype(natural_frequency, damping)
    return (1.0 + 4.0 * damping**2) / (4.0 * damping * natural_frequency)


def second_order_step(tau: np.ndarray, natural_frequency: float, damping: float) -> np.ndarray:
    """Unit step response of w_n^2 / (s^2 + 2 zeta w_n s + w_n^2) at times tau (s) after the step; 0 for
    tau < 0. Under-, critically and over-damped forms."""
    _check_prototype(natural_frequency, damping)
    tau = np.asarray(tau, dtype=float)
    t = np.maximum(tau, 0.0)
    wn, z = natural_frequency, damping
    if abs(z - 1.0) < 1e-9:
        s = 1.0 - np.exp(-wn * t) * (1.0 + wn * t)
    elif z < 1.0:
        root = math.sqrt(1.0 - z * z)
        wd = wn * root
        s = 1.0 - np.exp(-z * wn * t) * (np.cos(wd * t) + (z / root) * np.sin(wd * t))
    else:
        root = math.sqrt(z * z - 1.0)
        s1, s2 = -wn * (z - root), -wn * (z + root)
        s = 1.0 + (s2 * np.exp(s1 * t) - s1 * np.exp(s2 * t)) / (s1 - s2)
    return np.where(tau >= 0.0, s, 0.0)


def prototype_response(
    log_t: np.ndarray,
    log_ref: np.ndarray,
    sample_t: np.ndarray,
    natural_frequency: float,
    damping: float,
) -> np.ndarray:
    """Exact response of the second-order prototype to a piecewise-constant reference.

    log_t (n,) s and log_ref (n,) or (n, axes): the reference holds log_ref[k] from log_t[k] on. The prototype
    starts at rest at log_ref[0]. Returns the response at sample_t (m,) s, shaped (m,) or (m, axes).
    """
    log_t = np.asarray(log_t, dtype=float)
    ref = np.asarray(log_ref, dtype=float)
    squeeze = ref.ndim == 1
    ref2 = ref[:, None] if squeeze else ref
    sample_t = np.asarray(sample_t, dtype=float)
    out = np.tile(ref2[0], (sample_t.size, 1))
    for axis in range(ref2.shape[1]):
        jumps = np.diff(ref2[:, axis])
        where = np.nonzero(jumps)[0]
        step_t, step_size = log_t[where + 1], jumps[where]
        for lo in range(0, where.size, 256):  # bound memory: samples x 256 at a time
            tau = sample_t[:, None] - step_t[None, lo : lo + 256]
            s = second_order_step(tau, natural_frequency, damping)
            out[:, axis] += s @ step_size[lo : lo + 256]
    return out[:, 0] if squeeze else out


def _check_prototype(natural_frequency: float, damping: float) -> None:
    if not (natural_frequency > 0 and math.isfinite(natural_frequency)):
        raise ValueError(f"natural frequency must be positive (rad/s), got {natural_frequency}")
    if not (damping > 0 and math.isfinite(damping)):
        raise ValueError(f"damping must be positive, got {damping}")


# --- sampling ----------------------------------------------------------------------------------------


def sample_times(t_start: float, t_end: float, rate_hz: float) -> np.ndarray:
    """The instants t_start + k / rate_hz, k = 0..round((t_end - t_start) rate_hz), s (both ends included)."""
    if rate_hz <= 0:
        raise ValueError(f"rate must be positive (Hz), got {rate_hz}")
    if t_end < t_start:
        raise ValueError(f"t_end {t_end} s is before t_start {t_start} s")
    n = int(round((t_end - t_start) * rate_hz))
    return t_start + np.arange(n + 1) / rate_hz


def resample(log: FlightLog, times: Sequence[float] | np.ndarray) -> np.ndarray:
    """Rows of the log at the given instants (s), shape (len(times), len(COLUMNS)).

    A log row within 1 us of an instant is taken as is (the 100 Hz instants fall on rows of a 500 Hz log).
    Between rows the measured state is interpolated linearly and held columns (references, commands,
    effectiveness, configuration) keep the earlier row's value. Instants outside the log take the end row.
    The "t" column of the result is the requested instant.
    """
    if len(log) == 0:
        raise ValueError("the flight log is empty")
    data = log.data
    t = data[:, INDEX["t"]]
    times = np.asarray(times, dtype=float)
    hi = np.clip(np.searchsorted(t, times, side="left"), 0, len(t) - 1)
    lo = np.clip(hi - 1, 0, len(t) - 1)
    nearest = np.where(np.abs(t[lo] - times) <= np.abs(t[hi] - times), lo, hi)
    exact = np.abs(t[nearest] - times) <= _TIME_TOLERANCE_S
    span = t[hi] - t[lo]
    with np.errstate(invalid="ignore", divide="ignore"):
        w = np.where(span > 0, (times - t[lo]) / span, 0.0)
    w = np.clip(w, 0.0, 1.0)
    interp = data[lo] + w[:, None] * (data[hi] - data[lo])
    held = np.where((w >= 1.0)[:, None], data[hi], data[lo])
    out = np.where(_HELD_MASK[None, :], held, interp)
    out[exact] = data[nearest[exact]]
    out[:, INDEX["t"]] = times
    return out


def _covered(log: FlightLog, times: np.ndarray) -> np.ndarray:
    """Mask of instants within the log's time span, extended by one log period at each end."""
    t = log["t"]
    period = float(np.median(np.diff(t))) if len(t) > 1 else 0.0
    slack = period + _TIME_TOLERANCE_S
    return (times >= t[0] - slack) & (times <= t[-1] + slack)


# --- scores ------------------------------------------------------------------------------------------


def score(
    log: FlightLog,
    t_start: float = 0.0,
    t_end: float = 25.0,
    rate_hz: float = 100.0,
    natural_frequency_rad_s: float = DEFAULT_NATURAL_FREQUENCY_RAD_S,
    damping: float = DEFAULT_DAMPING,
) -> Scores:
    """Score a flight (docs/scoring.md): sample at rate_hz (Hz) on t_start <= t <= t_end (s).

    Instants the log does not reach (a flight that ended early) are left out: `samples` counts those
    scored and `complete` says whether all were. Raises ValueError if the log reaches none of them.
    """
    _check_prototype(natural_frequency_rad_s, damping)
    if len(log) == 0:
        raise ValueError("the flight log is empty")
    times = sample_times(t_start, t_end, rate_hz)
    covered = _covered(log, times)
    if not covered.any():
        raise ValueError(
            f"the flight log ({log['t'][0]:.3f}..{log['t'][-1]:.3f} s) does not reach {t_start}..{t_end} s"
        )
    times_in = times[covered]
    rows = resample(log, times_in)
    pos = rows[:, [INDEX[c] for c in POSITION]]
    ref = rows[:, [INDEX[c] for c in REFERENCE]]
    err2 = (ref - pos) ** 2
    mse_axes = err2.mean(axis=0)
    mse3 = float(mse_axes.sum())

    proto = prototype_response(log["t"], log.columns(*REFERENCE), times_in, natural_frequency_rad_s, damping)
    mse3_proto_vs_pos = float(((proto - pos) ** 2).sum(axis=1).mean())
    mse3_proto_vs_ref = float(((proto - ref) ** 2).sum(axis=1).mean())

    t = log["t"]
    window = (t >= t_start - _TIME_TOLERANCE_S) & (t <= t_end + _TIME_TOLERANCE_S)
    if window.any():
        full_err = log.columns(*REFERENCE)[window] - log.columns(*POSITION)[window]
        max_err = float(np.sqrt((full_err**2).sum(axis=1)).max())
    else:
        max_err = float(np.sqrt(err2.sum(axis=1)).max())

    thrust_min, thrust_max = running_thrust_range(log, t_start, t_end)
    return Scores(
        mse3=mse3,
        mse_x=float(mse_axes[0]),
        mse_y=float(mse_axes[1]),
        mse_z=float(mse_axes[2]),
        rmse3=math.sqrt(mse3),
        mse3_vs_prototype=mse3_proto_vs_pos,
        rmse3_vs_prototype=math.sqrt(mse3_proto_vs_pos),
        mse3_prototype=mse3_proto_vs_ref,
        max_position_error_m=max_err,
        thrust_running_min_n=thrust_min,
        thrust_running_max_n=thrust_max,
        samples=int(times_in.size),
        complete=bool(covered.all()),
        t_start=float(t_start),
        t_end=float(t_end),
        rate_hz=float(rate_hz),
        natural_frequency_rad_s=float(natural_frequency_rad_s),
        damping=float(damping),
    )


def running_thrust_range(
    log: FlightLog, t_start: float = 0.0, t_end: float = math.inf
) -> tuple[float, float]:
    """(min, max) thrust command (N) over rotors commanded to run (cmd > 0), log rows t_start < t <= t_end.
    (nan, nan) if no rotor was commanded to run."""
    t = log["t"]
    rows = (t > t_start) & (t <= t_end + _TIME_TOLERANCE_S)
    cmd = log.columns(*COMMANDS)[rows]
    running = cmd[cmd > 0]
    if running.size == 0:
        return math.nan, math.nan
    return float(running.min()), float(running.max())


def hold_error(log: FlightLog, point: Sequence[float], t_from: float, t_to: float) -> float:
    """Largest distance (m) of the true position from `point` (m, world), log rows t_from <= t <= t_to (s).

    E.g. "within 0.5 m of its hover point 5 s after the failure until t = 20 s":
    hold_error(log, (0, 0, 2), 6.0, 20.0) <= 0.5.
    """
    t = log["t"]
    rows = (t >= t_from - _TIME_TOLERANCE_S) & (t <= t_to + _TIME_TOLERANCE_S)
    if not rows.any():
        raise ValueError(f"the flight log has no rows within {t_from}..{t_to} s")
    d = log.columns(*POSITION)[rows] - np.asarray(point, dtype=float)[None, :]
    return float(np.sqrt((d**2).sum(axis=1)).max())
