"""Zenoh sessions and key expressions of an fcsim instance (the distribution layer; nothing home-made).

Keys: fcsim/<instance>/{sensors, actuators, faults, events, truth}. Default configuration: peer mode,
multicast and gossip scouting off, listening on loopback only (docs/environment.md, zenoh), and the low-latency unicast
transport (no batching; QoS off), which every peer of an instance must use too. Zenoh's own threads: in
lockstep one worker for everything (LOCKSTEP_RUNTIME, unless ZENOH_RUNTIME says otherwise), zenoh's defaults
otherwise. Instance N listens on BASE_PORT + 10 N (physics) and BASE_PORT + 10 N + 1 (flight controller), and
on a Unix socket named after the port, through which the two processes of the instance connect
(unix_endpoint). Another host joins by passing its own endpoints (`connect`) or a zenohd router, e.g.
FCSIM_ZENOH_CONNECT=tcp/10.0.0.5:7447 (and FCSIM_ZENOH_LISTEN for the other side's extra listening endpoints).
Every session of an instance is authenticated (firmware_py.zenoh_auth): the flight controller connects to the
physics, never the other way round, so the physics knows the user of every link it has.
"""

from __future__ import annotations

import json
import os
import queue
import socket
import threading
import time
from collections.abc import Callable
from pathlib import Path

import zenoh

from firmware_py.zenoh_auth import MAX_MESSAGE_BYTES, Credentials, Role, load, runtime_dir, session_config

BASE_PORT = 7447
PORTS_PER_INSTANCE = 10


def key(instance: int, topic: str) -> str:
    return f"fcsim/{instance}/{topic}"


def zenoh_port(instance: int, role: str) -> int:
    """TCP port the given role ("physics" or "fc") listens on for this instance."""
    return BASE_PORT + PORTS_PER_INSTANCE * instance + (0 if role == "physics" else 1)


class PortInUse(RuntimeError):
    pass


