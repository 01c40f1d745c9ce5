"""The active mission: an immutable snapshot swapped atomically, so the control loop can read it from another thread."""

from __future__ import annotations

import threading
from dataclasses import dataclass, replace

from firmware_py.mavlink.geo import DEFAULT_HOME, Home
from firmware_py.mavlink.mission_items import MissionItem


@dataclass(frozen=True)
class MissionSnapshot:
    """One consistent view of the active mission.

    `items[i].seq == i`. `current` is the seq of the item to execute (0 when empty). `version` counts mission
    changes (upload, clear), not `current` changes. `home` is the world origin the item positions were computed
    with (world frame: x north, y west, z up, m).
    """

    items: tuple[MissionItem, ...] = ()
    current: int = 0
    version: int = 0
    home: Home = DEFAULT_HOME


class MissionStore:
    """Holds the active MissionSnapshot; writers (protocol thread, mission executor) serialise on a lock."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._snapshot = MissionSnapshot()

    @property
    def snapshot(self) -> MissionSnapshot:
        """The current snapshot (a plain attribute read: atomic, never blocks)."""
        return self._snapshot

    def replace(self, items: tuple[MissionItem, ...], current: int, home: Home | None = None) -> MissionSnapshot:
        """Install a new mission (version + 1); `home` None keeps the previous one."""
        with self._lock:
            old = self._snapshot
            current = current if 0 <= current < len(items) else 0
            self._snapshot = MissionSnapshot(items, current, old.version + 1, home or old.home)
            return self._snapshot

    def set_current(self, seq: int) -> MissionSnapshot | None:
        """Make `seq` the current item; None (and no change) if it is not in the mission."""
        with self._lock:
            if not 0 <= seq < len(self._snapshot.items):
                return None
            self._snapshot = replace(self._snapshot, current=seq)
            return self._snapshot
