"""Wind and sensor-noise settings, and the seeded random processes behind them."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from firmware_py.jit import njit


@dataclass(frozen=True)
class Wind:
    """Constant wind plus Ornstein-Uhlenbeck gusts, world frame (m/s). Acts through linear drag (N s/m)."""

    mean_m_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    gust_std_m_s: float = 0.0  # stationary standard deviation of each gust component
    gust_time_constant_s: float = 1.0
    drag_n_s_m: float = 0.0  # linear drag coefficient on the air-relative velocity


@dataclass(frozen=True)
class SensorNoise:
    """One-sigma white noise added to each sensor frame (SI units)."""

    position_m: float = 0.0
    velocity_m_s: float = 0.0
    attitude_rad: float = 0.0  # small random rotation about each body axis
    gyro_rad_s: float = 0.0
    accel_m_s2: float = 0.0

    @property
    def enabled(self) -> bool:
        return any(v > 0 for v in (self.position_m, self.velocity_m_s, self.attitude_rad, self.gyro_rad_s,
                                   self.accel_m_s2))


NO_NOISE = SensorNoise()
# A motion-capture / good-EKF level of noise, the default for scenarios.
TYPICAL_NOISE = SensorNoise(position_m=0.002, velocity_m_s=0.005, attitude_rad=0.002, gyro_rad_s=0.005,
                            accel_m_s2=0.05)


class NormalDraws:
    """Standard normal draws from a seeded generator, `width` per call to `next`, drawn `block` calls at a time:
    the same numbers in the same order as rng.standard_normal(width) per call (numpy's Generator keeps no
    state between calls but the bit generator's), at a fraction of the cost of a numpy call per tick.
    The generator must serve this object alone (it runs ahead of the draws handed out)."""

    def __init__(self, rng: np.random.Generator, width: int, block: int = 256) -> None:
        self._rng = rng
        self._shape = (block, width)
        self._rows = np.empty((0, width))
        self._next = 0

    def next(self) -> np.ndarray:
        """The next `width` draws (a view of the block: writable, as numba compiles read-only arrays apart)."""
        if self._next == len(self._rows):
            self._rows = self._rng.standard_normal(self._shape)
            self._next = 0
        self._next += 1
        return self._rows[self._next - 1]


@dataclass
class GustProcess:
    """Seeded first-order Gauss-Markov gust velocity (m/s, world), advanced in steps of dt."""

    wind: Wind
    rng: np.random.Generator
    state: np.ndarray = field(default_factory=lambda: np.zeros(3))

    def advance(self, dt: float) -> np.ndarray:
        """Wind velocity (m/s, world) for the next dt seconds."""
        if self.calm:
            return self._mean
        if dt != self._dt:  # the coefficients of a step of dt (a run steps by one period throughout)
            w = self.wind
            a = math.exp(-dt / w.gust_time_constant_s)
            self._dt, self._a, self._b = dt, a, w.gust_std_m_s * math.sqrt(1 - a * a)
        wind = np.empty(3)
        _gust_step(self.state, self._a, self._b, self._normals.next(), self._mean, wind)
        return wind

    @property
    def calm(self) -> bool:
        """No gusts: the wind is the mean and no random numbers are drawn."""
        return self.wind.gust_std_m_s <= 0

    def __post_init__(self) -> None:
        self._mean = np.asarray(self.wind.mean_m_s, dtype=float)
        self._normals = NormalDraws(self.rng, 3)
        self._dt, self._a, self._b = math.nan, 0.0, 0.0


@njit(cache=True, aot="f8[::1], f8, f8, f8[::1], f8[::1], f8[::1]")
def _gust_step(state, a, b, normals, mean, wind):
    """One step of the gust process in place, state = a state + b normals, and wind = mean + state (m/s, world):
    numpy's element-wise arithmetic, compiled (three numpy calls on 3-vectors cost more than the step)."""
    for i in range(3):
        state[i] = state[i] * a + b * normals[i]
        wind[i] = mean[i] + state[i]
