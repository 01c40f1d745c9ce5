"""Start an fcsim SITL instance for a test, on ports nobody else uses, and stop it afterwards.

As a pytest plugin (the fixture `fcsim_sitl` starts one instance per test, lockstep at --speed 1):

    # conftest.py
    pytest_plugins = ["fcsim.testing"]

    # test_failure.py
    from gcs_scripts.client import connect

    def test_holds_after_rotor_loss(fcsim_sitl):
        with connect(fcsim_sitl.pymavlink_url, sysid=fcsim_sitl.sysid) as v:
            v.arm(); v.takeoff(2.0); v.wait_height(2.0)
            v.inject_failure(4)
            ...

Or directly: `with start_sitl(speed="2") as sitl: ...`. Each instance gets a free instance number (every zenoh and
MAVLink port it would use is free), its own parameter file in a temporary directory, and a GCS target port of its
own, so tests never see each other's vehicles and never touch a QGroundControl listening on 14550.
Each `fcsim sitl` is forked by this process's fork server (fcsim.sitl.forkserver, started with the first instance:
the imports and warm-ups done once, not per instance; FCSIM_TEST_FORK_SERVER=0 execs each instead).
The instance number is taken from FCSIM_TEST_INSTANCE_BASE (default 11) upwards, and stays below 40: PX4's port
scheme repeats itself after 40 instances (the API port 14540 + N is instance N - 40's local port 14580 + N - 40,
and instance 10's API port is the GCS port 14550), so numbers within 11..39 never meet each other's ports.
"""

# ruff: noqa: E402  (the BLAS kernels are pinned before numpy is imported)
from __future__ import annotations

from firmware_py.numerics import pin_blas_kernels

pin_blas_kernels()  # a test's flights are then the same on every machine

import atexit
import contextlib
import fcntl
import os
import signal
import socket
import subprocess
import tempfile
import threading
import time
import warnings
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, TYPE_CHECKING

from fcsim.sitl.forkserver import ForkServer, ServerError
from firmware_py import forking
from firmware_py.forking import ChildProcess, command_line
from firmware_py.mavlink.ports import API_LOCAL_BASE, API_REMOTE_BASE, GCS_LOCAL_BASE
from firmware_py.transport import zenoh_port

if TYPE_CHECKING:
    from fcsim.sitl.launcher import ProcessStarter

_claimed: dict[int, IO[str]] = {}  # instance number -> its claim file, locked while the number is handed out
_lock = threading.Lock()


def _port_free(port: int, kind: int) -> bool:
    """Whether 127.0.0.1:port can be bound now (kind: socket.SOCK_STREAM or SOCK_DGRAM)."""
    with socket.socket(socket.AF_INET, kind) as s:
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return False
    return True


LAST_INSTANCE = 39


def _claims_directory() -> Path:
    """Where claims are held: one per user and network namespace (a run in a namespace of its own has its own
    loopback ports, so it needs no claim of another's)."""
    try:
        namespace = os.readlink("/proc/self/ns/net").strip("net:[]")
    except OSError:
        namespace = "host"
    directory = Path(tempfile.gettempdir()) / f"fcsim-test-instances-{os.getuid()}-{namespace}"
    directory.mkdir(mode=0o700, exist_ok=True)
    return directory