def check_port_free(port: int, host: str = "127.0.0.1") -> None:
    """Raise PortInUse with a clear message if something already listens on host:port."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind((host, port))
        except OSError as exc:
            raise PortInUse(f"port {port} on {host} is already in use ({exc.strerror}); another fcsim instance? "
                            "pick another --instance") from exc


# zenoh-runtime's configuration (RON) for lockstep: receiving, sending, the network and accepting all run on the one
# worker of the application runtime, so a frame reaches a subscriber's callback on the thread that read it from
# the socket, with no hand-over between zenoh's threads (lockstep paper-case1 measured 4.1x -> 4.4x real time,
# round trip median 0.41 -> 0.38 ms). Not in real time, where it gained nothing and the loop missed more deadlines
# under a MAVLink flood (0.01-0.32 % in six runs, and 5.7 % once in a suite run, against 0.01-0.14 % with zenoh's
# default threads); a likely cause is the loop thread, at SCHED_FIFO, waiting for the GIL that the one busy
# worker, at normal priority, holds in a callback when it is preempted.
LOCKSTEP_RUNTIME = ("(rx: (handover: app), tx: (handover: app), net: (handover: app), acc: (handover: app), "
                    "app: (worker_threads: 1))")


def use_lockstep_runtime() -> None:
    """Set ZENOH_RUNTIME to LOCKSTEP_RUNTIME unless the user set it (an empty value, which makes zenoh panic,
    counts as unset). Call before the process opens its first session: zenoh reads it once, then."""
    if not os.environ.get("ZENOH_RUNTIME"):
        os.environ["ZENOH_RUNTIME"] = LOCKSTEP_RUNTIME


def _merge(into: dict, extra: dict) -> dict:
    """`into` with `extra` merged in, nested dictionaries key by key."""
    for k, v in extra.items():
        into[k] = _merge(dict(into.get(k, {})), v) if isinstance(v, dict) and isinstance(into.get(k), dict) else v
    return into


def _env_endpoints(name: str) -> list[str]:
    return [e for e in os.environ.get(name, "").split(",") if e]


def open_session(listen: list[str], connect: list[str], security: dict | None = None) -> zenoh.Session:
    """A zenoh peer session. Extra endpoints come from FCSIM_ZENOH_CONNECT and FCSIM_ZENOH_LISTEN (comma-separated);
    `security`: the authentication and access-control sections (zenoh_auth.session_config) merged in."""
    config = {
        "mode": "peer",
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
        "listen": {"endpoints": listen + _env_endpoints("FCSIM_ZENOH_LISTEN")},
        # The flight controller usually starts before the physics listens: retry its connection often.
        "connect": {"endpoints": connect + _env_endpoints("FCSIM_ZENOH_CONNECT"),
                    "retry": {"period_init_ms": 50, "period_max_ms": 500, "period_increase_factor": 1.5}},
        # Lockstep exchanges one small frame each way per tick: no batching (every peer must agree). No shared
        # memory: zenoh would put payloads from 3 kB up into a 16 MiB pool mapped into the receiver (measured:
        # +22 MB per process under large payloads); fcsim's frames are below 1.2 kB.
        "transport": {"unicast": {"lowlatency": True, "qos": {"enabled": False}},
                      "shared_memory": {"enabled": False}},
    }
    return zenoh.open(zenoh.Config.from_json5(json.dumps(_merge(config, security or {}))))


def instance_session(instance: int, role: str, lockstep: bool, credentials: Credentials | Path) -> zenoh.Session:
    """The session of one process of an instance, authenticated with the instance's credentials (or those in that
    directory, read once the port is known to be free): listens on its own loopback port (and Unix socket); the
    flight controller connects to the physics. In lockstep on zenoh's one-worker runtime (the process's first
    session must be this one)."""
    if lockstep:
        use_lockstep_runtime()
    own = zenoh_port(instance, role)
    check_port_free(own)
    if isinstance(credentials, Path):
        credentials = load(credentials)
    own_socket = unix_endpoint(own)
    listen = [f"tcp/127.0.0.1:{own}"] + ([own_socket] if own_socket else [])
    connect: list[str] = []
    if role == "fc":
        peer = zenoh_port(instance, "physics")
        peer_socket = unix_endpoint(peer)
        # over the peer's socket where both have one (a cheaper hop), else loopback TCP
        connect = [peer_socket] if own_socket and peer_socket else [f"tcp/127.0.0.1:{peer}"]
    security = session_config(credentials, Role.PHYSICS if role == "physics" else Role.FC, instance)
    return open_session(listen, connect, security)


def observer_session(instance: int, credentials: Credentials, role: Role = Role.OBSERVER,
                     peers: tuple[str, ...] = ("physics", "fc")) -> zenoh.Session:
    """A third peer's session, connected over loopback TCP to the instance's processes (`peers`), authenticated
    as `role`: an observer only reads (the health check, tests, tools); a test may stand in for one process."""
    connect = [f"tcp/127.0.0.1:{zenoh_port(instance, p)}" for p in peers]
    return open_session([], connect, session_config(credentials, role, instance, listening=False))


UNIX_PATH_MAX = 100  # bytes a socket path may have (the kernel's limit is 107), with room to spare


def unix_endpoint(port: int) -> str | None:
    """The Unix-socket endpoint a process listens on beside its TCP port: the two processes of an instance connect
    through it, a hop cheaper than loopback TCP (paper-case1 in lockstep 9.7-10.5x -> 10.1-11.1x real time on the
    2-core virtual machine of 2026-12-18). In a directory of this user's own ($XDG_RUNTIME_DIR or the temporary
    directory); zenoh takes over a socket file that a killed process left behind. None where that directory
    cannot be made or written (a read-only file system) or the path would be too long."""
    directory = str(runtime_dir())
    path = os.path.join(directory, f"zenoh-{port}.sock")
    if len(os.fsencode(path)) > UNIX_PATH_MAX:
        return None
    try:
        os.makedirs(directory, mode=0o700, exist_ok=True)
    except OSError:
        return None
    return f"unixsock-stream/{path}" if os.access(directory, os.W_OK | os.X_OK) else None


INBOX_LIMIT = 4096  # payloads an Inbox holds unread; more are dropped (counted with the oversize ones)


class Inbox:
    """Payloads of one key expression, queued by zenoh's callback thread; `get(timeout)` waits for one. For keys
    read now and then (faults, events, truth); a lockstep loop takes its peer's frames from a FrameInbox."""

    def __init__(self, session: zenoh.Session, key_expr: str) -> None:
        self._queue: queue.SimpleQueue[bytes] = queue.SimpleQueue()
        self.oversize = 0  # payloads larger than any frame, dropped unread
        self._sub = session.declare_subscriber(key_expr, self._on_sample)

    def _on_sample(self, sample: zenoh.Sample) -> None:
        if len(sample.payload) > MAX_MESSAGE_BYTES:
            self.oversize += 1
            return
        if self._queue.qsize() >= INBOX_LIMIT:  # nobody drains it: keep memory bounded
            self.oversize += 1
            return
        self._queue.put(sample.payload.to_bytes())

    def get(self, timeout: float | None) -> bytes | None:
        """The next payload, or None after timeout seconds."""
        try:
            return self._queue.get(timeout=timeout)
        except queue.Empty:
            return None

    def drain(self) -> list[bytes]:
        if self._queue.empty():  # the common case, without raising queue.Empty
            return []
        out = []
        while True:
            try:
                out.append(self._queue.get_nowait())
            except queue.Empty:
                return out


