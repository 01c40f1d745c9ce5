"""Reduced-attitude linear model about the relaxed hover (firmware_py.control.linearize)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.linalg import expm

from firmware_py.airframe import load_airframe
from firmware_py.control.hover import running_mask, solve_relaxed_hover
from firmware_py.control.linearize import (
    ReducedAttitudeModel,
    allocation_matrix,
    controllability_rank,
    is_stabilisable,
    linearize,
    reduced_attitude_derivative,
    with_integrators,
    with_motor_lag,
)

FAILURES = [[1], [2], [3], [4], [1, 3], [2, 4]]
NX, NY = 2, 3  # indices of n_x, n_y in the state


@pytest.fixture(scope="module")
def mueller():
    return load_airframe("mueller2014")


@pytest.fixture(scope="module")
def table2():
    return load_airframe("paper_table2")


def model_of(airframe, failed, method="exact", rho=0.5) -> ReducedAttitudeModel:
    return linearize(airframe, solve_relaxed_hover(airframe, failed, rho=rho), method=method)


# ---------------------------------------------------------------------------------- structure


def test_equilibrium_and_names(mueller):
    m = model_of(mueller, [4])
    np.testing.assert_allclose(m.equilibrium, [0.0, 5.3664, 0.0, 0.2744], atol=5e-5)
    assert m.state_names == ("p", "q", "n_x", "n_y")
    assert m.input_names == ("u1=dF3-dF1", "u2=dF2")
    assert m.method == "exact"
    assert m.A.shape == (4, 4) and m.B.shape == (4, 2) and m.B_rotor.shape == (4, 4)
    # The nonlinear reduced model is at rest at the equilibrium.
    h = m.hover
    np.testing.assert_allclose(
        reduced_attitude_derivative(mueller, h, m.equilibrium, h.thrust_n), 0, atol=1e-12
    )


def test_allocation_case_one():
    h = solve_relaxed_hover(load_airframe("mueller2014"), [4])
    T, names = allocation_matrix(h)
    np.testing.assert_allclose(T, [[-0.5, -0.5], [0.0, 1.0], [0.5, -0.5], [0.0, 0.0]])
    assert names == ("u1=dF3-dF1", "u2=dF2")
    u = np.array([0.3, -0.2])
    dF = T @ u
    assert dF[2] - dF[0] == pytest.approx(u[0])
    assert dF[1] == pytest.approx(u[1])
    assert dF.sum() == pytest.approx(0.0, abs=1e-15)  # total thrust held


@pytest.mark.parametrize("failed", FAILURES)
def test_allocation_holds_total_thrust(mueller, failed):
    m = model_of(mueller, failed)
    T = m.allocation
    np.testing.assert_allclose(T.sum(axis=0), 0.0, atol=1e-15)
    for i in failed:
        np.testing.assert_array_equal(T[i - 1], 0.0)
        np.testing.assert_array_equal(m.B_rotor[:, i - 1], 0.0)
    np.testing.assert_allclose(m.B, m.B_rotor @ T, atol=1e-12)
    idx = m.running_indices
    np.testing.assert_allclose(m.B, m.B_rotor[:, idx] @ T[idx], atol=1e-12)
    np.testing.assert_array_equal(m.B[2:], 0.0)  # inputs act on the rates only


def test_allocation_case_two(mueller):
    m = model_of(mueller, [1, 3])
    np.testing.assert_allclose(m.allocation, [[0.0], [-0.5], [0.0], [0.5]])
    assert m.input_names == ("u1=dF4-dF2",)


def test_bad_method(mueller):
    with pytest.raises(ValueError, match="method"):
        model_of(mueller, [4], method="magic")


# ----------------------------------------------------------------------------- exact Jacobians


def test_eq23_note_entry(mueller):
    """docs/controllers.md (Eq 23): the exact n_x_dot / n_y entry is r̄ + q̄ n̄_y / n̄_z (the paper has r̄)."""
    m = model_of(mueller, [4])
    h = m.hover
    p, q, r = h.omega_rad_s
    nx, ny, nz = h.axis
    assert m.A[NX, NY] == pytest.approx(r + q * ny / nz, rel=1e-7)
    assert m.A[NX, NY] == pytest.approx(18.8079 + 5.3664 * 0.2744 / 0.9616, rel=1e-4)
    assert m.A[NX, 1] == pytest.approx(-nz, rel=1e-9)
    assert m.A[NY, 0] == pytest.approx(nz, rel=1e-9)
    assert m.A[NY, NX] == pytest.approx(-r - p * nx / nz, rel=1e-7)


@pytest.mark.parametrize(("failed", "c_ref"), [([4], -10.10), ([2, 4], -15.87)])
def test_coupling_constant(mueller, failed, c_ref):
    m = model_of(mueller, failed)
    c = m.hover.coupling_constant
    assert c == pytest.approx(c_ref, rel=5e-3)
    # Diagonal inertia with I_xx = I_yy: the rate block is [[0, c], [-c, 0]].
    assert m.A[0, 1] == pytest.approx(c, rel=1e-7)
    assert m.A[1, 0] == pytest.approx(-c, rel=1e-7)
    assert abs(m.A[0, 0]) < 1e-8 and abs(m.A[1, 1]) < 1e-8


def test_exact_input_gains_case_one(mueller):
    """u1 -> q_dot = l / I_yy; u2 -> p_dot = (l - q̄ dh_P/du2) / I_xx, smaller than the paper's l / I_xx
    (lowering rotors 1, 3 and raising rotor 2 changes the propeller momentum)."""
    m = model_of(mueller, [4])
    h = m.hover
    ell, ixx, iyy = mueller.arm_length_m, mueller.inertia_kg_m2[0, 0], mueller.inertia_kg_m2[1, 1]
    kt, ipzz = mueller.thrust_coefficient_n_s2, mueller.propeller_inertia_zz_kg_m2
    f1, f2 = h.thrust_n[0], h.thrust_n[1]
    dh_du2 = ipzz * (1 / (2 * math.sqrt(kt * f2)) + 1 / (2 * math.sqrt(kt * f1)))
    assert m.B[0, 1] == pytest.approx((ell - h.omega_rad_s[1] * dh_du2) / ixx, rel=1e-6)
    assert m.B[1, 0] == pytest.approx(ell / iyy, rel=1e-6)
    assert abs(m.B[0, 0]) < 1e-6 and abs(m.B[1, 1]) < 1e-6
    paper = model_of(mueller, [4], method="paper")
    assert paper.B[0, 1] == pytest.approx(ell / ixx, rel=1e-12)
    assert m.B[0, 1] < 0.9 * paper.B[0, 1]


def test_exact_close_to_but_not_paper(mueller):
    exact = model_of(mueller, [4])
    paper = model_of(mueller, [4], method="paper")
    diff = exact.A - paper.A
    assert np.linalg.norm(diff) / np.linalg.norm(paper.A) < 0.1
    assert abs(diff[NX, NY]) > 1.0  # q̄ n̄_y / n̄_z = 1.53 1/s
    mask = np.ones((4, 4), dtype=bool)
    mask[NX, NY] = False
    np.testing.assert_allclose(diff[mask], 0.0, atol=1e-6)  # the only difference with diagonal inertia


def test_paper_model_form(mueller):
    m = model_of(mueller, [4], method="paper")
    h = m.hover
    c, r, nz = h.coupling_constant, h.omega_rad_s[2], h.axis[2]
    expected = [[0, c, 0, 0], [-c, 0, 0, 0], [0, -nz, 0, r], [nz, 0, -r, 0]]
    np.testing.assert_allclose(m.A, expected, rtol=1e-14)
    ell, ixx, iyy = mueller.arm_length_m, mueller.inertia_kg_m2[0, 0], mueller.inertia_kg_m2[1, 1]
    np.testing.assert_allclose(m.B, [[0, ell / ixx], [ell / iyy, 0], [0, 0], [0, 0]], rtol=1e-14)


@pytest.mark.parametrize(
    ("failed", "expected"),
    [
        ([1], [[-1, 0], [0, 1]]),  # u1 = dF4 - dF2 rolls negative, u2 = dF3 pitches positive
        ([2], [[0, -1], [1, 0]]),  # u1 = dF3 - dF1, u2 = dF4
        ([3], [[-1, 0], [0, -1]]),  # u1 = dF4 - dF2, u2 = dF1
        ([4], [[0, 1], [1, 0]]),
    ],
)
def test_paper_input_gains_rotate(mueller, failed, expected):
    m = model_of(mueller, failed, method="paper")
    gain = mueller.arm_length_m / mueller.inertia_kg_m2[0, 0]
    np.testing.assert_allclose(m.B[:2] / gain, expected, atol=1e-14)


def test_case_two_exact_equals_paper_for_diagonal_inertia(mueller):
    """q̄ = 0 and the pair's speed changes cancel in h_P: Eq 23 is exact in case II with diagonal inertia."""
    exact = model_of(mueller, [2, 4])
    paper = model_of(mueller, [2, 4], method="paper")
    np.testing.assert_allclose(exact.A, paper.A, atol=1e-6)
    np.testing.assert_allclose(exact.B, paper.B, rtol=1e-6, atol=1e-9)


