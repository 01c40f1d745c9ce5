"""Shared by the tests: the `fcsim_sitl` fixture (fcsim.testing), `ground_sitl` (one instance on the ground per test
module) and `vehicle` (a pymavlink client of it), one instance allocator for every test that starts
processes (`instances`), the processes of an instance as /proc shows them (in this test's network namespace only),
waiting on observable state, SITL processes started as a user would, and wire frames to send. BLAS kernels are
pinned before numpy loads, as the command line pins them (firmware_py/numerics.py)."""

# ruff: noqa: E402  (the kernels are pinned before numpy is imported)
from __future__ import annotations

import os

from firmware_py.numerics import pin_blas_kernels

pin_blas_kernels()
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MPLBACKEND", "Agg")

import re
import signal
import struct
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager, suppress
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pytest

from fcsim.sitl.launcher import Instance, InstanceConfig
from firmware_py import wire
from firmware_py.forking import command_line
from firmware_py.frames import ActuatorFrame, SensorFrame
from firmware_py.motor_faults import MotorFailure, RotorFault
from firmware_py.transport import Inbox, key, observer_session
from firmware_py.zenoh_auth import Role, default_directory, load

if TYPE_CHECKING:
    from fcsim.runner import RunResult

pytest_plugins = ["fcsim.testing"]

REPO = Path(__file__).resolve().parent.parent
SMOKE_SPEC = REPO / "campaigns" / "smoke.toml"  # the quick campaign users try first
CHILD_MODULES = ("firmware_py.process", "fcsim.sitl.physics_process", "firmware_py.mavlink.server")
HEADER = wire.HEADER_SIZE  # bytes
STARTUP_S = 90.0  # two Python processes importing numpy, scipy, numba: seen over 30 s on a loaded 2-core machine
# Python source for a test's own interpreter: fly_every_kind() flies every failure kind the detector judges, both
# controllers, gusts, a take-off, landings and touchdowns (tests/test_warm_up.py, tests/test_aot.py).
FLIGHTS_OF_EVERY_KIND = r"""
import json, sys
from dataclasses import replace
from fcsim.runner import run_scenario
from fcsim.scenarios import SCENARIOS, Failure, Hold, Scenario
from fcsim.physics.environment import Wind
from firmware_py.motor_faults import MotorFailure

def fly_every_kind():
    detected = [Failure(0.5, (4,), False), Failure(0.5, (2, 4), False),
                Failure(0.5, (2,), False, MotorFailure.PARTIAL, 0.5),
                Failure(0.5, (1,), False, MotorFailure.PARTIAL, 0.3)]
    for failure in detected:
        for controller in ("lqi", "mpc"):
            run_scenario(Scenario("warm", "", 2.0, (failure, Hold(0.5))), controller=controller, seed=1)
    for kind in (MotorFailure.STUCK, MotorFailure.GARBAGE, MotorFailure.SLOW, MotorFailure.DELAYED,
                 MotorFailure.INTERMITTENT):
        run_scenario(Scenario("warm", "", 2.0, (Failure(0.5, (3,), False, kind), Hold(0.5))), seed=1)
    run_scenario(Scenario("gusty", "", 1.0, (Hold(0.5),), wind=Wind((2.0, 0.0, 0.0), 1.0)), seed=1)
    run_scenario(SCENARIOS["takeoff-land"])
    run_scenario(SCENARIOS["land-case1"])
"""

# A suite started with Ctrl-C ignored (`nohup make test &`, or a script's background job: POSIX shells start those
# with SIGINT ignored) would hand that on to every process it starts, and the tests of Ctrl-C would hang or fail.
# Catching it here gives the children the default again (a caught signal is reset at exec), as from a terminal.
if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)


# --- processes of an instance, from /proc --------------------------------------------------------------------------
def _network_namespace(pid: int | str) -> str | None:
    try:
        return os.readlink(f"/proc/{pid}/ns/net")
    except OSError:
        return None


