"""Vehicle parameters: the PX4-named table, validation, MAVLink wire encoding and a persistent, thread-safe store.

Pure Python: the MAVLink endpoint builds PARAM_VALUE from ``ParamStore.by_index`` + ``encode_value`` and turns
PARAM_SET into ``ParamStore.set(name, decode_value(...))``. Values are held as clients read them back: INT32 as
``int``, REAL32 as a ``float`` already rounded to float32. Units are SI, per parameter (``ParamSpec.unit``).
The file (format in ``param_file``) holds only values that differ from the default, so a changed default reaches
every vehicle that never touched that parameter.
"""

from __future__ import annotations

import difflib
import math
import struct
import threading
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass
from enum import IntEnum
from pathlib import Path

from firmware_py.mavlink.param_file import WriteBehind, move_aside, read_values, remove_stale_temporaries, write_values

Value = int | float
NAME_MAX = 16  # PARAM_VALUE.param_id is char[16]; pymavlink does the NUL padding


class ParamType(IntEnum):
    """MAV_PARAM_TYPE of a parameter (the two PX4 uses)."""

    INT32 = 6
    REAL32 = 9


class ParamError(ValueError):
    """A parameter name or value was refused; the message is written for the user."""


def _f32(x: float) -> float:
    """x rounded to the nearest float32, as a Python float."""
    return struct.unpack("<f", struct.pack("<f", x))[0]


def _fmt(value: object) -> str:
    return f"{value:g}" if isinstance(value, float) else str(value)


@dataclass(frozen=True)
class ParamSpec:
    """One parameter. default/minimum/maximum are in ``unit``; non-empty ``choices`` (value, meaning) are the only
    INT32 values fcsim accepts; ``read_only`` ones cannot be set over MAVLink and are never persisted."""

    name: str
    type: ParamType
    default: Value
    minimum: Value
    maximum: Value
    unit: str = ""
    description: str = ""
    choices: tuple[tuple[int, str], ...] = ()
    read_only: bool = False

    def __post_init__(self) -> None:
        if not (0 < len(self.name) <= NAME_MAX and self.name.isascii()):
            raise ValueError(f"parameter name {self.name!r} must be 1..{NAME_MAX} ASCII characters")
        object.__setattr__(self, "minimum", self._coerce(self.minimum))
        object.__setattr__(self, "maximum", self._coerce(self.maximum))
        if self.minimum > self.maximum:
            raise ValueError(f"{self.name}: minimum {self.minimum} is above maximum {self.maximum}")
        object.__setattr__(self, "default", self.validate(self.default))

    def _coerce(self, value: object) -> Value:
        """value as this parameter's Python type (int, or float32-rounded float), without the range check."""
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ParamError(f"{self.name}: expected a number, got {type(value).__name__} {value!r}")
        if isinstance(value, float) and not math.isfinite(value):
            raise ParamError(f"{self.name}: {value} is not a valid value (NaN and infinity are refused)")
        if self.type is ParamType.INT32:
            if isinstance(value, float) and not value.is_integer():
                raise ParamError(f"{self.name} = {value:g} is not an integer ({self.name} is an INT32 parameter)")
            return int(value)
        try:
            return _f32(float(value))
        except OverflowError:  # beyond float32, hence outside every range
            return math.inf if value > 0 else -math.inf

    def validate(self, value: object) -> Value:
        """The value that would be stored for ``value``; ParamError (with the allowed range) if it is refused."""
        stored = self._coerce(value)
        unit = f" {self.unit}" if self.unit else ""
        if not self.minimum <= stored <= self.maximum:
            raise ParamError(f"{self.name} = {_fmt(value)}{unit} is out of range: allowed "
                             f"{_fmt(self.minimum)} .. {_fmt(self.maximum)}{unit}")
        if self.choices and stored not in dict(self.choices):
            options = ", ".join(f"{k} ({meaning})" for k, meaning in self.choices)
            raise ParamError(f"{self.name} = {stored} is not an option fcsim supports; use one of {options}")
        return stored


_I, _R = ParamType.INT32, ParamType.REAL32
_OFF_ON = ((0, "disabled"), (1, "enabled"))

