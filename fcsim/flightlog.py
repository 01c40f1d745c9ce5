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
"""

from __future__ import annotations

import csv
import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

COLUMNS: tuple[str, ...] = (
    "t", "x", "y", "z", "x_ref", "y_ref", "z_ref", "vx", "vy", "vz", "qw", "qx", "qy", "qz", "p", "q", "r",
    "F1", "F2", "F3", "F4", "cmd1", "cmd2", "cmd3", "cmd4", "lam1", "lam2", "lam3", "lam4",
    "n_x", "n_y", "n_z", "nbar_x", "nbar_y", "nbar_z", "config",
)
INDEX = {name: i for i, name in enumerate(COLUMNS)}


@dataclass
class FlightEvent:
    time_s: float
    text: str


@dataclass
class FlightLog:
    """Rows appended at the controller rate; arrays grow geometrically."""

    metadata: dict = field(default_factory=dict)
    events: list[FlightEvent] = field(default_factory=list)
    _data: np.ndarray = field(default_factory=lambda: np.zeros((1024, len(COLUMNS))))
    _rows: int = 0

    def append(self, row: np.ndarray) -> None:
        self.next_row()[:] = row

    def next_row(self) -> np.ndarray:
        """Append a row and return it (a view, zeros until written): lets a caller fill the row in place."""
        if self._rows == self._data.shape[0]:
            self._data = np.vstack([self._data, np.zeros_like(self._data)])
        self._rows += 1
        return self._data[self._rows - 1]

    def add_event(self, time_s: float, text: str) -> None:
        self.events.append(FlightEvent(time_s, text))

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
        with path.open("w", newline="") as fh:
            writer = csv.writer(fh)
            writer.writerow(COLUMNS)
            for row in self.data:
                writer.writerow([f"{v:.9g}" for v in row])
        side = {"metadata": self.metadata, "events": [{"t": e.time_s, "text": e.text} for e in self.events]}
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
            log.events = [FlightEvent(e["t"], e["text"]) for e in meta.get("events", [])]
        return log

    def save(self, path: Path) -> None:
        """Exact binary copy (numpy .npz with the metadata and events as JSON), for handing a log between
        processes without rounding."""
        side = {"metadata": self.metadata, "events": [{"t": e.time_s, "text": e.text} for e in self.events]}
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
        log.events = [FlightEvent(e["t"], e["text"]) for e in side.get("events", [])]
        log._data = data.copy()
        log._rows = data.shape[0]
        return log
