"""The link between the flight-controller process and its MAVLink endpoint process (firmware_py.mavlink.server).

One Unix SOCK_SEQPACKET socket pair: message boundaries are kept, order is kept, and the end of either process
is seen by the other at once (end of file). Messages are pickled tuples ("verb", ...), written non-blocking: a
peer that does not read never blocks the writer; what cannot be written yet waits in a backlog (bounded; the
vehicle state in it is replaced, never queued twice). Only the two processes of one instance share the socket,
so pickle is safe here.

Flight controller -> endpoint: ("config", EndpointConfig, params path, fixed params) once at start; the vehicle
state after a tick (at most every `state period` of sim time, which the endpoint sets to its fastest stream);
("event", severity, text); ("reached", seq); ("reply", request id, MAV_RESULT, text); ("stop",).
Endpoint -> flight controller: ("ready", parameter values, warnings) or ("error", text) once; ("request", id
(0: no answer wanted), verb, args, posted wall s; a request older than ACK_DEADLINE_S when it arrives is not
carried out, the endpoint has answered it); ("params", {name: value}); ("watch", last GCS heartbeat, last
setpoint) (wall s, monotonic clock, which both processes share); ("mission", items); ("state_period", s);
("stats", counters).

ControlBridge is the flight controller's side (used by the Autopilot between two ticks), EndpointBridge the
endpoint's (used by MavlinkEndpoint and CommandRouter). Both keep the Bridge interface of bridge.py.
"""

from __future__ import annotations

import collections
import contextlib
import pickle
import select
import socket
import time
from collections.abc import Callable
from typing import Any

from firmware_py.mavlink.bridge import Bridge, Request, VehicleState
from firmware_py.mavlink.commands import ACK_DEADLINE_S

STATE_TAG, MESSAGE_TAG = b"S", b"M"  # the first byte of a datagram: superseded states are never unpickled
SOCKET_BUFFER_BYTES = 1 << 20
MAX_BACKLOG = 4096  # messages waiting for a peer that does not read; beyond it the oldest are dropped (counted)
MAX_RECEIVE = 512  # datagrams read per call: a burst cannot hold a tick for long
WATCH_EVERY_S = 0.05  # wall s between two updates of the link-loss times (they are also sent before a request)
SETPOINTS = ("setpoint", "attitude_setpoint")  # offboard setpoints: only the newest of one poll is carried out


class RelayClosed(ConnectionError):
    """The other process closed its end (it exited or died)."""


