"""Quadrotor rigid-body dynamics, motor lag, ground contact: pure numba functions, fixed-step RK4.

State vector x (17,): position p (0:3, m, world), velocity v (3:6, m/s, world), attitude quaternion q
(6:10, (w,x,y,z) body->world), body rate omega (10:13, rad/s, body FLU), rotor thrust states F (13:17, N,
the thrust each rotor's motor is producing before propeller effectiveness lambda_i is applied).

Equations (docs/model.md, equations of motion), world z up:
    m pdd = R e3 sum(lambda_i F_i) - m g e3 + f_contact + f_drag
    I wd + w x (I w + h_P) = tau,  h_P = Ipzz * sum(s_i Omega_i) e3 over rotors with a propeller
    tau = (l(F2-F4) - c_y sum F, l(F3-F1) + c_x sum F, k_d(F1-F2+F3-F4) - gamma r) + tau_contact
where the thrust produced is F_i = lambda_i * thrust_scale * (rotor state i), and c is the centre of mass relative
to the rotors' centre (Airframe.cg_offset_m; 0 and thrust_scale 1 for a vehicle as designed).
Motor lag, exact: F <- c F + (1-c) F_cmd with c = exp(-dt/sigma). No wall-clock reads here.
"""

from __future__ import annotations

import math

import numpy as np

from firmware_py.airframe import GRAVITY, Airframe
from firmware_py.jit import njit

STATE_SIZE = 17
P, V, Q, W, F = slice(0, 3), slice(3, 6), slice(6, 10), slice(10, 13), slice(13, 17)

# Parameter vector layout (float64) for the jitted functions.
(
    K_MASS,
    K_ARM,
    K_IPZZ,
    K_KT,
    K_KD,
    K_GAMMA,
    K_SIGMA,
    K_FMIN,
    K_FMAX,
    K_LEG,
    K_GROUND_K,
    K_GROUND_C,
    K_MU,
    K_DRAG,
    K_GRAVITY,
) = range(15)
K_INERTIA = 15  # 9 entries, row-major
K_INERTIA_INV = 24  # 9 entries
K_THRUST_SCALE = 33  # thrust per newton of command (Airframe.thrust_scale)
K_CG = 34  # 3 entries: the centre of mass relative to the rotors' centre, m, body (Airframe.cg_offset_m)
PARAM_SIZE = 37

GROUND_STIFFNESS_N_M = 4000.0  # per foot
GROUND_DAMPING_N_S_M = 40.0  # per foot
GROUND_FRICTION = 0.6  # Coulomb coefficient
FRICTION_SMOOTHING_M_S = 0.01  # regularises Coulomb friction near zero slip speed


def pack_params(airframe: Airframe, drag_n_s_m: float = 0.0) -> np.ndarray:
    """Parameter vector for the jitted dynamics. drag_n_s_m: linear air drag on the relative wind (N s/m)."""
    k = np.zeros(PARAM_SIZE)
    k[K_MASS] = airframe.mass_kg
    k[K_ARM] = airframe.arm_length_m
    k[K_IPZZ] = airframe.propeller_inertia_zz_kg_m2
    k[K_KT] = airframe.thrust_coefficient_n_s2
    k[K_KD] = airframe.torque_coefficient_m
    k[K_GAMMA] = airframe.yaw_drag_n_m_s
    k[K_SIGMA] = airframe.motor_time_constant_s
    k[K_FMIN] = airframe.thrust_min_n
    k[K_FMAX] = airframe.thrust_max_n
    k[K_LEG] = airframe.leg_height_m
    k[K_GROUND_K] = GROUND_STIFFNESS_N_M
    k[K_GROUND_C] = GROUND_DAMPING_N_S_M
    k[K_MU] = GROUND_FRICTION
    k[K_DRAG] = drag_n_s_m
    k[K_GRAVITY] = GRAVITY
    k[K_INERTIA : K_INERTIA + 9] = airframe.inertia_kg_m2.ravel()
    k[K_INERTIA_INV : K_INERTIA_INV + 9] = np.linalg.inv(airframe.inertia_kg_m2).ravel()
    k[K_THRUST_SCALE] = airframe.thrust_scale
    k[K_CG : K_CG + 3] = airframe.cg_offset_m
    return k


