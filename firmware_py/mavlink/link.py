"""One MAVLink link over UDP: a socket bound to a local port, a default target, and the peers learned from it.

PX4 SITL conventions (instance N): the GCS link is bound to 18570 + N and sends to 14550; the API (offboard)
link is bound to 14580 + N and sends to 14540 + N. Every link replies to whoever has sent it valid MAVLink
(at most MAX_PEERS of them, the most recent kept). Parsing is robust: garbage, bad CRCs and truncated frames
are counted and skipped, never raised. Each datagram is parsed on its own (a truncated frame cannot swallow the
start of the next datagram).
"""

from __future__ import annotations

import errno
import os
import socket
import time
from collections import Counter
from dataclasses import dataclass

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import common as mavlink  # noqa: E402

from firmware_py.mavlink.ports import API_LOCAL_BASE, API_REMOTE_BASE, GCS_LOCAL_BASE, GCS_REMOTE_PORT  # noqa: E402
from firmware_py.mavlink.signing import Signing, Verdict, is_signed  # noqa: E402

MAX_PEERS = 8
RESOLVE_EVERY_S = 5.0  # wall s between name resolutions of a link's default target
MAX_DATAGRAMS_PER_POLL = 256  # a flood cannot keep the endpoint in one link's receive loop
AUTOPILOT_COMPONENT = 1

Address = tuple[str, int]


class LinkError(OSError):
    pass


V2_MAGIC, V1_MAGIC = 0xFD, 0xFE
V2_OVERHEAD, V1_OVERHEAD, SIGNATURE_LEN = 12, 8, 13


def frame_ends(data: bytes) -> list[int] | None:
    """Where each frame of the datagram ends, if it is a sequence of complete MAVLink 1/2 frames by their magic and
    length bytes (CRCs are checked by the parser); None if it is not."""
    pos, n, ends = 0, len(data), []
    while pos < n:
        magic = data[pos]
        if magic == V2_MAGIC and pos + 3 <= n:
            size = V2_OVERHEAD + data[pos + 1] + (SIGNATURE_LEN if data[pos + 2] & 1 else 0)
        elif magic == V1_MAGIC and pos + 2 <= n:
            size = V1_OVERHEAD + data[pos + 1]
        else:
            return None
        pos += size
        ends.append(pos)
    return ends if pos == n else None


def whole_frames(data: bytes) -> bool:
    """True if the datagram is a sequence of complete MAVLink 1/2 frames (frame_ends)."""
    return frame_ends(data) is not None


@dataclass(frozen=True)
class LinkConfig:
    name: str  # "gcs" or "api"
    bind: Address
    target: Address

    @classmethod
    def px4_defaults(cls, instance: int, bind_host: str = "127.0.0.1", gcs_host: str = "127.0.0.1",
                     api_host: str = "127.0.0.1", gcs_port: int | None = None,
                     api_port: int | None = None) -> tuple[LinkConfig, LinkConfig]:
        gcs = cls("gcs", (bind_host, GCS_LOCAL_BASE + instance), (gcs_host, gcs_port or GCS_REMOTE_PORT))
        api = cls("api", (bind_host, API_LOCAL_BASE + instance), (api_host, api_port or API_REMOTE_BASE + instance))
        return gcs, api


RECEIVE_BUFFER_BYTES = 4 << 20  # a burst of garbage must not crowd out the next real command


def _large_receive_buffer(sock: socket.socket) -> None:
    """Ask for RECEIVE_BUFFER_BYTES (root may exceed net.core.rmem_max; others get what the kernel allows)."""
    for option in (getattr(socket, "SO_RCVBUFFORCE", None), socket.SO_RCVBUF):
        if option is None:
            continue
        try:
            sock.setsockopt(socket.SOL_SOCKET, option, RECEIVE_BUFFER_BYTES)
            return
        except OSError:
            continue