class Channel:
    """One end of the socket pair: non-blocking sends with a backlog, batched receives."""

    def __init__(self, sock: socket.socket) -> None:
        self.sock = sock
        for option in (socket.SO_SNDBUF, socket.SO_RCVBUF):
            with contextlib.suppress(OSError):
                sock.setsockopt(socket.SOL_SOCKET, option, SOCKET_BUFFER_BYTES)
        sock.setblocking(False)
        self._backlog: collections.deque[bytes] = collections.deque()
        self.dropped = 0
        self.closed = False

    @staticmethod
    def pair() -> tuple[socket.socket, socket.socket]:
        return socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)

    def send(self, message: tuple) -> None:
        self._write(MESSAGE_TAG + pickle.dumps(message, protocol=pickle.HIGHEST_PROTOCOL))

    def send_state(self, state: VehicleState) -> None:
        data = STATE_TAG + pickle.dumps(state, protocol=pickle.HIGHEST_PROTOCOL)
        if self._backlog:  # a state still waiting is stale now: replace it
            self._backlog = collections.deque(d for d in self._backlog if d[:1] != STATE_TAG)
        self._write(data)

    def _write(self, data: bytes) -> None:
        if self.closed:
            return
        if self._backlog:
            self._backlog.append(data)
            self.flush()
            if len(self._backlog) > MAX_BACKLOG:
                self._backlog.popleft()
                self.dropped += 1
            return
        if not self._try(data):
            self._backlog.append(data)

    def flush(self) -> None:
        """Write what waits in the backlog, as far as the peer reads."""
        while self._backlog and self._try(self._backlog[0]):
            self._backlog.popleft()

    def _try(self, data: bytes) -> bool:
        try:
            self.sock.send(data)
            return True
        except (BlockingIOError, InterruptedError):
            return False
        except OSError:  # EPIPE / ECONNRESET: the peer is gone; receive() reports it
            self.closed = True
            self._backlog.clear()
            return True

    def receive(self) -> tuple[list[tuple], VehicleState | None]:
        """(messages in order, newest vehicle state or None) of what has arrived. RelayClosed at end of file."""
        messages: list[tuple] = []
        newest_state: bytes | None = None
        for _ in range(MAX_RECEIVE):
            try:
                data = self.sock.recv(SOCKET_BUFFER_BYTES)
            except (BlockingIOError, InterruptedError):
                break
            except OSError as exc:
                self.closed = True
                raise RelayClosed(str(exc)) from exc
            if not data:
                self.closed = True
                raise RelayClosed("the other process closed the relay")
            if data[:1] == STATE_TAG:
                newest_state = data
            else:
                messages.append(pickle.loads(data[1:]))
        state = pickle.loads(newest_state[1:]) if newest_state is not None else None
        return messages, state

    def wait_for(self, verbs: tuple[str, ...], timeout_s: float) -> tuple[tuple | None, list[tuple]]:
        """Block up to timeout_s for a message whose verb is in `verbs`; returns it (None on timeout) and the
        other messages that came before it."""
        deadline = time.monotonic() + timeout_s
        others: list[tuple] = []
        while True:
            messages, _ = self.receive()
            for i, message in enumerate(messages):
                if message[0] in verbs:
                    return message, others + messages[:i] + messages[i + 1:]
            others += messages
            left = deadline - time.monotonic()
            if left <= 0:
                return None, others
            select.select([self.sock], [], [], min(left, 0.1))

    def close(self) -> None:
        self.closed = True
        self.sock.close()


class ControlBridge(Bridge):
    """The flight controller's side. The Autopilot calls take_requests() before a tick and sets `state`, puts
    events and reached items after it; `exchange(time_s)` then sends them. Parameter changes and the link-loss
    times the endpoint sends are applied to `params` and `watch` as they arrive."""

    def __init__(self, channel: Channel, set_param: Callable[[str, Any], None],
                 on_mission: Callable[[tuple], None] = lambda items: None) -> None:
        super().__init__()
        self.channel = channel
        self.set_param = set_param
        self.on_mission = on_mission
        self.state_period_s = 0.01
        self._state_due_s = -1.0
        self.stats: dict[str, int] = {}

    def take_requests(self) -> list[Request]:
        """Requests that arrived since the last call (RelayClosed if the endpoint process is gone)."""
        messages, _ = self.channel.receive()
        return [r for r in (self.apply(m) for m in messages) if r is not None]

    def apply(self, message: tuple) -> Request | None:
        verb = message[0]
        if verb == "request":
            _, ident, what, args, posted = message
            if what in SETPOINTS:
                self.watch.last_setpoint_wall_s = posted
            if not ident:
                return Request(what, args, None, posted)
            if time.monotonic() - posted > ACK_DEADLINE_S:  # the endpoint has answered TEMPORARILY_REJECTED
                self._replier(ident)(0, "")  # (only to let it forget the request)
                return None
            return Request(what, args, self._replier(ident), posted)
        if verb == "params":
            for name, value in message[1].items():
                self.set_param(name, value)
        elif verb == "watch":
            self.watch.last_gcs_heartbeat_wall_s, self.watch.last_setpoint_wall_s = message[1], message[2]
        elif verb == "mission":
            self.on_mission(message[1])
        elif verb == "state_period":
            self.state_period_s = float(message[1])
        elif verb == "stats":
            self.stats = message[1]
        return None

    def _replier(self, ident: int) -> Callable[[int, str], None]:
        def reply(result: int, text: str) -> None:
            self.channel.send(("reply", ident, result, text))
        return reply

    def exchange(self, time_s: float) -> None:
        """After a tick: events, mission items reached and (when due in sim time) the vehicle state."""
        for severity, text in self.take_events():
            self.channel.send(("event", severity, text))
        for seq in self.take_reached():
            self.channel.send(("reached", seq))
        if self.state is not None and self.wants_state(time_s):
            due, period = self._state_due_s, self.state_period_s
            self._state_due_s = due + period if 0.0 <= time_s - due < period else time_s + period
            self.channel.send_state(self.state)
        self.channel.flush()

    def wants_state(self, time_s: float) -> bool:
        """A state is due every state period of sim time (and at once after the physics restarted)."""
        due = self._state_due_s
        return time_s >= due - 1e-9 or time_s < due - 1.0

    def close(self, timeout_s: float = 2.0) -> dict[str, int]:
        """Ask the endpoint to stop; returns its counters (empty if it did not answer within timeout_s)."""
        try:
            self.channel.send(("stop",))
            self.channel.flush()
            message, others = self.channel.wait_for(("stats",), timeout_s)
            for m in others:
                self.apply(m)
            if message is not None:
                self.apply(message)
        except RelayClosed:
            pass
        self.channel.close()
        return self.stats