def free_instance(start: int | None = None) -> int:
    """The first instance number >= start (<= LAST_INSTANCE) whose ports are all free and that no process handed
    out (a claim file locked until release_instance, or until this process ends: pytest-xdist workers and
    concurrent test runs never get the same number)."""
    n = int(os.environ.get("FCSIM_TEST_INSTANCE_BASE", "11")) if start is None else start
    directory = _claims_directory()
    with _lock:
        while True:
            if n > LAST_INSTANCE:
                raise RuntimeError(f"no free fcsim instance number up to {LAST_INSTANCE} (ports in use)")
            if n not in _claimed:
                claim = open(directory / f"instance-{n}.lock", "w")  # noqa: SIM115 (held while claimed)
                try:
                    fcntl.flock(claim, fcntl.LOCK_EX | fcntl.LOCK_NB)
                except OSError:
                    claim.close()
                else:
                    tcp = (zenoh_port(n, "physics"), zenoh_port(n, "fc"))
                    udp = (GCS_LOCAL_BASE + n, API_LOCAL_BASE + n, API_REMOTE_BASE + n)
                    if (all(_port_free(p, socket.SOCK_STREAM) for p in tcp)
                            and all(_port_free(p, socket.SOCK_DGRAM) for p in udp)):
                        _claimed[n] = claim
                        return n
                    claim.close()
            n += 1


def release_instance(n: int) -> None:
    """Hand an instance number from free_instance back (its processes have ended)."""
    with _lock:
        claim = _claimed.pop(n, None)
    if claim is not None:
        claim.close()


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


FORK_SERVER_ENV = "FCSIM_TEST_FORK_SERVER"  # "0": each instance's `fcsim sitl` a new interpreter
_fork_server: ForkServer | None = None  # this process's, started with its first instance
_fork_server_failed = False  # it could not be started: the instances are exec'd (said once, as a warning)


def fork_server(env: dict[str, str] | None = None) -> ForkServer | None:
    """This process's fork server (fcsim.sitl.forkserver), started the first time, if it may fork a process with
    environment `env` (default this process's; the one the server started with, but for the current test's name);
    None: exec one instead (also with FCSIM_TEST_FORK_SERVER=0)."""
    global _fork_server, _fork_server_failed
    env = dict(os.environ) if env is None else env
    if os.environ.get(FORK_SERVER_ENV, "1") == "0":
        return None
    with _lock:
        if _fork_server_failed:
            return None
        if _fork_server is None or not _fork_server.alive:
            try:
                _fork_server = ForkServer()
            except (OSError, ServerError) as exc:
                warnings.warn(f"fcsim.testing: no fork server ({exc}); each instance starts a new interpreter",
                              stacklevel=3)
                _fork_server_failed = True
                return None
            atexit.register(_fork_server.close)
        return _fork_server if _fork_server.matches(env) else None


def process_starter() -> ProcessStarter:
    """What starts a process of a test's instance (firmware_py.forking.start's signature): this process's fork
    server's `start` (the imports and warm-ups done once for all instances), else forking.start itself (here, a
    new interpreter that asks Linux to die with this process: no preexec_fn beside this one's threads)."""
    server = fork_server()
    return server.start if server is not None else forking.start


def _start_sitl_process(args: tuple[str, ...], out: IO[bytes]) -> subprocess.Popen | ChildProcess:
    """`python -m fcsim.cli sitl *args`, stdout and stderr to `out`, dying with this process."""
    command = ("fcsim.cli", ["sitl", *args])
    try:
        return process_starter()(*command, stdout=out, stderr=out, dies_with_parent=True)
    except ServerError:  # the server is gone since: a new interpreter instead
        return forking.start(*command, stdout=out, stderr=out, dies_with_parent=True)


@dataclass
class RunningSitl:
    instance: int
    process: subprocess.Popen | ChildProcess
    params_path: Path
    gcs_port: int
    log_path: Path
    args: tuple[str, ...] = field(default=())

    @property
    def sysid(self) -> int:
        return self.instance + 1

    @property
    def api_port(self) -> int:
        """The UDP port the vehicle's API link sends to (listen here: 14540 + instance)."""
        return API_REMOTE_BASE + self.instance

    @property
    def pymavlink_url(self) -> str:
        return f"udpin:127.0.0.1:{self.api_port}"

    @property
    def mavsdk_url(self) -> str:
        return f"udpin://127.0.0.1:{self.api_port}"

    @property
    def gcs_url(self) -> str:
        return f"udpin:127.0.0.1:{self.gcs_port}"

    def output(self) -> str:
        """Everything the instance wrote to stdout and stderr so far."""
        return self.log_path.read_text(errors="replace")

    def stop(self, timeout: float = 10.0) -> int:
        if self.process.poll() is None:
            self.process.send_signal(signal.SIGTERM)
            try:
                self.process.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait()
        return self.process.returncode


