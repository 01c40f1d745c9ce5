"""Airframe definitions: vehicle presets stored as TOML data files, loaded and validated.

Frames: body B is FLU (x forward, y left, z up along the rotor axes), origin at the centre of mass.
Rotors sit in a "+" layout (paper Eq 1): r1 = (l,0,0), r2 = (0,l,0), r3 = (-l,0,0), r4 = (0,-l,0).
Rotor i's reaction torque on the body is (-1)^(i+1) k_d F_i about z_B; signed rotor speeds are
omega_i = s_i * Omega_i with s = (-1, +1, -1, +1).

The simulator imports this module (as a simulator implements an autopilot's airframe format);
the flight controller uses the same data for its models.

Two optional fields describe a built vehicle rather than its design, so a simulated ("plant") vehicle can differ
from the airframe its flight controller believes in: `cg_offset_m` (where the centre of mass sits relative to the
rotors' centre) and `thrust_scale` (thrust produced per unit of thrust command). The simulator flies them; the
flight controller's models assume 0 and 1 whatever its file says.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from firmware_py.units import GRAVITY

AIRFRAME_DIR = Path(__file__).parent / "airframes"
ROTOR_SPIN_SIGNS = (-1.0, 1.0, -1.0, 1.0)  # s_i: sign of rotor i's speed about +z_B
ROTOR_COUNT = 4


class AirframeError(ValueError):
    """An airframe file is missing, malformed, or physically impossible."""


@dataclass(frozen=True)
class Airframe:
    """A quadrotor's physical parameters (SI units, body frame FLU)."""

    name: str
    description: str
    mass_kg: float
    arm_length_m: float
    inertia_kg_m2: np.ndarray = field(repr=False)  # 3x3, full tensor incl. propellers, body axes
    propeller_inertia_zz_kg_m2: float
    thrust_coefficient_n_s2: float  # k_T, N s^2/rad^2
    torque_coefficient_m: float  # k_d, N m per N of thrust
    yaw_drag_n_m_s: float  # gamma, N m s/rad
    motor_time_constant_s: float  # sigma, s
    thrust_min_n: float  # least thrust of a running rotor, N
    thrust_max_n: float  # most thrust of one rotor, N
    leg_height_m: float  # feet this far below the centre of mass, m
    # Plant-only (the flight controller assumes the defaults): the centre of mass relative to the rotors' centre
    # (m, body axes; the rotors and feet sit at their nominal places minus this), and the thrust each rotor produces
    # per newton of thrust command (its reaction torque and its limits scale with it: a propeller whose k_T differs
    # from the calibration the ESCs use).
    cg_offset_m: np.ndarray = field(default_factory=lambda: np.zeros(3), repr=False)
    thrust_scale: float = 1.0

    @property
    def weight_n(self) -> float:
        return self.mass_kg * GRAVITY

    @property
    def rotor_positions_m(self) -> np.ndarray:
        """4x3 rotor positions in body axes, rows r1..r4 (m)."""
        ell = self.arm_length_m
        return np.array([[ell, 0, 0], [0, ell, 0], [-ell, 0, 0], [0, -ell, 0]], dtype=float)

    def rotor_speed(self, thrust_n: float) -> float:
        """Rotor speed magnitude Omega (rad/s) producing the given thrust (N)."""
        return math.sqrt(max(thrust_n, 0.0) / self.thrust_coefficient_n_s2)

    def with_changes(self, **changes: object) -> Airframe:
        """A copy with some parameters changed (model-mismatch studies), validated again."""
        values = {name: getattr(self, name) for name in self.__dataclass_fields__}
        values.update(changes)
        return _validated(values, source=f"{self.name} (modified)")


_FLOAT_FIELDS = (
    "mass_kg",
    "arm_length_m",
    "propeller_inertia_zz_kg_m2",
    "thrust_coefficient_n_s2",
    "torque_coefficient_m",
    "yaw_drag_n_m_s",
    "motor_time_constant_s",
    "thrust_min_n",
    "thrust_max_n",
    "leg_height_m",
)


def available_airframes() -> list[str]:
    """Names of the shipped presets."""
    return sorted(p.stem for p in AIRFRAME_DIR.glob("*.toml"))


def load_airframe(name_or_path: str | Path) -> Airframe:
    """Load a preset by name (e.g. "mueller2014") or a TOML file by path; raise AirframeError if invalid."""
    path = Path(name_or_path)
    if path.suffix != ".toml":
        path = AIRFRAME_DIR / f"{name_or_path}.toml"
        if not path.exists():
            raise AirframeError(
                f"unknown vehicle {str(name_or_path)!r}; available: {', '.join(available_airframes())}"
            )
    if not path.exists():
        raise AirframeError(f"airframe file not found: {path}")
    try:
        values = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise AirframeError(f"{path}: not valid TOML: {exc}") from exc
    return _validated(values, source=str(path))