# Defaults suit the 0.5 kg, 2 m-scale SITL quadrotor. Index = position: append new parameters at the end.
PARAMETERS: tuple[ParamSpec, ...] = (
    ParamSpec("SYS_FAILURE_EN", _I, 1, 0, 1, "", "Allow MAV_CMD_INJECT_FAILURE (else DENIED). fcsim default 1 so "
              "rotor failures can be injected; PX4's default is 0.", _OFF_ON),
    ParamSpec("FD_ANNOUNCE", _I, 0, 0, 1, "", "fcsim-specific. 1: a failure injected over MAVLink is announced to "
              "the supervisor at once (the paper's assumption); 0: the supervisor must detect it.",
              ((0, "supervisor detects"), (1, "announced"))),
    ParamSpec("MIS_TAKEOFF_ALT", _R, 2.0, 0.5, 50.0, "m", "Takeoff altitude above home, used when NAV_TAKEOFF "
              "gives NaN. PX4 default 2.5 m."),
    ParamSpec("RTL_RETURN_ALT", _R, 2.0, 0.5, 100.0, "m", "Minimum altitude above home for the return leg. "
              "PX4 default 60 m."),
    ParamSpec("MPC_XY_CRUISE", _R, 1.0, 0.1, 5.0, "m/s", "Horizontal speed in missions, goto and return. "
              "PX4 default 5 m/s."),
    ParamSpec("MPC_Z_VEL_MAX_UP", _R, 1.0, 0.2, 3.0, "m/s", "Maximum climb speed. PX4 default 3 m/s."),
    ParamSpec("MPC_LAND_SPEED", _R, 0.5, 0.1, 1.0, "m/s", "Descent speed when landing. PX4 default 0.7 m/s."),
    ParamSpec("NAV_ACC_RAD", _R, 0.2, 0.05, 10.0, "m", "Waypoint acceptance radius (horizontal). "
              "PX4 default 10 m."),
    ParamSpec("COM_DISARM_LAND", _R, 2.0, -1.0, 20.0, "s", "Auto-disarm this long after landing is detected; "
              "<= 0 (PX4 uses -1) disables auto-disarm. Default as PX4."),
    ParamSpec("COM_DL_LOSS_T", _I, 10, 5, 300, "s", "Time without GCS heartbeats before NAV_DLL_ACT. Default as PX4."),
    ParamSpec("NAV_DLL_ACT", _I, 0, 0, 6, "", "Data-link-loss action. PX4: 0 Disabled, 1 Hold, 2 Return, 3 Land, "
              "5 Terminate, 6 Disarm (Lockdown in older PX4); fcsim supports 0, 1, 2, 3, 5. Default as PX4.",
              ((0, "disabled"), (1, "hold"), (2, "return"), (3, "land"), (5, "terminate"))),
    ParamSpec("COM_OF_LOSS_T", _R, 1.0, 0.0, 60.0, "s", "Time without offboard setpoints before COM_OBL_RC_ACT "
              "is taken. Default as PX4."),
    ParamSpec("COM_OBL_RC_ACT", _I, 0, 0, 7, "", "Offboard-loss action. PX4: 0 Position, 1 Altitude, 2 Manual, "
              "3 Return, 4 Land, 5 Hold, 6 Terminate, 7 Disarm; fcsim supports 0 (no pilot: treated as Hold), "
              "3, 4, 5, 6. Default as PX4.",
              ((0, "position, i.e. hold"), (3, "return"), (4, "land"), (5, "hold"), (6, "terminate"))),
    ParamSpec("MAV_SYS_ID", _I, 1, 1, 250, "", "MAVLink system id (read-only in fcsim: it is 1 + instance, from "
              "the command line).", read_only=True),
    ParamSpec("MAV_SIGN_CFG", _I, 0, 0, 1, "", "MAVLink 2 signing (docs/security.md). 0: off (frames that are "
              "signed are still checked); 1: on, only frames signed with the vehicle's key are accepted (PX4's 1 "
              "exempts USB, which fcsim does not have; PX4's 2 is fcsim's 1). fcsim sitl --signing-key sets it to 1.",
              ((0, "off"), (1, "on"))),
    ParamSpec("SIM_MOT_EFF", _R, 0.5, 0.0, 1.0, "", "fcsim-specific. Effectiveness a motor keeps under "
              "MAV_CMD_INJECT_FAILURE type WRONG (4): thrust and reaction torque scaled by it."),
    ParamSpec("SIM_MOT_SLOW", _R, 4.0, 1.0, 100.0, "", "fcsim-specific. Factor on a motor's time constant under "
              "failure type SLOW (5)."),
    ParamSpec("SIM_MOT_DELAY", _I, 50, 0, 2000, "ms", "fcsim-specific. How late commands reach a motor under "
              "failure type DELAYED (6)."),
    ParamSpec("SIM_MOT_INT", _I, 100, 2, 10000, "ms", "fcsim-specific. Mean length of a motor's random cut-outs "
              "under failure type INTERMITTENT (7); it runs 500 ms on average between them."),
)
_INDEX = {spec.name: i for i, spec in enumerate(PARAMETERS)}