@contextlib.contextmanager
def start_sitl(*, speed: str = "1", controller: str = "lqi", vehicle: str = "mueller2014", seed: int = 0,
               params_path: Path | None = None, extra: tuple[str, ...] = (), instance: int | None = None,
               ready_timeout: float = 120.0, signing_key: bytes | None = None) -> Iterator[RunningSitl]:
    """A running `fcsim sitl` (MAVLink on); stopped (SIGTERM) on exit. Raises RuntimeError if it does not come
    up within ready_timeout s (the message holds its output). signing_key: a 32-byte MAVLink signing key the
    vehicle starts with, signing on (connect with gcs_scripts.client.connect(..., signing_key=key))."""
    n = free_instance() if instance is None else instance
    with tempfile.TemporaryDirectory(prefix=f"fcsim-test-{n}-") as tmp:
        params = params_path or Path(tmp) / "params.json"
        gcs_port = free_udp_port()
        log_path = Path(tmp) / "sitl.log"
        if signing_key is not None:
            key_file = Path(tmp) / "signing.key"
            key_file.touch(mode=0o600)
            key_file.write_text(signing_key.hex())
            extra = (*extra, "--signing-key", str(key_file))
        args = ("--instance", str(n), "--speed", speed, "--controller", controller, "--vehicle", vehicle,
                "--seed", str(seed), "--params", str(params), "--gcs-target", f"127.0.0.1:{gcs_port}", *extra)
        with open(log_path, "wb") as out:
            proc = _start_sitl_process(args, out)
        sitl = RunningSitl(n, proc, params, gcs_port, log_path, args)
        try:
            _wait_ready(sitl, ready_timeout)
            yield sitl
        finally:
            sitl.stop()
            release_instance(n)


MODULES = {"fcsim.sitl.physics_process": "physics", "firmware_py.process": "fc",
           "firmware_py.mavlink.server": "endpoint"}  # the module each process of an instance runs


def instance_processes(instance: int) -> dict[str, int]:
    """{"physics" | "fc" | "endpoint": pid} of the running processes of an instance (from /proc)."""
    found = {}
    for entry in os.scandir("/proc"):
        if not entry.name.isdigit():
            continue
        try:
            argv = command_line(entry.name)
        except OSError:
            continue
        role = next((MODULES[a] for a in argv if a in MODULES), None)
        if role is not None and "--instance" in argv and argv[argv.index("--instance") + 1:][:1] == [str(instance)]:
            found[role] = int(entry.name)
    return found


def _wait_ready(sitl: RunningSitl, timeout: float) -> None:
    """Until the flight controller says its MAVLink endpoint is up (its log line)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if sitl.process.poll() is not None:
            raise RuntimeError(f"fcsim sitl exited with {sitl.process.returncode}:\n{sitl.output()[-3000:]}")
        if "instance " in sitl.output() and "MAVLink: sysid" in sitl.output() and "[physics] instance" in sitl.output():
            return
        time.sleep(0.1)
    raise RuntimeError(f"fcsim sitl did not come up within {timeout:g} s:\n{sitl.output()[-3000:]}")


try:  # the pytest fixture, when pytest is there
    import pytest

    @pytest.fixture
    def fcsim_sitl(request) -> Iterator[RunningSitl]:
        """One fcsim instance (lockstep, --speed 1, LQI) for this test; see the module docstring. With
        `@pytest.mark.parametrize("fcsim_sitl", [KEY], indirect=True)` it starts with that signing key."""
        with start_sitl(signing_key=getattr(request, "param", None)) as sitl:
            yield sitl
except ImportError:  # pragma: no cover
    pass
