"""Binary wire frames between the physics process and the flight controller (over zenoh).

Every payload starts with a 16-byte header, little-endian: magic b"FCSM", version (u16), kind (u16),
seq (u64), then the body for that kind. A payload of the wrong magic, version, kind or size raises WireError
with the reason; nothing is half-read.

  SENSORS   (physics -> FC)  sim time t (s) + SensorFrame arrays (SI units, world z up, body FLU)
  ACTUATORS (FC -> physics)  sim time t of the sensor frame answered + thrust commands (N), n_body, n_bar, the
            rotors' estimated effectiveness (4 doubles) + status
  FAULT     (anyone -> physics, FC)  rotor (1-4), motor failure type (u8, firmware_py.motor_faults.MotorFailure:
            OK clears), its parameter (double, NaN where the type has none), annunciate flag
  EVENT     (FC -> anyone)   a typed event (firmware_py.events.Event): sim time t (s), kind code (u8), rotor mask
            (u8, bit 0 = rotor 1), text length (u16), then the UTF-8 text (at most MAX_TEXT bytes)
  END       (physics -> FC, on the sensors key)  no body: the run is over
  TRUTH     (physics -> anyone)  sim time t (s) + TruthFrame arrays, laid out as SENSORS: the true state without
            sensor noise (logs, tests, ground-truth telemetry); 100 Hz of sim time, published without waiting,
            so a receiver may miss some

SENSORS and TRUTH bodies: t, position (3, m, world), velocity (3, m/s, world), attitude quaternion (4, w x y z,
body -> world), angular rate (3, rad/s, body), specific force (3, m/s^2, body), rotor speeds (4, rad/s): 21
doubles; a non-finite one rejects the frame.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass
from enum import IntEnum

import numpy as np

from firmware_py.events import Event, EventKind, mask_rotors, rotor_mask
from firmware_py.frames import ActuatorFrame, SensorFrame, TruthFrame
from firmware_py.motor_faults import PARAMETERS, MotorFailure, RotorFault

MAGIC = b"FCSM"
VERSION = 3  # 2: EVENT frames carry the event kind and its rotors; 3: ACTUATORS lambda_hat, FAULT a failure type
MAX_TEXT = 1024
_HEADER = struct.Struct("<4sHHQ")
HEADER_SIZE = _HEADER.size  # bytes: every frame starts with the header


class Kind(IntEnum):
    SENSORS = 1
    ACTUATORS = 2
    FAULT = 3
    EVENT = 4
    END = 5  # physics -> FC on the sensors key: the run is over (not a loss of the physics process)
    TRUTH = 6  # physics -> anyone on the truth key: the true state (no sensor noise)


class WireError(ValueError):
    """A payload that is not a valid frame of the expected kind (the message says why)."""


_FAULT = struct.Struct("<BBd?")  # rotor, failure type, its parameter, annunciated
_EVENT = struct.Struct("<dBBH")  # t, kind code, rotor mask, text length (then the text)
_F8 = np.dtype("<f8")
_KINDS = {int(k): k for k in Kind}


@dataclass(frozen=True)
class FaultCommand:
    """Give a rotor a fault (OK: healthy again); `annunciated`: the flight controller is told at once (a lost
    propeller only)."""

    rotor: int  # 1..4
    fault: RotorFault
    annunciated: bool = True


def _header(kind: Kind, seq: int) -> bytes:
    return _HEADER.pack(MAGIC, VERSION, int(kind), seq)


def _body(payload: bytes, kind: Kind, size: int | None) -> tuple[int, memoryview]:
    """Validate the header; return (seq, body). size: exact body size, or None for variable length."""
    if len(payload) < _HEADER.size:
        raise WireError(f"{kind.name}: {len(payload)} bytes is shorter than the {_HEADER.size}-byte header")
    magic, version, got, seq = _HEADER.unpack_from(payload)
    if magic != MAGIC:
        raise WireError(f"{kind.name}: bad magic {magic!r} (not an fcsim frame)")
    if version != VERSION:
        raise WireError(f"{kind.name}: wire version {version}, this build speaks version {VERSION}")
    if got != kind:
        raise WireError(f"expected a {kind.name} frame, got kind {got}")
    if size is not None and len(payload) - _HEADER.size != size:
        raise WireError(f"{kind.name}: body of {len(payload) - _HEADER.size} bytes, expected {size}")
    return seq, memoryview(payload)[_HEADER.size :]


def kind_of(payload: bytes) -> Kind | None:
    """The kind in a payload's header, or None if the header is not a valid fcsim header."""
    if len(payload) < _HEADER.size:
        return None
    magic, version, kind, _ = _HEADER.unpack_from(payload)
    return _KINDS.get(kind) if magic == MAGIC and version == VERSION else None


