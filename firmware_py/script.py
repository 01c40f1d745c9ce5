"""Timed command scripts: the flight controller's command API called at given sim times.

A script is data (JSON-able), so a scenario written on the simulator's side can drive a flight controller in
another process: each command runs at the first tick whose sim time is at or after its time, before that
tick's step. Verbs: start_in_flight [x, y, z], report_failure [rotors...], goto [x, y, z], takeoff [altitude],
land, arm, disarm, hold (where the vehicle is), offboard_velocity [vx, vy, vz] (m/s, world), mission [speed,
x1, y1, z1, x2, ...] (waypoints in m, world, flown at that horizontal speed in m/s).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from firmware_py.commander import CommandRefused
from firmware_py.events import Event, EventKind
from firmware_py.navigator import NavItem, NavKind

if TYPE_CHECKING:  # the physics process reads scripts, and flies no flight controller
    from firmware_py.flight_controller import FlightController

VERBS = ("start_in_flight", "report_failure", "goto", "takeoff", "land", "arm", "disarm", "hold",
         "offboard_velocity", "mission")


class ScriptError(ValueError):
    pass


@dataclass(frozen=True)
class TimedCommand:
    time_s: float
    verb: str
    args: tuple[float, ...] = ()

    def __post_init__(self) -> None:
        if self.verb not in VERBS:
            raise ScriptError(f"unknown command {self.verb!r}; known: {', '.join(VERBS)}")
        n = len(self.args)
        if self.verb == "mission" and (n < 4 or (n - 1) % 3):
            raise ScriptError(f"mission needs a speed and whole waypoints (x, y, z), got {n} numbers")


class CommandScript:
    """Applies due commands to a FlightController; refusals become events, never exceptions."""

    def __init__(self, commands: list[TimedCommand]) -> None:
        self._pending = sorted(commands, key=lambda c: c.time_s)

    def apply_due(self, fc: FlightController, t: float) -> None:
        while self._pending and self._pending[0].time_s <= t + 1e-9:
            cmd = self._pending.pop(0)
            try:
                _execute(fc, cmd)
            except CommandRefused as exc:
                fc.events.append(Event(t, EventKind.COMMAND_REFUSED, f"command refused: {exc}"))

    def to_json(self) -> str:
        return json.dumps([{"t": c.time_s, "verb": c.verb, "args": list(c.args)} for c in self._pending])

    @classmethod
    def from_json(cls, text: str) -> CommandScript:
        try:
            items = json.loads(text)
            return cls([TimedCommand(float(i["t"]), str(i["verb"]), tuple(float(a) for a in i.get("args", ())))
                        for i in items])
        except (json.JSONDecodeError, KeyError, TypeError, ValueError) as exc:
            raise ScriptError(f"not a command script: {exc}") from exc

    @classmethod
    def load(cls, path: Path) -> CommandScript:
        return cls.from_json(Path(path).read_text())


def _execute(fc: FlightController, cmd: TimedCommand) -> None:
    a = cmd.args
    if cmd.verb == "start_in_flight":
        fc.start_in_flight(np.array(a[:3]))
    elif cmd.verb == "report_failure":
        fc.report_failure({int(r) for r in a})
    elif cmd.verb == "goto":
        fc.goto(np.array(a[:3]))
    elif cmd.verb == "takeoff":
        fc.takeoff(a[0])
    elif cmd.verb == "land":
        fc.land()
    elif cmd.verb == "arm":
        fc.arm()
    elif cmd.verb == "disarm":
        fc.disarm(force=bool(a and a[0]))
    elif cmd.verb == "hold":
        fc.hold()
    elif cmd.verb == "offboard_velocity":
        fc.offboard(None, np.array(a[:3]))
    elif cmd.verb == "mission":
        waypoints = [tuple(a[i:i + 3]) for i in range(1, len(a), 3)]
        items = (NavItem(NavKind.SPEED, speed_m_s=a[0]), *(NavItem(NavKind.WAYPOINT, w) for w in waypoints))
        fc.start_mission(items, takeoff_height_m=waypoints[0][2])
