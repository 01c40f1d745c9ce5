"""Where a campaign's rows go: DIR/results.parquet, fed through an append-only journal so a kill loses nothing done.

Each finished case is appended at once as one JSON line to DIR/results.journal (one write: a SIGKILL loses at most
the cases still in flight; a torn last line is ignored). Now and then, and at the end, the journal is folded into
results.parquet: the whole table is written to a temporary file and renamed over the old one (atomic: a reader
sees the old table or the new, never half of one), then the journal is emptied. Reading merges both and keeps one
row per case_id, so a kill between the rename and the emptying duplicates nothing; resuming skips every case_id
stored.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

from fcsim.campaign.axes import AXES, ValueKind

RESULTS = "results.parquet"
JOURNAL = "results.journal"

# Columns after the axes, with their Arrow types (the results table's schema: docs/campaigns.md).
SCORE_COLUMNS: tuple[tuple[str, str], ...] = (
    ("survived", "bool"), ("outcome", "string"), ("max_deviation_m", "float64"), ("hold_error_m", "float64"),
    ("altitude_loss_m", "float64"), ("settle_time_s", "float64"), ("touchdown_speed_m_s", "float64"),
    ("detect_latency_s", "float64"), ("false_alarms", "int64"), ("false_reports", "int64"),
    ("saturation_s", "float64"), ("flips", "int64"),
    ("max_tilt_deg", "float64"), ("flight_time_s", "float64"), ("four_rotors", "bool"),
    ("heading_change_deg", "float64"), ("report_latency_s", "float64"), ("effectiveness_error", "float64"),
    ("error", "string"), ("wall_s", "float64"),
    ("fcsim_version", "string"),
)
_AXIS_TYPES = {ValueKind.TEXT: "string", ValueKind.NUMBER: "float64", ValueKind.INTEGER: "int64"}


def columns() -> list[tuple[str, str]]:
    """(name, Arrow type) of every column of the results table, in order."""
    return [("case_id", "string"), ("duration_s", "float64"), ("hold_s", "float64"),
            *((a.name, _AXIS_TYPES[a.kind]) for a in AXES), *SCORE_COLUMNS]


def schema():
    import pyarrow as pa

    types = {"bool": pa.bool_(), "string": pa.string(), "float64": pa.float64(), "int64": pa.int64()}
    return pa.schema([(name, types[kind]) for name, kind in columns()])


class ResultStore:
    """The rows of one campaign directory. Not thread-safe: one writer (the campaign's main process)."""

    def __init__(self, directory: Path) -> None:
        self.directory = Path(directory)
        self.results = self.directory / RESULTS
        self.journal = self.directory / JOURNAL
        self._rows: dict[str, dict] = {}
        self._unfolded = 0
        self._fd: int | None = None

    def exists(self) -> bool:
        """Whether the directory holds rows of a campaign already."""
        return self.results.exists() or (self.journal.exists() and self.journal.stat().st_size > 0)

    def open(self) -> None:
        """Read what is stored (parquet, then the journal) and start appending."""
        self.directory.mkdir(parents=True, exist_ok=True)
        self._rows = {row["case_id"]: row for row in read_rows(self.directory)}
        self._fd = os.open(self.journal, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
        self._unfolded = sum(1 for _ in _journal_rows(self.journal))

    @property
    def case_ids(self) -> set[str]:
        return set(self._rows)

    @property
    def rows(self) -> list[dict]:
        return list(self._rows.values())

    def add(self, row: dict) -> None:
        """Store a finished case's row now (one journal write). A case stored already is not stored again."""
        if row["case_id"] in self._rows:
            return
        line = json.dumps(_plain(row), allow_nan=True, separators=(",", ":")) + "\n"
        os.write(self._fd, line.encode())
        self._rows[row["case_id"]] = row
        self._unfolded += 1

    @property
    def unfolded(self) -> int:
        """Rows in the journal not yet in results.parquet."""
        return self._unfolded

    def fold(self, order: list[str] | None = None) -> None:
        """Write every row to results.parquet (atomically), then empty the journal. order: case_ids in the order
        the table should list them (the campaign's case order); rows not in it follow in the order stored."""
        import pyarrow as pa
        import pyarrow.parquet as pq

        rank = {case_id: i for i, case_id in enumerate(order or ())}
        rows = sorted(self._rows.values(), key=lambda r: rank.get(r["case_id"], len(rank)))
        table = pa.Table.from_pylist([_typed(r) for r in rows], schema=schema())
        tmp = self.results.with_name(f".{RESULTS}.{os.getpid()}.tmp")
        pq.write_table(table, tmp)
        with open(tmp, "rb") as fh:
            os.fsync(fh.fileno())
        os.replace(tmp, self.results)
        os.ftruncate(self._fd, 0)
        self._unfolded = 0

    def close(self) -> None:
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None


def read_rows(directory: Path) -> list[dict]:
    """Every stored row of a campaign directory, one per case_id (results.parquet first, then the journal)."""
    directory = Path(directory)
    rows: dict[str, dict] = {}
    results = directory / RESULTS
    if results.exists():
        import pyarrow.parquet as pq

        for row in pq.read_table(results).to_pylist():
            rows[row["case_id"]] = row
    for row in _journal_rows(directory / JOURNAL):
        rows.setdefault(row["case_id"], row)
    return list(rows.values())


def _journal_rows(path: Path):
    if not path.exists():
        return
    with path.open("rb") as fh:
        for line in fh:
            try:
                row = json.loads(line)
            except (json.JSONDecodeError, UnicodeDecodeError):  # the torn last line of a killed campaign
                continue
            if isinstance(row, dict) and "case_id" in row:
                yield row


def _plain(row: dict) -> dict:
    """JSON-ready values (numpy scalars as Python numbers)."""
    out = {}
    for key, value in row.items():
        if hasattr(value, "item"):
            value = value.item()
        out[key] = value
    return out


def _typed(row: dict) -> dict:
    """A row with every column of the schema (missing ones None) and NaN floats kept as floats."""
    out = {}
    for name, kind in columns():
        value = row.get(name)
        if kind == "float64" and value is not None:
            value = float(value)
        elif kind == "int64" and value is not None and not (isinstance(value, float) and math.isnan(value)):
            value = int(value)
        out[name] = value
    return out