def is_end(payload: bytes) -> bool:
    """Whether a payload is an END frame (the same answer as kind_of(payload) is Kind.END, sooner)."""
    return len(payload) >= _HEADER.size and payload.startswith(_PREFIXES[Kind.END])


def encode_end(seq: int) -> bytes:
    return _header(Kind.END, seq)


# The fixed-size frames a lockstep tick exchanges are read and written whole: their first 8 header bytes are
# compared at once, and only a payload that fails the comparison goes through _body, for the reason.
_SEQ_TIME = struct.Struct("<Qd")  # header seq, then the body's t
_STATE_FRAME = struct.Struct("<Q21d")  # from byte 8: seq, t and the 20 readings
_ACTUATOR_FRAME = struct.Struct("<Qd4d3d3d4d??BB")  # from byte 8: seq and the ACTUATORS body
_FLAGS = struct.Struct("<??BB")  # armed, flying, mode, configuration
READINGS_SIZE = 20  # doubles of a SENSORS or TRUTH body after t


def _prefix(kind: Kind) -> bytes:
    """The first 8 bytes of every header of this kind: magic, version, kind."""
    return _HEADER.pack(MAGIC, VERSION, int(kind), 0)[:8]


_PREFIXES = {k: _prefix(k) for k in Kind}


def _f8_bytes(values: np.ndarray) -> bytes:
    return np.asarray(values, dtype=_F8).tobytes()


def encode_readings(kind: Kind, seq: int, time_s: float, readings: np.ndarray) -> bytes:
    """A SENSORS or TRUTH payload from the (READINGS_SIZE,) array of its body after t, laid out as the frame's
    fields: position, velocity, attitude, angular rate, specific force, rotor speeds (the simulator's readings)."""
    values = np.asarray(readings, dtype=_F8)
    if values.shape != (READINGS_SIZE,) or kind not in (Kind.SENSORS, Kind.TRUTH):
        raise ValueError(f"{kind.name} readings of shape {values.shape}, expected ({READINGS_SIZE},)")
    return b"".join((_PREFIXES[kind], _SEQ_TIME.pack(seq, time_s), values.tobytes()))


def _encode_state(kind: Kind, frame: SensorFrame | TruthFrame) -> bytes:
    """A SENSORS or TRUTH payload: the two frame types have the same fields in the same order."""
    readings = np.concatenate((frame.position_m, frame.velocity_m_s, frame.attitude, frame.angular_rate_rad_s,
                               frame.specific_force_m_s2, frame.rotor_speed_rad_s))
    return encode_readings(kind, frame.seq, frame.time_s, readings)


def encode_sensors(frame: SensorFrame) -> bytes:
    return _encode_state(Kind.SENSORS, frame)


def encode_truth(frame: TruthFrame) -> bytes:
    return _encode_state(Kind.TRUTH, frame)


def _doubles(payload: bytes, count: int) -> np.ndarray:
    """The body's first `count` doubles as an ordinary (writable) array: a read-only view of the payload would be
    another array type to numba, compiled (and cached) a second time, and on a cold cache compiled in the middle of
    a flight."""
    return np.frombuffer(payload, dtype=_F8, count=count, offset=_HEADER.size).copy()


def _check_fixed(payload: bytes, kind: Kind, frame: struct.Struct) -> None:
    """Raise WireError with the reason unless the payload is a whole frame of this fixed-size kind: the quick
    comparison passes a good frame; _body names what is wrong with any other (a payload _body accepts is good)."""
    if len(payload) != 8 + frame.size or not payload.startswith(_PREFIXES[kind]):
        _body(payload, kind, 8 + frame.size - _HEADER.size)


def _decode_state(payload: bytes, kind: Kind) -> tuple[int, float, np.ndarray]:
    """(seq, t, the body's 21 doubles) of a SENSORS or TRUTH payload; non-finite values are rejected (their sum is
    not finite: a float sum is quicker than numpy's for a few values)."""
    _check_fixed(payload, kind, _STATE_FRAME)
    fields = _STATE_FRAME.unpack_from(payload, 8)
    if not math.isfinite(sum(fields[1:])):
        raise WireError(f"{kind.name}: non-finite values")
    return fields[0], fields[1], _doubles(payload, 21)


