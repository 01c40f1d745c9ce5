"""A MAVLink link's default target given by host name (a container's `--api-target gcs:14540`): resolved once
every RESOLVE_EVERY_S, not per datagram, and never sent to twice when the peer learned is the same address."""

from __future__ import annotations

import socket

from firmware_py.mavlink import link as link_module
from firmware_py.mavlink.link import Link, LinkConfig


def _link(host: str, port: int) -> Link:
    return Link(LinkConfig("api", ("127.0.0.1", 0), (host, port)), sysid=1)


def test_a_host_name_target_is_resolved_and_not_doubled_by_the_same_peer():
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as listener:
        listener.bind(("127.0.0.1", 0))
        port = listener.getsockname()[1]
        link = _link("localhost", port)
        try:
            assert link.target() == ("127.0.0.1", port)
            link._learn(("127.0.0.1", port))  # the ground station answered from the address it was sent to
            link._learn(("127.0.0.1", port + 1))
            assert link.destinations() == [("127.0.0.1", port), ("127.0.0.1", port + 1)]
        finally:
            link.close()


def test_an_unknown_host_name_is_skipped_and_retried_later(monkeypatch):
    link = _link("no-such-host.invalid", 14540)
    try:
        assert link.destinations() == []
        assert link.counts["unresolved_target"] == 1
        link.destinations()
        assert link.counts["unresolved_target"] == 1  # not looked up again within RESOLVE_EVERY_S
        monkeypatch.setattr(link_module.socket, "gethostbyname", lambda host: "10.1.2.3")
        link._resolve_at = 0.0  # the interval passed
        assert link.destinations() == [("10.1.2.3", 14540)]
    finally:
        link.close()
