"""Relaxed-hover solver (firmware_py.control.hover) and the `fcsim hover` command."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from fcsim import paper_reference
from fcsim.cli import main
from firmware_py.airframe import AIRFRAME_DIR, GRAVITY, load_airframe
from firmware_py.control.hover import (
    HoverError,
    RelaxedHover,
    equilibrium_residual,
    running_mask,
    solve_relaxed_hover,
)


@pytest.fixture(scope="module")
def mueller():
    return load_airframe("mueller2014")


@pytest.fixture(scope="module")
def table2():
    return load_airframe("paper_table2")


def rot_z(quarter_turns: int) -> np.ndarray:
    """Rotation about body z by quarter_turns * 90 degrees (maps rotor i's position to rotor i + k's)."""
    a = quarter_turns * math.pi / 2
    c, s = round(math.cos(a)), round(math.sin(a))
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])


# --------------------------------------------------------------------------------- reference values


def test_case_one_reference_values(mueller):
    """docs/model.md, reference equilibria: rotor 4 lost, rho = 0.5 (fcsim.paper_reference, to four decimals)."""
    ref = paper_reference.EQUILIBRIA["paper-case1"]
    h = solve_relaxed_hover(mueller, [4], rho=0.5)
    np.testing.assert_allclose(h.thrust_n, ref.thrust_exact_n, atol=5e-5)
    np.testing.assert_allclose(h.omega_rad_s, ref.omega_exact_rad_s, atol=5e-5)
    np.testing.assert_allclose(h.axis, [0.0, 0.2744, 0.9616], atol=5e-5)
    assert h.omega_rad_s[2] == pytest.approx(18.8079, abs=5e-5)
    assert h.coupling_constant == pytest.approx(-10.10, rel=5e-3)
    assert h.epsilon == pytest.approx(1.0 / np.linalg.norm(h.omega_rad_s), rel=1e-12)
    assert h.case == "one-rotor"
    assert h.failed == (4,)
    assert h.running == (1, 2, 3)
    assert h.pair == (1, 3)
    assert h.opposite == 2
    assert h.thrust_n[1] == pytest.approx(0.5 * h.thrust_n[0], rel=1e-12)


def test_case_two_reference_values(mueller):
    """docs/model.md, reference equilibria: rotors 2 and 4 lost."""
    ref = paper_reference.EQUILIBRIA["paper-case2"]
    h = solve_relaxed_hover(mueller, [4, 2])
    assert h.failed == (2, 4)
    np.testing.assert_allclose(h.thrust_n, ref.thrust_exact_n, atol=5e-5)
    np.testing.assert_allclose(h.omega_rad_s, ref.omega_exact_rad_s, atol=5e-5)
    np.testing.assert_allclose(h.axis, [0.0, 0.0, 1.0], atol=1e-12)
    assert h.coupling_constant == pytest.approx(-15.87, rel=5e-3)
    assert h.case == "two-opposing"
    assert h.pair == (1, 3)
    assert h.opposite is None
    # Closed form: r = k_d m g / gamma.
    assert h.omega_rad_s[2] == pytest.approx(
        mueller.torque_coefficient_m * mueller.weight_n / mueller.yaw_drag_n_m_s, rel=1e-12
    )


def test_case_one_matches_closed_form(mueller):
    """Diagonal inertia: p = 0, r = k_d (2 - rho) F1 / gamma, q = l F2 / ((Izz - Ixx) r + Ipzz omega_sum)."""
    for rho in (0.2, 0.5, 0.8):
        h = solve_relaxed_hover(mueller, [4], rho=rho)
        f1, f2 = h.thrust_n[0], h.thrust_n[1]
        ixx, izz = mueller.inertia_kg_m2[0, 0], mueller.inertia_kg_m2[2, 2]
        r = mueller.torque_coefficient_m * (2 - rho) * f1 / mueller.yaw_drag_n_m_s
        kt = mueller.thrust_coefficient_n_s2
        omega_sum = -2 * math.sqrt(f1 / kt) + math.sqrt(f2 / kt)
        q = mueller.arm_length_m * f2 / ((izz - ixx) * r + mueller.propeller_inertia_zz_kg_m2 * omega_sum)
        np.testing.assert_allclose(h.omega_rad_s, [0.0, q, r], rtol=1e-10, atol=1e-12)
        assert h.omega_sum_rad_s == pytest.approx(omega_sum, rel=1e-12)
        assert h.thrust_n.sum() * h.axis[2] == pytest.approx(mueller.weight_n, rel=1e-12)


def test_coupling_constant_formula(mueller):
    h = solve_relaxed_hover(mueller, [4])
    ixx, izz = mueller.inertia_kg_m2[0, 0], mueller.inertia_kg_m2[2, 2]
    ipzz = mueller.propeller_inertia_zz_kg_m2
    expected = (ixx - izz) * h.omega_rad_s[2] / ixx - ipzz * h.omega_sum_rad_s / ixx
    assert h.coupling_constant == pytest.approx(expected, rel=1e-12)
    assert h.omega_sum_rad_s < 0  # rotors 1 and 3 (negative spin) dominate


# ------------------------------------------------------------------------------------------ symmetry


@pytest.mark.parametrize("failed", [1, 2, 3])
def test_single_rotor_symmetry(mueller, failed):
    """Losing rotor k is losing rotor 4 rotated by k quarter turns about z; for odd k (rotors 1, 3: the other
    spin direction) the whole spin reverses, so omega = -R omega_4 while the (upward) axis is R n_4."""
    ref = solve_relaxed_hover(mueller, [4])
    h = solve_relaxed_hover(mueller, [failed])
    turns = failed % 4
    R = rot_z(turns)
    sign = (-1) ** turns
    np.testing.assert_allclose(h.thrust_n, np.roll(ref.thrust_n, turns), atol=1e-10)
    np.testing.assert_allclose(h.omega_rad_s, sign * R @ ref.omega_rad_s, atol=1e-9)
    np.testing.assert_allclose(h.axis, R @ ref.axis, atol=1e-10)
    assert np.linalg.norm(h.omega_rad_s) == pytest.approx(np.linalg.norm(ref.omega_rad_s), rel=1e-10)
    assert h.coupling_constant == pytest.approx(sign * ref.coupling_constant, rel=1e-10)
    assert h.omega_sum_rad_s == pytest.approx(sign * ref.omega_sum_rad_s, rel=1e-10)
    assert h.spin_rate_rad_s == pytest.approx(sign * ref.spin_rate_rad_s, rel=1e-10)
    assert h.axis[2] > 0


def test_single_rotor_roles(mueller):
    expected = {1: ((2, 4), 3), 2: ((1, 3), 4), 3: ((2, 4), 1), 4: ((1, 3), 2)}
    for failed, (pair, opp) in expected.items():
        h = solve_relaxed_hover(mueller, [failed], rho=0.5)
        assert h.pair == pair
        assert h.opposite == opp
        assert h.thrust_n[pair[0] - 1] == pytest.approx(h.thrust_n[pair[1] - 1], rel=1e-12)
        assert h.thrust_n[opp - 1] == pytest.approx(0.5 * h.thrust_n[pair[0] - 1], rel=1e-12)
        assert h.thrust_n[failed - 1] == 0.0
        assert h.running == tuple(i for i in (1, 2, 3, 4) if i != failed)


def test_spin_direction_follows_reaction_torque(mueller):
    """Rotors 1, 3 react +k_d F about z, rotors 2, 4 -k_d F: yaw drag balances the net reaction torque."""
    for failed, sign in (([4], 1), ([2], 1), ([1], -1), ([3], -1), ([2, 4], 1), ([1, 3], -1)):
        h = solve_relaxed_hover(mueller, failed)
        net = mueller.torque_coefficient_m * (h.thrust_n[0] - h.thrust_n[1] + h.thrust_n[2] - h.thrust_n[3])
        assert np.sign(h.omega_rad_s[2]) == sign == np.sign(net)
        assert h.axis[2] > 0
        np.testing.assert_allclose(np.cross(h.axis, h.omega_rad_s), 0.0, atol=1e-12)
        np.testing.assert_allclose(h.axis, sign * h.omega_rad_s * h.epsilon, atol=1e-14)


def test_pair_symmetry(mueller):
    ref = solve_relaxed_hover(mueller, [2, 4])
    h = solve_relaxed_hover(mueller, [1, 3])
    assert h.pair == (2, 4)
    np.testing.assert_allclose(h.thrust_n, np.roll(ref.thrust_n, 1), atol=1e-12)
    np.testing.assert_allclose(h.omega_rad_s, -ref.omega_rad_s, atol=1e-10)
    np.testing.assert_allclose(h.axis, ref.axis, atol=1e-12)
    assert h.coupling_constant == pytest.approx(-ref.coupling_constant, rel=1e-10)


def test_rho_zero_is_the_two_rotor_hover(mueller):
    """Case I with rho = 0 leaves the opposite rotor running at zero thrust: the case II equilibrium."""
    h = solve_relaxed_hover(mueller, [4], rho=0.0)
    ref = solve_relaxed_hover(mueller, [2, 4])
    np.testing.assert_allclose(h.thrust_n, ref.thrust_n, atol=1e-10)
    np.testing.assert_allclose(h.omega_rad_s, ref.omega_rad_s, atol=1e-8)


def test_vertical_force_argument(mueller):
    force = 1.2 * mueller.weight_n
    h = solve_relaxed_hover(mueller, [4], vertical_force_n=force)
    assert h.total_thrust_n * h.axis[2] == pytest.approx(force, rel=1e-12)
    assert np.max(np.abs(equilibrium_residual(mueller, h, vertical_force_n=force))) < 1e-9


def test_result_is_immutable(mueller):
    h = solve_relaxed_hover(mueller, [4])
    assert isinstance(h, RelaxedHover)
    with pytest.raises(ValueError):
        h.thrust_n[0] = 1.0
    with pytest.raises(AttributeError):
        h.rho = 0.3  # type: ignore[misc]


# ----------------------------------------------------------------------------- full inertia tensor


@pytest.mark.parametrize("failed", [[1], [2], [3], [4], [1, 3], [2, 4]])
def test_full_tensor_equilibrium(table2, failed):
    """paper_table2 has products of inertia: the equilibrium satisfies the full Euler equation, and the
    spin axis tilts away from body z in x and y."""
    h = solve_relaxed_hover(table2, failed)
    residual = equilibrium_residual(table2, h)
    assert np.max(np.abs(residual)) < 1e-9
    assert h.axis[2] > 0
    assert np.linalg.norm(h.axis) == pytest.approx(1.0, abs=1e-14)
    assert abs(h.axis[0]) > 1e-3 and abs(h.axis[1]) > 1e-2  # both tilt components present
    assert h.tilt_deg > 1.0
    assert h.total_thrust_n * h.axis[2] == pytest.approx(table2.mass_kg * GRAVITY, rel=1e-12)
    # Heavier vehicle: more thrust and a faster spin than the paper's (mueller2014) figures.
    assert h.spin_rate_magnitude_rad_s > 30.0


def test_full_tensor_against_simulator(table2):
    """The simulator's own derivative sees no angular acceleration at the equilibrium."""
    from fcsim.physics.dynamics import derivative, pack_params

    for failed in ([4], [2, 4]):
        h = solve_relaxed_hover(table2, failed)
        x = np.zeros(17)
        x[2] = 50.0
        x[6] = 1.0
        x[10:13] = h.omega_rad_s
        x[13:17] = h.thrust_n
        dx = derivative(x, np.array(h.thrust_n), running_mask(h.failed), pack_params(table2), np.zeros(3))
        np.testing.assert_allclose(dx[10:13], 0.0, atol=1e-9)


