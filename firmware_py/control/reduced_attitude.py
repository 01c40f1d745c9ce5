"""Reduced-attitude control after a propeller loss (Mueller & D'Andrea; the paper's LQI and MPC).

The vehicle spins about its primary axis n̄ (body-fixed, from the relaxed-hover solution) and gives up yaw.
The controlled direction is the desired thrust direction n_des (world, from the position loop) seen in body
axes, n = R^T n_des; driving (p, q, n_x, n_y) to the equilibrium (p̄, q̄, n̄_x, n̄_y) aligns the spin axis with
n_des. Total thrust is set so that its component along n_des gives the demanded force: sum F = |f| / n_z.

Design model (firmware_py.control.linearize): exact linearisation + motor-lag states + integrators on the
axis errors, discretised at the controller period. Inputs (paper Eq 25/26): u1 = dF_b - dF_a, u2 = dF_opp.

Before the reduced-attitude law takes over, a spin-up phase flies on the opposing pair alone (the rotor
opposite a single lost one is stopped), with their differential thrust damping the tilt they can reach,
until the body spins fast enough (Mueller & D'Andrea switch at about 10 rad/s).
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass, field

import numpy as np

from firmware_py.airframe import Airframe
from firmware_py.control import design_cache
from firmware_py.control.attitude import limit_tilt
from firmware_py.control.hover import HoverError, RelaxedHover, solve_relaxed_hover
from firmware_py.control.linearize import is_stabilisable, linearize, with_integrators, with_motor_lag
from firmware_py.control.lqi import BrysonLimits, bryson_weights, design_lqi, discretise
from firmware_py.control.mpc import ReducedAttitudeMPC
from firmware_py.control.phase import Phase
from firmware_py.control.schedule import (
    ScheduleSettings,
    quasi_hover,
    rho_at,
    spin_rate_grid,
    switch_on_rate,
)
from firmware_py.jit import njit


@dataclass(frozen=True)
class ReducedAttitudeTuning:
    bryson: BrysonLimits = field(default_factory=BrysonLimits)
    mpc_horizon: int = 20
    mpc_period_ticks: int = 2  # the MPC's sample time, in controller ticks
    max_tilt_rad: float = math.radians(35.0)
    min_axis_z: float = 0.3  # lower bound on n_z when dividing the force by it
    schedule: ScheduleSettings = field(default_factory=ScheduleSettings)
    mpc_grid_stride: int = 3  # the MPC keeps a QP at every this-many schedule points
    max_tilt_rate_rad_s: float = 8.0  # slew limit of the desired thrust direction
    time_scale_separation: float = 2.5  # inner-loop decay rate / outer-loop natural frequency, at least
    max_gain: float = 1e3  # design points whose LQI gain exceeds this (N per state unit) are left out
    # The gains are designed for motors this many times slower than the airframe says: robust to slower motors (a
    # campaign over motor lag: with 1.5, a rotor lost with 22.5 ms motors and +-20 % mass survives as with 15 ms;
    # with 1 it crashed), at no cost on the paper's scenario (MSE3 within 0.002 m^2). docs/controllers.md.
    design_lag_scale: float = 1.5


@njit(cache=True)
def _desired_direction(force_world, previous, has_previous, max_tilt_rad, max_step_rad):
    """Unit desired thrust direction (world) from the demanded force, tilt-limited and slewed from `previous`
    (if has_previous) by at most max_step_rad (a step in the position reference must not become a step in the
    attitude reference); also |force| (N)."""
    fmag = math.sqrt(force_world[0] ** 2 + force_world[1] ** 2 + force_world[2] ** 2)
    target = limit_tilt(force_world, max_tilt_rad)
    if not has_previous:
        return target, fmag
    cos = min(1.0, previous[0] * target[0] + previous[1] * target[1] + previous[2] * target[2])
    angle = math.acos(cos)
    if angle > max_step_rad:
        w = math.sin(max_step_rad) / math.sin(angle)
        v = math.sin(angle - max_step_rad) / math.sin(angle)
        target = v * previous + w * target
        target /= math.sqrt(target[0] ** 2 + target[1] ** 2 + target[2] ** 2)
    return target, fmag


@njit(cache=True)
def _integrate(z, x, integrated, dt):
    """Integrators on the axis errors: z += dt * x[integrated]."""
    for j in range(integrated.shape[0]):
        z[j] += dt * x[integrated[j]]


@njit(cache=True)
def _reduced_state(R, rate, n_world, fmag, min_axis_z, s_bar, thrust_bar, f_est, running, z):
    """The design model's state x = (s - s̄, dF of running rotors, z), n in body axes, and the nominal rotor
    thrusts f_nom (N): thrust_bar scaled so that sum F = |f| / n_z carries the demanded force along n."""
    n_b = R.T @ n_world
    scale = fmag / max(n_b[2], min_axis_z) / thrust_bar.sum()
    f_nom = thrust_bar * scale
    k = running.shape[0]
    x = np.empty(4 + k + z.shape[0])
    x[0] = rate[0] - s_bar[0]
    x[1] = rate[1] - s_bar[1]
    x[2] = n_b[0] - s_bar[2]
    x[3] = n_b[1] - s_bar[3]
    for j in range(k):
        i = running[j]
        x[4 + j] = f_est[i] - f_nom[i]
    for j in range(z.shape[0]):
        x[4 + k + j] = z[j]
    return x, n_b, f_nom


@njit(cache=True, aot="f8[:, ::1], f8[::1], f8[::1], f8[::1], b1, f8, f8, f8, f8[::1], f8[::1], f8[::1], i8[::1], "
                      "f8[::1]")
def _observe(R, rate, force_world, previous, has_previous, max_tilt_rad, max_step_rad, min_axis_z, s_bar,
             thrust_bar, f_est, running, z):
    """One tick's view of the design model: the desired direction n (world, slewed), the state x, n in body
    axes and the nominal thrusts f_nom (N); see _desired_direction and _reduced_state."""
    n_world, fmag = _desired_direction(force_world, previous, has_previous, max_tilt_rad, max_step_rad)
    x, n_b, f_nom = _reduced_state(R, rate, n_world, fmag, min_axis_z, s_bar, thrust_bar, f_est, running, z)
    return n_world, x, n_b, f_nom


@dataclass
class OperatingPoint:
    """One grid point of the schedule: quasi-equilibrium and the gains designed about it."""

    spin_rate_rad_s: float  # |r|
    hover: RelaxedHover
    s_bar: np.ndarray  # (p̄, q̄, n̄_x, n̄_y)
    thrust_bar: np.ndarray  # (4,) N at m g
    K: np.ndarray  # LQI gain, u = -K x
    mpc: ReducedAttitudeMPC | None = None
    bandwidth_rad_s: float = 0.0  # slowest closed-loop attitude decay rate (integrator modes left out), 1/s

    def __post_init__(self) -> None:
        self.K_neg = -self.K  # u = K_neg x, without negating K every tick
        self.reference = np.concatenate([self.s_bar, self.thrust_bar])  # both in one argument of the compiled tick

    @property
    def thrust_total(self) -> float:
        return float(self.thrust_bar.sum())


@dataclass
class Family:
    """Operating points sharing one structure: which rotors fly, which inputs, which integrators."""

    running: np.ndarray  # 0-based rotor indices with motor-lag states, ascending
    T: np.ndarray  # (4, n_u) allocation, dF = T u
    integrated: list[int]  # reduced-attitude state indices with integrators
    points: list[OperatingPoint]

    def __post_init__(self) -> None:
        # A contiguous, writable copy (the spin-up family's is a column of the full allocation, the linear model's is
        # read-only): a read-only T would be another signature of the compiled tick to load (20 ms a process)
        self.T = np.array(self.T, order="C")
        self.grid = [pt.spin_rate_rad_s for pt in self.points]
        self.mpc_points = [pt for pt in self.points if pt.mpc is not None]
        self.integrated_array = np.array(self.integrated, dtype=np.int64)
        # The running rotors and the integrators in one argument of the compiled tick: count, running, integrated.
        self.layout = np.array([len(self.running), *self.running, *self.integrated], dtype=np.int64)
        # Midpoints between grid points: the nearest point is found by bisection.
        self._bounds = [0.5 * (a + b) for a, b in zip(self.grid[:-1], self.grid[1:], strict=True)]

    def nearest(self, spin_rate: float) -> OperatingPoint:
        return self.points[bisect.bisect_left(self._bounds, spin_rate)]

    def nearest_mpc(self, spin_rate: float) -> OperatingPoint:
        return min(self.mpc_points, key=lambda pt: abs(pt.spin_rate_rad_s - spin_rate))


def _augment(model, running: np.ndarray, T: np.ndarray, integrated: list[int], sigma: float):
    """Design model: reduced attitude + motor lag of `running` rotors + integrators (continuous time)."""
    k, m = len(running), T.shape[1]
    A_lag = np.zeros((4 + k, 4 + k))
    A_lag[:4, :4] = model.A
    A_lag[:4, 4:] = model.B_rotor[:, running]
    A_lag[4:, 4:] = -np.eye(k) / sigma
    B_lag = np.zeros((4 + k, m))
    B_lag[4:] = T[running] / sigma
    return with_integrators(A_lag, B_lag, integrated)


@njit(cache=True)
def _allocate(f_nom, delta, pair_a, pair_b, opposite, lo, hi):
    """Rotor commands (N) from nominal thrusts f_nom and the controller's deviations delta, within [lo, hi].

    Attitude before altitude: the pair (a, b) first shifts together (a torque-free change of total thrust)
    to make room for its differential; only if the differential alone exceeds the range is it scaled down.
    The opposite rotor (case I, index >= 0) is clipped on its own; when its nominal share is below the floor
    it may stop. Failed rotors get 0. Returns (commands, saturated)."""
    cmd = np.zeros(4)
    ca = f_nom[pair_a] + delta[pair_a]
    cb = f_nom[pair_b] + delta[pair_b]
    span = hi - lo
    saturated = False
    if abs(ca - cb) > span:
        scale = span / abs(ca - cb)
        mid = 0.5 * (ca + cb)
        ca = mid + (ca - mid) * scale
        cb = mid + (cb - mid) * scale
        saturated = True
    s_lo = max(lo - ca, lo - cb)
    s_hi = min(hi - ca, hi - cb)
    shift = min(max(0.0, s_lo), s_hi)
    if shift != 0.0:
        saturated = True
    cmd[pair_a] = min(max(ca + shift, lo), hi)
    cmd[pair_b] = min(max(cb + shift, lo), hi)
    if opposite >= 0:
        c = f_nom[opposite] + delta[opposite]
        if c > hi:
            cmd[opposite] = hi
            saturated = True
        elif c < lo:
            cmd[opposite] = 0.0 if (f_nom[opposite] < lo and c < 0.5 * lo) else lo
            saturated = True
        else:
            cmd[opposite] = c
    return cmd, saturated


@njit(cache=True, aot="f8[::1], f8[::1], f8[:, ::1], i8, i8, i8, f8, f8, f8[::1], f8[::1], i8[::1], f8, f8[::1], f8")
def _actuate(f_nom, u, T, pair_a, pair_b, opposite, lo, hi, x, z, integrated, dt, f_est, lag):
    """Rotor commands (N) for the input u (dF = T u about f_nom, see _allocate); the integrators z advance
    unless the commands saturated, and the motor-lag model f_est (N) follows the commands (both in place).
    Returns (commands, saturated)."""
    cmd, saturated = _allocate(f_nom, T @ u, pair_a, pair_b, opposite, lo, hi)
    if not saturated:
        _integrate(z, x, integrated, dt)
    for i in range(4):
        f_est[i] = lag * f_est[i] + (1 - lag) * cmd[i]
    return cmd, saturated


# ReducedAttitudeController's per-tick state, one array (one argument for the compiled tick): the motor-lag model
# f_est (N, rotors 1-4), the integrators z (as many as the family has, at most 2), the inputs u (N, at most 2), the
# slewed desired direction n (world) and whether it is set yet (1.0).
F_EST, Z, U, N_WORLD, HAS_N_WORLD = 0, 4, 6, 8, 11
STATE_SIZE = 12
# Its constants (ReducedAttitudeController._constants): the tilt limit (rad), the direction's largest turn in a tick
# (rad), the least n_z divided by, a running rotor's thrust range (N), the tick (s) and the motor lag over a tick.
MAX_TILT, MAX_STEP, MIN_AXIS_Z, THRUST_LO, THRUST_HI, DT, LAG = range(7)


def state_views(state, n_integrators, n_inputs):
    """f_est, z, u and the slewed direction in a controller's state array (views; compiled as _state_views)."""
    return (state[F_EST:F_EST + 4], state[Z:Z + n_integrators], state[U:U + n_inputs],
            state[N_WORLD:N_WORLD + 3])


