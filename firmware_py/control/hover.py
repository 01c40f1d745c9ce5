"""Relaxed-hover equilibria of a quadrotor that has lost one propeller or two opposing ones.

Frames and units: body frame B is FLU (z along the rotor axes), world z up; thrusts in N, rates in rad/s.
Rotors: r1 = (l,0,0), r2 = (0,l,0), r3 = (-l,0,0), r4 = (0,-l,0); reaction torque of rotor i is
(-1)^(i+1) k_d F_i about z_B; signed rotor speeds omega_i = s_i sqrt(F_i/k_T) with s = (-1, +1, -1, +1).

A relaxed hover (Mueller & D'Andrea; docs/controllers.md, relaxed-hover solver) is a state in which the body spins at a
constant rate omega about a world-fixed (vertical) axis n while the position stays put on average:

    omega_dot = 0:   omega x (I omega + h_P e3) = tau(F, r),   h_P = I^P_zz * sum_running s_i Omega_i
    n || omega:      n = +/- omega/|omega| with n_z > 0 (n is world "up" seen in body axes)
    vertical force:  (sum F) n_z = m g

Case I (one rotor f lost): the two rotors a, b adjacent to f carry equal thrust F_a = F_b, the rotor
opposite f carries rho F_a. Case II (two opposing rotors lost): the remaining pair carries equal thrust.
Both give a square system of 4 equations (3 Euler rows + vertical force) in 4 unknowns (F_a, p, q, r).
With a diagonal inertia there are closed forms (used as the starting point); the full 3x3 tensor is
solved numerically by continuation from the diagonal closed form (products of inertia switched on
gradually, then rho raised from 0), and the spin axis then tilts away from body z. That branch can end in
a fold: for the paper_table2 tensor near rho = 0.77 (rotor 2 lost), 0.62 (rotor 3) and 0.85 (rotor 4);
beyond it solve_relaxed_hover raises HoverError.

The yaw rate r takes the sign of the net reaction torque (yaw drag balances it), so losing rotor 1 or 3
(which spin like each other) makes the body spin the opposite way to losing rotor 2 or 4. Since n
must point up (n_z > 0), n = omega/|omega| when r > 0 and n = -omega/|omega| when r < 0.

Design-time code: called once per failure configuration, never per control tick.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from firmware_py.airframe import ROTOR_COUNT, ROTOR_SPIN_SIGNS, Airframe
from firmware_py.control import design_cache
from firmware_py.control.attitude import cross

SPIN_SIGNS = np.array(ROTOR_SPIN_SIGNS)  # s_i, rotor i's speed sign about +z_B
REACTION_SIGNS = -SPIN_SIGNS  # (-1)^(i+1): rotor i's reaction torque is REACTION_SIGNS[i] k_d F_i about z_B

# Case I roles, keyed by the failed rotor (1-based): the two rotors held equal (a, b) and the opposite one.
CASE_I_ROLES: dict[int, tuple[tuple[int, int], int]] = {
    1: ((2, 4), 3),
    2: ((1, 3), 4),
    3: ((2, 4), 1),
    4: ((1, 3), 2),
}
OPPOSING_PAIRS = ((1, 3), (2, 4))

RESIDUAL_TOLERANCE = 1e-9  # largest accepted scaled residual of the equilibrium equations


class HoverError(ValueError):
    """The requested relaxed hover does not exist or the solver could not find it."""


@dataclass(frozen=True, eq=False)
class RelaxedHover:
    """A relaxed-hover equilibrium.

    failed: lost rotors (1-based, sorted). rho: the case I thrust ratio F_opposite / F_a as requested
    (not used in case II). thrust_n: (4,) N per rotor 1..4 (0 for lost rotors). omega_rad_s: (3,) body
    rate (p, q, r) in rad/s, body axes. axis: (3,) unit primary axis n̄ in body axes, parallel to omega,
    with n_z > 0 (world up seen from the body). epsilon: 1/|omega| in s. omega_sum_rad_s: signed sum
    s_i Omega_i of the rotors that still carry a propeller (rad/s). coupling_constant: c̄ of docs/controllers.md,
    section 6, (I_xx - I_zz) r̄ / I_xx - I^P_zz omega_sum / I_xx, in 1/s.
    """

    failed: tuple[int, ...]
    rho: float
    thrust_n: np.ndarray = field(repr=False)
    omega_rad_s: np.ndarray = field(repr=False)
    axis: np.ndarray = field(repr=False)
    epsilon: float
    omega_sum_rad_s: float
    coupling_constant: float

    @property
    def case(self) -> str:
        """The case name: "one-rotor" (case I) or "two-opposing" (case II)."""
        return "one-rotor" if len(self.failed) == 1 else "two-opposing"

    @property
    def running(self) -> tuple[int, ...]:
        """Rotors still carrying a propeller (1-based, ascending)."""
        return tuple(i for i in range(1, ROTOR_COUNT + 1) if i not in self.failed)

    @property
    def pair(self) -> tuple[int, int]:
        """Case I: the two rotors held at equal thrust (a, b); case II: the two running rotors."""
        if len(self.failed) == 1:
            return CASE_I_ROLES[self.failed[0]][0]
        a, b = self.running
        return (a, b)

    @property
    def opposite(self) -> int | None:
        """Case I: the rotor opposite the lost one (it carries rho F_a); case II: None."""
        return CASE_I_ROLES[self.failed[0]][1] if len(self.failed) == 1 else None

    @property
    def spin_rate_rad_s(self) -> float:
        """Signed spin rate about the primary axis, omega . n̄ (rad/s): positive = counter-clockwise seen
        from above."""
        return float(self.omega_rad_s @ self.axis)

    @property
    def spin_rate_magnitude_rad_s(self) -> float:
        """|omega| (rad/s)."""
        return float(np.linalg.norm(self.omega_rad_s))

    @property
    def total_thrust_n(self) -> float:
        """Sum of the rotor thrusts (N)."""
        return float(self.thrust_n.sum())

    @property
    def tilt_deg(self) -> float:
        """Angle between the primary axis and body z (degrees)."""
        return math.degrees(math.acos(min(1.0, float(self.axis[2]))))


def solve_relaxed_hover(
    airframe: Airframe,
    failed: Sequence[int],
    rho: float = 0.5,
    vertical_force_n: float | None = None,
) -> RelaxedHover:
    """The relaxed hover of `airframe` with rotors `failed` (1-based) lost.

    rho: case I ratio of the opposite rotor's thrust to the pair's (0 <= rho < 1); ignored in case II.
    vertical_force_n: the vertical force to balance (N, default m g).
    Raises HoverError for impossible requests (adjacent rotors, three rotors, bad numbers) or if the
    solver does not converge.
    """
    lost = _validated_failure(failed)
    rho = _validated_rho(rho)
    weight = airframe.weight_n if vertical_force_n is None else _validated_force(vertical_force_n)
    problem = _Problem(airframe, lost, running_mask(lost), weight)
    x = _solve_branch(problem, rho)
    return _build(problem, rho, x)


def cached_relaxed_hover(airframe: Airframe, failed: Sequence[int], rho: float = 0.5) -> RelaxedHover:
    """solve_relaxed_hover(airframe, failed, rho), taken from firmware_py.control.design_cache when it holds the
    solution (bit-identical; no import of scipy.optimize), else solved and stored. Raises HoverError as it does."""
    lost = tuple(sorted(failed))
    parts = ("relaxed hover", design_cache.airframe_key(airframe), lost, rho)
    return design_cache.cached(parts, lambda: solve_relaxed_hover(airframe, lost, rho=rho), RelaxedHover)


# ---------------------------------------------------------------------------------------------- inputs


def _validated_failure(failed: Sequence[int]) -> tuple[int, ...]:
    try:
        rotors = [int(i) for i in failed]
    except (TypeError, ValueError) as exc:
        raise HoverError(f"failed rotors must be integers 1..4, got {failed!r}") from exc
    if any(float(i) != float(j) for i, j in zip(rotors, failed, strict=True)):
        raise HoverError(f"failed rotors must be integers 1..4, got {list(failed)!r}")
    bad = [i for i in rotors if not 1 <= i <= ROTOR_COUNT]
    if bad:
        raise HoverError(f"rotor numbers must be 1..4, got {bad}")
    lost = tuple(sorted(set(rotors)))
    if len(lost) != len(rotors):
        raise HoverError(f"rotor listed twice in {rotors}")
    if not lost:
        raise HoverError("no rotor lost: a relaxed hover needs one rotor or two opposing rotors lost")
    if len(lost) >= 3:
        raise HoverError(
            f"{len(lost)} rotors lost {lost}: a relaxed hover needs at least two opposing rotors running"
        )
    if len(lost) == 2 and lost not in OPPOSING_PAIRS:
        raise HoverError(
            f"rotors {lost[0]} and {lost[1]} are adjacent: two adjacent rotors lost has no relaxed hover "
            "(only opposing pairs 1,3 or 2,4)"
        )
    return lost


def _validated_rho(rho: float) -> float:
    try:
        value = float(rho)
    except (TypeError, ValueError) as exc:
        raise HoverError(f"rho must be a number in [0, 1), got {rho!r}") from exc
    if not (math.isfinite(value) and 0.0 <= value < 1.0):
        raise HoverError(f"rho must be in [0, 1), got {rho!r}")
    return value


def _validated_force(force: float) -> float:
    value = float(force)
    if not (math.isfinite(value) and value > 0.0):
        raise HoverError(f"vertical_force_n must be a positive finite number of N, got {force!r}")
    return value


def _thrust_pattern(lost: tuple[int, ...], rho: float) -> np.ndarray:
    """(4,) thrusts relative to F_a: 1 on the equal pair, rho on the opposite rotor, 0 on lost rotors."""
    pattern = np.zeros(ROTOR_COUNT)
    if len(lost) == 1:
        (a, b), opp = CASE_I_ROLES[lost[0]]
        pattern[[a - 1, b - 1]] = 1.0
        pattern[opp - 1] = rho
    else:
        for i in range(1, ROTOR_COUNT + 1):
            if i not in lost:
                pattern[i - 1] = 1.0
    return pattern


# --------------------------------------------------------------------------------------------- physics


def rotor_torque(airframe: Airframe, thrust_n: np.ndarray, yaw_rate_rad_s: float) -> np.ndarray:
    """Body torque (N m) of rotor thrusts (4,) N plus yaw drag at yaw rate r (rad/s)."""
    f1, f2, f3, f4 = thrust_n
    ell = airframe.arm_length_m
    return np.array(
        [
            ell * (f2 - f4),
            ell * (f3 - f1),
            airframe.torque_coefficient_m * float(REACTION_SIGNS @ thrust_n)
            - airframe.yaw_drag_n_m_s * yaw_rate_rad_s,
        ]
    )


def signed_rotor_speed_sum(airframe: Airframe, thrust_n: np.ndarray, running: np.ndarray) -> float:
    """omega_Sigma = sum over running rotors of s_i sqrt(F_i / k_T), rad/s (negative thrusts count as 0)."""
    speeds = np.sqrt(np.maximum(thrust_n, 0.0) / airframe.thrust_coefficient_n_s2)
    return float(np.sum(SPIN_SIGNS * speeds * running))


def angular_acceleration(
    airframe: Airframe, omega_rad_s: np.ndarray, thrust_n: np.ndarray, running: np.ndarray
) -> np.ndarray:
    """omega_dot (rad/s^2, body) from I omega_dot + omega x (I omega + h_P e3) = tau, full inertia tensor.

    running: (4,) 1 for rotors that still carry a propeller (they contribute to h_P), 0 otherwise.
    """
    inertia = airframe.inertia_kg_m2
    h_p = airframe.propeller_inertia_zz_kg_m2 * signed_rotor_speed_sum(airframe, thrust_n, running)
    momentum = inertia @ omega_rad_s + np.array([0.0, 0.0, h_p])
    rhs = rotor_torque(airframe, thrust_n, omega_rad_s[2]) - cross(omega_rad_s, momentum)
    return np.linalg.solve(inertia, rhs)


def running_mask(failed: Sequence[int]) -> np.ndarray:
    """(4,) 1.0 for rotors that still carry a propeller, 0.0 for lost ones (failed is 1-based). In case I
    with rho = 0 the opposite rotor still counts as running (at zero thrust)."""
    return np.array([0.0 if i in failed else 1.0 for i in range(1, ROTOR_COUNT + 1)])


# ------------------------------------------------------------------------------------------- solving


@dataclass(frozen=True, eq=False)
class _Problem:
    """What stays fixed while solving: vehicle, lost rotors, running mask (4,), vertical force W (N)."""

    airframe: Airframe
    lost: tuple[int, ...]
    running: np.ndarray
    weight: float

    def pattern(self, rho: float) -> np.ndarray:
        return _thrust_pattern(self.lost, rho)

    def spin(self, rho: float) -> float:
        """Sign of r: that of the net reaction torque (the same for every rho in [0, 1))."""
        return 1.0 if REACTION_SIGNS @ self.pattern(rho) > 0 else -1.0


def _residual(problem: _Problem, inertia: np.ndarray, rho: float, x: np.ndarray) -> np.ndarray:
    """Scaled residual (4,) of the equilibrium equations at x = (F_a, p, q, r) with inertia tensor `inertia`.

    Rows 0-2: tau - omega x (I omega + h_P e3), divided by l W. Row 3: (sum F) n_z - W, divided by W,
    with n_z = spin * r / |omega| (the primary axis points up).
    """
    af = problem.airframe
    thrust = problem.pattern(rho) * x[0]
    omega = x[1:4]
    h_p = af.propeller_inertia_zz_kg_m2 * signed_rotor_speed_sum(af, thrust, problem.running)
    momentum = inertia @ omega + np.array([0.0, 0.0, h_p])
    euler = rotor_torque(af, thrust, omega[2]) - cross(omega, momentum)
    norm = float(np.linalg.norm(omega))
    n_z = problem.spin(rho) * omega[2] / norm if norm > 0 else 0.0
    vertical = thrust.sum() * n_z - problem.weight
    return np.concatenate([euler / (af.arm_length_m * problem.weight), [vertical / problem.weight]])


def _solve_branch(problem: _Problem, rho: float) -> np.ndarray:
    """(F_a, p, q, r) of the relaxed hover, on the branch connected to the diagonal-inertia closed form.

    Diagonal inertia: the closed form, polished by the full solver. Full tensor: continuation, so the
    branch is well defined even where several equilibria exist: (1) switch the products of inertia on
    gradually, I(s) = D + s (I - D), s: 0 -> 1, at rho = 0 in case I (the requested rho in case II);
    (2) case I: raise rho from 0 to the requested value. If the branch ends on the way (a fold: the
    paper_table2 tensor has one at large rho) there is no relaxed hover near it and HoverError is raised.
    """
    inertia = np.asarray(problem.airframe.inertia_kg_m2, dtype=float)
    diagonal = np.diag(np.diag(inertia))
    if np.array_equal(inertia, diagonal):
        x0 = _diagonal_closed_form(problem, rho)
        x = _solve_at(problem, inertia, rho, x0)
        return _checked(problem, inertia, rho, x0 if x is None else x)
    rho_start = 0.0 if len(problem.lost) == 1 else rho
    x = _diagonal_closed_form(problem, rho_start)
    x, reached = _continue(lambda t: (diagonal + t * (inertia - diagonal), rho_start), problem, x)
    if reached < 1.0:
        raise HoverError(
            f"no relaxed hover found for rotor(s) {_names(problem.lost)} lost: the branch from the "
            f"diagonal-inertia solution ends at {100 * reached:.0f}% of the products of inertia"
        )
    if rho != rho_start:
        x, reached = _continue(lambda t: (inertia, rho_start + t * (rho - rho_start)), problem, x)
        if reached < 1.0:
            fold = rho_start + reached * (rho - rho_start)
            raise HoverError(
                f"no relaxed hover for rotor {_names(problem.lost)} lost with rho = {rho:g}: the equilibrium "
                f"branch ends (fold) near rho = {fold:.3f}; use a smaller rho"
            )
    return _checked(problem, inertia, rho, x)


def _continue(
    path: Callable[[float], tuple[np.ndarray, float]], problem: _Problem, x: np.ndarray
) -> tuple[np.ndarray, float]:
    """Follow the solution along path(t) = (inertia, rho), t: 0 -> 1, with adaptive steps.

    Returns the last solution and how far (t) it got: 1.0 when the path was followed to the end.
    """
    done, step = 0.0, 0.25
    while done < 1.0:
        trial = min(1.0, done + step)
        inertia, rho = path(trial)
        candidate = _solve_at(problem, inertia, rho, x)
        if candidate is not None and _close(candidate, x):
            x, done, step = candidate, trial, min(2.0 * step, 0.5)
        else:
            step *= 0.5
            if step < 1e-5:
                break
    return x, done


def _close(new: np.ndarray, old: np.ndarray) -> bool:
    """A continuation step that moved the solution this little stayed on the same branch."""
    return float(np.max(np.abs(new - old) / np.maximum(np.abs(old).max(), 1.0))) < 0.25


def _solve_at(problem: _Problem, inertia: np.ndarray, rho: float, x0: np.ndarray) -> np.ndarray | None:
    """One hybrid-Powell solve (scipy root, "hybr", xtol 1e-14) from x0; None unless it converged on the
    physical branch (positive thrust, spin sign set by the reaction torque)."""

    def residual(x: np.ndarray) -> np.ndarray:
        return _residual(problem, inertia, rho, x)

    from scipy.optimize import root  # here: a flight controller booting from design_cache never imports it

    scale = np.array([max(abs(x0[0]), 1.0), *([max(float(np.linalg.norm(x0[1:])), 1.0)] * 3)])
    sol = root(lambda z: residual(z * scale), x0 / scale, method="hybr", options={"xtol": 1e-14})
    x = sol.x * scale
    if not np.all(np.isfinite(x)) or float(np.max(np.abs(residual(x)))) > RESIDUAL_TOLERANCE:
        return None
    if x[0] <= 0.0 or problem.spin(rho) * x[3] <= 0.0:
        return None
    return x


def _checked(problem: _Problem, inertia: np.ndarray, rho: float, x: np.ndarray) -> np.ndarray:
    """x itself if it solves the equilibrium equations to RESIDUAL_TOLERANCE; HoverError otherwise."""
    worst = float(np.max(np.abs(_residual(problem, inertia, rho, x))))
    if not worst <= RESIDUAL_TOLERANCE:
        raise HoverError(f"relaxed-hover solver did not converge (scaled residual {worst:.3g})")
    if x[0] <= 0.0 or problem.spin(rho) * x[3] <= 0.0:
        raise HoverError("relaxed-hover solver converged to a non-physical branch (negative thrust or spin)")
    return x


def _diagonal_closed_form(problem: _Problem, rho: float) -> np.ndarray:
    """(F_a, p, q, r) from the closed forms with the diagonal of the inertia tensor (docs/controllers.md).

    Yaw: r = k_d sum((-1)^(i+1) F_i) / gamma (the p q (I_yy - I_xx) term vanishes since p q = 0).
    Roll/pitch with diagonal inertia: q = tau_x / ((I_zz - I_yy) r + h_P),
    p = tau_y / ((I_xx - I_zz) r - h_P). Then a 1-D root search (brentq) on F_a for (sum F) n_z = W.
    """
    af = problem.airframe
    diag = np.diag(af.inertia_kg_m2)
    pattern = problem.pattern(rho)
    spin = problem.spin(rho)

    def rates(f_a: float) -> np.ndarray:
        thrust = pattern * f_a
        r = af.torque_coefficient_m * float(REACTION_SIGNS @ thrust) / af.yaw_drag_n_m_s
        h_p = af.propeller_inertia_zz_kg_m2 * signed_rotor_speed_sum(af, thrust, problem.running)
        tau = rotor_torque(af, thrust, r)
        q = tau[0] / ((diag[2] - diag[1]) * r + h_p) if tau[0] != 0.0 else 0.0
        p = tau[1] / ((diag[0] - diag[2]) * r - h_p) if tau[1] != 0.0 else 0.0
        return np.array([p, q, r])

    def vertical_excess(f_a: float) -> float:
        omega = rates(f_a)
        return float(pattern.sum() * f_a * spin * omega[2] / np.linalg.norm(omega) - problem.weight)

    low = problem.weight / pattern.sum()
    if vertical_excess(low) >= 0.0:
        return np.concatenate([[low], rates(low)])
    high = 2.0 * low
    for _ in range(60):
        if vertical_excess(high) > 0.0:
            break
        high *= 2.0
    else:
        raise HoverError("no relaxed hover: the spin axis cannot be made vertical enough (diagonal inertia)")
    from scipy.optimize import brentq

    f_a = brentq(vertical_excess, low, high, xtol=1e-14, rtol=1e-14)
    return np.concatenate([[f_a], rates(f_a)])


def _names(rotors: tuple[int, ...]) -> str:
    return ",".join(str(i) for i in rotors)


def _build(problem: _Problem, rho: float, x: np.ndarray) -> RelaxedHover:
    af = problem.airframe
    thrust = problem.pattern(rho) * x[0]
    omega = np.array(x[1:4])
    norm = float(np.linalg.norm(omega))
    axis = problem.spin(rho) * omega / norm
    omega_sum = signed_rotor_speed_sum(af, thrust, problem.running)
    ixx, izz = af.inertia_kg_m2[0, 0], af.inertia_kg_m2[2, 2]
    coupling = (ixx - izz) * omega[2] / ixx - af.propeller_inertia_zz_kg_m2 * omega_sum / ixx
    for arr in (thrust, omega, axis):
        arr.setflags(write=False)
    return RelaxedHover(
        failed=problem.lost,
        rho=rho,
        thrust_n=thrust,
        omega_rad_s=omega,
        axis=axis,
        epsilon=1.0 / norm,
        omega_sum_rad_s=omega_sum,
        coupling_constant=float(coupling),
    )


def equilibrium_residual(
    airframe: Airframe, hover: RelaxedHover, vertical_force_n: float | None = None
) -> np.ndarray:
    """Unscaled residuals of a hover: (omega_dot (3,) rad/s^2 from the full Euler equation,
    |omega x n̄| (rad/s), (sum F) n̄_z - W (N)). All are ~0 at a true equilibrium."""
    weight = airframe.weight_n if vertical_force_n is None else float(vertical_force_n)
    wdot = angular_acceleration(airframe, hover.omega_rad_s, hover.thrust_n, running_mask(hover.failed))
    parallel = float(np.linalg.norm(np.cross(hover.omega_rad_s, hover.axis)))
    vertical = hover.total_thrust_n * float(hover.axis[2]) - weight
    return np.concatenate([wdot, [parallel, vertical]])


__all__ = [
    "HoverError",
    "RelaxedHover",
    "angular_acceleration",
    "equilibrium_residual",
    "rotor_torque",
    "running_mask",
    "signed_rotor_speed_sum",
    "solve_relaxed_hover",
]