def test_full_tensor_couples_rates(table2):
    m = model_of(table2, [4])
    assert abs(m.A[0, 0]) > 0.1 and abs(m.A[1, 1]) > 0.1  # products of inertia: p_dot depends on p
    assert abs(m.B[0, 0]) > 0.1  # and u1 reaches p_dot


# ---------------------------------------------------------------------------- controllability


@pytest.mark.parametrize("vehicle", ["mueller2014", "paper_table2"])
@pytest.mark.parametrize("failed", FAILURES)
@pytest.mark.parametrize("method", ["exact", "paper"])
def test_controllable(vehicle, failed, method):
    m = model_of(load_airframe(vehicle), failed, method=method)
    assert controllability_rank(m.A, m.B) == 4
    assert is_stabilisable(m.A, m.B)


def test_case_two_integrators(mueller):
    """docs/controllers.md (LQI, Eq 27): with one input, integrators on both n_x and n_y are not stabilisable;
    one integrator on n_x is (rotors 2, 4 lost: u1 pitches, DC gain u1 -> n_y is zero)."""
    m = model_of(mueller, [2, 4])
    A_both, B_both = with_integrators(m.A, m.B, [NX, NY])
    assert controllability_rank(A_both, B_both) < 6
    assert not is_stabilisable(A_both, B_both)
    A_x, B_x = with_integrators(m.A, m.B, [NX])
    assert controllability_rank(A_x, B_x) == 5
    assert is_stabilisable(A_x, B_x)
    A_y, B_y = with_integrators(m.A, m.B, [NY])
    assert not is_stabilisable(A_y, B_y)
    # DC gain u1 -> n: zero on n_y, not on n_x.
    dc = -np.linalg.solve(m.A, m.B)[:, 0]
    assert abs(dc[NY]) < 1e-9 * abs(dc[NX])


