"""A disk cache of the reduced-attitude controllers' designs (firmware_py.control.reduced_attitude.ControllerLibrary),
so that an SITL instance boots, and an in-process flight meets its failure, without designing them again (0.1-0.5 s
of CPU a failure case and the import of scipy.optimize: at every boot of every instance, in every campaign worker,
at the failure of every `fcsim scenario`).

One file per failure case's design: the designed controller (pickled, reset, as just built; or the HoverError that
says why the case has none), or a relaxed hover alone (the one a run's report shows: hover.cached_relaxed_hover),
under a name that is the SHA-256 of everything it depends on: the airframe's values, the controller settings, the
tick, the rotors lost, the bytes of the modules that design and run it (firmware_py/control/*.py and the airframe,
units and frames modules), the versions of Python, numpy, scipy and osqp, and the BLAS kernels pinned
(OPENBLAS_CORETYPE). Any change of any of these is another name, so a stored design is always the one a fresh design
would give, bit for bit.

Where: $FCSIM_CACHE_DIR/designs, else $XDG_CACHE_HOME/fcsim/designs (~/.cache/fcsim/designs); FCSIM_CACHE_DIR=off
turns the cache off. The directory and every file in it must belong to this user and be writable by it alone (a
pickle runs code when loaded): otherwise, or when a file cannot be read or does not load, the design is done
afresh and nothing breaks. A read-only file system only costs the design time. Controllers that cannot be pickled
(MPC holds OSQP solvers) are designed every time.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import pickle
import stat
import sys
import tempfile
from collections.abc import Callable
from functools import lru_cache
from pathlib import Path
from typing import Any, TypeVar

T = TypeVar("T")

CACHE_ENV = "FCSIM_CACHE_DIR"
KEEP_FILES = 120  # designs kept (6 failure cases per airframe and settings); older ones are removed as new come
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
    # The BLAS kernels round differently from one CPU type to the next (firmware_py/numerics.py): a design made with
    # the host's own kernels (a script that did not pin them) is another design than the pinned one.
    kernels = os.environ.get("OPENBLAS_CORETYPE", "host")
    digest.update(f"{sys.version}|{numpy.__version__}|{scipy.__version__}|{osqp_version}|{kernels}".encode())
    return digest.hexdigest()


def design_key(*parts: object) -> str:
    """The file name (hex SHA-256) of a design that depends on `parts` (values with a stable repr) and the code."""
    text = repr(parts).encode()
    return hashlib.sha256(code_fingerprint().encode() + b"\0" + text).hexdigest()


def airframe_key(airframe: Any) -> tuple:
    """An airframe's values (a firmware_py.airframe.Airframe), arrays as their bytes: a tuple with a stable repr."""
    return tuple(
        v.tobytes() if hasattr(v := getattr(airframe, name), "tobytes") else v for name in airframe.__dataclass_fields__
    )


def cached(parts: tuple, compute: Callable[[], T], expected: type | tuple[type, ...]) -> T:
    """compute()'s value, taken from the cache when it holds one of type `expected` under design_key(*parts), else
    computed and stored; an exception from compute() propagates and nothing is stored."""
    key = design_key(*parts)
    stored = load(key)
    if isinstance(stored, expected):
        return stored  # type: ignore[return-value]
    value = compute()
    store(key, value)
    return value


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