def test_full_tensor_differs_from_diagonal(table2):
    diagonal = table2.with_changes(inertia_kg_m2=np.diag(np.diag(table2.inertia_kg_m2)).tolist())
    full = solve_relaxed_hover(table2, [2, 4])
    diag = solve_relaxed_hover(diagonal, [2, 4])
    np.testing.assert_allclose(diag.axis, [0, 0, 1], atol=1e-12)
    assert full.axis[2] < 1 - 1e-4
    assert full.thrust_n[0] > diag.thrust_n[0]  # the tilt costs thrust


# ------------------------------------------------------------------------------------------- errors


@pytest.mark.parametrize("pair", [(1, 2), (2, 3), (3, 4), (4, 1)])
def test_adjacent_pair_has_no_hover(mueller, pair):
    with pytest.raises(HoverError, match="adjacent"):
        solve_relaxed_hover(mueller, pair)


@pytest.mark.parametrize(
    ("failed", "rho", "match"),
    [
        ([0], 0.5, "1..4"),
        ([5], 0.5, "1..4"),
        ([1, 2, 3], 0.5, "3 rotors"),
        ([], 0.5, "no rotor"),
        ([2, 2], 0.5, "twice"),
        ([2.5], 0.5, "integers"),
        ([4], 1.0, "rho"),
        ([4], -0.1, "rho"),
        ([4], float("nan"), "rho"),
    ],
)
def test_bad_requests(mueller, failed, rho, match):
    with pytest.raises(HoverError, match=match):
        solve_relaxed_hover(mueller, failed, rho=rho)