def test_case_two_integrators_other_pair(mueller):
    """Rotors 1, 3 lost: u1 rolls instead, so the one possible integrator is on n_y."""
    m = model_of(mueller, [1, 3])
    assert is_stabilisable(*with_integrators(m.A, m.B, [NY]))
    assert not is_stabilisable(*with_integrators(m.A, m.B, [NX]))
    assert not is_stabilisable(*with_integrators(m.A, m.B, [NX, NY]))


def test_case_one_integrators_both(mueller):
    m = model_of(mueller, [4])
    A_i, B_i = with_integrators(m.A, m.B, [NX, NY])
    assert controllability_rank(A_i, B_i) == 6
    assert is_stabilisable(A_i, B_i)


def test_full_tensor_case_two_integrators(table2):
    m = model_of(table2, [2, 4])
    assert not is_stabilisable(*with_integrators(m.A, m.B, [NX, NY]))
    assert is_stabilisable(*with_integrators(m.A, m.B, [NX]))


# ---------------------------------------------------------------------------------- motor lag


@pytest.mark.parametrize("failed", [[4], [2, 4]])
def test_motor_lag_augmentation(mueller, failed):
    m = model_of(mueller, failed)
    sigma = mueller.motor_time_constant_s
    A_aug, B_aug = with_motor_lag(m, sigma)
    idx = m.running_indices
    k = len(idx)
    assert A_aug.shape == (4 + k, 4 + k) and B_aug.shape == (4 + k, m.n_inputs)
    np.testing.assert_array_equal(A_aug[:4, :4], m.A)
    np.testing.assert_array_equal(A_aug[:4, 4:], m.B_rotor[:, idx])
    np.testing.assert_array_equal(A_aug[4:, :4], 0.0)
    np.testing.assert_allclose(A_aug[4:, 4:], -np.eye(k) / sigma)
    np.testing.assert_array_equal(B_aug[:4], 0.0)
    np.testing.assert_allclose(B_aug[4:], m.allocation[idx] / sigma)
    # The lag states settle at T u, where the attitude rows see B u: the DC behaviour is unchanged.
    u = np.full(m.n_inputs, 0.1)
    dF_ss = m.allocation[idx] @ u
    np.testing.assert_allclose(A_aug[4:, 4:] @ dF_ss + B_aug[4:] @ u, 0.0, atol=1e-12)
    np.testing.assert_allclose(A_aug[:4, 4:] @ dF_ss, m.B @ u, atol=1e-12)
    # The total-thrust lag mode is not excited by u (thrust held) but decays at -1/sigma: stabilisable.
    assert controllability_rank(A_aug, B_aug) == 4 + k - 1
    assert is_stabilisable(A_aug, B_aug)
    assert np.any(np.isclose(np.linalg.eigvals(A_aug).real, -1 / sigma))


