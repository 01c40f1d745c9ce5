"""Physics checks of the simulated quadrotor (docs/model.md: rotors, equations of motion), against mechanics.

Frames: world z up, body FLU, quaternions (w, x, y, z) body -> world. Units SI.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from fcsim.physics import dynamics as dyn
from fcsim.physics.environment import TYPICAL_NOISE, NormalDraws, SensorNoise, Wind
from fcsim.physics.simulator import Simulator
from firmware_py.airframe import GRAVITY, ROTOR_SPIN_SIGNS, load_airframe

PRESETS = ("mueller2014", "paper_table2")
NO_WIND = np.zeros(3)


def airborne(name: str, z: float = 10.0, **kwargs: object) -> Simulator:
    """A Simulator with the vehicle level and at rest at height z (m), rotors stopped."""
    sim = Simulator(load_airframe(name), **kwargs)  # type: ignore[arg-type]
    sim.state[:] = 0.0
    sim.state[2] = z
    sim.state[6] = 1.0
    return sim


def quat_axis_angle(axis: tuple[float, float, float], angle: float) -> np.ndarray:
    a = np.asarray(axis, dtype=float) / np.linalg.norm(axis)
    return np.concatenate([[math.cos(angle / 2)], math.sin(angle / 2) * a])


def rotation(sim: Simulator) -> np.ndarray:
    return dyn.rotation_matrix(sim.state[6:10])


def derivative(sim: Simulator, thrust: np.ndarray | None = None) -> np.ndarray:
    """dx/dt of the simulator's state with the given rotor thrusts (default: its rotor states)."""
    f = sim.state[13:17].copy() if thrust is None else np.asarray(thrust, dtype=float)
    return dyn.derivative(sim.state, f, sim.effectiveness, sim.params, NO_WIND)


def propeller_momentum(sim: Simulator) -> float:
    """h_P = I^P_zz * sum(s_i Omega_i) over rotors with a propeller, from F = k_T Omega^2 (kg m^2/s)."""
    a = sim.airframe
    speeds = np.sqrt(sim.state[13:17] / a.thrust_coefficient_n_s2)
    return a.propeller_inertia_zz_kg_m2 * float(np.dot(ROTOR_SPIN_SIGNS, speeds * (sim.effectiveness > 0)))


# --- translation -----------------------------------------------------------------------------------------


def test_free_fall() -> None:
    sim = airborne("mueller2014", z=10.0)
    for n in range(1, 101):
        sim.advance(np.zeros(4), 0.01)
        t = 0.01 * n
        assert sim.time_s == pytest.approx(t, abs=1e-12)
        assert sim.state[2] == pytest.approx(10.0 - 0.5 * GRAVITY * t * t, abs=1e-9)
        assert sim.state[5] == pytest.approx(-GRAVITY * t, abs=1e-9)
    np.testing.assert_array_equal(sim.state[0:2], 0.0)
    np.testing.assert_array_equal(sim.state[6:10], [1, 0, 0, 0])
    assert not sim.touchdowns


@pytest.mark.parametrize("name", PRESETS)
def test_hover_trim(name: str) -> None:
    sim = airborne(name, z=2.0)
    sim.place_in_hover((0.3, -0.2, 2.0))
    cmd = np.full(4, sim.airframe.weight_n / 4)
    drift = 0.0
    for _ in range(500):
        sim.advance(cmd, 0.01)
        drift = max(drift, float(np.linalg.norm(sim.state[0:3] - [0.3, -0.2, 2.0])))
    assert sim.time_s == pytest.approx(5.0)
    assert drift < 1e-9
    assert np.linalg.norm(sim.state[10:13]) < 1e-12
    assert abs(sim.state[6]) == pytest.approx(1.0, abs=1e-15)


def test_thrust_acts_along_body_z() -> None:
    """m a = R e3 sum F - m g e3: tilted 30 deg about x, the thrust pushes towards -y (body z leans to -y)."""
    sim = airborne("mueller2014")
    sim.state[6:10] = quat_axis_angle((1, 0, 0), math.radians(30))
    f = np.array([1.0, 1.5, 1.0, 1.5])  # no net torque from arm moments
    acc = derivative(sim, f)[3:6]
    total = f.sum() / sim.airframe.mass_kg
    np.testing.assert_allclose(acc, [0.0, -total * 0.5, total * math.sqrt(3) / 2 - GRAVITY], atol=1e-12)