_state_views = njit(cache=True)(state_views)


@njit(cache=True, aot="f8[:, ::1], f8[::1], f8[::1], f8[::1], f8[::1], f8[:, ::1], f8[:, ::1], i8[::1], i8, i8, "
                      "i8, f8[::1], f8[::1], f8[::1]")
def _lqi_step(R, rate, force_world, constants, reference, K_neg, T, layout, pair_a, pair_b, opposite, state,
              n_body_out, cmd_out):
    """One LQI tick in one compiled call: _observe, u = K_neg x, _actuate. reference: the operating point's s̄ and
    thrust_bar (OperatingPoint.reference); layout: the family's running rotors and integrators (Family.layout);
    state and constants: the controller's (F_EST.., MAX_TILT..), its f_est, z, u and direction advanced in place.
    Writes n in body axes and the rotor commands (N) into the two last arrays (arrays handed back from a compiled
    call cost more than filling them); returns saturated."""
    k = layout[0]
    running, integrated = layout[1:1 + k], layout[1 + k:]
    f_est, z, u, previous = _state_views(state, integrated.shape[0], T.shape[1])
    n_world, x, n_b, f_nom = _observe(R, rate, force_world, previous, state[HAS_N_WORLD] != 0.0, constants[MAX_TILT],
                                      constants[MAX_STEP], constants[MIN_AXIS_Z], reference[0:4], reference[4:8],
                                      f_est, running, z)
    u[:] = K_neg @ x
    cmd, saturated = _actuate(f_nom, u, T, pair_a, pair_b, opposite, constants[THRUST_LO], constants[THRUST_HI], x,
                              z, integrated, constants[DT], f_est, constants[LAG])
    previous[:] = n_world
    state[HAS_N_WORLD] = 1.0
    n_body_out[:] = n_b
    cmd_out[:] = cmd
    return saturated


