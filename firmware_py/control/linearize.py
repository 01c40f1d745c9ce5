"""Linear reduced-attitude model about a relaxed-hover equilibrium (docs/controllers.md, exact linearisation).

State s = (p, q, n_x, n_y): body rates p, q (rad/s, body FLU axes) and the body-axis components of a
world-fixed unit vector n (the desired thrust direction, world up at the equilibrium), which moves as
n_dot = -omega x n with n_z = sqrt(1 - n_x^2 - n_y^2). The yaw rate r is held at its equilibrium value r̄.
Equilibrium s̄ = (p̄, q̄, n̄_x, n̄_y).

Inputs: the paper's Eq 25/26 differential thrusts with the total thrust held (the altitude loop owns it):
    case I  (lost f; pair a, b; opposite o):  u1 = dF_b - dF_a,  u2 = dF_o
            dF_a = -u2/2 - u1/2,  dF_b = -u2/2 + u1/2,  dF_o = u2
    case II (running a, b):                   u1 = dF_b - dF_a,  dF_a = -u1/2,  dF_b = +u1/2
encoded as the allocation matrix T (4 x n_u, rows rotors 1..4, zero rows for lost rotors): dF = T u (N).

method="exact": Jacobians by central differences of the nonlinear model (full inverse-inertia Euler
equation, with the propeller momentum h_P depending on each rotor's thrust through its speed).
method="paper": the paper's approximate Eq 23 with pure torque-arm input gains, for comparison only.

Design-time code: evaluated once per failure configuration, never per control tick.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from firmware_py.airframe import ROTOR_COUNT, Airframe
from firmware_py.control.attitude import cross
from firmware_py.control.hover import RelaxedHover, angular_acceleration, running_mask

STATE_NAMES = ("p", "q", "n_x", "n_y")
METHODS = ("exact", "paper")

RATE_STEP_RAD_S = 1e-5  # central-difference step on p, q (the rate rows are quadratic in omega: exact)
AXIS_STEP = 1e-6  # step on n_x, n_y (dimensionless)
THRUST_STEP_FRACTION = 1e-5  # step on F_i relative to max(F̄_i, W/4)


@dataclass(frozen=True, eq=False)
class ReducedAttitudeModel:
    """s_dot = A (s - s̄) + B u, with u the differential-thrust inputs (N); also per-rotor B_rotor.

    A: (4, 4) in 1/s (rates rows: rad/s^2 per rad/s or per unit n). B: (4, n_u), rad/s^2 per N in the
    rate rows (zero rows for n). B_rotor: (4, 4), the Jacobian with respect to each rotor's thrust
    deviation dF_i (zero columns for lost rotors); B = B_rotor @ allocation. allocation: T (4, n_u),
    dF = T u. equilibrium: s̄ (4,). method: "exact" or "paper".
    """

    A: np.ndarray = field(repr=False)
    B: np.ndarray = field(repr=False)
    B_rotor: np.ndarray = field(repr=False)
    allocation: np.ndarray = field(repr=False)
    equilibrium: np.ndarray = field(repr=False)
    hover: RelaxedHover = field(repr=False)
    state_names: tuple[str, ...]
    input_names: tuple[str, ...]
    method: str

    @property
    def running_indices(self) -> list[int]:
        """0-based indices of the running rotors (ascending), the order of the motor-lag states."""
        return [i - 1 for i in self.hover.running]

    @property
    def n_inputs(self) -> int:
        return self.B.shape[1]


def allocation_matrix(hover: RelaxedHover) -> tuple[np.ndarray, tuple[str, ...]]:
    """T (4 x n_u) mapping the inputs u (N) to per-rotor thrust deviations dF = T u (N), and input names."""
    a, b = hover.pair
    if hover.opposite is None:
        T = np.zeros((ROTOR_COUNT, 1))
        T[a - 1, 0], T[b - 1, 0] = -0.5, 0.5
        return T, (f"u1=dF{b}-dF{a}",)
    opp = hover.opposite
    T = np.zeros((ROTOR_COUNT, 2))
    T[a - 1] = (-0.5, -0.5)
    T[b - 1] = (0.5, -0.5)
    T[opp - 1] = (0.0, 1.0)
    return T, (f"u1=dF{b}-dF{a}", f"u2=dF{opp}")


def reduced_attitude_derivative(
    airframe: Airframe, hover: RelaxedHover, state: np.ndarray, thrust_n: np.ndarray
) -> np.ndarray:
    """Nonlinear s_dot (4,) at state s = (p, q, n_x, n_y) with rotor thrusts (4,) N and r = r̄.

    (p_dot, q_dot) from the full Euler equation; (n_x_dot, n_y_dot) from n_dot = -omega x n.
    """
    p, q, n_x, n_y = state
    omega = np.array([p, q, hover.omega_rad_s[2]])
    n = np.array([n_x, n_y, np.sqrt(max(1.0 - n_x * n_x - n_y * n_y, 0.0))])
    wdot = angular_acceleration(airframe, omega, thrust_n, running_mask(hover.failed))
    ndot = -cross(omega, n)
    return np.array([wdot[0], wdot[1], ndot[0], ndot[1]])


def linearize(airframe: Airframe, hover: RelaxedHover, method: str = "exact") -> ReducedAttitudeModel:
    """The reduced-attitude linear model of `airframe` about `hover`.

    method: "exact" (numerical Jacobians of the nonlinear model) or "paper" (Eq 23 form, comparison only).
    """
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    s_bar = np.array([*hover.omega_rad_s[:2], *hover.axis[:2]])
    T, names = allocation_matrix(hover)
    if method == "exact":
        A = _state_jacobian(airframe, hover, s_bar)
        B_rotor = _thrust_jacobian(airframe, hover, s_bar)
    else:
        A = _paper_state_matrix(hover)
        B_rotor = _paper_thrust_matrix(airframe, hover)
    B = B_rotor @ T
    for arr in (A, B, B_rotor, T, s_bar):
        arr.setflags(write=False)
    return ReducedAttitudeModel(
        A=A,
        B=B,
        B_rotor=B_rotor,
        allocation=T,
        equilibrium=s_bar,
        hover=hover,
        state_names=STATE_NAMES,
        input_names=names,
        method=method,
    )


def _state_jacobian(airframe: Airframe, hover: RelaxedHover, s_bar: np.ndarray) -> np.ndarray:
    """Central-difference d s_dot / d s at (s̄, F̄), 4x4."""
    steps = np.array([RATE_STEP_RAD_S, RATE_STEP_RAD_S, AXIS_STEP, AXIS_STEP])
    steps[:2] *= max(1.0, float(np.linalg.norm(hover.omega_rad_s)))
    A = np.zeros((4, 4))
    for j, h in enumerate(steps):
        e = np.zeros(4)
        e[j] = h
        plus = reduced_attitude_derivative(airframe, hover, s_bar + e, hover.thrust_n)
        minus = reduced_attitude_derivative(airframe, hover, s_bar - e, hover.thrust_n)
        A[:, j] = (plus - minus) / (2.0 * h)
    return A


def _thrust_jacobian(airframe: Airframe, hover: RelaxedHover, s_bar: np.ndarray) -> np.ndarray:
    """d s_dot / d F_i at (s̄, F̄), 4x4, zero columns for lost rotors.

    Central differences; a running rotor at (nearly) zero thrust (case I with rho = 0) gets a forward
    difference, since h_P ~ sqrt(F) has no derivative at F = 0 (the result is then a secant slope).
    """
    B = np.zeros((4, ROTOR_COUNT))
    scale = airframe.weight_n / ROTOR_COUNT
    base = reduced_attitude_derivative(airframe, hover, s_bar, hover.thrust_n)
    for i in hover.running:
        f_bar = float(hover.thrust_n[i - 1])
        h = THRUST_STEP_FRACTION * max(f_bar, scale)
        e = np.zeros(ROTOR_COUNT)
        e[i - 1] = h
        plus = reduced_attitude_derivative(airframe, hover, s_bar, hover.thrust_n + e)
        if f_bar > 2.0 * h:
            minus = reduced_attitude_derivative(airframe, hover, s_bar, hover.thrust_n - e)
            B[:, i - 1] = (plus - minus) / (2.0 * h)
        else:
            B[:, i - 1] = (plus - base) / h
    return B


def _paper_state_matrix(hover: RelaxedHover) -> np.ndarray:
    """The paper's Eq 23 A matrix (Mueller & D'Andrea's approximation)."""
    c = hover.coupling_constant
    r = float(hover.omega_rad_s[2])
    n_z = float(hover.axis[2])
    return np.array(
        [
            [0.0, c, 0.0, 0.0],
            [-c, 0.0, 0.0, 0.0],
            [0.0, -n_z, 0.0, r],
            [n_z, 0.0, -r, 0.0],
        ]
    )