# --- rotation --------------------------------------------------------------------------------------------


def test_quaternion_kinematics_follow_body_rate() -> None:
    """R' = R [w]x: a constant body rate about a principal axis turns the body about it at that rate."""
    sim = airborne("mueller2014", z=1000.0)
    sim.params[dyn.K_GAMMA] = 0.0
    sim.state[10:13] = (0.0, 0.0, 2.0)
    sim.advance(np.zeros(4), 1.0)
    np.testing.assert_allclose(sim.state[6:10], quat_axis_angle((0, 0, 1), 2.0), atol=1e-12)
    # Tilted first (30 deg about world x), then a body-x rate: world = R0 * rotation about body x.
    sim = airborne("mueller2014", z=1000.0)
    sim.state[6:10] = quat_axis_angle((0, 0, 1), 0.5)
    sim.state[10:13] = (1.0, 0.0, 0.0)
    sim.advance(np.zeros(4), 1.0)
    c, s = math.cos(0.5), math.sin(0.5)
    expected = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]) @ np.array(
        [[1, 0, 0], [0, math.cos(1.0), -math.sin(1.0)], [0, math.sin(1.0), math.cos(1.0)]]
    )
    np.testing.assert_allclose(rotation(sim), expected, atol=1e-11)


def torque_free(sim: Simulator) -> Simulator:
    """No external torque: rotors stopped (or balanced with k_d = 0), no yaw drag, far above the ground."""
    sim.params[dyn.K_GAMMA] = 0.0
    return sim


def test_torque_free_full_inertia_conserves_momentum_and_energy() -> None:
    sim = torque_free(airborne("paper_table2", z=1e4))
    inertia = sim.airframe.inertia_kg_m2
    w0 = np.array([3.0, -2.0, 5.0])
    sim.state[10:13] = w0
    L0 = rotation(sim) @ inertia @ w0
    E0 = 0.5 * w0 @ inertia @ w0
    max_change = 0.0
    for _ in range(100):
        sim.advance(np.zeros(4), 0.1)
        w = sim.state[10:13]
        L = rotation(sim) @ inertia @ w
        assert np.linalg.norm(L - L0) / np.linalg.norm(L0) < 1e-6
        assert abs(0.5 * w @ inertia @ w - E0) / E0 < 1e-6
        max_change = max(max_change, float(np.linalg.norm(w - w0)))
    assert max_change > 0.5  # the body rate really does wander (not a trivial spin about a principal axis)


def test_yaw_drag_is_a_torque() -> None:
    """Control: with gamma restored, the same tumble loses energy and yaw momentum."""
    sim = airborne("paper_table2", z=1e4)
    inertia = sim.airframe.inertia_kg_m2
    w0 = np.array([3.0, -2.0, 5.0])
    sim.state[10:13] = w0
    sim.advance(np.zeros(4), 1.0)
    w = sim.state[10:13]
    assert 0.5 * w @ inertia @ w < 0.99 * 0.5 * w0 @ inertia @ w0


def test_spinning_propellers_conserve_total_angular_momentum() -> None:
    """h_P constant, no torque (k_d = 0, gamma = 0, F1 = F3, F2 = F4): R (I w + h_P e3) is conserved."""
    sim = torque_free(airborne("paper_table2", z=1e4))
    sim.params[dyn.K_KD] = 0.0
    thrust = np.array([0.5, 3.0, 0.5, 3.0])
    sim.state[13:17] = thrust
    inertia = sim.airframe.inertia_kg_m2
    h = propeller_momentum(sim)
    assert h > 0.02  # propellers 2 and 4 (spinning +z) are faster: large gyroscopic term
    sim.state[10:13] = (3.0, -2.0, 5.0)
    e3 = np.array([0.0, 0.0, 1.0])

    def total() -> np.ndarray:
        return rotation(sim) @ (inertia @ sim.state[10:13] + h * e3)

    def body_only() -> np.ndarray:
        return rotation(sim) @ inertia @ sim.state[10:13]

    L0, B0 = total(), body_only()
    body_change = 0.0
    for _ in range(100):
        sim.advance(thrust, 0.1)
        np.testing.assert_allclose(sim.state[13:17], thrust, rtol=1e-12)
        assert np.linalg.norm(total() - L0) / np.linalg.norm(L0) < 1e-6
        body_change = max(body_change, float(np.linalg.norm(body_only() - B0) / np.linalg.norm(B0)))
    assert body_change > 0.1  # without h_P the momentum balance would fail: the term matters here