# Gain schedules depend only on the airframe, the failure, the period and the tuning: designed once per
# process (as an autopilot would at boot) and shared; the MPC solvers' warm starts are reset for each user.
_SCHEDULES: dict[tuple, tuple[Family, Family]] = {}


class ReducedAttitudeController:
    """Rotor thrusts (N) from the body attitude, body rates and the demanded force, for one failure case.

    Two gain-scheduled families: spin-up (the opposing pair alone, input u1, no integrators) for
    |r| below the switch-on rate, and reduced-attitude (all running rotors, integrators on the axis errors).
    """

    def __init__(
        self,
        airframe: Airframe,
        hover: RelaxedHover,
        dt: float,
        kind: str = "lqi",
        tuning: ReducedAttitudeTuning | None = None,
    ) -> None:
        if kind not in ("lqi", "mpc"):
            raise ValueError(f"kind must be 'lqi' or 'mpc', got {kind!r}")
        self.airframe = airframe
        self.hover = hover
        self.dt = dt
        self.kind = kind
        self.tuning = t = tuning or ReducedAttitudeTuning()
        self.design_lag_s = airframe.motor_time_constant_s * t.design_lag_scale  # the motor lag the gains assume
        self.model = model = linearize(airframe, hover, method="exact")
        self.switch_on_rate_rad_s = r_on = switch_on_rate(airframe, hover, t.schedule)
        pair = np.array(sorted(i - 1 for i in hover.pair), dtype=np.int64)
        self._pair = (int(pair[0]), int(pair[1]))
        self._opposite = hover.opposite - 1 if hover.opposite else -1
        key = (design_cache.airframe_key(airframe), hover.failed, hover.rho, dt, kind, t)
        if key not in _SCHEDULES:
            T = np.ascontiguousarray(model.allocation)
            spin_grid = np.arange(0.5 * t.schedule.step_rad_s, r_on + 1e-9, t.schedule.step_rad_s)
            spin_up = self._family(pair, T[:, :1], [], spin_grid, lambda r: 0.0)
            flight = self._family(
                np.array(model.running_indices, dtype=np.int64),
                T,
                self._integrators(model),
                spin_rate_grid(airframe, hover, t.schedule),
                lambda r: rho_at(hover, r, r_on),
            )
            _SCHEDULES[key] = (spin_up, flight)
        self.spin_up, self.flight = _SCHEDULES[key]
        self.lag = math.exp(-dt / airframe.motor_time_constant_s)
        # Per-tick constants, computed once (MAX_TILT..): the commanded direction's largest turn in a tick is
        # max_tilt_rate_rad_s * dt.
        self._constants = np.array([t.max_tilt_rad, t.max_tilt_rate_rad_s * dt, t.min_axis_z, airframe.thrust_min_n,
                                    airframe.thrust_max_n, dt, self.lag])
        self._state = np.zeros(STATE_SIZE)  # F_EST..: f_est, z, u and the slewed direction are views of it
        self.reset()

    _VIEWS = ("f_est", "z", "u", "_n_world")  # views of _state: not pickled, rebuilt from it

    def __getstate__(self) -> dict:
        return {k: v for k, v in self.__dict__.items() if k not in self._VIEWS}

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self._bind_state(self._family_now or self.flight)

    def _bind_state(self, family: Family) -> None:
        """f_est, z, u and the slewed direction as views of _state, z and u sized for the family flown."""
        self.f_est, self.z, self.u, self._n_world = state_views(self._state, len(family.integrated), family.T.shape[1])

    def reset(self) -> None:
        """Forget the flight: integrators, motor-lag model, inputs, the slewed direction and the MPC solvers' warm
        starts, as a controller just built (a flight controller prepares one per failure at boot and resets it
        when that failure happens, instead of designing it in flight)."""
        for family in (self.spin_up, self.flight):
            for point in family.mpc_points:
                point.mpc.reset()
        self._state[:] = 0.0  # no direction set yet (HAS_N_WORLD 0)
        # f_est: the thrust each rotor is believed to produce (motor-lag model), N; z, u: sized by the family flown.
        self._bind_state(self.flight)
        self.n_body = np.array([0.0, 0.0, 1.0])
        self.saturated = False
        self._tick = 0
        self._family_now: Family | None = None
        self._opposite_now = -1  # the opposite rotor (0-based) the family flown commands, -1 for none

    def _integrators(self, model) -> list[int]:
        """Integrators on both axis errors with two inputs; with one input, on the one that keeps the
        design stabilisable (the first of n_x, n_y that keeps it stabilisable: docs/controllers.md, LQI)."""
        if self.hover.opposite is not None:
            return [2, 3]
        A, B = with_motor_lag(model, self.design_lag_s)
        for j in (2, 3):
            if is_stabilisable(*with_integrators(A, B, [j])):
                return [j]
        return []

    def _family(self, running, T, integrated, grid, rho_of) -> Family:
        points = []
        for i, r in enumerate(grid):
            point = self._design(
                r,
                rho_of(r),
                running,
                T,
                integrated,
                with_mpc=self.kind == "mpc" and i % self.tuning.mpc_grid_stride == 0,
            )
            if point is not None:
                points.append(point)
        if self.kind == "mpc" and not any(p.mpc for p in points):
            for i, p in enumerate(points):
                points[i] = self._design(
                    p.spin_rate_rad_s, rho_of(p.spin_rate_rad_s), running, T, integrated, with_mpc=True
                )
                if points[i].mpc is not None:
                    break
        return Family(running, T, integrated, points)

    def _design(self, spin_rate, rho, running, T, integrated, with_mpc) -> OperatingPoint | None:
        a, t, dt = self.airframe, self.tuning, self.dt
        try:
            point = quasi_hover(a, self.hover, spin_rate, rho)
        except HoverError:  # no quasi-equilibrium near the rate where c̄ = 0 (full inertia tensors)
            return None
        model = linearize(a, point, method="exact")
        A_aug, B_aug = _augment(model, running, T, integrated, self.design_lag_s)
        Q, R = bryson_weights(2, 2, len(running), len(integrated), T.shape[1], t.bryson)
        Ad, Bd = discretise(A_aug, B_aug, dt)
        try:
            K, _ = design_lqi(Ad, Bd, Q, R)
        except np.linalg.LinAlgError:  # near the rate where c̄ = 0 the pair alone cannot stabilise the rates
            return None
        if not np.all(np.isfinite(K)) or np.max(np.abs(K)) > t.max_gain:
            return None
        mpc = self._design_mpc(A_aug, B_aug, Q, R) if with_mpc else None
        s_bar = np.array([*point.omega_rad_s[:2], *point.axis[:2]])
        poles = np.log(np.linalg.eigvals(Ad - Bd @ K).astype(complex)) / dt
        attitude = sorted(poles, key=abs)[len(integrated):]
        bandwidth = float(min(-p.real for p in attitude))
        return OperatingPoint(spin_rate, point, s_bar, point.thrust_n.copy(), K, mpc, bandwidth)

    def _input_bounds(self, f_nom: np.ndarray, opposite: int, n_u: int) -> tuple[np.ndarray, np.ndarray]:
        """Bounds on u (N) matching what _allocate can deliver: u1 within the pair's thrust span, u2 within
        the opposite rotor's limits (down to stopped when its share is below the floor)."""
        a = self.airframe
        lo, hi = a.thrust_min_n, a.thrust_max_n
        ia, ib = self._pair
        offset = f_nom[ib] - f_nom[ia]
        lower = np.empty(n_u)
        upper = np.empty(n_u)
        lower[0], upper[0] = -(hi - lo) - offset, (hi - lo) - offset
        if n_u > 1:
            f_opp = f_nom[opposite]
            lower[1] = -f_opp if f_opp < lo else lo - f_opp
            upper[1] = hi - f_opp
        return lower, upper

    def _design_mpc(self, A_aug, B_aug, Q, R) -> ReducedAttitudeMPC | None:
        t, dt = self.tuning, self.dt
        Ts = dt * t.mpc_period_ticks
        Ad, Bd = discretise(A_aug, B_aug, Ts)
        # Weights per unit time match the LQI's: scale the stage cost with the sample time.
        Qm, Rm = Q * (Ts / dt), R * (Ts / dt)
        try:
            Km, Pm = design_lqi(Ad, Bd, Qm, Rm)
        except np.linalg.LinAlgError:
            return None
        mpc = ReducedAttitudeMPC(Ad, Bd, Qm, Rm, Pm, t.mpc_horizon)
        mpc.set_fallback(Km)
        return mpc

    def prime(self, thrust_now_n: np.ndarray) -> None:
        """Start the motor-lag model from the thrusts being commanded when the controller takes over."""
        self.f_est[:] = thrust_now_n

    def outer_loop_frequency(self, spin_rate: float, ceiling: float) -> float:
        """Natural frequency (rad/s) the position loop may use at |r| = spin_rate: the inner loop's slowest
        attitude mode divided by the time-scale separation, at most `ceiling`."""
        bandwidth = self.flight.nearest(spin_rate).bandwidth_rad_s
        return min(max(bandwidth / self.tuning.time_scale_separation, 0.5), ceiling)

    def step(self, R: np.ndarray, rate: np.ndarray, force_world: np.ndarray, phase: Phase) -> np.ndarray:
        family = self.spin_up if phase is Phase.SPIN_UP else self.flight
        if family is not self._family_now:
            self._family_now = family
            self._state[Z:N_WORLD] = 0.0  # integrators and inputs start at 0 (f_est and the direction go on)
            self._bind_state(family)
            self._opposite_now = self._opposite if len(family.running) == 3 else -1
            self._tick = 0
        cmd = self._control(family, R, rate, force_world)
        self._tick += 1
        return cmd

    def _control(self, family: Family, R: np.ndarray, rate: np.ndarray, force_world: np.ndarray) -> np.ndarray:
        spin = abs(float(rate[2]))
        point = family.nearest(spin)
        pair_a, pair_b = self._pair
        if self.kind == "lqi":
            # New arrays every tick, as before (a caller may keep what it was handed).
            self.n_body, cmd = np.empty(3), np.empty(4)
            self.saturated = _lqi_step(R, rate, force_world, self._constants, point.reference, point.K_neg, family.T,
                                       family.layout, pair_a, pair_b, self._opposite_now, self._state, self.n_body,
                                       cmd)
            return cmd
        c, state = self._constants, self._state
        n_world, x, self.n_body, f_nom = _observe(
            R, rate, force_world, self._n_world, state[HAS_N_WORLD] != 0.0, c[MAX_TILT], c[MAX_STEP], c[MIN_AXIS_Z],
            point.s_bar, point.thrust_bar, self.f_est, family.running, self.z)
        self._n_world[:] = n_world
        state[HAS_N_WORLD] = 1.0
        if self._tick % self.tuning.mpc_period_ticks == 0:
            lower, upper = self._input_bounds(f_nom, self._opposite_now, family.T.shape[1])
            self.u[:] = family.nearest_mpc(spin).mpc.solve(x, lower, upper)
        cmd, self.saturated = _actuate(f_nom, self.u, family.T, pair_a, pair_b, self._opposite_now, c[THRUST_LO],
                                       c[THRUST_HI], x, self.z, family.integrated_array, self.dt, self.f_est, self.lag)
        return cmd


