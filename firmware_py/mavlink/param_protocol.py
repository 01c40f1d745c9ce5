"""The parameter protocol (PARAM_REQUEST_LIST, PARAM_REQUEST_READ, PARAM_SET -> PARAM_VALUE), as PX4 answers it.

INT32 values travel bytewise in the float field (MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE). A refused
PARAM_SET (unknown name, NaN, out of range, read-only) is answered with the unchanged PARAM_VALUE (for a known
name) and a STATUSTEXT that says why; an unknown name in PARAM_REQUEST_READ gets no answer (PX4 does the same).
"""

from __future__ import annotations

from collections.abc import Callable

from firmware_py.mavlink.link import mavlink
from firmware_py.mavlink.params import (
    ParamError,
    ParamSpec,
    ParamStore,
    Value,
    decode_value,
    encode_value,
    find_spec,
    spec_for,
)

Send = Callable[[mavlink.MAVLink_message], None]
Warn = Callable[[str], None]


def param_value(store: ParamStore, spec: ParamSpec, value: Value) -> mavlink.MAVLink_message:
    return mavlink.MAVLink_param_value_message(spec.name.encode(), encode_value(spec, value), int(spec.type),
                                               store.count, store.index_of(spec.name))


def handle_param_message(msg: mavlink.MAVLink_message, store: ParamStore, send: Send, warn: Warn) -> bool:
    """Answer one parameter-protocol message; False if `msg` is not one."""
    kind = msg.get_type()
    if kind == "PARAM_REQUEST_LIST":
        for spec, value in store:
            send(param_value(store, spec, value))
    elif kind == "PARAM_REQUEST_READ":
        if msg.param_index >= 0:
            if msg.param_index >= store.count:
                return True
            spec, value = store.by_index(msg.param_index)
        else:
            spec = find_spec(_name(msg.param_id))
            if spec is None:
                return True  # unknown: no answer, as PX4 (and no "did you mean" search per request)
            value = store.get(spec.name)
        send(param_value(store, spec, value))
    elif kind == "PARAM_SET":
        name = _name(msg.param_id)
        try:
            spec = spec_for(name)
        except ParamError as exc:
            warn(f"PARAM_SET {name}: {exc}")
            return True
        try:
            value = store.set(name, decode_value(spec, msg.param_value, msg.param_type))
        except ParamError as exc:
            warn(f"PARAM_SET {name}: {exc}")
            value = store.get(name)
        send(param_value(store, spec, value))
    else:
        return False
    return True


def _name(param_id: str | bytes) -> str:
    if isinstance(param_id, bytes):
        param_id = param_id.decode(errors="replace")
    return param_id.rstrip("\x00")
