"""`fcsim health` (a container's HEALTHCHECK) and `fcsim sitl --after-failure wait` (the container stays up after
a process died, so that its health check can say so), and the environment defaults of `fcsim sitl`.

Instances come from fcsim.testing.free_instance (11..39); no process may be left behind.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time

import pytest
from conftest import REPO, instance_pids, launch_sitl, text, wait_exchanging, wait_for, wait_gone, wait_sitl_up

from fcsim.sitl import credentials
from fcsim.testing import free_instance
from firmware_py.zenoh_auth import CredentialsMissing, default_directory, load


def health(instance: int, timeout_s: float = 2.0) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "fcsim.cli", "health", "--instance", str(instance), "--timeout",
                           str(timeout_s)], cwd=REPO, capture_output=True, text=True, timeout=60)


def test_health_turns_unhealthy_when_the_physics_dies_and_the_launcher_waits(tmp_path):
    """The probe starts before the instance, as the image build's warm-up (docker/warm-cache.sh) starts it beside
    `fcsim sitl`, and finds the credentials a killed instance of the same number left behind (planted here; a
    SIGKILLed launcher cannot remove them): it reconnects once the launcher has replaced them, then sees frames."""
    n = free_instance()
    assert not instance_pids(n)
    credentials.create(default_directory(n))  # stale: the launcher makes new ones
    early = subprocess.Popen([sys.executable, "-m", "fcsim.cli", "health", "--instance", str(n), "--timeout", "120"],
                             cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    proc, out, err = launch_sitl(n, tmp_path, "--after-failure", "wait", "--no-mavlink")
    try:
        first, problems = early.communicate(timeout=150)
        assert early.returncode == 0, first + problems
        assert f"fcsim instance {n}: healthy" in first
        wait_sitl_up(proc, out, err)
        wait_exchanging(n)
        ok = health(n)
        assert ok.returncode == 0, ok.stdout + ok.stderr
        assert "healthy" in ok.stdout
        physics = next(pid for pid, cmd in instance_pids(n).items() if "fcsim.sitl.physics_process" in cmd)
        os.kill(physics, signal.SIGKILL)
        killed = time.monotonic()
        wait_for(lambda: "staying up until stopped" in text(err), 10.0, what="the launcher to report and wait")
        bad = health(n)
        took = time.monotonic() - killed
        print(f"\nphysics SIGKILL -> health exit {bad.returncode} after {took:.2f} s: {bad.stdout.strip()!r}")
        assert bad.returncode == 1, bad.stdout + bad.stderr
        assert "no sensors frame (physics)" in bad.stdout and "no actuators frame" in bad.stdout
        assert proc.poll() is None, "the launcher exited although --after-failure wait"
        left = instance_pids(n)
        assert list(left) == [proc.pid], f"only the launcher should be left: {left}"  # the fc was stopped
        assert "the physics process killed by signal 9" in text(err)
        sent = time.monotonic()
        proc.send_signal(signal.SIGTERM)
        code = proc.wait(10)
        stop_s = time.monotonic() - sent
    finally:
        for started in (early, proc):
            if started.poll() is None:
                started.kill()
                started.wait()
    print(f"SIGTERM after the failure: exit {code} after {stop_s:.2f} s")
    assert code == 1  # the failure is remembered: a clean stop of a healthy service is 0
    assert stop_s < 15.0  # 0.3 s quiet (6.7 s seen on a loaded machine); docker/test.sh checks docker stop's 5 s
    assert "Traceback" not in text(err)
    wait_gone(n, 3.0)


def test_a_probe_waits_for_credentials_not_made_yet(tmp_path):
    """A probe that looks before the launcher has made the credentials waits for them (until its deadline)."""
    from fcsim.commands.health import await_credentials

    directory = tmp_path / "instance"
    maker = threading.Timer(0.3, credentials.create, (directory,))
    maker.start()
    try:
        found = await_credentials(directory, time.monotonic() + 30.0)
    finally:
        maker.join()
    assert found == load(directory)
    with pytest.raises(CredentialsMissing):
        await_credentials(tmp_path / "never", time.monotonic() + 0.2)


def test_health_fails_fast_with_nothing_running():
    n = free_instance()
    started = time.monotonic()
    result = health(n, 0.5)
    assert result.returncode == 1
    assert "unhealthy" in result.stdout
    assert time.monotonic() - started < 30.0


def test_sitl_options_default_from_the_environment(tmp_path):
    """FCSIM_* variables set the defaults (the port map shows them); a command-line argument wins."""
    n = free_instance()
    env = {**os.environ, "FCSIM_INSTANCE": str(n), "FCSIM_CONTROLLER": "mpc", "FCSIM_SEED": "7",
           "FCSIM_MAVLINK_BIND": "127.0.0.1", "FCSIM_API_TARGET": "127.0.0.1:40999", "FCSIM_GCS_TARGET": "bogus:1",
           "FCSIM_REALTIME": "yes"}
    args = ["--gcs-target", "127.0.0.1:40998", "--params", str(tmp_path / "params.json")]
    out = tmp_path / "out"
    with open(out, "wb") as fo:
        proc = subprocess.Popen([sys.executable, "-m", "fcsim.cli", "sitl", *args], cwd=REPO, env=env, stdout=fo,
                                stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL)
    try:
        wait_for(lambda: "Ctrl-C stops" in text(out) or proc.poll() is not None, 60.0, what="the port map")
        port_map = text(out)
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(10) == 0, text(out)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert f"instance {n}: realtime" in port_map and "controller mpc, seed 7" in port_map
    assert "-> 127.0.0.1:40998" in port_map and "-> 127.0.0.1:40999" in port_map
    wait_gone(n, 3.0)


@pytest.mark.parametrize(("name", "value", "message"), [("FCSIM_REALTIME", "maybe", "FCSIM_REALTIME='maybe'"),
                                                        ("FCSIM_INSTANCE", "x", "invalid int value")])
def test_bad_environment_values_are_clear_errors(name, value, message):
    result = subprocess.run([sys.executable, "-m", "fcsim.cli", "sitl"], cwd=REPO, capture_output=True, text=True,
                            env={**os.environ, name: value}, timeout=60, stdin=subprocess.DEVNULL)
    assert result.returncode == 2
    assert message in result.stderr