def _validated(values: dict, source: str) -> Airframe:
    required = set(_FLOAT_FIELDS) | {"name", "inertia_kg_m2"}
    missing = sorted(required - values.keys())
    if missing:
        raise AirframeError(f"{source}: missing {', '.join(missing)}")
    unknown = sorted(values.keys() - required - {"description", *_PLANT_FIELDS})
    if unknown:
        raise AirframeError(f"{source}: unknown field(s) {', '.join(unknown)}")
    numbers: dict[str, float] = {}
    for key in _FLOAT_FIELDS:
        value = values[key]
        if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
            raise AirframeError(f"{source}: {key} must be a finite number, got {value!r}")
        if value <= 0 and key != "thrust_min_n":
            raise AirframeError(f"{source}: {key} must be positive, got {value}")
        numbers[key] = float(value)
    if not 0 <= numbers["thrust_min_n"] < numbers["thrust_max_n"]:
        raise AirframeError(f"{source}: need 0 <= thrust_min_n < thrust_max_n")
    if 4 * numbers["thrust_max_n"] <= numbers["mass_kg"] * GRAVITY:
        raise AirframeError(f"{source}: four rotors at thrust_max_n cannot lift mass_kg")
    try:
        inertia = np.array(values["inertia_kg_m2"], dtype=float)
    except (TypeError, ValueError) as exc:
        raise AirframeError(f"{source}: inertia_kg_m2 must be a 3x3 array of numbers") from exc
    if inertia.shape != (3, 3) or not np.all(np.isfinite(inertia)):
        raise AirframeError(f"{source}: inertia_kg_m2 must be a 3x3 array of finite numbers")
    if not np.allclose(inertia, inertia.T, rtol=0, atol=1e-12):
        raise AirframeError(f"{source}: inertia_kg_m2 must be symmetric")
    eig = np.linalg.eigvalsh(inertia)
    if eig[0] <= 0:
        raise AirframeError(f"{source}: inertia_kg_m2 must be positive definite")
    if eig[0] + eig[1] < eig[2] * (1 - 1e-9):
        raise AirframeError(f"{source}: inertia_kg_m2 violates the triangle inequality of principal moments")
    inertia.setflags(write=False)
    return Airframe(
        name=str(values["name"]),
        description=str(values.get("description", "")),
        inertia_kg_m2=inertia,
        **numbers,
        **_plant_fields(values, source, numbers["arm_length_m"]),
    )


_PLANT_FIELDS = ("cg_offset_m", "thrust_scale")


def airframe_toml(airframe: Airframe) -> str:
    """The airframe as the TOML text load_airframe reads back into an equal airframe (floats exactly: repr)."""

    def number(x: float) -> str:
        return repr(float(x))

    def vector(v) -> str:
        return "[" + ", ".join(number(x) for x in v) + "]"

    lines = [f"name = {_toml_string(airframe.name)}", f"description = {_toml_string(airframe.description)}"]
    lines += [f"{key} = {number(getattr(airframe, key))}" for key in _FLOAT_FIELDS]
    lines.append("inertia_kg_m2 = [" + ", ".join(vector(row) for row in airframe.inertia_kg_m2) + "]")
    lines.append(f"cg_offset_m = {vector(airframe.cg_offset_m)}")
    lines.append(f"thrust_scale = {number(airframe.thrust_scale)}")
    return "\n".join(lines) + "\n"


def _toml_string(text: str) -> str:
    escaped = text.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n")
    return f'"{escaped}"'


def _plant_fields(values: dict, source: str, arm_m: float) -> dict:
    """The optional plant-only fields, validated: cg_offset_m (3 finite numbers, m, horizontally within a quarter of
    the arm) and thrust_scale (a finite number within 0.1..10)."""
    try:
        offset = np.array(values.get("cg_offset_m", (0.0, 0.0, 0.0)), dtype=float)
    except (TypeError, ValueError) as exc:
        raise AirframeError(f"{source}: cg_offset_m must be 3 numbers (m, body axes)") from exc
    if offset.shape != (3,) or not np.all(np.isfinite(offset)):
        raise AirframeError(f"{source}: cg_offset_m must be 3 finite numbers (m, body axes)")
    if math.hypot(offset[0], offset[1]) > 0.25 * arm_m:
        raise AirframeError(f"{source}: cg_offset_m is more than a quarter of the arm ({0.25 * arm_m:g} m) "
                            "from the rotors' centre")
    scale = values.get("thrust_scale", 1.0)
    if isinstance(scale, bool) or not isinstance(scale, int | float) or not 0.1 <= scale <= 10.0:
        raise AirframeError(f"{source}: thrust_scale must be a number within 0.1..10, got {scale!r}")
    offset.setflags(write=False)
    return {"cg_offset_m": offset, "thrust_scale": float(scale)}