def _processes() -> Iterator[tuple[int, list[str]]]:
    """(pid, argv) of every live process in this test's network namespace (zombies have exited: left out). A test
    run in a namespace of its own (its own loopback and ports) does not see another run's instances of the same
    numbers."""
    mine = _network_namespace("self")
    for entry in os.scandir("/proc"):
        if not entry.name.isdigit():
            continue
        try:
            with open(f"/proc/{entry.name}/stat", "rb") as f:
                stat = f.read()
            argv = command_line(entry.name)
        except OSError:
            continue
        if _network_namespace(entry.name) != mine:
            continue
        if stat[stat.rindex(b")") + 2 :][:1] in (b"Z", b"X") or not argv:
            continue
        yield int(entry.name), argv


def instance_pids(instance: int) -> dict[int, str]:
    """pid -> command line of every process of this instance: the physics, the flight controller, its MAVLink
    endpoint and any `fcsim sitl` launcher."""
    found = {}
    for pid, argv in _processes():
        if pid == os.getpid() or "--instance" not in argv:
            continue
        i = argv.index("--instance")
        if i + 1 >= len(argv) or argv[i + 1] != str(instance):
            continue
        if any(m in argv for m in CHILD_MODULES) or ("fcsim.cli" in argv and "sitl" in argv):
            found[pid] = " ".join(argv)
    return found


def wait_for(predicate: Callable[[], object], timeout: float, interval: float = 0.01,
             what: str | Callable[[], str] = "") -> float:
    """Poll until predicate() is true; return the seconds waited. Fails the test after timeout (saying what)."""
    start = time.monotonic()
    while not predicate():
        if time.monotonic() - start > timeout:
            pytest.fail(f"timed out after {timeout:g} s waiting for {what() if callable(what) else what}")
        time.sleep(interval)
    return time.monotonic() - start


def wait_gone(instance: int, timeout: float) -> float:
    return wait_for(lambda: not instance_pids(instance), timeout, 0.005,
                    lambda: f"the processes of instance {instance} to end: {instance_pids(instance)}")


@pytest.fixture
def instances():
    """claim() -> a free instance number (fcsim.testing.free_instance: every port it would use is free), checked
    idle; at teardown kills (by pid) and reports anything the test left, and hands the number back."""
    from fcsim.testing import free_instance, release_instance  # the plugin (imported by pytest, not here first)

    claimed: list[int] = []

    def claim() -> int:
        n = free_instance()
        busy = instance_pids(n)
        assert not busy, f"instance {n} is busy: {busy}"
        claimed.append(n)
        return n

    yield claim
    leftovers = {}
    for n in claimed:
        deadline = time.monotonic() + 5.0
        while instance_pids(n) and time.monotonic() < deadline:
            time.sleep(0.02)
        left = instance_pids(n)
        for pid in left:
            with suppress(ProcessLookupError):
                os.kill(pid, signal.SIGKILL)
        if left:
            leftovers[n] = left
        release_instance(n)
    assert not leftovers, f"processes left behind: {leftovers}"


def text(path: Path) -> str:
    return path.read_text(errors="replace") if path.exists() else ""


def children_up(errlog: Path) -> bool:
    """Both processes print their first line once their zenoh session is open."""
    t = text(errlog)
    return "[fc] instance" in t and "[physics] instance" in t


@contextmanager
def probe(instance: int, role: Role = Role.OBSERVER, peers: tuple[str, ...] = ("physics", "fc")):
    """Our own zenoh session, connected to the processes of the instance (as a third peer would), with the
    instance's credentials: an observer, or standing in for one process (`role`) towards the other."""
    session = observer_session(instance, load(default_directory(instance)), role, peers)
    try:
        yield session
    finally:
        session.close()


