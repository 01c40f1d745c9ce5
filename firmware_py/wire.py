"""Binary wire frames between the physics process and the flight controller (over zenoh).

Every payload starts with a 16-byte header, little-endian: magic b"FCSM", version (u16), kind (u16),
seq (u64), then the body for that kind. A payload of the wrong magic, version, kind or size raises WireError
with the reason; nothing is half-read.

  SENSORS   (physics -> FC)  sim time t (s) + SensorFrame arrays (SI units, world z up, body FLU)
  ACTUATORS (FC -> physics)  sim time t of the sensor frame answered + thrust commands (N) + status
  FAULT     (anyone -> physics, FC)  rotor (1-4), effectiveness lambda (0 lost .. 1 healthy), annunciate flag
  EVENT     (FC -> anyone)   sim time t (s) + UTF-8 text (variable length, at most MAX_TEXT bytes)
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

from firmware_py.frames import ActuatorFrame, SensorFrame, TruthFrame

MAGIC = b"FCSM"
VERSION = 1
MAX_TEXT = 1024
_HEADER = struct.Struct("<4sHHQ")


class Kind(IntEnum):
    SENSORS = 1
    ACTUATORS = 2
    FAULT = 3
    EVENT = 4
    END = 5  # physics -> FC on the sensors key: the run is over (not a loss of the physics process)
    TRUTH = 6  # physics -> anyone on the truth key: the true state (no sensor noise)


class WireError(ValueError):
    """A payload that is not a valid frame of the expected kind (the message says why)."""


# SENSORS and TRUTH: t, position 3, velocity 3, quaternion 4, rate 3, specific force 3, speeds 4
_STATE = struct.Struct("<d20d")
_ACTUATORS = struct.Struct("<d4d3d3d??BB")  # t, thrust 4, n_body 3, n_bar 3, armed, flying, mode, configuration
_ACTUATOR_DOUBLES = 11
_FAULT = struct.Struct("<Bd?")  # rotor, effectiveness, annunciated
_EVENT = struct.Struct("<dH")  # t, text length (then the text)
_F8 = np.dtype("<f8")
_KINDS = {int(k): k for k in Kind}


@dataclass(frozen=True)
class FaultCommand:
    """Set a rotor's propeller effectiveness; `annunciated`: the flight controller is told at once."""

    rotor: int  # 1..4
    effectiveness: float  # 0 = propeller lost, 1 = healthy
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


def encode_end(seq: int) -> bytes:
    return _header(Kind.END, seq)


_TIME = struct.Struct("<d")


def _encode_state(kind: Kind, frame: SensorFrame | TruthFrame) -> bytes:
    """A SENSORS or TRUTH payload: the two frame types have the same fields in the same order."""
    arrays = np.concatenate((frame.position_m, frame.velocity_m_s, frame.attitude, frame.angular_rate_rad_s,
                             frame.specific_force_m_s2, frame.rotor_speed_rad_s))
    return _header(kind, frame.seq) + _TIME.pack(frame.time_s) + arrays.astype("<f8").tobytes()


def encode_sensors(frame: SensorFrame) -> bytes:
    return _encode_state(Kind.SENSORS, frame)


def encode_truth(frame: TruthFrame) -> bytes:
    return _encode_state(Kind.TRUTH, frame)


def _doubles(payload: bytes, count: int) -> np.ndarray:
    """The body's first `count` doubles as an ordinary (writable) array: a read-only view of the payload would be
    another array type to numba, compiled (and cached) a second time, and on a cold cache compiled in the middle of
    a flight."""
    return np.frombuffer(payload, dtype=_F8, count=count, offset=_HEADER.size).copy()


def _finite(payload: bytes, layout: struct.Struct, first: int, count: int) -> bool:
    """Whether doubles first .. first + count - 1 of the body are all finite (their sum is: a float sum is quicker
    than numpy's for a few values)."""
    return math.isfinite(sum(layout.unpack_from(payload, _HEADER.size)[first : first + count]))


def _decode_state(payload: bytes, kind: Kind) -> tuple[int, np.ndarray]:
    """(seq, the body's 21 doubles) of a SENSORS or TRUTH payload; non-finite values are rejected."""
    seq, _ = _body(payload, kind, _STATE.size)
    if not _finite(payload, _STATE, 0, 21):
        raise WireError(f"{kind.name}: non-finite values")
    return seq, _doubles(payload, 21)


def decode_sensors(payload: bytes) -> SensorFrame:
    seq, v = _decode_state(payload, Kind.SENSORS)
    return SensorFrame(seq, float(v[0]), v[1:4], v[4:7], v[7:11], v[11:14], v[14:17], v[17:21])


def decode_truth(payload: bytes) -> TruthFrame:
    seq, v = _decode_state(payload, Kind.TRUTH)
    return TruthFrame(seq, float(v[0]), v[1:4], v[4:7], v[7:11], v[11:14], v[14:17], v[17:21])


def encode_actuators(frame: ActuatorFrame, time_s: float) -> bytes:
    doubles = np.concatenate(((time_s,), frame.thrust_cmd_n, frame.n_body, frame.n_bar)).astype("<f8")
    flags = bytes((bool(frame.armed), bool(frame.flying), frame.mode, frame.configuration))
    return _header(Kind.ACTUATORS, frame.seq) + doubles.tobytes() + flags


def decode_actuators(payload: bytes) -> tuple[ActuatorFrame, float]:
    """(frame, sim time of the sensor frame it answers). Non-finite thrust commands are rejected."""
    seq, body = _body(payload, Kind.ACTUATORS, _ACTUATORS.size)
    if not _finite(payload, _ACTUATORS, 1, 4):
        raise WireError("ACTUATORS: non-finite thrust command")
    v = _doubles(payload, _ACTUATOR_DOUBLES)
    armed, flying, mode, configuration = body[8 * _ACTUATOR_DOUBLES :]
    frame = ActuatorFrame(seq, v[1:5], bool(armed), bool(flying), mode, configuration, v[5:8], v[8:11])
    return frame, float(v[0])


def encode_fault(cmd: FaultCommand, seq: int = 0) -> bytes:
    return _header(Kind.FAULT, seq) + _FAULT.pack(cmd.rotor, cmd.effectiveness, cmd.annunciated)


def decode_fault(payload: bytes) -> FaultCommand:
    _, body = _body(payload, Kind.FAULT, _FAULT.size)
    rotor, lam, annunciated = _FAULT.unpack(body)
    if rotor not in (1, 2, 3, 4):
        raise WireError(f"FAULT: rotor {rotor} is not 1..4")
    if not 0.0 <= lam <= 1.0:
        raise WireError(f"FAULT: effectiveness {lam} is not within [0, 1]")
    return FaultCommand(rotor, lam, annunciated)


def encode_event(time_s: float, text: str, seq: int = 0) -> bytes:
    data = text.encode()[:MAX_TEXT]
    return _header(Kind.EVENT, seq) + _EVENT.pack(time_s, len(data)) + data


def decode_event(payload: bytes) -> tuple[float, str]:
    _, body = _body(payload, Kind.EVENT, None)
    if len(body) < _EVENT.size:
        raise WireError("EVENT: truncated")
    t, n = _EVENT.unpack_from(body)
    if len(body) != _EVENT.size + n or n > MAX_TEXT:
        raise WireError(f"EVENT: text length {n} does not match the {len(body) - _EVENT.size} bytes sent")
    return t, bytes(body[_EVENT.size :]).decode(errors="replace")
