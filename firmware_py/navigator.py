"""Navigator: flies a list of navigation items (a mission, or the legs of a return to launch) one after another.

Items are in the world frame (x north, y west, z up, metres; z is the height of the centre of mass). Each
tick the commander asks for the current target; the navigator advances when an item is done and reports
each reached item once, so the MAVLink layer can send MISSION_ITEM_REACHED.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum

import numpy as np


def distance_m(a: np.ndarray, b: np.ndarray) -> float:
    """|a - b| of two positions (m): np.linalg.norm(a - b) to the bit (the same squares, summed in its order), at a
    quarter of its cost (a per-tick check)."""
    d0, d1, d2 = a[0] - b[0], a[1] - b[1], a[2] - b[2]
    return math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)


class NavKind(Enum):
    TAKEOFF = "take off to the item's height"
    WAYPOINT = "fly to the position, then hold there for hold_s"
    LOITER = "hold at the position (or where the vehicle is) for hold_s"
    LAND = "fly to the position's x, y at the present height, then land"
    RETURN = "return to launch, then land"
    SPEED = "change the cruise speed"


@dataclass(frozen=True)
class NavItem:
    kind: NavKind
    position: tuple[float, float, float] | None = None  # world, m; None: keep the present position
    hold_s: float = 0.0  # WAYPOINT / LOITER: time to hold after arriving, s
    radius_m: float = 0.0  # acceptance radius, m (0: the navigator's default)
    speed_m_s: float = 0.0  # SPEED: new cruise speed, m/s
    seq: int = -1  # the mission item number this came from (-1: not a mission item)


@dataclass
class Leg:
    """What the commander should do now."""

    action: str  # "goto" (fly to target), "land", "return" or "done"
    target: np.ndarray


class Navigator:
    """Walks a tuple of NavItems. `update(time_s, position)` returns the current Leg."""

    def __init__(self, items: tuple[NavItem, ...], default_radius_m: float, start: int = 0,
                 reached: list[int] | None = None) -> None:
        self.items = items
        self.default_radius_m = default_radius_m
        self.index = start
        # seq numbers reached since the last read (the caller clears it; it may share one list between navigators)
        self.reached: list[int] = [] if reached is None else reached
        self.cruise_speed_m_s: float | None = None
        self._target: np.ndarray | None = None
        self._arrived_at: float | None = None

    @property
    def finished(self) -> bool:
        return self.index >= len(self.items)

    @property
    def current_seq(self) -> int:
        return self.items[self.index].seq if not self.finished else -1

    def complete_current(self) -> None:
        """The current item is done (e.g. its landing touched down)."""
        if not self.finished:
            self._next()

    def _next(self) -> None:
        item = self.items[self.index]
        if item.seq >= 0:
            self.reached.append(item.seq)
        self.index += 1
        self._target = None
        self._arrived_at = None

    def update(self, time_s: float, position: np.ndarray) -> Leg:
        while not self.finished:
            item = self.items[self.index]
            if item.kind is NavKind.SPEED:
                self.cruise_speed_m_s = item.speed_m_s if item.speed_m_s > 0 else None
                self._next()
                continue
            if item.kind is NavKind.RETURN:
                return Leg("return", position.copy())
            if self._target is None:
                self._target = self._target_of(item, position)
            if item.kind is NavKind.LAND:
                if np.hypot(*(position[:2] - self._target[:2])) < self._radius(item):
                    return Leg("land", self._target)
                return Leg("goto", self._target)
            radius = self._radius(item)
            if item.kind is NavKind.TAKEOFF:
                arrived = abs(position[2] - self._target[2]) < radius
            else:
                arrived = distance_m(position, self._target) < radius
            if arrived and self._arrived_at is None:
                self._arrived_at = time_s
            if self._arrived_at is not None and time_s - self._arrived_at >= item.hold_s - 1e-9:
                self._next()
                continue
            return Leg("goto", self._target)
        return Leg("done", position.copy())

    def _radius(self, item: NavItem) -> float:
        return item.radius_m if item.radius_m > 0 else self.default_radius_m

    @staticmethod
    def _target_of(item: NavItem, position: np.ndarray) -> np.ndarray:
        if item.position is None:
            return position.copy()
        target = np.array(item.position, dtype=float)
        if item.kind is NavKind.TAKEOFF:
            target[:2] = position[:2]
        elif item.kind is NavKind.LAND:
            target[2] = position[2]
        return target


def return_legs(position: np.ndarray, home: np.ndarray, return_height_m: float) -> tuple[NavItem, ...]:
    """Return to launch: climb to the return height (if lower), fly over home at that height, land there."""
    z = max(float(position[2]), return_height_m)
    return (
        NavItem(NavKind.WAYPOINT, (float(position[0]), float(position[1]), z)),
        NavItem(NavKind.WAYPOINT, (float(home[0]), float(home[1]), z)),
        NavItem(NavKind.LAND, (float(home[0]), float(home[1]), z)),
    )
