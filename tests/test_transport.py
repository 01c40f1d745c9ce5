"""FrameInbox, the inbox a lockstep loop waits on: frames from a peer session over loopback, timeouts, the waking
DELETEs that never leave the session and are never taken for frames; the Unix socket the two processes of an
instance connect through.

Zenoh sessions use free instance numbers from the `instances` fixture (conftest.py).
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable

import pytest

from firmware_py import transport
from firmware_py.transport import (
    FrameInbox,
    Inbox,
    instance_session,
    key,
    open_session,
    publisher,
    unix_endpoint,
    zenoh_port,
)
from firmware_py.zenoh_auth import Role, session_config  # noqa: E402


@pytest.fixture
def creds(tmp_path):
    from fcsim.sitl import credentials
    from firmware_py.zenoh_auth import load

    return load(credentials.create(tmp_path / "credentials"))


@pytest.fixture
def linked(instances):
    """(sender, receiver, instance): two peer sessions on loopback, the receiver connected to the sender."""
    n = instances()
    sender = open_session([f"tcp/127.0.0.1:{zenoh_port(n, 'physics')}"], [])
    receiver = open_session([f"tcp/127.0.0.1:{zenoh_port(n, 'fc')}"], [f"tcp/127.0.0.1:{zenoh_port(n, 'physics')}"])
    yield sender, receiver, n
    receiver.close()
    sender.close()


def _routed(linked, topic: str) -> tuple[Callable[[bytes], None], FrameInbox]:
    """(put on the sender, FrameInbox on the receiver) for a key, once probes show the subscription has reached the
    sender (the probes are then forgotten)."""
    sender, receiver = linked[:2]
    inbox, put = FrameInbox(receiver, topic), publisher(sender, topic)
    deadline = time.monotonic() + 10.0
    while time.monotonic() < deadline:
        put(b"probe")
        if inbox.get(timeout=0.05) == b"probe":
            time.sleep(0.05)
            inbox.drain()
            return put, inbox
    raise AssertionError("the subscription never reached the sender")


def test_frames_arrive_in_order_and_a_late_one_wakes_a_sleeping_get(linked):
    put, inbox = _routed(linked, key(linked[2], "sensors"))
    for i in range(5):
        put(bytes([i]) * 8)
    assert [inbox.get(timeout=1.0) for _ in range(5)] == [bytes([i]) * 8 for i in range(5)]
    # A frame that comes long after the spin: get() was asleep in the channel and the frame woke it.
    began = time.monotonic()
    threading.Timer(0.1, put, args=(b"late frame",)).start()
    assert inbox.get(timeout=2.0) == b"late frame"
    assert time.monotonic() - began >= 0.09


def test_get_times_out_and_the_waking_deletes_stay_in_the_session(linked):
    sender, receiver, n = linked
    topic = key(n, "actuators")
    inbox = FrameInbox(receiver, topic)
    watcher = Inbox(sender, topic)  # sees whatever leaves the receiver's session on this key
    timeouts = []
    for timeout in (0.02, 0.1):
        began = time.monotonic()
        assert inbox.get(timeout=timeout) is None
        timeouts.append(time.monotonic() - began)
    assert timeouts[0] >= 0.02 and timeouts[1] >= 0.1
    # Within two waking periods when the machine is idle; the bound leaves room for a busy CI machine.
    assert timeouts[0] < 0.02 + 0.5 and timeouts[1] < 0.1 + 0.5
    time.sleep(0.1)
    assert watcher.drain() == [], "a waking DELETE went to the peer"
    assert inbox.drain() == [], "a waking DELETE was taken for a frame"


def test_a_sleeping_get_is_woken_when_its_timeout_is_up_not_at_a_fixed_cadence(linked):
    """The waking helper sleeps until the sleeper's timeout is up: one DELETE for a get(timeout=0.5) with no frame
    (at a 5 ms cadence it sent about 100). Each would wake the sleeping loop, and in a paced lockstep instance
    the helper of each process woke 200 times a second."""
    _sender, receiver, n = linked
    topic = key(n, "actuators")
    inbox = FrameInbox(receiver, topic)
    deletes = []
    # The waking DELETEs stay in the receiver's session, where a second subscriber sees them.
    counter = receiver.declare_subscriber(topic, lambda sample: deletes.append(sample.kind))
    inbox.get(timeout=0.05)  # the helper is started
    time.sleep(0.1)
    deletes.clear()
    began = time.monotonic()
    assert inbox.get(timeout=0.5) is None
    assert time.monotonic() - began >= 0.5
    time.sleep(0.05)
    counter.undeclare()
    assert 1 <= len(deletes) <= 3, len(deletes)


def test_an_empty_payload_from_a_peer_is_a_frame_for_the_gate_to_reject(linked):
    """Only this session's own DELETEs wake; a peer's empty put reaches the loop, whose frame gate logs it."""
    put, inbox = _routed(linked, key(linked[2], "sensors"))
    put(b"")
    assert inbox.get(timeout=1.0) == b""


def test_drain_keeps_the_newest_frames_when_the_ring_is_full(linked):
    put, inbox = _routed(linked, key(linked[2], "sensors"))
    count = transport.FRAME_RING + 10
    for i in range(count):
        put(i.to_bytes(2, "little"))
    time.sleep(0.5)  # all have arrived
    got = inbox.drain()
    assert [int.from_bytes(p, "little") for p in got] == list(range(count - transport.FRAME_RING, count))


def test_an_instance_connects_over_its_unix_socket_even_one_a_killed_process_left_behind(instances, creds):
    n = instances()
    endpoint = unix_endpoint(zenoh_port(n, "physics"))
    killed = subprocess.run([sys.executable, "-c", "import os, signal\n"
                             "from firmware_py.transport import open_session\n"
                             f"session = open_session([{endpoint!r}], [])\n"
                             "os.kill(os.getpid(), signal.SIGKILL)"], timeout=60)
    assert killed.returncode == -signal.SIGKILL
    assert os.path.exists(endpoint.removeprefix("unixsock-stream/")), "the killed session left no socket file"
    # no TCP listener: the flight controller can only come over the socket
    physics = open_session([endpoint], [], session_config(creds, Role.PHYSICS, n))
    _assert_linked(instance_session(n, "fc", lockstep=False, credentials=creds), physics, key(n, "actuators"))


def test_without_a_socket_directory_an_instance_connects_over_tcp(instances, tmp_path, monkeypatch, creds):
    n = instances()
    not_a_directory = tmp_path / "file"
    not_a_directory.write_text("")
    monkeypatch.setenv("XDG_RUNTIME_DIR", str(not_a_directory))
    assert unix_endpoint(zenoh_port(n, "physics")) is None
    physics = instance_session(n, "physics", lockstep=False, credentials=creds)
    _assert_linked(physics, instance_session(n, "fc", lockstep=False, credentials=creds), key(n, "sensors"))


def _assert_linked(sender, receiver, topic: str) -> None:
    """A frame put on `topic` by the sender's session reaches the receiver's; both sessions are closed after."""
    try:
        put, inbox = _routed((sender, receiver), topic)
        put(b"frame")
        assert inbox.get(timeout=1.0) == b"frame"
    finally:
        receiver.close()
        sender.close()
