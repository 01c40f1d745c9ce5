"""LQI design for the reduced-attitude loop, Q by Bryson's rule, R = I.

The design model is the reduced-attitude linearisation with motor-lag states and integrators on the primary-axis
errors (Case I: n_x and n_y; Case II: n_x only — with one input, integrating n_y as well is not stabilisable),
discretised with a zero-order hold at the controller period.

The discrete Riccati equation is solved by scipy.linalg (the same computation python-control's dlqr makes without
slycot, to the bit; test_linearize checks it against control.dlqr): importing python-control (and scipy.signal)
costs about a second, more than a whole flight. scipy.linalg itself is imported by the functions that use it: a
flight controller whose designs come from firmware_py.control.design_cache never imports it (0.2 s at every boot).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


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
    from scipy.linalg import expm

    n, m = B.shape
    block = np.vstack((np.hstack((A, B)), np.zeros((m, n + m))))  # exp([[A, B], [0, 0]] dt) = [[Ad, Bd], [0, I]]
    ms = expm(dt * block)[:n, :]
    return np.ascontiguousarray(ms[:, :n]), np.ascontiguousarray(ms[:, n:])


def design_lqi(Ad: np.ndarray, Bd: np.ndarray, Q: np.ndarray, R: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Discrete LQR gain K (u = -K x) and the Riccati solution P (terminal cost for the MPC)."""
    from scipy.linalg import solve, solve_discrete_are

    A, B = np.array(Ad, ndmin=2, dtype=float), np.array(Bd, ndmin=2, dtype=float)
    Q, R = np.array(Q, ndmin=2, dtype=float), np.array(R, ndmin=2, dtype=float)
    cross = np.zeros((Q.shape[0], R.shape[1]))
    P = solve_discrete_are(A, B, Q, R, e=None, s=cross)
    K = solve(B.T @ P @ B + R, B.T @ P @ A + cross.T)
    return np.ascontiguousarray(K), np.ascontiguousarray(P)