def wait_exchanging(instance: int, timeout: float = STARTUP_S) -> None:
    """Until actuator frames (answers to sensor frames) flow on the instance's keys."""
    with probe(instance) as session:
        answers = Inbox(session, key(instance, "actuators"))
        deadline = time.monotonic() + timeout
        got = 0
        while got < 10:
            assert time.monotonic() < deadline, f"instance {instance}: no lockstep exchange within {timeout:g} s"
            if answers.get(0.5) is not None:
                got += 1


@contextmanager
def service(instance: int, errlog: Path, tmp: Path, speed: str = "1", mode: str = "lockstep"):
    """An Instance in service mode (no scenario: on the ground until stopped), its stderr to errlog; its processes
    started by fcsim.testing.process_starter (this worker's fork server, imported and warmed up once)."""
    from fcsim.testing import process_starter  # here: pytest rewrites the plugin's asserts when it loads it

    with open(errlog, "wb") as err:
        inst = Instance(InstanceConfig(instance, mode=mode, speed=speed, scenario=None), tmp, stderr=err,
                        start=process_starter())
        try:
            inst.start()
            wait_for(lambda: children_up(errlog), STARTUP_S, what=f"both processes of instance {instance}")
            wait_exchanging(instance)
            yield inst
        finally:
            inst.stop()


def launch_sitl(instance: int, tmp: Path, *extra: str) -> tuple[subprocess.Popen, Path, Path]:
    """`fcsim sitl --instance N` in its own session (process group), as from a terminal; stdout, stderr to files."""
    out, err = tmp / f"sitl{instance}.out", tmp / f"sitl{instance}.err"
    with open(out, "wb") as fo, open(err, "wb") as fe:
        proc = subprocess.Popen([sys.executable, "-m", "fcsim.cli", "sitl", "--instance", str(instance), *extra],
                                stdout=fo, stderr=fe, stdin=subprocess.DEVNULL, cwd=REPO, start_new_session=True)
    return proc, out, err


def wait_sitl_up(proc: subprocess.Popen, out: Path, err: Path) -> None:
    def up() -> bool:
        assert proc.poll() is None, f"fcsim sitl exited with {proc.returncode}:\n{text(err)}"
        return "Ctrl-C stops" in text(out) and children_up(err)

    wait_for(up, STARTUP_S, what="fcsim sitl to come up")


def physics_sim_time(errlog: Path) -> float:
    """The sim time the physics process reports at its end ("done: ...; sim time X s")."""
    m = re.search(r"sim time ([0-9.]+) s in", text(errlog))
    assert m, f"no end-of-run line from the physics process:\n{text(errlog)}"
    return float(m.group(1))



# --- wire frames -------------------------------------------------------------------------------------------------
def sensor_frame(seq: int = 7, position: tuple[float, float, float] = (0.0, 0.0, 0.1)) -> SensorFrame:
    return SensorFrame(seq, 0.014, np.array(position), np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0]),
                       np.array([0.01, -0.02, 0.03]), np.array([0.0, 0.0, 9.81]), np.array([1.0, 2.0, 3.0, 4.0]))


def actuator_frame(seq: int = 7, thrust: tuple[float, ...] = (1.0, 2.0, 3.0, 4.0)) -> ActuatorFrame:
    return ActuatorFrame(seq, np.array(thrust, dtype=float), True, True, 3, 2, np.array([0.1, 0.2, 0.97]),
                         np.array([0.0, 0.3, 0.95]), np.array([1.0, 0.5, 0.0, 0.9]))


def bad_variants(good: bytes, kind: wire.Kind, non_finite: bytes) -> list[tuple[bytes, str]]:
    """(payload, the reason the receiver must log) for one frame kind."""
    other = wire.encode_fault(wire.FaultCommand(1, RotorFault(MotorFailure.PARTIAL, 0.5)))
    body = len(good) - HEADER
    return [
        (b"\x00garbage", f"8 bytes is shorter than the {HEADER}-byte header"),
        (b"XXXX" + good[4:], "bad magic"),
        (good[:4] + struct.pack("<H", 99) + good[6:], "wire version 99"),
        (other, f"expected a {kind.name} frame, got kind 3"),
        (good[:-5], f"body of {body - 5} bytes, expected {body}"),
        (good + b"\x00", f"body of {body + 1} bytes, expected {body}"),
        (non_finite, "non-finite"),
    ]