class EndpointBridge(Bridge):
    """The endpoint's side: `post` sends a request (an offboard setpoint waits for the end of the poll or the next
    command, superseded by a newer one); `pump()` at the start of a poll reads the newest state, events, reached
    items and replies; `flush()` at its end sends what waits."""

    def __init__(self, channel: Channel) -> None:
        super().__init__()
        self.channel = channel
        self._next_id = 0
        self._replies: dict[int, Request] = {}
        self._setpoint: Request | None = None  # the newest offboard setpoint of this poll, not sent yet
        self._watch_sent: tuple = (None, None)
        self._watch_sent_wall_s = 0.0
        self.state_period_s: float | None = None
        self.stopping = False

    def post(self, request: Request) -> None:
        request.posted_wall_s = request.posted_wall_s or time.monotonic()
        if request.verb in SETPOINTS:
            self._setpoint = request
            return
        self._send_setpoint()
        self._send_watch(force=True)  # the loop must know the link times the request was posted with
        self._send(request)

    def _send(self, request: Request) -> None:
        ident = 0  # no answer expected
        if request.reply is not None:
            self._next_id += 1
            ident = self._next_id
            self._replies[ident] = request
        self.channel.send(("request", ident, request.verb, request.args, request.posted_wall_s))

    def _send_setpoint(self) -> None:
        if self._setpoint is not None:
            self._send(self._setpoint)
            self._setpoint = None

    def _send_watch(self, force: bool = False) -> None:
        now = time.monotonic()
        times = (self.watch.last_gcs_heartbeat_wall_s, self.watch.last_setpoint_wall_s)
        if times != self._watch_sent and (force or now - self._watch_sent_wall_s >= WATCH_EVERY_S):
            self._watch_sent, self._watch_sent_wall_s = times, now
            self.channel.send(("watch", *times))

    def set_state_period(self, period_s: float) -> None:
        if period_s != self.state_period_s:
            self.state_period_s = period_s
            self.channel.send(("state_period", period_s))

    def pump(self) -> None:
        """Read what the flight controller sent (RelayClosed if it is gone)."""
        messages, state = self.channel.receive()
        if state is not None:
            self.state = state
        for message in messages:
            verb = message[0]
            if verb == "event":
                self.events.put((message[1], message[2]))
            elif verb == "reached":
                self.reached.put(message[1])
            elif verb == "reply":
                request = self._replies.pop(message[1], None)
                if request is not None and request.reply is not None:
                    request.reply(message[2], message[3])
            elif verb == "stop":
                self.stopping = True

    def flush(self) -> None:
        self._send_setpoint()
        self._send_watch()
        self.channel.flush()