# A lockstep loop spins this long (s) for its peer's frame before it sleeps: in lockstep the answer usually comes
# within 0.3 ms, and a core that keeps running hands over sooner than one that idles and is woken (paper-case1 in
# lockstep 6.6-7.1x -> 7.8-8.3x real time on the 2-core virtual machine of 2026-12-18). While it spins it yields
# the core to any other thread at every turn.
SPIN_S = 0.0005
# A get() asleep in zenoh's channel is woken within this long (s) after its timeout is up, and at least every
# SIGNAL_WAKE_S without one, to let signal handlers run.
WAKE_S = 0.005
SIGNAL_WAKE_S = 0.1
FRAME_RING = 8  # frames a FrameInbox keeps unread (16 ms of real-time frames); a newer one pushes the oldest out,
# and a flood of large payloads holds at most this many (10,000 fuzzed frames on the sensor key, a tenth of them
# 70-200 kB: the flight controller +6.6 MB with 8, +10 MB with 16)
_DELETE = zenoh.SampleKind.DELETE


class FrameInbox:
    """The frames of the one key a lockstep loop waits on each tick (sensors, actuators), taken by the loop's own
    thread from zenoh's ring channel: no Python callback thread between zenoh and the loop.

    `get(timeout)` spins (yielding the core) for SPIN_S, then sleeps in the channel. It spins only while frames
    come within SPIN_S (lockstep faster than real time), and never with spin=False (a paced lockstep, where a
    frame a few tens of microseconds later costs nothing and spinning costs a tenth of a core or more, measured:
    the physics of an idle instance at speed 1, 0.26 cores): a loop whose frames come later sleeps at once. A
    sleeping get() is woken by a DELETE on the key that a helper thread publishes to this session only; DELETE
    samples are never frames. The helper sleeps until the sleeping get()'s timeout is up (or
    SIGNAL_WAKE_S), not at a fixed cadence: a paced loop's get() sleeps about a tick each time and seldom times out,
    so the helper wakes every timeout or so (40-50 times a second in a lockstep instance) instead of 200 times. In
    real time the loop takes what arrived with `drain`; the ring keeps the newest FRAME_RING frames.
    """

    def __init__(self, session: zenoh.Session, key_expr: str, spin: bool = True) -> None:
        self._sub = session.declare_subscriber(key_expr, zenoh.handlers.RingChannel(FRAME_RING))
        self._may_spin = spin
        self._wake = session.declare_publisher(key_expr, allowed_destination=zenoh.Locality.SESSION_LOCAL)
        self._wake_at: float | None = None  # time.monotonic() by which a get() asleep in the channel must wake
        self._waker: threading.Thread | None = None
        self._spin = spin  # the last frame came within SPIN_S: spin for the next one (else sleep at once)
        self.oversize = 0  # payloads larger than any frame, dropped unread
        self._closed = False

    def get(self, timeout: float | None) -> bytes | None:
        """The next frame's payload, or None after timeout seconds (to within WAKE_S)."""
        start = time.monotonic()
        spin_until = start + SPIN_S if self._spin else start
        while True:
            sample = self._sub.try_recv()
            while sample is None and time.monotonic() < spin_until:
                os.sched_yield()
                sample = self._sub.try_recv()
            if sample is None:
                self._start_waker()
                self._wake_at = (start + timeout) if timeout is not None else time.monotonic() + SIGNAL_WAKE_S
                try:
                    sample = self._sub.recv()
                finally:
                    self._wake_at = None
            if sample.kind != _DELETE and self._fits(sample):
                self._spin = self._may_spin and time.monotonic() - start < SPIN_S
                return sample.payload.to_bytes()
            if timeout is not None and time.monotonic() - start >= timeout:
                self._spin = False
                return None

    def drain(self) -> list[bytes]:
        """The payloads that arrived since the last call, oldest first."""
        out = []
        while (sample := self._sub.try_recv()) is not None:
            if sample.kind != _DELETE and self._fits(sample):
                out.append(sample.payload.to_bytes())
        return out

    def _fits(self, sample: zenoh.Sample) -> bool:
        """False (and counted) for a payload larger than any frame: it is dropped without being copied."""
        if len(sample.payload) <= MAX_MESSAGE_BYTES:
            return True
        self.oversize += 1
        return False

    def _start_waker(self) -> None:
        """Start the waking thread, the first time get() sleeps (a FrameInbox only drained never needs it)."""
        if self._waker is None:
            self._waker = threading.Thread(target=self._wake_sleeper, name="frame inbox waker", daemon=True)
            self._waker.start()

    def close(self) -> None:
        """Stop the waking thread before the session closes: a thread still inside zenoh while the interpreter
        finalises can abort the process ("FATAL: exception not rethrown", seen once under load at exit)."""
        self._closed = True
        if self._waker is not None:
            self._waker.join(2 * WAKE_S)

    def _wake_sleeper(self) -> None:
        while not self._closed:
            wake_at = self._wake_at
            now = time.monotonic()
            if wake_at is None or wake_at > now:  # nobody asleep (look again soon), or not yet due
                time.sleep(WAKE_S if wake_at is None else max(WAKE_S, wake_at - now))
                continue
            try:
                self._wake.delete()
            except zenoh.ZError:  # the session was closed
                return
            time.sleep(WAKE_S)  # the sleeper looks at its timeout meanwhile


