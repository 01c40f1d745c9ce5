"""Issue 18, acceptance 2: the README's two-host setup, physics on host A and the flight controller on host B,
each in a network namespace of its own joined by a veth pair (the test makes and removes them), over zenoh TLS
with mutual certificates and the instance's user/password credentials; meanwhile a stranger on host B with
another instance's certificates and passwords cannot join.

Needs root (ip netns); skipped with the reason elsewhere.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest

from fcsim.flightlog import FlightLog
from fcsim.scenarios import SCENARIOS, controller_commands
from fcsim.sitl import credentials
from firmware_py.script import CommandScript
from firmware_py.transport import zenoh_port

REPO = Path(__file__).resolve().parent.parent
INSTANCE = 46
SCENARIO = "hover-loss-4"  # 20 s of sim time at --speed max
ADDRESS = {"a": "10.231.46.1", "b": "10.231.46.2"}
TLS_PORT = zenoh_port(INSTANCE, "physics") + 5

pytestmark = pytest.mark.skipif(os.geteuid() != 0 or shutil.which("ip") is None,
                                reason="needs root and iproute2 for network namespaces")


def _ip(*args: str) -> None:
    subprocess.run(["ip", *args], check=True, capture_output=True, timeout=10)


@contextmanager
def two_hosts() -> Iterator[dict[str, str]]:
    """Namespaces {"a": name, "b": name} linked by a veth pair with ADDRESS; removed afterwards."""
    names = {side: f"fcsim-two-{side}-{os.getpid()}" for side in ADDRESS}
    try:
        for name in names.values():
            _ip("netns", "add", name)
        _ip("link", "add", f"fv{os.getpid()}a", "type", "veth", "peer", "name", f"fv{os.getpid()}b")
        for side, name in names.items():
            dev = f"fv{os.getpid()}{side}"
            _ip("link", "set", dev, "netns", name)
            _ip("-n", name, "addr", "add", f"{ADDRESS[side]}/30", "dev", dev)
            _ip("-n", name, "link", "set", dev, "up")
            _ip("-n", name, "link", "set", "lo", "up")
        yield names
    finally:
        for name in names.values():
            subprocess.run(["ip", "netns", "del", name], capture_output=True, timeout=10)


def _in(ns: str, runtime: Path, env: dict[str, str], *argv: str, log: Path) -> subprocess.Popen:
    runtime.mkdir(mode=0o700, exist_ok=True)
    full_env = {**os.environ, "XDG_RUNTIME_DIR": str(runtime), **env}  # no Unix socket shared across "hosts"
    with open(log, "wb") as out:
        return subprocess.Popen(["ip", "netns", "exec", ns, sys.executable, *argv], cwd=REPO, env=full_env,
                                stdout=out, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL)


STRANGER = """
import sys, time
from pathlib import Path
from firmware_py.transport import open_session
from firmware_py.zenoh_auth import Role, load, session_config
creds = load(Path(sys.argv[1]))
session = open_session([], [sys.argv[2]], session_config(creds, Role.FC, int(sys.argv[3]), listening=False))
time.sleep(5.0)
print("peers", len(list(session.info.peers_zid())), flush=True)
session.close()
"""


def _fly(tmp_path: Path) -> tuple[int | None, Path, Path, Path, str]:
    """Physics on A, flight controller on B, and meanwhile a stranger on B (certificates and passwords of another
    instance) trying to join; (physics exit status or None if it timed out, logs, flight log, the stranger's
    verdict)."""
    creds = credentials.create(tmp_path / "credentials", tls=True)
    stranger = credentials.create(tmp_path / "stranger", tls=True)
    script = tmp_path / "script.json"
    script.write_text(CommandScript(controller_commands(SCENARIOS[SCENARIO])).to_json())
    flight = tmp_path / "flight.npz"
    common = ["--instance", str(INSTANCE), "--mode", "lockstep"]
    with two_hosts() as ns:
        physics = _in(ns["a"], tmp_path / "run-a", {"FCSIM_ZENOH_CREDENTIALS": str(creds),
                                                   "FCSIM_ZENOH_LISTEN": f"tls/{ADDRESS['a']}:{TLS_PORT}"},
                      "-m", "fcsim.sitl.physics_process", *common, "--scenario", SCENARIO, "--speed", "max",
                      "--log-out", str(flight), log=tmp_path / "physics.log")
        fc = _in(ns["b"], tmp_path / "run-b", {"FCSIM_ZENOH_CREDENTIALS": str(creds),
                                               "FCSIM_ZENOH_CONNECT": f"tls/{ADDRESS['a']}:{TLS_PORT}"},
                 "-m", "firmware_py.process", *common, "--no-mavlink", "--script", str(script),
                 log=tmp_path / "fc.log")
        probe = subprocess.run(["ip", "netns", "exec", ns["b"], sys.executable, "-c", STRANGER, str(stranger),
                                f"tls/{ADDRESS['a']}:{TLS_PORT}", str(INSTANCE)], cwd=REPO, capture_output=True,
                               text=True, timeout=60)
        try:
            code = physics.wait(timeout=150)
        except subprocess.TimeoutExpired:
            code = None
        finally:
            for proc in (physics, fc):
                if proc.poll() is None:
                    proc.terminate()
                    try:
                        proc.wait(timeout=10)
                    except subprocess.TimeoutExpired:
                        proc.kill()
                        proc.wait()
    return code, tmp_path / "physics.log", tmp_path / "fc.log", flight, probe.stdout + probe.stderr


def test_physics_and_flight_controller_fly_across_two_hosts_over_tls(tmp_path):
    pytest.importorskip("cryptography")
    code, physics_log, fc_log, flight, stranger = _fly(tmp_path)
    logs = physics_log.read_text(errors="replace") + fc_log.read_text(errors="replace")
    assert code == 0, logs[-3000:]
    log = FlightLog.load(flight)
    assert log.metadata["outcome"] == "COMPLETED", logs[-2000:]
    print(f"\ntwo hosts over TLS: {physics_log.read_text().splitlines()[-1]}")
    assert "peers 0" in stranger, f"a stranger joined the instance over TLS: {stranger}"
