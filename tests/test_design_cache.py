"""The boot-time designs kept on disk (firmware_py.control.design_cache): what a flight controller loads is what it
would have designed, bit for bit; a cache that is not private, a damaged file, another airframe or the cache off
each mean a fresh design, never an error."""

from __future__ import annotations

import os
import pickle
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from firmware_py.airframe import load_airframe
from firmware_py.control import design_cache
from firmware_py.control.phase import Phase
from firmware_py.control.reduced_attitude import ControllerLibrary
from firmware_py.flight_controller import ControllerSettings


@pytest.fixture
def cache(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    monkeypatch.setenv("FCSIM_CACHE_DIR", str(tmp_path))
    return tmp_path / "designs"


def library(vehicle: str = "mueller2014", cached: bool = True) -> ControllerLibrary:
    return ControllerLibrary(load_airframe(vehicle), ControllerSettings(), 0.002, cached=cached)


def same(a: object, b: object, seen: set | None = None) -> bool:
    """Whether two object graphs hold the same values: arrays equal in dtype, shape and every bit, floats equal
    (NaN to NaN), objects attribute by attribute."""
    seen = set() if seen is None else seen
    if (id(a), id(b)) in seen:
        return True
    seen.add((id(a), id(b)))
    if type(a) is not type(b):
        return False
    if isinstance(a, np.ndarray):
        return a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()
    if isinstance(a, float):
        return a == b or (a != a and b != b)
    if isinstance(a, (list, tuple)):
        return len(a) == len(b) and all(same(x, y, seen) for x, y in zip(a, b, strict=True))
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(same(a[k], b[k], seen) for k in a)
    if hasattr(a, "__dict__") and not isinstance(a, type):
        return same(vars(a), vars(b), seen)
    return a == b


def state(lib: ControllerLibrary) -> dict:
    """Every designed controller, by failure case."""
    return {tuple(sorted(k)): v for k, v in lib.designed.items()}


def fly_each(lib: ControllerLibrary) -> list[np.ndarray]:
    """Thrusts (N) of every designed controller over 200 ticks of a tumbling attitude."""
    out = []
    for failed in sorted(lib.designed, key=sorted):
        ctrl = lib.get(failed)
        weight = ctrl.airframe.weight_n
        for k in range(200):
            a = 0.3 * np.sin(0.05 * k)
            R = np.array([[1.0, 0.0, 0.0], [0.0, np.cos(a), -np.sin(a)], [0.0, np.sin(a), np.cos(a)]])
            phase = Phase.SPIN_UP if k < 20 else Phase.REDUCED
            out.append(ctrl.step(R, np.array([0.1 * a, -0.2 * a, 18.0]), np.array([0.0, 0.0, weight]), phase))
    return out


def test_a_loaded_design_is_the_fresh_design_bit_for_bit(cache: Path) -> None:
    fresh = library()
    fresh.design_all()  # designs and stores, a file per failure case
    assert len(list(cache.glob("*.pickle"))) == 6
    loaded = library()
    loaded.design_all()
    assert same(state(loaded), state(fresh))
    nudged = pickle.loads(pickle.dumps(state(loaded)))
    K = nudged[(4,)].flight.points[0].K
    K[0, 0] = np.nextafter(K[0, 0], np.inf)
    assert not same(nudged, state(fresh))  # one bit of one gain is seen
    uncached = library(cached=False)
    uncached.design_all()
    assert all(np.array_equal(a, b) for a, b in zip(fly_each(loaded), fly_each(uncached), strict=True))


def test_the_key_changes_with_the_airframe_and_the_settings(cache: Path) -> None:
    library("mueller2014").design_all()
    library("paper_table2").design_all()
    other = ControllerLibrary(load_airframe("mueller2014"), ControllerSettings(rho=0.6), 0.002)
    other.design_all()
    assert len(list(cache.glob("*.pickle"))) == 3 * 6


def test_the_key_changes_with_the_blas_kernels(cache: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Kernels for another CPU round differently (firmware_py/numerics.py): a process that pinned others, or none (a
    script importing fcsim without fcsim.cli), designs other controllers, and must not hand them to a pinned one."""
    library("mueller2014").design_all()
    monkeypatch.setenv("OPENBLAS_CORETYPE", "Sandybridge")
    design_cache.code_fingerprint.cache_clear()
    try:
        library("mueller2014").design_all()
    finally:
        design_cache.code_fingerprint.cache_clear()
    assert len(list(cache.glob("*.pickle"))) == 2 * 6


def test_a_damaged_file_is_designed_again_and_replaced(cache: Path) -> None:
    library().get(frozenset({4}))
    (stored,) = cache.glob("*.pickle")
    good = stored.read_bytes()
    stored.write_bytes(good[: len(good) // 2])  # a write cut short (the cache writes atomically; a disk may not)
    lib = library()
    lib.design_all()
    # The same design, not necessarily the same bytes: the first design a process makes shares objects with the gain
    # schedules it builds (the pickle then refers to them once), a later one of the same case does not.
    assert len(lib.designed) == 6 and same(pickle.loads(stored.read_bytes()), pickle.loads(good))


def test_a_cache_others_may_write_is_not_read(cache: Path) -> None:
    library().get(frozenset({4}))
    (stored,) = cache.glob("*.pickle")
    stored.write_bytes(pickle.dumps({"planted": True}))
    os.chmod(cache, 0o777)
    lib = library()
    lib.design_all()  # would load {"planted": True} if it trusted the directory
    assert len(lib.designed) == 6
    assert design_cache.load(stored.stem) is None
    os.chmod(cache, 0o700)
    assert design_cache.load(stored.stem) == {"planted": True}  # private again: read


def test_the_cache_off_writes_nothing(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("FCSIM_CACHE_DIR", "off")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    library().design_all()
    assert design_cache.cache_directory() is None and not any(tmp_path.iterdir())


def test_mpc_designs_are_not_stored(cache: Path) -> None:
    lib = ControllerLibrary(load_airframe("mueller2014"), ControllerSettings(reduced_attitude="mpc"), 0.002)
    lib.design_all()
    assert len(lib.designed) == 6 and not list(cache.glob("*.pickle"))


def test_a_failure_in_process_loads_its_design_and_hover_from_the_cache(cache: Path, tmp_path: Path) -> None:
    """`fcsim scenario` with the designs in the cache (a first run stored them): the flight meets its failure and
    its report shows the relaxed hover without solving anything, so scipy.optimize is never imported (0.3 s of
    the command's start-up), and the report's equilibrium is the one solved afresh."""
    from firmware_py.control.hover import cached_relaxed_hover, solve_relaxed_hover

    airframe = load_airframe("mueller2014")
    library().get(frozenset({4}))  # what the flight's failure needs
    solved = solve_relaxed_hover(airframe, [4], rho=0.5)
    cached_relaxed_hover(airframe, [4], rho=0.5)  # stores it
    assert same(cached_relaxed_hover(airframe, [4], rho=0.5), solved)
    script = ("import sys; from fcsim.cli import main; "
              f"code = main(['scenario', 'hover-loss-4', '--no-plots', '--out', {str(tmp_path / 'out')!r}]); "
              "print('optimize imported' if 'scipy.optimize' in sys.modules else 'optimize not imported', code)")
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120,
                          env={**os.environ, "FCSIM_CACHE_DIR": str(cache.parent)})
    assert proc.stdout.splitlines()[-1] == "optimize not imported 0", (proc.stdout[-500:], proc.stderr[-1500:])