def test_motor_lag_rejects_bad_sigma(mueller):
    with pytest.raises(ValueError):
        with_motor_lag(model_of(mueller, [4]), 0.0)


# ---------------------------------------------------------------- linear vs nonlinear response


def _quaternion_with_up(n: np.ndarray) -> np.ndarray:
    """Unit quaternion (w, x, y, z) of a body->world rotation R with R^T e3 = n (world up seen as n)."""
    axis = np.cross(n, [0.0, 0.0, 1.0])
    s = float(np.linalg.norm(axis))
    if s < 1e-15:
        return np.array([1.0, 0.0, 0.0, 0.0])
    angle = math.atan2(s, n[2])
    return np.concatenate([[math.cos(angle / 2)], math.sin(angle / 2) * axis / s])


def _simulate(airframe, model, ds0, u, t_end, dt=1e-4) -> np.ndarray:
    """Deviation of (p, q, n_x, n_y) after t_end s of the simulator's full rigid-body dynamics (RK4),
    thrusts held at F̄ + T u (no motor lag), starting at s̄ + ds0 with r = r̄."""
    from fcsim.physics.dynamics import derivative, pack_params, rotation_matrix

    h = model.hover
    k = pack_params(airframe)
    lam = running_mask(h.failed)
    s0 = model.equilibrium + ds0
    n0 = np.array([s0[2], s0[3], math.sqrt(1 - s0[2] ** 2 - s0[3] ** 2)])
    thrust = np.array(h.thrust_n + model.allocation @ u)
    x = np.zeros(17)
    x[2] = 100.0  # far above the ground
    x[6:10] = _quaternion_with_up(n0)
    x[10:13] = (s0[0], s0[1], h.omega_rad_s[2])
    x[13:17] = thrust
    wind = np.zeros(3)
    for _ in range(int(round(t_end / dt))):
        k1 = derivative(x, thrust, lam, k, wind)
        k2 = derivative(x + 0.5 * dt * k1, thrust, lam, k, wind)
        k3 = derivative(x + 0.5 * dt * k2, thrust, lam, k, wind)
        k4 = derivative(x + dt * k3, thrust, lam, k, wind)
        x = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        x[6:10] /= np.linalg.norm(x[6:10])
    n_body = rotation_matrix(x[6:10])[2, :]  # R^T e3
    return np.array([x[10], x[11], n_body[0], n_body[1]]) - model.equilibrium


def _linear_response(model, ds0, u, t) -> np.ndarray:
    n, nu = 4, model.n_inputs
    M = np.zeros((n + nu, n + nu))
    M[:n, :n] = model.A
    M[:n, n:] = model.B
    E = expm(M * t)
    return E[:n, :n] @ ds0 + E[:n, n:] @ u


@pytest.mark.parametrize(
    ("vehicle", "failed"), [("mueller2014", [4]), ("mueller2014", [1]), ("paper_table2", [4])]
)
def test_linear_model_predicts_nonlinear_response(vehicle, failed):
    airframe = load_airframe(vehicle)
    exact = model_of(airframe, failed)
    paper = model_of(airframe, failed, method="paper")
    cases = [
        (np.array([0.05, -0.03, 0.002, -0.001]), np.zeros(2)),  # initial-condition response
        (np.zeros(4), np.array([0.02, 0.02])),  # input response (N)
    ]
    for ds0, u in cases:
        t = 0.02
        truth = _simulate(airframe, exact, ds0, u, t)
        moved = np.linalg.norm(truth - ds0)
        assert moved > 1e-3  # the state really moved
        err_exact = np.linalg.norm(_linear_response(exact, ds0, u, t) - truth)
        err_paper = np.linalg.norm(_linear_response(paper, ds0, u, t) - truth)
        assert err_exact < 0.01 * np.linalg.norm(truth)
        assert err_exact < err_paper