def decode_sensors(payload: bytes) -> SensorFrame:
    seq, t, v = _decode_state(payload, Kind.SENSORS)
    return SensorFrame(seq, t, v[1:4], v[4:7], v[7:11], v[11:14], v[14:17], v[17:21])


def decode_truth(payload: bytes) -> TruthFrame:
    seq, t, v = _decode_state(payload, Kind.TRUTH)
    return TruthFrame(seq, t, v[1:4], v[4:7], v[7:11], v[11:14], v[14:17], v[17:21])


def encode_actuators(frame: ActuatorFrame, time_s: float) -> bytes:
    return b"".join((_PREFIXES[Kind.ACTUATORS], _SEQ_TIME.pack(frame.seq, time_s), _f8_bytes(frame.thrust_cmd_n),
                     _f8_bytes(frame.n_body), _f8_bytes(frame.n_bar), _f8_bytes(frame.effectiveness),
                     _FLAGS.pack(bool(frame.armed), bool(frame.flying), frame.mode, frame.configuration)))


def decode_actuators(payload: bytes) -> tuple[ActuatorFrame, float]:
    """(frame, sim time of the sensor frame it answers). Non-finite thrust commands are rejected."""
    _check_fixed(payload, Kind.ACTUATORS, _ACTUATOR_FRAME)
    seq, t, f1, f2, f3, f4, *_, armed, flying, mode, configuration = _ACTUATOR_FRAME.unpack_from(payload, 8)
    if not math.isfinite(f1 + f2 + f3 + f4):
        raise WireError("ACTUATORS: non-finite thrust command")
    v = _doubles(payload, 15)
    return ActuatorFrame(seq, v[1:5], armed, flying, mode, configuration, v[5:8], v[8:11], v[11:15]), t


def encode_fault(cmd: FaultCommand, seq: int = 0) -> bytes:
    return encode_fault_fields(cmd.rotor, int(cmd.fault.kind), cmd.fault.value, cmd.annunciated, seq)


def encode_fault_fields(rotor: int, kind: int, value: float, annunciated: bool, seq: int = 0) -> bytes:
    """A FAULT payload from its raw fields (which decode_fault checks)."""
    return _header(Kind.FAULT, seq) + _FAULT.pack(rotor, kind, value, annunciated)


def decode_fault(payload: bytes) -> FaultCommand:
    _, body = _body(payload, Kind.FAULT, _FAULT.size)
    rotor, kind, value, annunciated = _FAULT.unpack(body)
    if rotor not in (1, 2, 3, 4):
        raise WireError(f"FAULT: rotor {rotor} is not 1..4")
    if kind not in iter(MotorFailure):
        raise WireError(f"FAULT: failure type {kind} is not one of 0..{max(MotorFailure)}")
    if kind in PARAMETERS and not math.isfinite(value):
        raise WireError(f"FAULT: {MotorFailure(kind).label} {PARAMETERS[kind].meaning} {value} is not finite")
    try:
        fault = RotorFault(MotorFailure(kind), value)
    except ValueError as exc:
        raise WireError(f"FAULT: {exc}") from None
    return FaultCommand(rotor, fault, annunciated)


def encode_event(event: Event, seq: int = 0) -> bytes:
    data = event.text.encode()[:MAX_TEXT]
    body = _EVENT.pack(event.time_s, event.kind.code, rotor_mask(event.rotors), len(data))
    return _header(Kind.EVENT, seq) + body + data


def decode_event(payload: bytes) -> Event:
    _, body = _body(payload, Kind.EVENT, None)
    if len(body) < _EVENT.size:
        raise WireError("EVENT: truncated")
    t, code, mask, n = _EVENT.unpack_from(body)
    if len(body) != _EVENT.size + n or n > MAX_TEXT:
        raise WireError(f"EVENT: text length {n} does not match the {len(body) - _EVENT.size} bytes sent")
    try:
        kind = EventKind.from_code(code)
    except ValueError as exc:
        raise WireError(f"EVENT: {exc}") from None
    if mask > 0b1111:
        raise WireError(f"EVENT: rotor mask {mask:#x} names rotors beyond 4")
    return Event(t, kind, bytes(body[_EVENT.size :]).decode(errors="replace"), mask_rotors(mask))