class Link:
    """A UDP MAVLink 2 link of the autopilot (sysid, compid 1). Not thread-safe: one thread owns it."""

    def __init__(self, config: LinkConfig, sysid: int, signing: Signing | None = None, link_id: int = 0) -> None:
        self.config = config
        self.sysid = sysid
        self.signing = signing if signing is not None else Signing()  # shared by the vehicle's links
        self.link_id = link_id  # MAVLink signing's link id of this link
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        _large_receive_buffer(self.sock)
        try:
            self.sock.bind(config.bind)
        except OSError as exc:
            self.sock.close()
            if exc.errno == errno.EADDRINUSE:
                raise LinkError(f"MAVLink {config.name} port {config.bind[1]} is already in use "
                                f"(another fcsim instance? use --instance)") from exc
            raise LinkError(f"cannot bind MAVLink {config.name} link to {config.bind}: {exc}") from exc
        self.sock.setblocking(False)
        self.mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=AUTOPILOT_COMPONENT)  # sends
        self.parser = self._fresh_parser()
        self.peers: dict[Address, float] = {}  # address -> wall time of its last valid message
        self.counts: Counter[str] = Counter()
        self._resolved: Address | None = None
        self._resolve_at = 0.0  # monotonic s of the next name resolution of the target

    def fileno(self) -> int:
        return self.sock.fileno()

    def target(self) -> Address | None:
        """The default target with its host name resolved (None while it does not resolve). Resolved again every
        RESOLVE_EVERY_S s of wall time, not per datagram: a container's target is a service name whose address
        the container runtime's DNS gives, and may change when that container restarts."""
        now = time.monotonic()
        if now >= self._resolve_at:
            self._resolve_at = now + RESOLVE_EVERY_S
            host, port = self.config.target
            try:
                self._resolved = (socket.gethostbyname(host), port)
            except OSError:  # socket.gaierror: not (yet) known
                self._resolved = None
                self.counts["unresolved_target"] += 1
        return self._resolved

    def destinations(self) -> list[Address]:
        """The default target (if it resolves) and every peer learned, each once (peers are IP addresses)."""
        target = self.target()
        out = [target] if target is not None else []
        out.extend(a for a in self.peers if a != target)
        return out

    def send(self, msg: mavlink.MAVLink_message, to: Address | None = None) -> None:
        """Send to one address, or to the default target and every peer."""
        signing, own = self.signing, self.mav.signing
        own.sign_outgoing = signing.key is not None  # signed while the vehicle has a key
        if own.sign_outgoing:
            own.secret_key, own.link_id, own.timestamp = signing.key, self.link_id, signing.next_timestamp()
        buf = msg.pack(self.mav)
        self.mav.seq = (self.mav.seq + 1) % 256
        for addr in [to] if to is not None else self.destinations():
            try:
                self.sock.sendto(buf, addr)
                self.counts["sent"] += 1
            except OSError:  # nobody listening (ICMP refused), or a full buffer: telemetry is best effort
                self.counts["send_errors"] += 1

    def receive(self) -> list[tuple[mavlink.MAVLink_message, Address]]:
        """Every valid message waiting on the socket (up to MAX_DATAGRAMS_PER_POLL datagrams)."""
        out = []
        for _ in range(MAX_DATAGRAMS_PER_POLL):
            try:
                data, addr = self.sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:  # e.g. ECONNREFUSED reported for an earlier send
                self.counts["socket_errors"] += 1
                continue
            self.counts["datagrams"] += 1
            ends = frame_ends(data)
            if ends is None:  # cheap check first: resynchronising on garbage byte by byte is slow
                self.counts["bad"] += 1
                continue
            data = self._admitted(data, ends)
            if not data:
                continue
            parser = self.parser
            parser.buf, parser.buf_index, parser.have_prefix_error = bytearray(), 0, False
            parser.expected_length = mavlink.HEADER_LEN_V1 + 2
            try:
                msgs = parser.parse_buffer(data) or []
            except Exception:  # pymavlink raises for some malformed input even when robust
                self.counts["bad"] += 1
                self.parser = self._fresh_parser()
                continue
            if len(parser.buf) > parser.buf_index:  # a frame cut short at the end of the datagram
                self.counts["bad"] += 1
            for msg in msgs:
                if msg.get_type() == "BAD_DATA":
                    self.counts["bad"] += 1
                    continue
                if msg.get_srcSystem() == self.sysid and msg.get_srcComponent() == AUTOPILOT_COMPONENT:
                    self.counts["own_echo"] += 1  # our own message looped back: ignore
                    continue
                self.counts["valid"] += 1
                # a signed frame got here only if its signature checked out against the key (Signing.admit)
                msg._signed = self.signing.key is not None and is_signed(msg.get_msgbuf())
                self._learn(addr)
                out.append((msg, addr))
        return out

    def _admitted(self, data: bytes, ends: list[int]) -> bytes:
        """The frames of a datagram that signing lets through (signing.Signing.admit); the others are counted by
        why they were dropped."""
        signing = self.signing
        if not signing.enabled and signing.key is None:
            return data
        kept, start = [], 0
        for end in ends:
            frame = data[start:end]
            verdict = signing.admit(frame)
            if verdict is Verdict.ACCEPTED:
                kept.append(frame)
            else:
                self.counts[verdict.value] += 1
            start = end
        return b"".join(kept)

    def _fresh_parser(self) -> mavlink.MAVLink:
        mav = mavlink.MAVLink(None, srcSystem=self.sysid, srcComponent=AUTOPILOT_COMPONENT)
        mav.robust_parsing = True
        return mav

    def _learn(self, addr: Address) -> None:
        self.peers.pop(addr, None)
        self.peers[addr] = time.monotonic()
        while len(self.peers) > MAX_PEERS:
            self.peers.pop(next(iter(self.peers)))

    def close(self) -> None:
        self.sock.close()