@pytest.mark.parametrize("rotor", [1, 2, 3, 4])
def test_single_rotor_torque_signs(rotor: int) -> None:
    """Extra thrust dF on rotor i: torque r_i x (dF e3) plus the reaction (-1)^(i+1) k_d dF e3."""
    sim = airborne("mueller2014")
    a = sim.airframe
    base = np.full(4, 1.0)
    extra = base.copy()
    extra[rotor - 1] += 0.5
    dw = derivative(sim, extra)[10:13] - derivative(sim, base)[10:13]
    r = a.rotor_positions_m[rotor - 1]
    reaction = (-1) ** (rotor + 1) * a.torque_coefficient_m * 0.5
    # A rotor's reaction torque opposes its spin direction s_i.
    assert np.sign(reaction) == -ROTOR_SPIN_SIGNS[rotor - 1]
    tau = np.cross(r, [0.0, 0.0, 0.5]) + [0.0, 0.0, reaction]
    np.testing.assert_allclose(dw, np.linalg.solve(a.inertia_kg_m2, tau), rtol=1e-9, atol=1e-12)


def test_rotor_sign_summary() -> None:
    sim = airborne("mueller2014")
    up1 = derivative(sim, [1.5, 1.0, 1.0, 1.0])[10:13]
    assert up1[2] > 0 and up1[1] < 0 and up1[0] == 0  # rotor 1 (front): yaw +, pitch - (nose up)
    up2 = derivative(sim, [1.0, 1.5, 1.0, 1.0])[10:13]
    assert up2[0] > 0 and up2[2] < 0 and up2[1] == 0  # rotor 2 (left): roll + (left side up)


def test_gyroscopic_term_sign() -> None:
    """w = (0, q, 0), h_P e3 spinning: I w' = -w x (I w + h_P e3), so p' = -q h_P / I_xx (diagonal I)."""
    sim = airborne("mueller2014")
    a = sim.airframe
    thrust = np.array([1.0, 2.0, 1.0, 2.0])  # no arm torques; rotors 2, 4 faster
    sim.state[13:17] = thrust
    sim.state[10:13] = (0.0, 1.5, 0.0)
    omega = np.sqrt(thrust / a.thrust_coefficient_n_s2)
    h = a.propeller_inertia_zz_kg_m2 * (-omega[0] + omega[1] - omega[2] + omega[3])
    assert h > 0
    dw = derivative(sim)[10:13]
    ixx, izz = a.inertia_kg_m2[0, 0], a.inertia_kg_m2[2, 2]
    assert dw[0] == pytest.approx(-1.5 * h / ixx, rel=1e-12)
    assert dw[0] < 0
    assert dw[1] == pytest.approx(0.0, abs=1e-12)
    assert dw[2] == pytest.approx(a.torque_coefficient_m * (1 - 2 + 1 - 2) / izz, rel=1e-12)
    # Reversing which pair is faster reverses the gyroscopic roll acceleration.
    sim.state[13:17] = (2.0, 1.0, 2.0, 1.0)
    assert derivative(sim)[10] == pytest.approx(1.5 * h / ixx, rel=1e-12)


def test_euler_coupling_term() -> None:
    """Diagonal I, w = (p, q, 0), rotors stopped: r' = (I_xx - I_yy) p q / I_zz (zero for mueller2014's
    I_xx = I_yy; checked with an asymmetric airframe)."""
    a = load_airframe("mueller2014").with_changes(inertia_kg_m2=np.diag([3e-3, 4e-3, 5.5e-3]))
    sim = Simulator(a)
    sim.state[2] = 10.0
    sim.state[10:13] = (2.0, 3.0, 0.0)
    dw = derivative(sim)[10:13]
    assert dw[2] == pytest.approx((3e-3 - 4e-3) * 6.0 / 5.5e-3, rel=1e-12)


