"""LQI design for the reduced-attitude loop (python-control), Q by Bryson's rule, R = I.

The design model is the reduced-attitude linearisation with motor-lag states and integrators on the primary-axis
errors (Case I: n_x and n_y; Case II: n_x only — with one input, integrating n_y as well is not stabilisable),
discretised with a zero-order hold at the controller period.
"""

from __future__ import annotations

from dataclasses import dataclass

import control
import numpy as np
from scipy.signal import cont2discrete


@dataclass(frozen=True)
class BrysonLimits:
    """Largest acceptable deviation of each state (Bryson's rule q_ii = 1 / m_i^2), SI units."""

    rate_rad_s: float = 1.0  # p, q
    axis: float = 0.03  # n_x, n_y (unit vector components)
    thrust_n: float = 1.0  # motor-lag states dF
    integral_s: float = 0.02  # integrals of the axis errors (s)
    input_n: float = 1.0  # R = I / input_n^2; 1 N gives the paper's R = I


def bryson_weights(
    n_rates: int, n_axis: int, n_thrust: int, n_int: int, n_u: int, limits: BrysonLimits
) -> tuple[np.ndarray, np.ndarray]:
    diag = (
        [1 / limits.rate_rad_s**2] * n_rates
        + [1 / limits.axis**2] * n_axis
        + [1 / limits.thrust_n**2] * n_thrust
        + [1 / limits.integral_s**2] * n_int
    )
    return np.diag(diag), np.eye(n_u) / limits.input_n**2


def discretise(A: np.ndarray, B: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Zero-order-hold discretisation of x_dot = A x + B u at period dt (s)."""
    n, m = B.shape
    Ad, Bd, *_ = cont2discrete((A, B, np.eye(n), np.zeros((n, m))), dt, method="zoh")
    return np.ascontiguousarray(Ad), np.ascontiguousarray(Bd)


def design_lqi(Ad: np.ndarray, Bd: np.ndarray, Q: np.ndarray, R: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Discrete LQR gain K (u = -K x) and the Riccati solution P (terminal cost for the MPC)."""
    K, P, _ = control.dlqr(Ad, Bd, Q, R)
    return np.ascontiguousarray(K), np.ascontiguousarray(P)