def find_spec(name: str) -> ParamSpec | None:
    """The spec named ``name`` (trailing NULs ignored), or None: cheap, for lookups a flood may repeat."""
    index = _INDEX.get(name.rstrip("\x00"))
    return None if index is None else PARAMETERS[index]


def spec_for(name: str) -> ParamSpec:
    """The spec named ``name`` (trailing NULs of a raw param_id ignored); ParamError if there is none."""
    index = _INDEX.get(name.rstrip("\x00"))
    if index is None:
        close = difflib.get_close_matches(name.upper(), _INDEX, n=1)
        raise ParamError(f"unknown parameter {name!r}" + (f" (did you mean {close[0]}?)" if close else ""))
    return PARAMETERS[index]


def encode_value(spec: ParamSpec, value: Value) -> float:
    """PARAM_VALUE.param_value for ``value``: REAL32 as is; INT32 bytewise (PX4's PARAM_ENCODE_BYTEWISE), i.e. the
    int32's little-endian bytes read as a float32. Python 3.11 quiets signalling NaNs, so int32 values in
    -8388607..-4194305 and 2139095041..2143289343 would not survive; no range in PARAMETERS reaches them."""
    if spec.type is ParamType.INT32:
        return struct.unpack("<f", struct.pack("<i", int(value)))[0]
    return float(value)


def decode_value(spec: ParamSpec, wire_value: float, wire_type: int) -> Value:
    """The validated value a PARAM_SET carries: bytes reinterpreted when the client says INT32, otherwise the float
    taken at face value (an integral float is accepted for an INT32 parameter). ParamError if refused, also for an
    INT32 set of a REAL32 parameter (PX4: "param types mismatch"; MAVSDK reports WRONG_TYPE, so nothing may change)."""
    if wire_type == ParamType.INT32:
        if spec.type is ParamType.REAL32:
            raise ParamError(f"{spec.name} is a REAL32 parameter: the set was sent as INT32 (types mismatch)")
        return spec.validate(struct.unpack("<i", struct.pack("<f", wire_value))[0])
    return spec.validate(float(wire_value))