def build_reduced_attitude_controller(
    airframe: Airframe, failed: frozenset[int], settings, dt: float, kind: str = "lqi"
) -> ReducedAttitudeController:
    """The controller for a failure case (raises HoverError if no relaxed hover exists)."""
    hover = solve_relaxed_hover(airframe, sorted(failed), rho=settings.rho)
    return ReducedAttitudeController(airframe, hover, dt, kind)


class ControllerLibrary:
    """The reduced-attitude controllers of one airframe and one set of settings: each failure case designed once,
    on first use (or all at once by `design_all`), and handed out reset, as just built.

    A flight controller keeps one; flights that follow each other with the same airframe and settings (the cases of
    a campaign) may share one, so no flight pays the design time (0.1-0.5 s a case on these machines). Flights
    never run at once on one library: a controller handed out belongs to the flight that asked last.

    cached: take a case's design from firmware_py.control.design_cache when it holds it (bit-identical to designing
    it, and no import of scipy.optimize), and store it there otherwise; False designs every case afresh.
    """

    SURVIVABLE = ((1,), (2,), (3,), (4,), (1, 3), (2, 4))  # the failure cases with a relaxed hover in principle

    def __init__(self, airframe: Airframe, settings, dt: float, cached: bool = True) -> None:
        self.airframe = airframe
        self.settings = settings
        self.dt = dt
        self.cached = cached
        self._designed: dict[frozenset[int], ReducedAttitudeController | HoverError] = {}

    @property
    def designed(self) -> dict[frozenset[int], ReducedAttitudeController]:
        """The controllers designed so far, by failure case (a copy; none is reset by reading it)."""
        return {k: v for k, v in self._designed.items() if isinstance(v, ReducedAttitudeController)}

    def get(self, failed: frozenset[int]) -> ReducedAttitudeController:
        """The controller of a failure case, reset (HoverError if the case has no relaxed hover)."""
        found = self._designed.get(failed)
        if found is None:
            found = self._designed[failed] = self._design(failed)
        if isinstance(found, HoverError):
            raise found
        found.reset()
        return found

    def _design(self, failed: frozenset[int]) -> ReducedAttitudeController | HoverError:
        """A failure case's controller, or why it has none: from the disk cache when cached, else designed."""

        def design() -> ReducedAttitudeController | HoverError:
            try:
                return build_reduced_attitude_controller(self.airframe, failed, self.settings, self.dt,
                                                         kind=self.settings.reduced_attitude)
            except HoverError as exc:
                return exc

        if not self.cached:
            return design()
        # An MPC is designed every time: its OSQP solvers cannot be pickled (design_cache.store says False).
        parts = (design_cache.airframe_key(self.airframe), self.settings, self.dt, tuple(sorted(failed)))
        return design_cache.cached(parts, design, (ReducedAttitudeController, HoverError))

    def design_all(self) -> list[ReducedAttitudeController]:
        """Design every survivable case now (boot time); returns the controllers of those that have one."""
        out = []
        for failed in self.SURVIVABLE:
            try:
                out.append(self.get(frozenset(failed)))
            except HoverError:
                continue
        return out