def test_bad_vertical_force(mueller):
    with pytest.raises(HoverError, match="vertical_force_n"):
        solve_relaxed_hover(mueller, [4], vertical_force_n=-1.0)


def test_hover_error_is_value_error():
    assert issubclass(HoverError, ValueError)


# ---------------------------------------------------------------------------------------------- CLI


def run_cli(capsys, *args: str) -> tuple[int, str, str]:
    code = main(["hover", *args])
    out = capsys.readouterr()
    return code, out.out, out.err


def test_cli_json_case_one(capsys):
    code, out, err = run_cli(capsys, "--failed", "4", "--json")
    assert code == 0
    data = json.loads(out)
    for key in (
        "vehicle",
        "failed",
        "rho",
        "thrust_n",
        "omega_rad_s",
        "axis",
        "epsilon",
        "coupling_constant",
        "case",
    ):
        assert key in data
    assert data["vehicle"] == "mueller2014"
    assert data["failed"] == [4]
    assert data["rho"] == 0.5
    assert data["case"] == "one-rotor"
    np.testing.assert_allclose(data["thrust_n"], [2.0403, 1.0202, 2.0403, 0.0], atol=5e-5)
    np.testing.assert_allclose(data["omega_rad_s"], [0.0, 5.3664, 18.8079], atol=5e-5)
    np.testing.assert_allclose(data["axis"], [0.0, 0.2744, 0.9616], atol=5e-5)
    assert data["coupling_constant"] == pytest.approx(-10.10, rel=5e-3)
    assert data["epsilon"] == pytest.approx(1 / np.linalg.norm(data["omega_rad_s"]), rel=1e-12)