def publisher(session: zenoh.Session, key_expr: str) -> Callable[[bytes], None]:
    """A put function for a key, reliable and blocking under congestion (lockstep frames must not be dropped)."""
    pub = session.declare_publisher(key_expr, congestion_control=zenoh.CongestionControl.BLOCK)
    return pub.put


class LatestPublisher:
    """Publishes a key from a thread of its own, so `put` never waits for the network (for frames a receiver
    may miss, such as truth). `put` hands the payload over and returns; the thread sends the newest payload
    handed over; one that a newer payload replaces before it was sent is dropped (counted in `dropped`).

    Declared with congestion control DROP, but the low-latency transport of open_session writes every put
    straight to the peer's socket and ignores it: a peer that stops reading blocks a put once the socket
    buffers fill. Here only this thread waits, never the caller.
    """

    def __init__(self, session: zenoh.Session, key_expr: str) -> None:
        self._pub = session.declare_publisher(key_expr, congestion_control=zenoh.CongestionControl.DROP)
        self._lock = threading.Lock()
        self._wake = threading.Event()
        self._slot: bytes | None = None  # the payload not sent yet
        self._closed = False
        self.dropped = 0  # payloads replaced before they were sent
        self.failed = 0  # puts zenoh refused (e.g. the session was closed under the thread)
        self.wanted = False  # a subscriber matches the key: callers may skip building payloads nobody reads
        self._matching = self._pub.declare_matching_listener(self._on_matching)
        self._thread = threading.Thread(target=self._run, name=f"publish {key_expr}", daemon=True)
        self._thread.start()

    def _on_matching(self, status: zenoh.MatchingStatus) -> None:
        self.wanted = status.matching

    def put(self, payload: bytes) -> None:
        """Hand a payload over for sending (returns at once)."""
        with self._lock:
            if self._slot is not None:
                self.dropped += 1
            self._slot = payload
        self._wake.set()

    def _run(self) -> None:
        while True:
            self._wake.wait()
            with self._lock:
                payload, self._slot = self._slot, None
                self._wake.clear()
                closed = self._closed
            if payload is not None:
                try:
                    self._pub.put(payload)
                except zenoh.ZError:
                    self.failed += 1
            if closed:
                return

    def close(self, timeout_s: float = 0.5) -> None:
        """Send what is pending, stop the thread (waiting at most timeout_s, s: a put blocked on a peer that
        stopped reading is left to its daemon thread) and undeclare the publisher."""
        with self._lock:
            self._closed = True
        self._wake.set()
        self._thread.join(timeout_s)
        if not self._thread.is_alive():
            self._pub.undeclare()
