"""The parameter file on disk: its JSON format, an atomic durable write (at once, or in a thread of its own), and
setting a bad file aside.

Format (UTF-8 JSON): {"format": "fcsim-params", "version": 1, "values": {NAME: value}}. This module knows nothing
about which names or values are valid; ``params.ParamStore`` checks those.
"""

from __future__ import annotations

import contextlib
import json
import os
import tempfile
import threading
import time
from collections.abc import Callable, Mapping
from pathlib import Path

FILE_FORMAT = "fcsim-params"
FILE_VERSION = 1


def read_values(path: Path) -> tuple[dict[str, object], list[str]]:
    """The file's {name: raw value} and warnings. A missing file gives ({}, []); an unreadable, unparsable or
    wrongly shaped one gives ({}, [reason]). Never raises."""
    try:
        raw = path.read_bytes()
    except FileNotFoundError:
        return {}, []
    except OSError as exc:
        return {}, [f"could not read parameter file {path} ({exc}); using defaults"]
    try:
        doc = json.loads(raw.decode("utf-8"))
    except (ValueError, RecursionError) as exc:  # UnicodeDecodeError and JSONDecodeError are ValueErrors
        return {}, [f"parameter file {path} is not valid JSON ({exc}); using defaults"]
    if not (isinstance(doc, dict) and doc.get("format") == FILE_FORMAT and doc.get("version") == FILE_VERSION
            and isinstance(doc.get("values"), dict)):
        return {}, [f"parameter file {path} is not a {FILE_FORMAT} version {FILE_VERSION} file; using defaults"]
    return doc["values"], []


def write_values(path: Path, values: Mapping[str, int | float]) -> None:
    """Replace ``path`` atomically (temp file in the same directory, flush + fsync, os.replace, directory fsync),
    creating missing directories. Raises OSError; on failure the old file is untouched and no temp file is left."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            json.dump({"format": FILE_FORMAT, "version": FILE_VERSION, "values": dict(values)}, f, indent=2,
                      allow_nan=False)
            f.write("\n")
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
    with contextlib.suppress(OSError):  # makes the rename durable where directories can be opened (POSIX)
        dir_fd = os.open(path.parent, os.O_RDONLY)
        try:
            os.fsync(dir_fd)
        finally:
            os.close(dir_fd)


def remove_stale_temporaries(path: Path) -> list[Path]:
    """Delete the temporary files a write of ``path`` that was killed midway left (``.<name>.*.tmp``)."""
    removed = []
    for tmp in path.parent.glob(f".{path.name}.*.tmp"):
        with contextlib.suppress(OSError):
            tmp.unlink()
            removed.append(tmp)
    return removed


def move_aside(path: Path) -> Path:
    """Rename a bad file to ``<path>.corrupt-<UTC time>`` (kept for inspection) and return the new path."""
    aside = path.with_name(f"{path.name}.corrupt-{time.strftime('%Y%m%dT%H%M%SZ', time.gmtime())}")
    os.replace(path, aside)
    return aside


class WriteBehind:
    """Writes the newest values submitted, with write_values, in a thread of its own (as PX4's parameter
    autosave): the caller never waits for the disk. On a busy machine an fsync can wait seconds for the writeback
    of other processes' data, and a MAVLink endpoint waiting with it would stop answering. Values submitted while
    a write is under way are coalesced into the next write. A failed write is reported to on_error(text)."""

    def __init__(self, path: Path, on_error: Callable[[str], None]) -> None:
        self.path = path
        self.on_error = on_error
        self._cond = threading.Condition()
        self._pending: Mapping[str, int | float] | None = None
        self._busy = False
        self._closed = False
        self.submitted = 0  # generation of the newest values submitted (1, 2, ...)
        self.saved = 0  # generation of the newest values written (or whose write failed and was reported)
        self._thread = threading.Thread(target=self._run, name="param-writer", daemon=True)
        self._thread.start()

    def submit(self, values: Mapping[str, int | float]) -> int:
        """Hand values over for writing; returns their generation (done once `saved` reaches it)."""
        with self._cond:
            self._pending = values
            self.submitted += 1
            self._cond.notify()
            return self.submitted

    def close(self, timeout_s: float = 5.0) -> bool:
        """Write what is pending and stop; False if that did not finish within timeout_s."""
        with self._cond:
            self._closed = True
            self._cond.notify()
        self._thread.join(timeout_s)
        return not self._thread.is_alive()

    def _run(self) -> None:
        while True:
            with self._cond:
                while self._pending is None and not self._closed:
                    self._cond.wait()
                values, self._pending = self._pending, None
                generation = self.submitted
                if values is None:  # closed, nothing left
                    return
            try:
                write_values(self.path, values)
            except OSError as exc:
                self.on_error(f"parameters not saved to {self.path} ({exc}); they hold until the service stops")
            self.saved = generation  # (an int written by this thread alone: read without the lock)
