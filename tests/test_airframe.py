"""Airframe presets load with the values of docs/model.md (vehicle presets), and bad airframe files fail clearly."""

from __future__ import annotations

import math
import tomllib
from pathlib import Path

import numpy as np
import pytest

from firmware_py.airframe import (
    AIRFRAME_DIR,
    GRAVITY,
    Airframe,
    AirframeError,
    available_airframes,
    load_airframe,
)


def preset_values(name: str = "mueller2014") -> dict:
    return tomllib.loads((AIRFRAME_DIR / f"{name}.toml").read_text())


def toml_value(value: object) -> str:
    if isinstance(value, str):
        return f'"{value}"'
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, list):
        return "[" + ", ".join(toml_value(v) for v in value) + "]"
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
    return repr(value)


def write_airframe(tmp_path: Path, values: dict) -> Path:
    path = tmp_path / "vehicle.toml"
    path.write_text("".join(f"{key} = {toml_value(value)}\n" for key, value in values.items()))
    return path


def load_modified(tmp_path: Path, drop: tuple[str, ...] = (), **changes: object) -> Airframe:
    values = preset_values()
    for key in drop:
        del values[key]
    values.update(changes)
    return load_airframe(write_airframe(tmp_path, values))


# --- the presets -----------------------------------------------------------------------------------------


def test_presets_available() -> None:
    assert {"mueller2014", "paper_table2"} <= set(available_airframes())


def test_mueller2014_values() -> None:
    a = load_airframe("mueller2014")
    assert a.name == "mueller2014"
    assert a.mass_kg == 0.5
    assert a.arm_length_m == 0.17
    np.testing.assert_array_equal(a.inertia_kg_m2, np.diag([3.2e-3, 3.2e-3, 5.5e-3]))
    assert a.propeller_inertia_zz_kg_m2 == 1.5e-5
    assert a.thrust_coefficient_n_s2 == 6.41e-6
    assert a.torque_coefficient_m == 1.69e-2
    assert a.yaw_drag_n_m_s == 2.75e-3
    assert a.motor_time_constant_s == 0.015
    assert (a.thrust_min_n, a.thrust_max_n) == (0.2, 3.8)
    assert a.weight_n == pytest.approx(0.5 * GRAVITY)
    np.testing.assert_array_equal(
        a.rotor_positions_m, [[0.17, 0, 0], [0, 0.17, 0], [-0.17, 0, 0], [0, -0.17, 0]]
    )
    # F = k_T Omega^2
    assert a.thrust_coefficient_n_s2 * a.rotor_speed(2.0) ** 2 == pytest.approx(2.0)
    assert a.rotor_speed(-1.0) == 0.0


def test_paper_table2_values() -> None:
    a = load_airframe("paper_table2")
    assert a.mass_kg == 1.0543
    assert a.arm_length_m == 0.2258
    expected = [[8.5e-3, -4.04e-4, 2.33e-5], [-4.04e-4, 8.9e-3, -1.73e-4], [2.33e-5, -1.73e-4, 1.51e-2]]
    np.testing.assert_array_equal(a.inertia_kg_m2, expected)
    assert a.propeller_inertia_zz_kg_m2 == 4.125e-5
    assert a.thrust_coefficient_n_s2 == 6.41e-6
    # Two rotors must be able to hold it (m g / 2 = 5.17 N each), and thrust_min < thrust_max.
    assert a.thrust_max_n > a.weight_n / 2
    assert 0 <= a.thrust_min_n < a.thrust_max_n


def test_inertia_is_read_only() -> None:
    a = load_airframe("paper_table2")
    with pytest.raises(ValueError):
        a.inertia_kg_m2[0, 0] = 1.0


def test_load_by_path_and_with_changes(tmp_path: Path) -> None:
    a = load_airframe(write_airframe(tmp_path, preset_values("paper_table2")))
    assert a.mass_kg == 1.0543
    b = a.with_changes(mass_kg=1.2)
    assert b.mass_kg == 1.2 and a.mass_kg == 1.0543
    np.testing.assert_array_equal(a.inertia_kg_m2, b.inertia_kg_m2)
    with pytest.raises(AirframeError, match="mass_kg must be positive"):
        a.with_changes(mass_kg=-1.0)
    with pytest.raises(AirframeError, match="unknown field"):
        a.with_changes(colour="red")


# --- errors ----------------------------------------------------------------------------------------------


def test_error_is_a_value_error() -> None:
    assert issubclass(AirframeError, ValueError)


def test_unknown_name_lists_presets() -> None:
    with pytest.raises(AirframeError, match="unknown vehicle 'nosuch'") as exc:
        load_airframe("nosuch")
    assert "mueller2014" in str(exc.value) and "paper_table2" in str(exc.value)


def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(AirframeError, match="not found"):
        load_airframe(tmp_path / "absent.toml")


@pytest.mark.parametrize("key", ["mass_kg", "inertia_kg_m2", "name", "thrust_max_n", "leg_height_m"])
def test_missing_field(tmp_path: Path, key: str) -> None:
    with pytest.raises(AirframeError, match=f"missing {key}"):
        load_modified(tmp_path, drop=(key,))