# --- the run's own temporary directory ---------------------------------------------------------------------------
def run_root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The run's own temporary directory, the same for every xdist worker (popen-gwN/.. under xdist)."""
    base = tmp_path_factory.getbasetemp()
    return base.parent if os.environ.get("PYTEST_XDIST_WORKER") else base


# --- the flight controllers' boot-time designs: one cache for the whole run, shared by the xdist workers -----------
@pytest.fixture(scope="session", autouse=True)
def design_cache(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Path]:
    """FCSIM_CACHE_DIR for every process the suite starts: a fresh directory of this run (the first instance of a
    vehicle designs, the others load; firmware_py.control.design_cache), never the user's own cache."""
    root = run_root(tmp_path_factory)
    before = os.environ.get("FCSIM_CACHE_DIR")
    os.environ["FCSIM_CACHE_DIR"] = str(root / "fcsim-cache")
    yield root / "fcsim-cache"
    if before is None:
        os.environ.pop("FCSIM_CACHE_DIR", None)
    else:
        os.environ["FCSIM_CACHE_DIR"] = before


# --- flights flown once per test run, shared by the xdist workers ------------------------------------------------
@pytest.fixture(scope="session")
def flights(tmp_path_factory: pytest.TempPathFactory) -> Callable[..., RunResult]:
    """fly(scenario, controller="lqi", vehicle="mueller2014", seed=0) -> the fcsim.runner.RunResult of that
    in-process flight, flown once per test run and shared by every test that scores, compares or hashes it: the
    first worker that needs a flight flies it and stores it (pickled) in the run's temporary directory, the
    others load it (a lock file keeps a second worker from flying it meanwhile: it waits, then loads)."""
    import fcntl
    import pickle

    from fcsim.runner import run_scenario

    store = run_root(tmp_path_factory) / "flights"
    store.mkdir(exist_ok=True)
    cache: dict[tuple[str, str, str, int], RunResult] = {}

    def fly(scenario: str, controller: str = "lqi", vehicle: str = "mueller2014", seed: int = 0) -> RunResult:
        key = (scenario, controller, vehicle, seed)
        if key not in cache:
            path = store / f"{scenario}_{controller}_{vehicle}_{seed}.pickle"
            with open(path.with_suffix(".lock"), "w") as lock:
                fcntl.flock(lock, fcntl.LOCK_EX)
                if path.exists():
                    cache[key] = pickle.loads(path.read_bytes())
                else:
                    cache[key] = run_scenario(scenario, controller=controller, vehicle=vehicle, seed=seed)
                    tmp = path.with_suffix(".tmp")
                    tmp.write_bytes(pickle.dumps(cache[key], protocol=pickle.HIGHEST_PROTOCOL))
                    tmp.replace(path)
        return cache[key]

    return fly


# --- real-time tests: skipped, loudly, while the hypervisor steals the CPU -------------------------------------------
STEAL_LIMIT = 0.05  # of a core: above it, a real-time loop's deadlines are the host's, not fcsim's


def steal_fraction(window_s: float = 1.0) -> float | None:
    """The share of one core the hypervisor took over the next window_s seconds (None: the kernel does not say)."""
    from firmware_py.service import host_steal_s

    before = host_steal_s()
    time.sleep(window_s)
    after = host_steal_s()
    return None if before is None or after is None else (after - before) / window_s