# --- motors ----------------------------------------------------------------------------------------------


def test_motor_lag_step() -> None:
    sim = airborne("mueller2014", z=100.0)
    sigma = sim.airframe.motor_time_constant_s
    assert sigma == 0.015
    cmd = np.array([2.0, 2.0, 2.0, 2.0])
    samples = []
    for n in range(1, 101):
        sim.advance(cmd, 0.001)
        t = 0.001 * n
        np.testing.assert_allclose(sim.state[13:17], 2.0 * (1 - math.exp(-t / sigma)), rtol=1e-12)
        samples.append(sim.state[13] / 2.0)
    # 63.2 % of the step is reached at t = sigma (the 15th 1-ms sample), not before.
    assert samples[14] == pytest.approx(1 - math.exp(-1), rel=1e-12)
    assert samples[13] < 0.632 <= samples[14]
    # From a non-zero level to another: F = F1 + (F0 - F1) exp(-t/sigma).
    sim.advance(np.full(4, 3.0), 0.03)
    f0 = sim.state[13]
    sim.advance(np.full(4, 1.0), 0.015)
    assert sim.state[13] == pytest.approx(1.0 + (f0 - 1.0) * math.exp(-1.0), rel=1e-12)


def test_thrust_saturation_and_stop() -> None:
    sim = airborne("mueller2014", z=100.0)
    a = sim.airframe
    sim.state[13:17] = 1.0
    sim.advance(np.array([10.0, 0.05, 0.0, -1.0]), 1.0)
    np.testing.assert_allclose(sim.state[13:17], [a.thrust_max_n, a.thrust_min_n, 0.0, 0.0], atol=1e-12)
    sim.advance(np.array([np.nan, 1e-9, np.inf, -np.inf]), 1.0)
    np.testing.assert_allclose(sim.state[13:17], [0.0, a.thrust_min_n, a.thrust_max_n, 0.0], atol=1e-12)
    frame = sim.sensor_frame(0)
    assert frame.rotor_speed_rad_s[0] == pytest.approx(0.0, abs=1e-3)
    assert frame.rotor_speed_rad_s[2] == pytest.approx(math.sqrt(a.thrust_max_n / a.thrust_coefficient_n_s2))


# --- propeller failures ----------------------------------------------------------------------------------


def test_rotor_loss_removes_thrust_and_torque_at_once() -> None:
    sim = airborne("mueller2014", z=2.0)
    sim.place_in_hover((0.0, 0.0, 2.0))
    a = sim.airframe
    f = a.weight_n / 4
    ell, kd = a.arm_length_m, a.torque_coefficient_m
    ixx, iyy, izz = np.diag(a.inertia_kg_m2)
    np.testing.assert_allclose(derivative(sim)[10:13], 0.0, atol=1e-12)

    sim.set_effectiveness(4, 0.0)
    np.testing.assert_allclose(sim.rotor_thrust_n(), [f, f, f, 0.0])
    dx = derivative(sim)
    # Rotor 4 (right, spinning +z) gone: roll torque l F2, yaw torque k_d (F1 - F2 + F3) = k_d F.
    np.testing.assert_allclose(dx[10:13], [ell * f / ixx, 0.0, kd * f / izz], rtol=1e-12, atol=1e-12)
    assert dx[5] == pytest.approx(3 * f / a.mass_kg - GRAVITY, rel=1e-12)
    # Its propeller's angular momentum is gone too: the gyroscopic roll term uses rotors 1-3 only.
    sim.state[10:13] = (0.0, 0.5, 0.0)
    omega = a.rotor_speed(f)
    h = a.propeller_inertia_zz_kg_m2 * (-omega + omega - omega)
    assert derivative(sim)[10] == pytest.approx((ell * f - 0.5 * h) / ixx, rel=1e-12)
    sim.state[10:13] = 0.0
    # The vehicle starts rolling right away.
    sim.advance(np.full(4, f), 0.01)
    assert sim.state[10] == pytest.approx(ell * f / ixx * 0.01, rel=1e-3)