class ParamStore:
    """Current values of PARAMETERS, persisted to ``path`` (None: memory only). Safe to share between threads.

    ``fixed`` gives read-only parameters their value for this vehicle (e.g. {"MAV_SYS_ID": 1 + instance}).
    ``on_change(name, value)``, if set, is called after a set() that changed a value."""

    def __init__(self, path: Path | str | None = None, fixed: Mapping[str, Value] | None = None) -> None:
        self.path = Path(path) if path is not None else None
        self._lock = threading.Lock()
        self._defaults = [spec.default for spec in PARAMETERS]
        for name, value in (fixed or {}).items():
            spec = spec_for(name)
            if not spec.read_only:
                raise ValueError(f"{name} is not read-only; only read-only parameters can be fixed")
            self._defaults[_INDEX[name]] = spec.validate(value)
        self._values = list(self._defaults)
        self.version = 0  # counts the changes of any value (load, set): readers may cache what they derive from it
        self.on_change: Callable[[str, Value], None] | None = None
        self._writer: WriteBehind | None = None

    def load(self) -> list[str]:
        """Reset to defaults and apply the file. Returns warnings and never raises for a bad file: unknown names
        are dropped, refused values fall back to their default, and a file with any problem is moved aside
        (``param_file.move_aside``) and replaced by a clean one."""
        with self._lock:
            self._values = list(self._defaults)
            self.version += 1
            if self.path is None:
                return []
            remove_stale_temporaries(self.path)  # a save killed midway; the file itself is whole (os.replace)
            raw_values, warnings = read_values(self.path)
            for name, value in raw_values.items():
                spec = PARAMETERS[_INDEX[name]] if name in _INDEX else None
                if spec is None or spec.read_only:
                    kind = "unknown" if spec is None else "read-only"
                    warnings.append(f"parameter file {self.path}: {kind} parameter {name!r} dropped")
                    continue
                try:
                    self._values[_INDEX[name]] = spec.validate(value)
                    self.version += 1
                except ParamError as exc:
                    warnings.append(f"parameter file {self.path}: {exc}; using the default {_fmt(spec.default)}")
            if warnings and self.path.exists():
                try:
                    warnings.append(f"the original file was moved to {move_aside(self.path)}")
                    self._save(self._values)
                except OSError as exc:
                    warnings.append(f"could not replace {self.path} ({exc})")
            return warnings

    def write_behind(self, on_error: Callable[[str], None]) -> None:
        """From now on set() saves in a thread of its own (param_file.WriteBehind) and returns at once; a failed
        save is reported to on_error(text) instead of refusing the value. close() writes what is pending."""
        if self.path is not None and self._writer is None:
            self._writer = WriteBehind(self.path, on_error)

    def close(self, timeout_s: float = 5.0) -> bool:
        """Finish a pending write-behind save (False if it did not within timeout_s)."""
        return self._writer.close(timeout_s) if self._writer is not None else True

    def _save(self, values: list[Value]) -> None:
        """Persist ``values`` (only those differing from the default; read-only ones never). Raises OSError."""
        assert self.path is not None
        changed = {s.name: v for s, v in zip(PARAMETERS, values, strict=True) if not s.read_only and v != s.default}
        if self._writer is not None:
            self.last_generation = self._writer.submit(changed)
        else:
            write_values(self.path, changed)

    # The write-behind generation of the newest set() (0: nothing pending); durable(g) once it is on disk.
    last_generation = 0

    def durable(self, generation: int) -> bool:
        """Whether the values of write-behind generation `generation` are on disk (or their write failed and was
        reported): a PARAM_SET is echoed only then."""
        return self._writer is None or self._writer.saved >= generation

    def get(self, name: str) -> Value:
        """Current value of ``name`` (in its unit)."""
        i = _INDEX.get(name)
        if i is None:  # a raw param_id with trailing NULs, or no such name (ParamError)
            i = _INDEX[spec_for(name).name]
        with self._lock:
            return self._values[i]

    def set(self, name: str, value: object) -> Value:
        """Validate, persist, then store ``value``; returns what is stored (and echoed). On ParamError (refused
        value or the file could not be written) nothing changes. After write_behind() the save happens after the
        return, and a failed save does not refuse the value."""
        spec = spec_for(name)
        if spec.read_only:
            raise ParamError(f"{spec.name} cannot be set: {spec.description}")
        stored = spec.validate(value)
        i = _INDEX[spec.name]
        with self._lock:
            changed = stored != self._values[i]
            if changed and self.path is not None:
                try:
                    self._save([stored if j == i else v for j, v in enumerate(self._values)])
                except OSError as exc:
                    raise ParamError(f"{spec.name} not changed: could not save {self.path} ({exc})") from exc
            self._values[i] = stored
            self.version += changed
        if changed and self.on_change is not None:
            self.on_change(spec.name, stored)
        return stored

    def by_index(self, index: int) -> tuple[ParamSpec, Value]:
        """(spec, value) at ``index`` (0-based, as PARAM_VALUE.param_index); ParamError if out of range."""
        if not 0 <= index < len(PARAMETERS):
            raise ParamError(f"no parameter with index {index} (valid: 0 .. {len(PARAMETERS) - 1})")
        with self._lock:
            return PARAMETERS[index], self._values[index]

    def index_of(self, name: str) -> int:
        """PARAM_VALUE.param_index of ``name``."""
        return _INDEX[spec_for(name).name]

    @property
    def count(self) -> int:
        """PARAM_VALUE.param_count."""
        return len(PARAMETERS)

    def __len__(self) -> int:
        return len(PARAMETERS)

    def __iter__(self) -> Iterator[tuple[ParamSpec, Value]]:
        """(spec, value) pairs in index order, from a snapshot taken at the call."""
        with self._lock:
            snapshot = list(self._values)
        return iter(zip(PARAMETERS, snapshot, strict=True))