def skip_if_stolen(steal_s: float | None, seconds: float, what: str) -> None:
    """Skip the running real-time test if the hypervisor took more than STEAL_LIMIT of a core over `seconds`."""
    if steal_s is not None and seconds > 0 and steal_s / seconds > STEAL_LIMIT:
        pytest.skip(f"REAL-TIME TEST SKIPPED ({what}): the hypervisor took {100 * steal_s / seconds:.0f} % of a core "
                    f"(limit {100 * STEAL_LIMIT:.0f} %), so the loop's deadlines measure the host, not fcsim")


# The test files that take longest (wall seconds on these 2-core machines, `make test` of 2026-12-21: test_sitl.py 90,
# test_mavlink.py 78, test_gcs_scripts.py 68, ... test_campaign.py 14), longest first; the others follow in name
# order. `make test` hands whole files to its two workers in collection order (--dist loadfile
# --no-loadscope-reorder), so the long ones start first and the short ones fill in at the end: the workers finish
# within seconds of each other (by test count, xdist's default, the single long flights of test_mavproxy.py and
# test_motor_failures_mavlink.py came last, and one worker idled 15-20 s). A file missing here costs only balance.
LONGEST_FILES_FIRST = ("test_sitl.py", "test_mavlink.py", "test_gcs_scripts.py", "test_closed_loop.py",
                       "test_campaign_backends.py", "test_mavsdk.py", "test_signing.py", "test_report.py",
                       "test_motor_failures_mavlink.py", "test_mavproxy.py", "test_mavlink_hardening.py",
                       "test_zenoh_security.py", "test_fuzz.py", "test_campaign.py")


def pytest_sessionstart(session: pytest.Session) -> None:
    """On a cold numba cache (a fresh clone), compile the per-tick code here, once, before the xdist workers start:
    the suite opens with its longest files, whose SITL processes would otherwise all compile the same functions at
    once (about a minute of CPU each, docs/environment.md) and could miss their start-up timeouts."""
    if hasattr(session.config, "workerinput") or _compiled_code_cached():
        return
    from fcsim.sitl.physics_process import warm_up
    from firmware_py.airframe import load_airframe
    from firmware_py.control.reduced_attitude import ControllerLibrary
    from firmware_py.flight_controller import ControllerSettings, FlightController
    from firmware_py.frames import CONTROL_RATE_HZ

    started = time.monotonic()
    airframe, settings = load_airframe("mueller2014"), ControllerSettings()
    # Designed afresh (cached=False): the user's design cache is not the suite's to fill.
    FlightController(airframe, settings, ControllerLibrary(airframe, settings, 1.0 / CONTROL_RATE_HZ,
                                                           cached=False)).prepare()
    warm_up(airframe)
    print(f"\nnumba's cache was cold: the per-tick code compiled in {time.monotonic() - started:.0f} s")


def _compiled_code_cached() -> bool:
    """Whether numba's cache holds compiled code of the flight controller's (in NUMBA_CACHE_DIR if set)."""
    root = os.environ.get("NUMBA_CACHE_DIR")
    where = Path(root) if root else REPO / "firmware_py" / "control" / "__pycache__"
    return where.is_dir() and any(where.rglob("*.nbi"))


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    rank = {name: i for i, name in enumerate(LONGEST_FILES_FIRST)}
    items.sort(key=lambda item: rank.get(item.path.name, len(rank)))  # stable: each file's own order is kept


def pytest_runtest_setup(item: pytest.Item) -> None:
    if item.get_closest_marker("realtime") is not None:
        stolen = steal_fraction()
        if stolen is not None:
            skip_if_stolen(stolen, 1.0, "before the test")


# --- one instance on the ground per test module, and a pymavlink client of it ------------------------------------
@pytest.fixture(scope="module")
def ground_sitl():
    """One instance on the ground for the tests that do not fly (module scope: started once)."""
    from fcsim.testing import start_sitl

    with start_sitl() as sitl:
        yield sitl


@pytest.fixture
def vehicle(ground_sitl):
    from gcs_scripts.client import connect

    with connect(ground_sitl.pymavlink_url, sysid=ground_sitl.sysid) as v:
        yield v