def test_cli_json_pair_and_vehicle(capsys):
    code, out, _ = run_cli(capsys, "--vehicle", "paper_table2", "--failed", "2,4", "--json")
    assert code == 0
    data = json.loads(out)
    assert data["vehicle"] == "paper_table2"
    assert data["failed"] == [2, 4]
    assert data["case"] == "two-opposing"
    assert data["rho"] is None
    assert len(data["thrust_n"]) == 4 and len(data["omega_rad_s"]) == 3 and len(data["axis"]) == 3
    assert data["thrust_n"][1] == data["thrust_n"][3] == 0.0
    assert data["thrust_n"][0] == pytest.approx(data["thrust_n"][2], rel=1e-12)


def test_cli_rho_option(capsys):
    code, out, _ = run_cli(capsys, "--failed", "1", "--rho", "0.3", "--json")
    assert code == 0
    data = json.loads(out)
    assert data["rho"] == 0.3
    assert data["thrust_n"][2] == pytest.approx(0.3 * data["thrust_n"][1], rel=1e-12)


def test_cli_text_table(capsys):
    code, out, _ = run_cli(capsys, "--failed", "4")
    assert code == 0
    for text in ("2.0403", "1.0202", "lost", "5.3664", "18.8079", "0.2744", "0.9616", "-10.09", "epsilon"):
        assert text in out


def test_cli_toml_path(capsys, tmp_path: Path):
    path = tmp_path / "custom.toml"
    path.write_text((AIRFRAME_DIR / "mueller2014.toml").read_text())
    code, out, _ = run_cli(capsys, "--vehicle", str(path), "--failed", "2,4", "--json")
    assert code == 0
    np.testing.assert_allclose(json.loads(out)["omega_rad_s"], [0, 0, 30.1435], atol=5e-5)


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--failed", "1,2"], "adjacent"),
        (["--failed", "x"], "--failed"),
        (["--failed", "4", "--rho", "2"], "--rho"),
        (["--failed", "4", "--rho", "abc"], "--rho"),
        (["--failed", "7"], "1..4"),
        (["--failed", "1,2,3"], "rotors lost"),
        (["--vehicle", "no_such_vehicle", "--failed", "4"], "unknown vehicle"),
    ],
)
def test_cli_errors_exit_2(capsys, args, message):
    code, out, err = run_cli(capsys, *args)
    assert code == 2
    assert out == ""
    assert message in err
    assert err.startswith("fcsim hover: error:")


def test_full_tensor_branch_fold(table2):
    """With the paper_table2 products of inertia the case I branch ends (a fold) at large rho: rotor 3
    lost near rho = 0.62. Below it the equilibrium exists; above it the solver says so instead of
    returning a point from some unrelated branch."""
    h = solve_relaxed_hover(table2, [3], rho=0.6)
    assert np.max(np.abs(equilibrium_residual(table2, h))) < 1e-9
    with pytest.raises(HoverError, match="fold"):
        solve_relaxed_hover(table2, [3], rho=0.9)
    # Rotor 1 lost has no fold below rho = 0.99.
    h = solve_relaxed_hover(table2, [1], rho=0.95)
    assert np.max(np.abs(equilibrium_residual(table2, h))) < 1e-9


def test_full_tensor_rho_continuation_is_smooth(table2):
    """The selected equilibrium moves continuously with rho (one branch, no jumps)."""
    previous = None
    for rho in np.linspace(0.0, 0.5, 21):
        h = solve_relaxed_hover(table2, [3], rho=rho)
        x = np.concatenate([[h.thrust_n[1]], h.omega_rad_s])
        if previous is not None:
            assert np.max(np.abs(x - previous)) < 2.0
        previous = x
