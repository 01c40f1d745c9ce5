"""A disk cache of the flight controller's boot-time designs (ControllerLibrary.design_all), so that an instance
starts without redesigning the reduced-attitude controllers of every failure case (about 0.6 s of CPU and the
import of scipy.optimize, at every boot of every SITL instance).

One file per design: the designed controllers (pickled, reset, as just built) under a name that is the SHA-256 of
everything the design depends on: the airframe's values, the controller settings, the tick, the controller kind,
the bytes of the modules that design and run them (firmware_py/control/*.py and the airframe, units and frames
modules) and the versions of Python, numpy, scipy and osqp. Any change of any of these is another name, so a
stored design is always the one a fresh design would give, bit for bit.

Where: $FCSIM_CACHE_DIR/designs, else $XDG_CACHE_HOME/fcsim/designs (~/.cache/fcsim/designs); FCSIM_CACHE_DIR=off
turns the cache off. The directory and every file in it must belong to this user and be writable by it alone (a
pickle runs code when loaded): otherwise, or when a file cannot be read or does not load, the design is done
afresh and nothing breaks. A read-only file system only costs the design time. Controllers that cannot be pickled
(MPC holds OSQP solvers) are designed at every boot.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import pickle
import stat
import sys
import tempfile
from functools import lru_cache
from pathlib import Path

CACHE_ENV = "FCSIM_CACHE_DIR"
KEEP_FILES = 32  # designs kept; older ones (other airframes, earlier code) are removed when a new one is stored
_PACKAGE = Path(__file__).resolve().parents[1]  # firmware_py/
_SOURCES = ("control/*.py", "airframe.py", "units.py", "frames.py")


def cache_directory() -> Path | None:
    """The directory designs are kept in, or None when the cache is off."""
    given = os.environ.get(CACHE_ENV, "")
    if given.strip().lower() == "off":
        return None
    if given:
        return Path(given) / "designs"
    base = os.environ.get("XDG_CACHE_HOME") or os.path.expanduser("~/.cache")
    return Path(base) / "fcsim" / "designs"


@lru_cache(maxsize=1)
def code_fingerprint() -> str:
    """SHA-256 of the design code's bytes and of the numerical libraries' versions."""
    from importlib.metadata import PackageNotFoundError, version  # not `import osqp`: an LQI boot never needs it

    import numpy
    import scipy

    try:
        osqp_version = version("osqp")
    except PackageNotFoundError:  # pragma: no cover - a dependency of the project
        osqp_version = "absent"
    digest = hashlib.sha256()
    for pattern in _SOURCES:
        for path in sorted(_PACKAGE.glob(pattern)):
            digest.update(path.relative_to(_PACKAGE).as_posix().encode() + b"\0" + path.read_bytes() + b"\0")
    digest.update(f"{sys.version}|{numpy.__version__}|{scipy.__version__}|{osqp_version}".encode())
    return digest.hexdigest()


def design_key(*parts: object) -> str:
    """The file name (hex SHA-256) of a design that depends on `parts` (values with a stable repr) and the code."""
    text = repr(parts).encode()
    return hashlib.sha256(code_fingerprint().encode() + b"\0" + text).hexdigest()


def _private(path: Path) -> bool:
    """Whether `path` belongs to this user and nobody else may write it."""
    info = path.stat()
    return info.st_uid == os.getuid() and not stat.S_IMODE(info.st_mode) & 0o022


def load(key: str) -> object | None:
    """The design stored under `key`, or None (none stored, the cache off or not private, a file that does not
    load: the caller designs afresh)."""
    directory = cache_directory()
    if directory is None:
        return None
    path = directory / f"{key}.pickle"
    try:
        if not (_private(directory) and _private(path)):
            return None
        with open(path, "rb") as f:
            return pickle.load(f)
    except Exception:  # absent, unreadable, truncated, from other code: a cache miss, never an error
        return None


def store(key: str, design: object) -> bool:
    """Store `design` under `key` (atomically: a reader sees the whole file or none). False if it cannot be pickled
    or written; old designs beyond KEEP_FILES are removed."""
    directory = cache_directory()
    if directory is None:
        return False
    try:
        payload = pickle.dumps(design, protocol=pickle.HIGHEST_PROTOCOL)
    except Exception:  # e.g. an MPC's OSQP solver
        return False
    try:
        directory.mkdir(mode=0o700, parents=True, exist_ok=True)
        if not _private(directory):
            return False
        fd, tmp = tempfile.mkstemp(dir=directory, prefix=f".{key[:16]}.", suffix=".tmp")
        try:
            with os.fdopen(fd, "wb") as f:
                f.write(payload)
            os.replace(tmp, directory / f"{key}.pickle")
        except BaseException:
            with contextlib.suppress(OSError):
                os.unlink(tmp)
            raise
        _prune(directory)
        return True
    except OSError:  # a read-only or full file system: the next boot designs again
        return False


def _prune(directory: Path) -> None:
    files = sorted(directory.glob("*.pickle"), key=lambda p: p.stat().st_mtime, reverse=True)
    for old in files[KEEP_FILES:]:
        with contextlib.suppress(OSError):
            old.unlink()
