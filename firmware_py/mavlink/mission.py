"""MAVLink mission protocol, vehicle side, as PX4 behaves: the dispatcher, download, clear and set-current.

Only MAV_MISSION_TYPE_MISSION is stored. Fence and rally are answered as empty so that QGC and MAVSDK do not time
out: REQUEST_LIST -> COUNT 0, COUNT 0 and CLEAR_ALL -> ACK ACCEPTED; anything else of another type -> ACK
UNSUPPORTED. CLEAR_ALL of MAV_MISSION_TYPE_ALL clears the mission.

Upload: see `mission_upload`. Download: REQUEST_LIST -> COUNT, then MISSION_REQUEST_INT / MISSION_REQUEST ->
MISSION_ITEM_INT / MISSION_ITEM from the snapshot taken at REQUEST_LIST, in each item's upload frame; an unknown
seq -> ACK INVALID_SEQUENCE (PX4: ERROR). The client's ACK, or DOWNLOAD_TIMEOUT_S of silence, ends it. Downloads
and uploads may overlap (they share no data). MISSION_SET_CURRENT with a valid seq sets the current item and
answers MISSION_CURRENT; an invalid one is ignored with STATUSTEXT CRITICAL "WPM: WP CURR CMD: Not in list" (PX4
sends no ACK for it).

Thread use: call `handle` and `tick` from one thread (the MAVLink endpoint's); read `snapshot` and call
`set_current` from any thread.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

from firmware_py.mavlink.geo import Home
from firmware_py.mavlink.mission_items import MissionItem, item_message
from firmware_py.mavlink.mission_store import MissionSnapshot, MissionStore
from firmware_py.mavlink.mission_upload import MAX_ITEMS, MAX_RETRIES, MISSION, RETRY_INTERVAL_S, MissionUpload, Peer

DOWNLOAD_TIMEOUT_S = RETRY_INTERVAL_S * (MAX_RETRIES + 1)
_EMPTY_TYPES = (mavlink.MAV_MISSION_TYPE_FENCE, mavlink.MAV_MISSION_TYPE_RALLY)

Send = Callable[[mavlink.MAVLink_message, Any], None]  # (message, the endpoint's peer object)


@dataclass
class _Download:
    peer: Peer
    snapshot: MissionSnapshot
    active_at: float


def mission_current_message(snapshot: MissionSnapshot, mission_state: int | None = None) -> mavlink.MAVLink_message:
    """MISSION_CURRENT for `snapshot` (total = UINT16_MAX when empty, as PX4); `mission_state` a MISSION_STATE
    (default: NO_MISSION when empty, else UNKNOWN)."""
    total = len(snapshot.items)
    if mission_state is None:
        mission_state = mavlink.MISSION_STATE_UNKNOWN if total else mavlink.MISSION_STATE_NO_MISSION
    return mavlink.MAVLink_mission_current_message(snapshot.current, total or 0xFFFF, mission_state)


class MissionProtocol:
    """Vehicle side of the mission protocol; see the module docstring for the behaviour.

    `home_provider()` gives the world origin used to convert an upload (read once per upload). `send(msg, peer)`
    transmits a reply to the peer object given with the request. Optional: `on_set_current(seq)` after the current
    item changes, `on_mission_changed(snapshot)` after each upload/clear, `mission_state()` -> MISSION_STATE for
    MISSION_CURRENT replies. With `system_id` set, messages addressed to another system/component are not consumed.
    """

    def __init__(
        self,
        home_provider: Callable[[], Home],
        send: Send,
        clock: Callable[[], float] = time.monotonic,
        *,
        on_set_current: Callable[[int], None] | None = None,
        on_mission_changed: Callable[[MissionSnapshot], None] | None = None,
        mission_state: Callable[[], int] | None = None,
        system_id: int | None = None,
        component_id: int = mavlink.MAV_COMP_ID_AUTOPILOT1,
        max_items: int = MAX_ITEMS,
        store: MissionStore | None = None,
    ) -> None:
        self._send = send
        self._clock = clock
        self._on_set_current = on_set_current
        self._on_mission_changed = on_mission_changed
        self._mission_state = mission_state
        self._system_id = system_id
        self._components = (0, component_id, mavlink.MAV_COMP_ID_MISSIONPLANNER)
        self.store = store or MissionStore()
        self._upload = MissionUpload(self._reply, clock, home_provider, self._commit, max_items)
        self._download: _Download | None = None
        self._handlers: dict[str, Callable[[Any, Peer], None]] = {
            "MISSION_COUNT": self._upload.on_count,
            "MISSION_ITEM_INT": self._upload.on_item,
            "MISSION_ITEM": self._upload.on_item,
            "MISSION_REQUEST_LIST": self._on_request_list,
            "MISSION_REQUEST_INT": self._on_request,
            "MISSION_REQUEST": self._on_request,
            "MISSION_ACK": self._on_ack,
            "MISSION_CLEAR_ALL": self._on_clear_all,
            "MISSION_SET_CURRENT": self._on_set_current_msg,
        }

    @property
    def snapshot(self) -> MissionSnapshot:
        return self.store.snapshot

    @property
    def mission(self) -> tuple[MissionItem, ...]:
        return self.store.snapshot.items

    @property
    def version(self) -> int:
        return self.store.snapshot.version

    @property
    def current(self) -> int:
        return self.store.snapshot.current

    @property
    def uploading(self) -> bool:
        return self._upload.active

    def handle(self, msg: mavlink.MAVLink_message, peer: Any) -> bool:
        """Process one incoming message; True if it was a mission-protocol message (consumed)."""
        name = msg.get_type()
        handler = self._handlers.get(name)
        if handler is None or not self._addressed_to_us(msg):
            return False
        src = Peer(peer, msg.get_srcSystem(), msg.get_srcComponent())
        mission_type = getattr(msg, "mission_type", MISSION)
        if mission_type == MISSION or (name == "MISSION_CLEAR_ALL" and mission_type == mavlink.MAV_MISSION_TYPE_ALL):
            handler(msg, src)
        else:
            self._other_type(name, msg, src, mission_type)
        return True

    def tick(self) -> None:
        """Drive retries and timeouts; call every 10-50 ms."""
        self._upload.tick()
        if self._download is not None and self._clock() - self._download.active_at >= DOWNLOAD_TIMEOUT_S:
            self._download = None

    def set_current(self, seq: int, notify: bool = True) -> bool:
        """Make `seq` the current item (False if not in the mission); calls on_set_current(seq) if `notify`."""
        if self.store.set_current(seq) is None:
            return False
        if notify and self._on_set_current is not None:
            self._on_set_current(seq)
        return True

    # --- message handlers ---------------------------------------------------------------------------------------

    def _on_request_list(self, msg: Any, peer: Peer) -> None:
        snapshot = self.store.snapshot
        self._download = _Download(peer, snapshot, self._clock()) if snapshot.items else None
        self._reply(mavlink.MAVLink_mission_count_message(peer.system, peer.component, len(snapshot.items)), peer)

    def _on_request(self, msg: Any, peer: Peer) -> None:
        download = self._download
        if download is not None and download.peer == peer:
            download.active_at = self._clock()
            snapshot = download.snapshot
        else:
            snapshot = self.store.snapshot
        if not 0 <= msg.seq < len(snapshot.items):
            self._reply(peer.ack(mavlink.MAV_MISSION_INVALID_SEQUENCE), peer)
            return
        use_int = msg.get_type() == "MISSION_REQUEST_INT"
        current = msg.seq == snapshot.current
        item = snapshot.items[msg.seq]
        self._reply(item_message(item, snapshot.home, peer.system, peer.component, current, use_int), peer)

    def _on_ack(self, msg: Any, peer: Peer) -> None:
        if not self._upload.on_ack(msg, peer) and self._download is not None and self._download.peer == peer:
            self._download = None

    def _on_clear_all(self, msg: Any, peer: Peer) -> None:
        self._commit((), 0, None)
        self._reply(peer.ack(mavlink.MAV_MISSION_ACCEPTED, msg.mission_type), peer)

    def _on_set_current_msg(self, msg: Any, peer: Peer) -> None:
        if self.set_current(msg.seq):
            state = self._mission_state() if self._mission_state is not None else None
            self._reply(mission_current_message(self.store.snapshot, state), peer)
        else:
            text = b"WPM: WP CURR CMD: Not in list"
            self._reply(mavlink.MAVLink_statustext_message(mavlink.MAV_SEVERITY_CRITICAL, text), peer)

    def _other_type(self, name: str, msg: Any, peer: Peer, mission_type: int) -> None:
        """Fence/rally look empty (count 0, clears and empty uploads accepted); the rest is unsupported."""
        empty = mission_type in _EMPTY_TYPES
        if name == "MISSION_ACK":
            return
        if empty and name == "MISSION_REQUEST_LIST":
            self._reply(mavlink.MAVLink_mission_count_message(peer.system, peer.component, 0, mission_type), peer)
        elif empty and (name == "MISSION_CLEAR_ALL" or (name == "MISSION_COUNT" and msg.count == 0)):
            self._reply(peer.ack(mavlink.MAV_MISSION_ACCEPTED, mission_type), peer)
        else:
            self._reply(peer.ack(mavlink.MAV_MISSION_UNSUPPORTED, mission_type), peer)

    # --- helpers --------------------------------------------------------------------------------------------------

    def _addressed_to_us(self, msg: Any) -> bool:
        if self._system_id is None:
            return True
        return msg.target_system in (0, self._system_id) and msg.target_component in self._components

    def _reply(self, msg: mavlink.MAVLink_message, peer: Peer) -> None:
        self._send(msg, peer.link)

    def _commit(self, items: tuple[MissionItem, ...], current: int, home: Home | None) -> None:
        snapshot = self.store.replace(items, current, home)
        if self._on_mission_changed is not None:
            self._on_mission_changed(snapshot)
