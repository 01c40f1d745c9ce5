"""A flight's time series: one row per flight-controller tick, named columns, CSV out and back in.

Columns (SI units, world frame z up unless said):
  t                       sim time, s
  x y z                   true position, m
  x_ref y_ref z_ref       position reference the scenario asked for (the raw step), m
  vx vy vz                true velocity, m/s
  qw qx qy qz             true attitude quaternion, body -> world
  p q r                   true body rates, rad/s (body FLU)
  F1 F2 F3 F4             thrust each rotor produces (after propeller effectiveness), N
  cmd1 cmd2 cmd3 cmd4     the flight controller's thrust commands, N (0 = stopped)
  lam1 lam2 lam3 lam4     propeller effectiveness lambda_i (1 healthy, 0 lost)
  n_x n_y n_z             flight controller's desired thrust direction seen in body axes (reduced attitude)
  nbar_x nbar_y nbar_z    the relaxed-hover equilibrium's primary axis in body axes (0,0,1 in nominal flight)
  config                  controller configuration code (firmware_py.supervisor.Configuration value)
  lamhat1 .. lamhat4      the flight controller's estimate of each rotor's effectiveness (firmware_py.effectiveness)
"""

from __future__ import annotations

import csv
import json
from dataclasses import dataclass, field
from enum import Enum
from pathlib import Path

import numpy as np

from firmware_py.events import EventKind

COLUMNS: tuple[str, ...] = (
    "t", "x", "y", "z", "x_ref", "y_ref", "z_ref", "vx", "vy", "vz", "qw", "qx", "qy", "qz", "p", "q", "r",
    "F1", "F2", "F3", "F4", "cmd1", "cmd2", "cmd3", "cmd4", "lam1", "lam2", "lam3", "lam4",
    "n_x", "n_y", "n_z", "nbar_x", "nbar_y", "nbar_z", "config", "lamhat1", "lamhat2", "lamhat3", "lamhat4",
)
INDEX = {name: i for i, name in enumerate(COLUMNS)}


class WorldEvent(Enum):
    """Events of the simulated world (the physics side of a flight), beside the flight controller's EventKind."""

    FAILURE_INJECTED = "a scripted propeller failure took effect in the physics"
    FAULT = "a fault command (e.g. from MAVLink) gave a rotor a fault in the physics, or cleared it"
    OUTCOME = "the run reached an outcome (a crash, a loss) and the simulation goes on"


_KINDS_BY_NAME: dict[str, EventKind | WorldEvent] = {k.name: k for k in (*EventKind, *WorldEvent)}
assert len(_KINDS_BY_NAME) == len(EventKind) + len(WorldEvent), "event kind names must be unique"


@dataclass
class FlightEvent:
    """One event of a flight at sim time time_s (s): its kind (the flight controller's EventKind or the world's
    WorldEvent; None in logs written before kinds existed), its sentence, and the rotors (1-4) it concerns."""

    time_s: float
    text: str
    kind: EventKind | WorldEvent | None = None
    rotors: frozenset[int] = frozenset()

    def as_json(self) -> dict:
        return {"t": self.time_s, "text": self.text, "kind": self.kind.name if self.kind else None,
                "rotors": sorted(self.rotors)}

    @classmethod
    def from_json(cls, item: dict) -> FlightEvent:
        kind = _KINDS_BY_NAME.get(item.get("kind") or "")
        return cls(float(item["t"]), str(item["text"]), kind, frozenset(int(r) for r in item.get("rotors", ())))


@dataclass
class FlightLog:
    """Rows appended at the controller rate; arrays grow geometrically."""

    metadata: dict = field(default_factory=dict)
    events: list[FlightEvent] = field(default_factory=list)
    _data: np.ndarray = field(default_factory=lambda: np.zeros((1024, len(COLUMNS))))
    _rows: int = 0

    def append(self, row: np.ndarray) -> None:
        self.next_row()[:] = row

    def reserve(self, rows: int) -> None:
        """Make room for `rows` rows in all, so a flight of known length never grows the array."""
        if rows > self._data.shape[0]:
            data = np.zeros((rows, self._data.shape[1]))
            data[: self._rows] = self._data[: self._rows]
            self._data = data

    def next_row(self) -> np.ndarray:
        """Append a row and return it (a view, zeros until written): lets a caller fill the row in place."""
        if self._rows == self._data.shape[0]:
            self._data = np.vstack([self._data, np.zeros_like(self._data)])
        self._rows += 1
        return self._data[self._rows - 1]

    def add_event(self, time_s: float, text: str, kind: EventKind | WorldEvent | None = None,
                  rotors: frozenset[int] = frozenset()) -> None:
        self.events.append(FlightEvent(time_s, text, kind, frozenset(rotors)))

    def events_of(self, kind: EventKind | WorldEvent) -> list[FlightEvent]:
        """The events of one kind, in time order."""
        return [e for e in self.events if e.kind is kind]

    def _sidecar(self) -> dict:
        return {"metadata": self.metadata, "events": [e.as_json() for e in self.events]}

    @property
    def data(self) -> np.ndarray:
        """(rows, len(COLUMNS)) view of the recorded rows."""
        return self._data[: self._rows]

    def __len__(self) -> int:
        return self._rows

    def __getitem__(self, name: str) -> np.ndarray:
        return self.data[:, INDEX[name]]

    def columns(self, *names: str) -> np.ndarray:
        return self.data[:, [INDEX[n] for n in names]]

    def write_csv(self, path: Path) -> None:
        """CSV with a header row; metadata and events go to a JSON file beside it (same stem, .json)."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        # A row in one %-format (9 significant digits, as f"{v:.9g}" gives them), CRLF-terminated as csv writes
        # rows: a 25 s log's 12,500 rows take 0.1 s this way, 0.4 s value by value.
        row_format = ",".join(["%.9g"] * len(COLUMNS)) + "\r\n"
        with path.open("w", newline="") as fh:
            fh.write(",".join(COLUMNS) + "\r\n")
            fh.writelines(row_format % tuple(row) for row in self.data.tolist())
        side = self._sidecar()
        path.with_suffix(".json").write_text(json.dumps(side, indent=2, default=str))

    @classmethod
    def read_csv(cls, path: Path) -> FlightLog:
        path = Path(path)
        with path.open() as fh:
            header = next(csv.reader(fh))
        if tuple(header) != COLUMNS:
            raise ValueError(f"{path}: not an fcsim flight log (unexpected columns)")
        data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
        log = cls()
        log._data = data.copy()
        log._rows = data.shape[0]
        side = path.with_suffix(".json")
        if side.exists():
            meta = json.loads(side.read_text())
            log.metadata = meta.get("metadata", {})
            log.events = [FlightEvent.from_json(e) for e in meta.get("events", [])]
        return log

    def save(self, path: Path) -> None:
        """Exact binary copy (numpy .npz with the metadata and events as JSON), for handing a log between
        processes without rounding."""
        side = self._sidecar()
        with Path(path).open("wb") as fh:
            np.savez(fh, data=self.data, side=np.array(json.dumps(side, default=str)))

    @classmethod
    def load(cls, path: Path) -> FlightLog:
        with np.load(Path(path), allow_pickle=False) as npz:
            data = npz["data"]
            side = json.loads(str(npz["side"]))
        if data.ndim != 2 or data.shape[1] != len(COLUMNS):
            raise ValueError(f"{path}: not an fcsim flight log")
        log = cls(metadata=side.get("metadata", {}))
        log.events = [FlightEvent.from_json(e) for e in side.get("events", [])]
        log._data = data.copy()
        log._rows = data.shape[0]
        return log
