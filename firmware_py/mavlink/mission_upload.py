"""Vehicle side of a mission upload (MISSION_COUNT -> REQUEST_INT / ITEM_INT ... -> ACK), as PX4 behaves.

One uploader at a time (peer link + sysid + compid). A MISSION_COUNT from another peer during an upload is refused
with ACK MAV_MISSION_ERROR, as PX4 does; one from the same peer restarts the upload (PX4 only resends the first
request). Items are requested with MISSION_REQUEST_INT, or MISSION_REQUEST after the client sends a legacy
MISSION_ITEM or ACKs a request with MAV_MISSION_UNSUPPORTED (PX4's int/float switch). A request unanswered for
RETRY_INTERVAL_S is repeated, as is the request for the expected seq when another seq arrives; after MAX_RETRIES
repeats without progress (1.5 s in all) the upload ends with ACK OPERATION_CANCELLED. A rejected item ends it with
the reason; a client ACK other than ACCEPTED / UNSUPPORTED cancels it silently. In all these cases the active
mission is kept. After the last item the new mission is committed (current = the item flagged current, else 0),
then ACK ACCEPTED; a repeat of that last item is ACKed again (the client lost the ACK). COUNT 0 commits an empty
mission. Item conversion uses the home read once at MISSION_COUNT.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

from firmware_py.mavlink.geo import Home
from firmware_py.mavlink.mission_items import MissionItem, MissionItemRejected, item_from_message

RETRY_INTERVAL_S = 0.25  # repeat an unanswered item request after this long
MAX_RETRIES = 5  # repeats without progress before an upload is cancelled
MAX_ITEMS = 500
MISSION = mavlink.MAV_MISSION_TYPE_MISSION


@dataclass(frozen=True)
class Peer:
    """Who sent a message: the endpoint's opaque link object (handed back with replies), MAVLink sysid and compid."""

    link: Any
    system: int
    component: int

    def ack(self, result: int, mission_type: int = MISSION) -> mavlink.MAVLink_message:
        """MISSION_ACK addressed to this peer."""
        return mavlink.MAVLink_mission_ack_message(self.system, self.component, result, mission_type)


Reply = Callable[[mavlink.MAVLink_message, Peer], None]
Commit = Callable[[tuple[MissionItem, ...], int, Home | None], None]  # items, current seq, home (None: keep)


@dataclass
class _Transfer:
    peer: Peer
    count: int
    home: Home
    requested_at: float = 0.0
    items: list[MissionItem] = field(default_factory=list)
    current: int = 0
    use_int: bool = True
    retries: int = 0


class MissionUpload:
    """Receives uploads; `commit(items, current, home)` installs a completed (or empty) mission."""

    def __init__(
        self,
        reply: Reply,
        clock: Callable[[], float],
        home_provider: Callable[[], Home],
        commit: Commit,
        max_items: int = MAX_ITEMS,
    ) -> None:
        self._reply = reply
        self._clock = clock
        self._home_provider = home_provider
        self._commit = commit
        self._max_items = max_items
        self._transfer: _Transfer | None = None
        self._completed: tuple[Peer, int] | None = None  # uploader and last seq of the last finished upload

    @property
    def active(self) -> bool:
        return self._transfer is not None

    def on_count(self, msg: Any, peer: Peer) -> None:
        if self._transfer is not None and self._transfer.peer != peer:
            self._reply(peer.ack(mavlink.MAV_MISSION_ERROR), peer)  # busy with another uploader
            return
        self._transfer = self._completed = None
        if msg.count > self._max_items:
            self._reply(peer.ack(mavlink.MAV_MISSION_NO_SPACE), peer)
        elif msg.count == 0:
            self._commit((), 0, None)
            self._reply(peer.ack(mavlink.MAV_MISSION_ACCEPTED), peer)
        else:
            self._transfer = _Transfer(peer, msg.count, self._home_provider())
            self._request(self._transfer)

    def on_item(self, msg: Any, peer: Peer) -> None:
        """MISSION_ITEM_INT or legacy MISSION_ITEM."""
        transfer = self._transfer
        if transfer is None or transfer.peer != peer:
            again = self._completed == (peer, msg.seq)
            self._reply(peer.ack(mavlink.MAV_MISSION_ACCEPTED if again else mavlink.MAV_MISSION_ERROR), peer)
            return
        if msg.seq != len(transfer.items):
            self._retry(transfer)
            return
        try:
            item = item_from_message(msg, transfer.home)
        except MissionItemRejected as rejected:
            self._transfer = None
            self._reply(peer.ack(rejected.result), peer)
            return
        transfer.items.append(item)
        transfer.retries = 0
        transfer.use_int = msg.get_type() == "MISSION_ITEM_INT"
        if msg.current:
            transfer.current = msg.seq
        if len(transfer.items) < transfer.count:
            self._request(transfer)
            return
        self._transfer, self._completed = None, (peer, msg.seq)
        self._commit(tuple(transfer.items), transfer.current, transfer.home)
        self._reply(peer.ack(mavlink.MAV_MISSION_ACCEPTED), peer)

    def on_ack(self, msg: Any, peer: Peer) -> bool:
        """A client's MISSION_ACK; True if it concerned the upload in progress."""
        transfer = self._transfer
        if transfer is None or transfer.peer != peer:
            return False
        if msg.type == mavlink.MAV_MISSION_UNSUPPORTED:  # the client wants the other request message
            transfer.use_int = not transfer.use_int
            self._request(transfer)
        elif msg.type != mavlink.MAV_MISSION_ACCEPTED:
            self._transfer = None
        return True

    def tick(self) -> None:
        """Repeat an unanswered request, or cancel the upload."""
        transfer = self._transfer
        if transfer is not None and self._clock() - transfer.requested_at >= RETRY_INTERVAL_S:
            self._retry(transfer)

    def _request(self, transfer: _Transfer) -> None:
        if transfer.use_int:
            cls = mavlink.MAVLink_mission_request_int_message
        else:
            cls = mavlink.MAVLink_mission_request_message
        peer = transfer.peer
        self._reply(cls(peer.system, peer.component, len(transfer.items), MISSION), peer)
        transfer.requested_at = self._clock()

    def _retry(self, transfer: _Transfer) -> None:
        """Ask for the expected item again, or give up after MAX_RETRIES repeats without progress."""
        if transfer.retries >= MAX_RETRIES:
            self._transfer = None
            self._reply(transfer.peer.ack(mavlink.MAV_MISSION_OPERATION_CANCELLED), transfer.peer)
            return
        transfer.retries += 1
        self._request(transfer)
