"""The parameter protocol (PARAM_REQUEST_LIST, PARAM_REQUEST_READ, PARAM_SET -> PARAM_VALUE), as PX4 answers it.

INT32 values travel bytewise in the float field (MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE). A refused
PARAM_SET (unknown name, NaN, out of range, read-only) is answered with the unchanged PARAM_VALUE (for a known
name) and a STATUSTEXT that says why; an unknown name in PARAM_REQUEST_READ gets no answer (PX4 does the same).

PARAM_REQUEST_LIST is streamed, as PX4 does, at LIST_RATE_HZ values per second to each peer (ParamLists): a
request from a peer whose list is still going out starts it over instead of adding another, and at most
MAX_LISTS peers are streamed to at once (the oldest is dropped), so a flood of one-datagram requests cannot make
the vehicle send more than MAX_LISTS * LIST_RATE_HZ values a second.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Hashable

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
LIST_RATE_HZ = 500.0  # PARAM_VALUEs a second to one peer (the 14 parameters take 28 ms)
MAX_LISTS = 8  # peers a list is streamed to at once


class ParamLists:
    """The parameter lists being streamed, one per peer (key: any hashable naming it, e.g. (link, address))."""

    def __init__(self, store: ParamStore) -> None:
        self.store = store
        self._lists: dict[Hashable, tuple[Send, int, float]] = {}  # peer -> (send, next index, next due, wall s)
        self.restarted = 0  # requests that restarted a list already going out to that peer
        self.dropped = 0  # lists dropped for a newer peer

    def request(self, peer: Hashable, send: Send) -> None:
        if self._lists.pop(peer, None) is not None:
            self.restarted += 1
        self._lists[peer] = (send, 0, time.monotonic())
        while len(self._lists) > MAX_LISTS:
            self._lists.pop(next(iter(self._lists)))
            self.dropped += 1

    @property
    def streaming(self) -> bool:
        """Whether a list is going out."""
        return bool(self._lists)

    def tick(self) -> None:
        """Send what is due of every list."""
        now = time.monotonic()
        for peer, (send, index, due) in list(self._lists.items()):
            while index < self.store.count and due <= now:
                spec, value = self.store.by_index(index)
                send(param_value(self.store, spec, value))
                index, due = index + 1, due + 1.0 / LIST_RATE_HZ
            if index >= self.store.count:
                del self._lists[peer]
            else:
                self._lists[peer] = (send, index, max(due, now - 1.0 / LIST_RATE_HZ))


def param_value(store: ParamStore, spec: ParamSpec, value: Value) -> mavlink.MAVLink_message:
    return mavlink.MAVLink_param_value_message(spec.name.encode(), encode_value(spec, value), int(spec.type),
                                               store.count, store.index_of(spec.name))


class DurableEchoes:
    """PARAM_VALUE echoes of PARAM_SETs, each sent once its value is on disk (ParamStore.durable): a client told
    the value was set may rely on it surviving a power cut. The endpoint never waits: tick() sends what is done."""

    def __init__(self, store: ParamStore) -> None:
        self.store = store
        self._waiting: list[tuple[int, Send, mavlink.MAVLink_message, float]] = []
        self.latencies_s: list[float] = []  # from PARAM_SET to its echo, the most recent MAX_LATENCIES

    def add(self, generation: int, send: Send, echo: mavlink.MAVLink_message) -> None:
        self._waiting.append((generation, send, echo, time.monotonic()))
        self.tick()

    @property
    def waiting(self) -> bool:
        """Whether an echo waits for its value to reach the disk."""
        return bool(self._waiting)

    def tick(self) -> None:
        if not self._waiting:
            return
        still = []
        for generation, send, echo, since in self._waiting:
            if self.store.durable(generation):
                send(echo)
                self.latencies_s = self.latencies_s[-MAX_LATENCIES + 1:] + [time.monotonic() - since]
            else:
                still.append((generation, send, echo, since))
        self._waiting = still


MAX_LATENCIES = 256


def handle_param_message(msg: mavlink.MAVLink_message, store: ParamStore, send: Send, warn: Warn,
                         lists: ParamLists, peer: Hashable, echoes: DurableEchoes) -> bool:
    """Answer one parameter-protocol message from `peer`; False if `msg` is not one."""
    kind = msg.get_type()
    if kind == "PARAM_REQUEST_LIST":
        lists.request(peer, send)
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
        echoes.add(store.last_generation, send, param_value(store, spec, value))
    else:
        return False
    return True


def _name(param_id: str | bytes) -> str:
    if isinstance(param_id, bytes):
        param_id = param_id.decode(errors="replace")
    return param_id.rstrip("\x00")