def test_several_missing_fields_named(tmp_path: Path) -> None:
    with pytest.raises(AirframeError, match="missing arm_length_m, mass_kg"):
        load_modified(tmp_path, drop=("mass_kg", "arm_length_m"))


def test_unknown_field(tmp_path: Path) -> None:
    with pytest.raises(AirframeError, match="unknown field.*rotor_count"):
        load_modified(tmp_path, rotor_count=6)


@pytest.mark.parametrize("bad", ["heavy", True, [0.5], math.nan, math.inf])
def test_non_numeric_or_non_finite(tmp_path: Path, bad: object) -> None:
    with pytest.raises(AirframeError, match="mass_kg must be a finite number"):
        load_modified(tmp_path, mass_kg=bad)


@pytest.mark.parametrize("key", ["mass_kg", "arm_length_m", "yaw_drag_n_m_s", "motor_time_constant_s",
                                 "thrust_coefficient_n_s2", "propeller_inertia_zz_kg_m2"])
@pytest.mark.parametrize("bad", [0.0, -0.1])
def test_non_positive(tmp_path: Path, key: str, bad: float) -> None:
    with pytest.raises(AirframeError, match=f"{key} must be positive"):
        load_modified(tmp_path, **{key: bad})


def test_integer_values_accepted(tmp_path: Path) -> None:
    a = load_modified(tmp_path, mass_kg=1, thrust_max_n=4)
    assert a.mass_kg == 1.0 and isinstance(a.mass_kg, float)


@pytest.mark.parametrize(("fmin", "fmax"), [(3.8, 3.8), (4.0, 3.8), (-0.1, 3.8)])
def test_thrust_limits(tmp_path: Path, fmin: float, fmax: float) -> None:
    with pytest.raises(AirframeError, match="thrust_min_n < thrust_max_n"):
        load_modified(tmp_path, thrust_min_n=fmin, thrust_max_n=fmax)


def test_cannot_lift_itself(tmp_path: Path) -> None:
    with pytest.raises(AirframeError, match="cannot lift"):
        load_modified(tmp_path, mass_kg=2.0)  # 4 x 3.8 N < 19.6 N


def test_non_symmetric_inertia(tmp_path: Path) -> None:
    inertia = [[3.2e-3, 1e-4, 0.0], [0.0, 3.2e-3, 0.0], [0.0, 0.0, 5.5e-3]]
    with pytest.raises(AirframeError, match="symmetric"):
        load_modified(tmp_path, inertia_kg_m2=inertia)


@pytest.mark.parametrize(
    "inertia",
    [
        [[3.2e-3, 0.0, 0.0], [0.0, -3.2e-3, 0.0], [0.0, 0.0, 5.5e-3]],
        [[1e-3, 2e-3, 0.0], [2e-3, 1e-3, 0.0], [0.0, 0.0, 5.5e-3]],  # symmetric, eigenvalue -1e-3
        [[0.0, 0.0, 0.0], [0.0, 3.2e-3, 0.0], [0.0, 0.0, 5.5e-3]],
    ],
)
def test_not_positive_definite(tmp_path: Path, inertia: list) -> None:
    with pytest.raises(AirframeError, match="positive definite"):
        load_modified(tmp_path, inertia_kg_m2=inertia)


def test_impossible_principal_moments(tmp_path: Path) -> None:
    with pytest.raises(AirframeError, match="triangle inequality"):
        load_modified(tmp_path, inertia_kg_m2=[[1e-3, 0.0, 0.0], [0.0, 1e-3, 0.0], [0.0, 0.0, 3e-3]])


@pytest.mark.parametrize(
    "inertia",
    [
        [[3.2e-3, 0.0], [0.0, 3.2e-3]],
        [3.2e-3, 3.2e-3, 5.5e-3],
        [[3.2e-3, 0.0, 0.0], [0.0, 3.2e-3, 0.0], [0.0, 0.0, math.nan]],
        [["a", "b", "c"], ["d", "e", "f"], ["g", "h", "i"]],
        [[3.2e-3, 0.0, 0.0], [0.0, 3.2e-3], [0.0, 0.0, 5.5e-3]],
    ],
)
def test_malformed_inertia(tmp_path: Path, inertia: list) -> None:
    with pytest.raises(AirframeError, match="inertia_kg_m2 must be a 3x3 array"):
        load_modified(tmp_path, inertia_kg_m2=inertia)


@pytest.mark.parametrize(
    "text",
    ["mass_kg = ", "name = \"x\"\nname = \"y\"\n", "[[[", "mass_kg = 0.5 kg\n"],
)
def test_malformed_toml(tmp_path: Path, text: str) -> None:
    path = tmp_path / "broken.toml"
    path.write_text(text)
    with pytest.raises(AirframeError, match="not valid TOML") as exc:
        load_airframe(path)
    assert str(path) in str(exc.value)