def _paper_thrust_matrix(airframe: Airframe, hover: RelaxedHover) -> np.ndarray:
    """Pure torque-arm gains: rotor i at r_i = (x_i, y_i, 0) gives tau = (y_i, -x_i) dF_i, divided by
    the diagonal inertia (I_xx, I_yy); no h_P or product-of-inertia effects. Zero columns for lost rotors."""
    positions = airframe.rotor_positions_m
    arms = np.vstack([positions[:, 1], -positions[:, 0]])  # 2x4: (tau_x, tau_y) per N of rotor i
    gains = arms / np.diag(airframe.inertia_kg_m2)[:2, None]
    B = np.zeros((4, ROTOR_COUNT))
    B[:2] = gains * running_mask(hover.failed)
    return B


def with_motor_lag(model: ReducedAttitudeModel, time_constant_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Augment the model with first-order motor lag on the running rotors' thrust deviations.

    Augmented state: (p, q, n_x, n_y, dF_j for j in model.hover.running, ascending rotor number), where
    dF_j is the thrust deviation the rotor actually produces (N). dF_dot = (T u - dF) / sigma, and the
    attitude rows are driven by B_rotor dF:
        A_aug = [[A, B_rotor[:, running]], [0, -I / sigma]],  B_aug = [[0], [T[running] / sigma]].
    Returns (A_aug, B_aug), shapes (4 + k, 4 + k) and (4 + k, n_u) with k running rotors.
    """
    sigma = float(time_constant_s)
    if not np.isfinite(sigma) or sigma <= 0.0:
        raise ValueError(f"time_constant_s must be positive, got {time_constant_s!r}")
    idx = model.running_indices
    k = len(idx)
    n_u = model.n_inputs
    A_aug = np.zeros((4 + k, 4 + k))
    A_aug[:4, :4] = model.A
    A_aug[:4, 4:] = model.B_rotor[:, idx]
    A_aug[4:, 4:] = -np.eye(k) / sigma
    B_aug = np.zeros((4 + k, n_u))
    B_aug[4:] = model.allocation[idx] / sigma
    return A_aug, B_aug


def with_integrators(
    A: np.ndarray, B: np.ndarray, integrated_states: list[int] | tuple[int, ...]
) -> tuple[np.ndarray, np.ndarray]:
    """Append integrator states z_dot = s[integrated_states] (for LQI).

    A_i = [[A, 0], [C, 0]], B_i = [[B], [0]], C selecting the integrated states (0-based indices)."""
    n = A.shape[0]
    m = len(integrated_states)
    C = np.zeros((m, n))
    for row, j in enumerate(integrated_states):
        C[row, j] = 1.0
    A_i = np.zeros((n + m, n + m))
    A_i[:n, :n] = A
    A_i[n:, :n] = C
    B_i = np.vstack([B, np.zeros((m, B.shape[1]))])
    return A_i, B_i


def controllability_rank(A: np.ndarray, B: np.ndarray, tol: float | None = None) -> int:
    """Rank of [B, AB, ..., A^(n-1) B] (columns scaled to unit norm before the SVD)."""
    n = A.shape[0]
    blocks = [B]
    for _ in range(n - 1):
        blocks.append(A @ blocks[-1])
    ctrb = np.hstack(blocks)
    norms = np.linalg.norm(ctrb, axis=0)
    ctrb = ctrb[:, norms > 0] / norms[norms > 0]
    return int(np.linalg.matrix_rank(ctrb, tol=tol))


def is_stabilisable(A: np.ndarray, B: np.ndarray, tol: float = 1e-9) -> bool:
    """PBH test: every eigenvalue with Re >= 0 satisfies rank [A - lambda I, B] = n."""
    n = A.shape[0]
    scale = max(float(np.linalg.norm(A)), float(np.linalg.norm(B)), 1.0)
    for lam in np.linalg.eigvals(A):
        if lam.real < -tol * scale:
            continue
        sv = np.linalg.svd(np.hstack([A - lam * np.eye(n), B]), compute_uv=False)
        if sv[n - 1] <= tol * sv[0]:
            return False
    return True