def test_partial_loss_and_recovery() -> None:
    sim = airborne("mueller2014", z=2.0)
    sim.place_in_hover((0.0, 0.0, 2.0))
    a = sim.airframe
    f = a.weight_n / 4
    sim.set_effectiveness(4, 0.5)
    np.testing.assert_allclose(sim.rotor_thrust_n(), [f, f, f, 0.5 * f])
    dw = derivative(sim)[10:13]
    np.testing.assert_allclose(
        dw, [a.arm_length_m * 0.5 * f / a.inertia_kg_m2[0, 0], 0.0,
             a.torque_coefficient_m * 0.5 * f / a.inertia_kg_m2[2, 2]], rtol=1e-12, atol=1e-12)
    sim.set_effectiveness(4, 1.0)
    np.testing.assert_allclose(derivative(sim)[10:13], 0.0, atol=1e-12)


def test_opposing_pair_loss() -> None:
    sim = airborne("mueller2014", z=2.0)
    sim.place_in_hover((0.0, 0.0, 2.0))
    a = sim.airframe
    f = a.weight_n / 4
    sim.set_effectiveness(2, 0.0)
    sim.set_effectiveness(4, 0.0)
    dw = derivative(sim)[10:13]
    np.testing.assert_allclose(dw, [0.0, 0.0, 2 * a.torque_coefficient_m * f / a.inertia_kg_m2[2, 2]],
                               rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize(("rotor", "value"), [(0, 0.0), (5, 0.0), (-1, 1.0), (1, -0.1), (2, 1.01),
                                              (3, math.nan), (4, math.inf)])
def test_invalid_effectiveness(rotor: int, value: float) -> None:
    sim = airborne("mueller2014")
    with pytest.raises(ValueError):
        sim.set_effectiveness(rotor, value)
    np.testing.assert_array_equal(sim.effectiveness, 1.0)


# --- ground contact --------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", PRESETS)
def test_resting_on_ground_is_stable(name: str) -> None:
    sim = Simulator(load_airframe(name))
    assert sim.on_ground
    z0 = sim.state[2]
    lowest = 0.0
    for _ in range(1250):
        sim.advance(np.zeros(4), 0.004)
        lowest = min(lowest, dyn.lowest_foot_height(sim.state, sim.params))
        assert abs(sim.state[2] - z0) < 1e-6 and abs(sim.state[5]) < 1e-6  # no bounce
    assert lowest > -0.005
    assert np.linalg.norm(sim.state[0:2]) < 1e-12 and np.linalg.norm(sim.state[10:13]) < 1e-9
    assert sim.on_ground and not sim.touchdowns
    # Accelerometer on the ground at rest: (0, 0, g).
    np.testing.assert_allclose(sim.specific_force_body(), [0, 0, GRAVITY], atol=1e-6)


@pytest.mark.parametrize("name", PRESETS)
@pytest.mark.parametrize("period", [0.001, 0.004, 0.01])
def test_drop_from_one_metre(name: str, period: float) -> None:
    sim = airborne(name, z=1.0 + load_airframe(name).leg_height_m)  # lowest foot 1 m above the ground
    assert dyn.lowest_foot_height(sim.state, sim.params) == pytest.approx(1.0)
    lowest = 1.0
    for _ in range(int(round(3.0 / period))):
        sim.advance(np.zeros(4), period)
        lowest = min(lowest, dyn.lowest_foot_height(sim.state, sim.params))
    assert lowest > -0.02
    assert sim.on_ground
    assert np.linalg.norm(sim.state[3:6]) < 1e-3 and np.linalg.norm(sim.state[10:13]) < 1e-3
    assert sim.state[2] == pytest.approx(sim.airframe.leg_height_m - sim.airframe.weight_n / 16000, abs=1e-4)
    first = sim.touchdowns[0]
    # Free fall from h: contact at t = sqrt(2 h / g) with speed sqrt(2 g h), whatever the command period.
    assert first.vertical_speed_m_s == pytest.approx(math.sqrt(2 * GRAVITY * 1.0), rel=1e-3)
    assert first.time_s == pytest.approx(math.sqrt(2 * 1.0 / GRAVITY), abs=1e-4)
    assert first.horizontal_speed_m_s == 0.0
    assert first.body_z_tilt_deg == pytest.approx(0.0, abs=1e-6)
    # Any rebound is much smaller than the drop.
    assert all(t.vertical_speed_m_s < 0.25 * first.vertical_speed_m_s for t in sim.touchdowns[1:])


def test_tilted_touchdown_record() -> None:
    sim = airborne("mueller2014", z=0.5)
    sim.state[6:10] = quat_axis_angle((1, 0, 0), math.radians(10))
    sim.state[3] = 1.0  # sliding forwards too
    for _ in range(100):
        sim.advance(np.zeros(4), 0.004)
    first = sim.touchdowns[0]
    assert first.body_z_tilt_deg == pytest.approx(10.0, abs=1e-6)
    assert first.horizontal_speed_m_s == pytest.approx(1.0, abs=1e-9)
    # The lowest foot (rotor 4's, on the right, dipped by the roll) falls from its own height.
    h0 = 0.5 - sim.airframe.leg_height_m * math.cos(math.radians(10)) - 0.17 * math.sin(math.radians(10))
    assert first.vertical_speed_m_s == pytest.approx(math.sqrt(2 * GRAVITY * h0), rel=1e-3)


def test_sliding_decelerates_by_friction() -> None:
    sim = Simulator(load_airframe("mueller2014"))
    sim.state[3] = 1.0
    mu = dyn.GROUND_FRICTION
    for _ in range(50):
        sim.advance(np.zeros(4), 0.001)
    # Coulomb friction on the full weight: v = v0 - mu g t.
    assert sim.state[3] == pytest.approx(1.0 - mu * GRAVITY * 0.05, rel=0.03)
    for _ in range(100):
        sim.advance(np.zeros(4), 0.01)
    assert abs(sim.state[3]) < 1e-3 and abs(sim.state[4]) < 1e-9
    # Stopping distance v0^2 / (2 mu g).
    assert sim.state[0] == pytest.approx(1.0 / (2 * mu * GRAVITY), rel=0.05)
    assert sim.on_ground and math.degrees(math.acos(rotation(sim)[2, 2])) < 2.0


def test_take_off() -> None:
    sim = Simulator(load_airframe("mueller2014"))
    w = sim.airframe.weight_n
    sim.advance(np.full(4, 0.9 * w / 4), 1.0)  # below the weight: stays put
    assert sim.on_ground and abs(sim.state[5]) < 1e-6
    sim.advance(np.full(4, 1.3 * w / 4), 1.0)  # 30 % above the weight: climbs at ~0.3 g
    assert not sim.on_ground
    assert sim.state[5] == pytest.approx(0.3 * GRAVITY * 1.0, rel=0.05)
    assert dyn.lowest_foot_height(sim.state, sim.params) > 1.0
    np.testing.assert_allclose(sim.state[0:2], 0.0, atol=1e-9)
    assert not sim.touchdowns


# --- determinism and sensors -----------------------------------------------------------------------------


def run_noisy(seed: int, steps: int = 300) -> tuple[np.ndarray, list[np.ndarray]]:
    wind = Wind(mean_m_s=(1.0, -0.5, 0.0), gust_std_m_s=0.8, gust_time_constant_s=0.5, drag_n_s_m=0.1)
    sim = Simulator(load_airframe("paper_table2"), seed=seed, wind=wind, noise=TYPICAL_NOISE)
    sim.place_in_hover((0.0, 0.0, 5.0))
    f = sim.airframe.weight_n / 4
    frames = []
    for i in range(steps):
        sim.advance(f * np.array([1.0, 1.0 + 0.01 * math.sin(0.1 * i), 1.0, 1.0]), 0.004)
        fr = sim.sensor_frame(i)
        frames.append(np.concatenate([[fr.seq, fr.time_s], fr.position_m, fr.velocity_m_s, fr.attitude,
                                      fr.angular_rate_rad_s, fr.specific_force_m_s2, fr.rotor_speed_rad_s]))
    return sim.state.copy(), frames


def test_determinism() -> None:
    s1, f1 = run_noisy(7)
    s2, f2 = run_noisy(7)
    assert s1.tobytes() == s2.tobytes()
    assert all(a.tobytes() == b.tobytes() for a, b in zip(f1, f2, strict=True))
    s3, f3 = run_noisy(8)
    assert not np.array_equal(s1, s3)  # different gusts
    assert not np.array_equal(f1[0][2:5], f3[0][2:5])  # different sensor noise


def test_normal_draws_in_blocks_are_the_per_call_draws() -> None:
    draws = NormalDraws(np.random.default_rng(5), 15, block=4)
    rng = np.random.default_rng(5)
    for _ in range(10):  # across block boundaries
        assert draws.next().tobytes() == rng.standard_normal(15).tobytes()


def test_noise_free_sensor_frame_is_truth() -> None:
    sim = airborne("paper_table2", z=3.0, noise=SensorNoise())
    sim.state[0:3] = (1.0, -2.0, 3.0)
    sim.state[3:6] = (0.1, 0.2, -0.3)
    sim.state[6:10] = quat_axis_angle((1, 2, 3), 0.4)
    sim.state[10:13] = (0.5, -0.4, 2.0)
    sim.state[13:17] = (1.0, 2.0, 3.0, 4.0)
    frame = sim.sensor_frame(42)
    assert frame.seq == 42 and frame.time_s == sim.time_s
    np.testing.assert_array_equal(frame.position_m, sim.state[0:3])
    np.testing.assert_array_equal(frame.velocity_m_s, sim.state[3:6])
    np.testing.assert_array_equal(frame.attitude, sim.state[6:10])
    np.testing.assert_array_equal(frame.angular_rate_rad_s, sim.state[10:13])
    np.testing.assert_allclose(frame.rotor_speed_rad_s, np.sqrt(sim.state[13:17] / 6.41e-6), rtol=1e-15)
    # Accelerometer: thrust only, along body z (no drag, no contact), whatever the attitude.
    np.testing.assert_allclose(frame.specific_force_m_s2, [0, 0, 10.0 / sim.airframe.mass_kg], atol=1e-12)
    # The frame holds copies: changing it does not touch the simulation.
    frame.position_m[0] = 99.0
    assert sim.state[0] == 1.0


def test_noisy_sensor_frame_statistics() -> None:
    sim = airborne("mueller2014", z=3.0, noise=TYPICAL_NOISE, seed=3)
    pos = np.array([sim.sensor_frame(i).position_m for i in range(2000)])
    np.testing.assert_allclose(pos.std(axis=0), TYPICAL_NOISE.position_m, rtol=0.1)
    sigma = TYPICAL_NOISE.position_m
    np.testing.assert_allclose(pos.mean(axis=0), [0, 0, 3.0], atol=4 * sigma / math.sqrt(len(pos)))
    q = sim.sensor_frame(0).attitude
    assert np.linalg.norm(q) == pytest.approx(1.0)


def test_specific_force_hover_and_free_fall() -> None:
    sim = airborne("mueller2014", z=5.0)
    sim.place_in_hover((0.0, 0.0, 5.0))
    np.testing.assert_allclose(sim.sensor_frame(0).specific_force_m_s2, [0, 0, GRAVITY], atol=1e-12)
    sim.advance(np.zeros(4), 0.5)  # rotors spin down; after 33 sigma it is free fall
    np.testing.assert_allclose(sim.sensor_frame(1).specific_force_m_s2, 0.0, atol=1e-12)


def test_plain_integrator_matches_simulator() -> None:
    """dynamics.integrate (no touchdown search) and the Simulator take identical steps in flight."""
    sim = airborne("paper_table2", z=5.0)
    sim.state[10:13] = (0.3, -0.2, 1.0)
    sim.state[13:17] = 2.0
    x = sim.state.copy()
    cmd = np.array([3.0, 2.0, 0.1, 9.0])
    sim.advance(cmd, 0.05)
    dyn.integrate(x, cmd, np.ones(4), sim.params, NO_WIND, sim.dt, 50)
    assert x.tobytes() == sim.state.tobytes()
