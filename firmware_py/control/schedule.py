"""Gain schedule of the reduced-attitude loop over the spin rate r.

After a failure the body spins up from r = 0 toward the relaxed hover's r̄ with the time constant I_zz/gamma
(about 2 s), so for seconds the vehicle flies far from the equilibrium that the paper linearises about; and the
coupling constant c̄(r) = ((I_xx - I_zz) r - Ipzz ω_Σ) / I_xx changes sign at a low spin rate (8 rad/s for
mueller2014), where one input alone loses control of the rates. The schedule holds, on a grid of spin rates, a
quasi-equilibrium (p̄, q̄, n̄, F̄) with r held — ω̇_x = ω̇_y = 0 (ṙ free), n ∥ ω, (ΣF) n_z = m g — and the LQI gain
designed about it. In Case I the opposite rotor's share ρ(r) ramps from 0 at the switch-on rate to ρ̄ at r̄,
so the quasi-equilibria join the spin-up (ρ = 0, on the pair alone) continuously to the relaxed hover.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from firmware_py.airframe import Airframe
from firmware_py.control.attitude import cross
from firmware_py.control.hover import (
    HoverError,
    RelaxedHover,
    rotor_torque,
    running_mask,
    signed_rotor_speed_sum,
)


@dataclass(frozen=True)
class ScheduleSettings:
    switch_on_margin: float = 1.3  # switch-on rate = this x the rate where c̄ = 0 (at least min_switch_on)
    min_switch_on_rad_s: float = 10.0
    top_factor: float = 1.4  # the grid runs up to this x r̄
    step_rad_s: float = 1.0


def coupling_zero_rate(airframe: Airframe, hover: RelaxedHover) -> float:
    """|r| at which c̄ changes sign when the pair carries the weight (rad/s); 0 if it never does."""
    I = airframe.inertia_kg_m2
    pair_thrust = airframe.weight_n / 2
    omega = np.sqrt(pair_thrust / airframe.thrust_coefficient_n_s2)
    spin_signs = np.array([-1.0, 1.0, -1.0, 1.0])
    a, b = hover.pair
    h = airframe.propeller_inertia_zz_kg_m2 * omega * (spin_signs[a - 1] + spin_signs[b - 1])
    denom = I[0, 0] - I[2, 2]
    r = h / denom
    return abs(r) if r * np.sign(hover.omega_rad_s[2]) > 0 else 0.0


def switch_on_rate(airframe: Airframe, hover: RelaxedHover, settings: ScheduleSettings) -> float:
    """|r| (rad/s) at which reduced-attitude control takes over from the spin-up."""
    return max(settings.min_switch_on_rad_s, settings.switch_on_margin * coupling_zero_rate(airframe, hover))


def rho_at(hover: RelaxedHover, spin_rate: float, r_on: float) -> float:
    """Case I opposite-rotor share at |r| = spin_rate: 0 at r_on, ρ̄ at |r̄| and above."""
    if hover.opposite is None:
        return 0.0
    r_bar = abs(hover.omega_rad_s[2])
    frac = np.clip((spin_rate - r_on) / max(r_bar - r_on, 1e-6), 0.0, 1.0)
    return float(hover.rho * frac)


def quasi_hover(airframe: Airframe, hover: RelaxedHover, spin_rate: float, rho: float) -> RelaxedHover:
    """The quasi-equilibrium at |r| = spin_rate (r's sign as in `hover`) with opposite share rho."""
    sign = float(np.sign(hover.omega_rad_s[2]))
    r = sign * spin_rate
    pattern = np.zeros(4)
    a, b = hover.pair
    pattern[a - 1] = pattern[b - 1] = 1.0
    if hover.opposite is not None:
        pattern[hover.opposite - 1] = rho
    running = running_mask(hover.failed)
    weight = airframe.weight_n
    inertia = airframe.inertia_kg_m2

    def residual(x: np.ndarray) -> np.ndarray:
        f_a, p, q = x
        thrust = pattern * f_a
        omega = np.array([p, q, r])
        # I wdot = rhs with wdot = (0, 0, rdot): the transverse rows, less what the yaw acceleration needs.
        h = airframe.propeller_inertia_zz_kg_m2 * signed_rotor_speed_sum(airframe, thrust, running)
        rhs = rotor_torque(airframe, thrust, r) - cross(omega, inertia @ omega + np.array([0.0, 0.0, h]))
        transverse = rhs[:2] - inertia[:2, 2] / inertia[2, 2] * rhs[2]
        norm = np.linalg.norm(omega)
        n_z = abs(r) / norm if norm > 1e-12 else 1.0
        return np.array([*(transverse / (airframe.arm_length_m * weight)), (thrust.sum() * n_z - weight) / weight])

    from scipy.optimize import fsolve  # here: a flight controller booting from design_cache never imports it

    x0 = np.array([weight / pattern.sum(), 0.0, 0.0])
    x, _, _, msg = fsolve(residual, x0, full_output=True, xtol=1e-12)
    if np.max(np.abs(residual(x))) > 1e-8:  # judged by the residual: at r = 0 fsolve may report no progress
        raise HoverError(f"no quasi-equilibrium at r = {r:.2f} rad/s: {msg}")
    omega = np.array([x[1], x[2], r])
    norm = float(np.linalg.norm(omega))
    axis = sign * omega / norm if norm > 1e-12 else np.array([0.0, 0.0, 1.0])
    return replace(
        hover,
        rho=rho,
        thrust_n=pattern * x[0],
        omega_rad_s=omega,
        axis=axis,
        epsilon=1.0 / norm if norm > 1e-12 else float("inf"),
    )


def spin_rate_grid(airframe: Airframe, hover: RelaxedHover, settings: ScheduleSettings) -> np.ndarray:
    """The |r| values (rad/s) of the schedule, from the switch-on rate to top_factor x |r̄|, r̄ included."""
    r_on = switch_on_rate(airframe, hover, settings)
    r_bar = abs(hover.omega_rad_s[2])
    top = max(settings.top_factor * r_bar, r_on + settings.step_rad_s)
    grid = np.arange(r_on, top + 1e-9, settings.step_rad_s)
    return np.unique(np.concatenate([grid, [r_bar]]))