@njit(cache=True, aot="f8[::1]")
def rotation_matrix(q: np.ndarray) -> np.ndarray:
    """Body->world rotation matrix of a unit quaternion (w, x, y, z)."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    R = np.empty((3, 3))
    R[0, 0] = 1 - 2 * (y * y + z * z)
    R[0, 1] = 2 * (x * y - w * z)
    R[0, 2] = 2 * (x * z + w * y)
    R[1, 0] = 2 * (x * y + w * z)
    R[1, 1] = 1 - 2 * (x * x + z * z)
    R[1, 2] = 2 * (y * z - w * x)
    R[2, 0] = 2 * (x * z - w * y)
    R[2, 1] = 2 * (y * z + w * x)
    R[2, 2] = 1 - 2 * (x * x + y * y)
    return R


@njit(cache=True)
def foot_position_body(i: int, k: np.ndarray) -> tuple[float, float, float]:
    """Foot i (under rotor i) in body axes about the centre of mass, m (a tuple: no array allocated in the inner
    loops)."""
    ell, cx, cy, cz = k[K_ARM], k[K_CG], k[K_CG + 1], k[K_CG + 2]
    z = -k[K_LEG] - cz
    if i == 0:
        return ell - cx, 0.0 - cy, z
    if i == 1:
        return 0.0 - cx, ell - cy, z
    if i == 2:
        return -ell - cx, 0.0 - cy, z
    return 0.0 - cx, -ell - cy, z


@njit(cache=True, aot="f8[::1], f8[::1], f8[::1], f8[::1], f8[::1]")
def derivative(
    x: np.ndarray, thrust: np.ndarray, lam: np.ndarray, k: np.ndarray, wind: np.ndarray
) -> np.ndarray:
    """dx/dt for the rigid body (rotor states are advanced separately, exactly).

    thrust: F_i (N), lam: lambda_i, wind: air velocity (m/s, world).
    """
    dx = np.zeros(STATE_SIZE)
    q = x[6:10]
    # rotation_matrix(q) as nine scalars (no array in the RK4's inner calls): the same expressions.
    qw, qx, qy, qz = q[0], q[1], q[2], q[3]
    r00 = 1 - 2 * (qy * qy + qz * qz)
    r01 = 2 * (qx * qy - qw * qz)
    r02 = 2 * (qx * qz + qw * qy)
    r10 = 2 * (qx * qy + qw * qz)
    r11 = 1 - 2 * (qx * qx + qz * qz)
    r12 = 2 * (qy * qz - qw * qx)
    r20 = 2 * (qx * qz - qw * qy)
    r21 = 2 * (qy * qz + qw * qx)
    r22 = 1 - 2 * (qx * qx + qy * qy)
    wx, wy, wz = x[10], x[11], x[12]
    m = k[K_MASS]
    ell = k[K_ARM]
    kd = k[K_KD]

    ks = k[K_THRUST_SCALE]
    f1 = lam[0] * thrust[0] * ks
    f2 = lam[1] * thrust[1] * ks
    f3 = lam[2] * thrust[2] * ks
    f4 = lam[3] * thrust[3] * ks
    total = f1 + f2 + f3 + f4

    # Propeller angular momentum (only rotors that still carry a propeller), signed speeds s = (-1, 1, -1, 1).
    omega_sum = 0.0
    for i in range(4):
        if lam[i] > 0.0:
            s = -1.0 if i % 2 == 0 else 1.0
            omega_sum += s * math.sqrt(max(thrust[i], 0.0) / k[K_KT])
    hz = k[K_IPZZ] * omega_sum

    # Force (N, world) and torque (N m, body) as scalars: no arrays allocated in the RK4's inner calls (the same
    # operations, in the same order, as on arrays).
    drag = k[K_DRAG]
    fx = r02 * total - drag * (x[3] - wind[0])
    fy = r12 * total - drag * (x[4] - wind[1])
    fz = r22 * total - drag * (x[5] - wind[2])
    fz -= m * k[K_GRAVITY]

    # Thrust acts at the rotors, r_i - c about the centre of mass c: tau_xy = sum (r_i - c) x F_i e3.
    tx = ell * (f2 - f4) - k[K_CG + 1] * total
    ty = ell * (f3 - f1) + k[K_CG] * total
    tz = kd * (f1 - f2 + f3 - f4) - k[K_GAMMA] * wz

    # Ground contact: spring-damper feet with regularised Coulomb friction.
    for i in range(4):
        rb = foot_position_body(i, k)
        depth = -(x[2] + r20 * rb[0] + r21 * rb[1] + r22 * rb[2])
        if depth > 0.0:
            # foot velocity in world: v + R (w x rb)
            cx = wy * rb[2] - wz * rb[1]
            cy = wz * rb[0] - wx * rb[2]
            cz = wx * rb[1] - wy * rb[0]
            fv0 = x[3] + r00 * cx + r01 * cy + r02 * cz
            fv1 = x[4] + r10 * cx + r11 * cy + r12 * cz
            fv2 = x[5] + r20 * cx + r21 * cy + r22 * cz
            normal = k[K_GROUND_K] * depth - k[K_GROUND_C] * fv2
            if normal > 0.0:
                slip = math.sqrt(fv0 * fv0 + fv1 * fv1 + FRICTION_SMOOTHING_M_S**2)
                fw0 = -k[K_MU] * normal * fv0 / slip
                fw1 = -k[K_MU] * normal * fv1 / slip
                fw2 = normal
                fx += fw0
                fy += fw1
                fz += fw2
                # torque in body axes: rb x (R^T fw)
                fb0 = r00 * fw0 + r10 * fw1 + r20 * fw2
                fb1 = r01 * fw0 + r11 * fw1 + r21 * fw2
                fb2 = r02 * fw0 + r12 * fw1 + r22 * fw2
                tx += rb[1] * fb2 - rb[2] * fb1
                ty += rb[2] * fb0 - rb[0] * fb2
                tz += rb[0] * fb1 - rb[1] * fb0

    for j in range(3):
        dx[j] = x[3 + j]
    dx[3] = fx / m
    dx[4] = fy / m
    dx[5] = fz / m

    # Quaternion kinematics: qd = 0.5 q (x) (0, w)
    dx[6] = 0.5 * (-qx * wx - qy * wy - qz * wz)
    dx[7] = 0.5 * (qw * wx + qy * wz - qz * wy)
    dx[8] = 0.5 * (qw * wy - qx * wz + qz * wx)
    dx[9] = 0.5 * (qw * wz + qx * wy - qy * wx)

    # Euler: I wd = tau - w x (I w + h)
    inertia = k[K_INERTIA : K_INERTIA + 9]
    inv = k[K_INERTIA_INV : K_INERTIA_INV + 9]
    hx = inertia[0] * wx + inertia[1] * wy + inertia[2] * wz
    hy = inertia[3] * wx + inertia[4] * wy + inertia[5] * wz
    hzz = inertia[6] * wx + inertia[7] * wy + inertia[8] * wz + hz
    rhs0 = tx - (wy * hzz - wz * hy)
    rhs1 = ty - (wz * hx - wx * hzz)
    rhs2 = tz - (wx * hy - wy * hx)
    dx[10] = inv[0] * rhs0 + inv[1] * rhs1 + inv[2] * rhs2
    dx[11] = inv[3] * rhs0 + inv[4] * rhs1 + inv[5] * rhs2
    dx[12] = inv[6] * rhs0 + inv[7] * rhs1 + inv[8] * rhs2
    return dx


@njit(cache=True)
def motor_command_limits(cmd: np.ndarray, k: np.ndarray) -> np.ndarray:
    """What the ESCs make of a thrust command (N).

    <= 0 or NaN stops the rotor; otherwise clipped to [Fmin, Fmax].
    """
    out = np.zeros(4)
    for i in range(4):
        c = cmd[i]
        if c > 0.0:
            out[i] = min(max(c, k[K_FMIN]), k[K_FMAX])
    return out


@njit(cache=True)
def lag_factors(lag_scale: np.ndarray, k: np.ndarray, dt: float) -> np.ndarray:
    """Per rotor, the exact first-order lag factor exp(-dt / (sigma * lag_scale_i)) of one step of dt seconds."""
    c = np.empty(4)
    for i in range(4):
        c[i] = math.exp(-dt / (k[K_SIGMA] * lag_scale[i]))
    return c


@njit(cache=True)
def _stage(out: np.ndarray, x: np.ndarray, h: float, slope: np.ndarray) -> np.ndarray:
    """out = x + h slope (the Euler step of h seconds along slope), returned."""
    for j in range(STATE_SIZE):
        out[j] = x[j] + h * slope[j]
    return out


@njit(cache=True)
def _rk4_step(
    x: np.ndarray, target: np.ndarray, c: np.ndarray, lam: np.ndarray, k: np.ndarray, wind: np.ndarray, dt: float
) -> None:
    """One RK4 step of dt seconds in place: rigid body with the rotor thrusts held at their start-of-step
    values, then the rotor states moved exactly along their first-order lags (c_i = exp(-dt/sigma_i)) to
    `target`."""
    thrust = x[13:17].copy()
    xs = np.empty(STATE_SIZE)  # the state at an inner stage, x + h k
    k1 = derivative(x, thrust, lam, k, wind)
    k2 = derivative(_stage(xs, x, 0.5 * dt, k1), thrust, lam, k, wind)
    k3 = derivative(_stage(xs, x, 0.5 * dt, k2), thrust, lam, k, wind)
    k4 = derivative(_stage(xs, x, dt, k3), thrust, lam, k, wind)
    for j in range(13):
        x[j] += dt / 6.0 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j])
    norm = math.sqrt(x[6] ** 2 + x[7] ** 2 + x[8] ** 2 + x[9] ** 2)
    for j in range(6, 10):
        x[j] /= norm
    for i in range(4):
        x[13 + i] = c[i] * x[13 + i] + (1.0 - c[i]) * target[i]


@njit(cache=True, aot="f8[::1], f8[::1], f8[::1], f8[::1], f8[::1], f8, i8")
def integrate(
    x: np.ndarray, cmd: np.ndarray, lam: np.ndarray, k: np.ndarray, wind: np.ndarray, dt: float, steps: int
) -> None:
    """Advance x in place by `steps` RK4 steps of dt seconds with the thrust command (N) held.

    Within a step the rotor thrusts are held at their start-of-step values; after it they move exactly
    along the first-order lag toward the (limited) command.
    """
    target = motor_command_limits(cmd, k)
    c = lag_factors(np.ones(4), k, dt)
    for _ in range(steps):
        _rk4_step(x, target, c, lam, k, wind, dt)


# The lowest foot must rise this high (m) before the next ground contact counts as a touchdown.
AIRBORNE_HEIGHT_M = 0.01


@njit(cache=True, aot="f8[::1], f8[::1], f8[::1], f8[::1], f8[::1], f8, i8, b1, f8[::1], f8[::1]")
def integrate_until_touchdown(
    x: np.ndarray,
    cmd: np.ndarray,
    lam: np.ndarray,
    k: np.ndarray,
    wind: np.ndarray,
    dt: float,
    steps: int,
    airborne: bool,
    before: np.ndarray,
    lag_scale: np.ndarray,
) -> tuple[int, bool, bool]:
    """As `integrate`, but stop after the step in which a touchdown happens.

    airborne: whether the vehicle counts as airborne at the start (it becomes so once the lowest foot is
    above AIRBORNE_HEIGHT_M); a touchdown is the first step ending with the lowest foot at or below z = 0
    while airborne.
    `before` receives the state at the start of that step (still in free flight).
    lag_scale (4,): each rotor's motor time constant over the airframe's (1 healthy; a slow motor's > 1).
    Returns (steps taken, touched down, airborne at the end).
    """
    target = motor_command_limits(cmd, k)
    c = lag_factors(lag_scale, k, dt)
    for n in range(steps):
        if airborne:
            before[:] = x
        _rk4_step(x, target, c, lam, k, wind, dt)
        height = lowest_foot_height(x, k)
        if height > AIRBORNE_HEIGHT_M:
            airborne = True
        elif height <= 0.0 and airborne:
            return n + 1, True, False
    return steps, False, airborne


@njit(cache=True, aot="f8[::1], f8[::1]")
def lowest_foot_height(x: np.ndarray, k: np.ndarray) -> float:
    """Height of the lowest foot above the ground plane z = 0 (m); negative while compressing the ground."""
    R = rotation_matrix(x[6:10])
    lowest = 1e9
    for i in range(4):
        rb = foot_position_body(i, k)
        h = x[2] + R[2, 0] * rb[0] + R[2, 1] * rb[1] + R[2, 2] * rb[2]
        lowest = min(lowest, h)
    return lowest


# Layout of the sensor_readings array: position, velocity, attitude, gyro, accelerometer, rotor speeds.
READINGS_SIZE = 20
READINGS = (slice(0, 3), slice(3, 6), slice(6, 10), slice(10, 13), slice(13, 16), slice(16, 20))


@njit(cache=True, aot="f8[::1], f8[::1], f8[::1], f8[::1], f8[::1], f8[::1], f8[::1]")
def sensor_readings(x, lam, k, wind, normals, sigma, out):
    """Noisy sensor readings of the state into `out`, one (READINGS_SIZE,) array laid out as READINGS: position (m,
    world), velocity (m/s, world), attitude (unit quaternion), gyro (rad/s, body), accelerometer (m/s^2, body),
    rotor speeds (rad/s). One array, not six, and the caller's: handing arrays back to Python costs more than
    computing them.

    normals: (15,) standard normal draws; sigma: (5,) one-sigma noise of position (m), velocity (m/s),
    attitude (rad, small rotation about each body axis), gyro (rad/s), accelerometer (m/s^2).
    The accelerometer reads (acceleration + g e3) in body axes, contact and drag included.
    """
    thrust = x[13:17].copy()
    dx = derivative(x, thrust, lam, k, wind)
    R = rotation_matrix(x[6:10])
    acc_w = dx[3:6].copy()
    acc_w[2] += k[K_GRAVITY]
    out[0:3] = x[0:3] + sigma[0] * normals[0:3]
    out[3:6] = x[3:6] + sigma[1] * normals[3:6]
    out[10:13] = x[10:13] + sigma[3] * normals[9:12]
    out[13:16] = R.T @ acc_w + sigma[4] * normals[12:15]
    q = x[6:10]
    h0, h1, h2 = 0.5 * sigma[2] * normals[6], 0.5 * sigma[2] * normals[7], 0.5 * sigma[2] * normals[8]
    quat = np.empty(4)
    quat[0] = q[0] - q[1] * h0 - q[2] * h1 - q[3] * h2
    quat[1] = q[0] * h0 + q[1] + q[2] * h2 - q[3] * h1
    quat[2] = q[0] * h1 - q[1] * h2 + q[2] + q[3] * h0
    quat[3] = q[0] * h2 + q[1] * h1 - q[2] * h0 + q[3]
    quat /= math.sqrt(quat[0] ** 2 + quat[1] ** 2 + quat[2] ** 2 + quat[3] ** 2)
    out[6:10] = quat
    out[16:20] = np.sqrt(np.maximum(x[13:17], 0.0) / k[K_KT])
