"""The fork server (fcsim.sitl.forkserver) that fcsim.testing starts instances from: a served `fcsim sitl` is forked
warm (its imports and warm-ups were the server's), reads as the exec'd command would, reports its exit status,
takes the request's environment, and nothing it started outlives its client."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
from conftest import REPO, wait_for

from fcsim.sitl.forkserver import ForkServer
from fcsim.testing import instance_processes
from firmware_py.forking import command_line


def cpu_s(pid: int) -> float:
    """User + system CPU seconds a process has used itself (/proc/PID/stat)."""
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def running(pid: int) -> bool:
    """Whether a process exists and has not ended (a zombie has)."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def parent_of(pid: int) -> int:
    with open(f"/proc/{pid}/status") as f:
        return next(int(line.split()[1]) for line in f if line.startswith("PPid:"))


@pytest.fixture(scope="module")
def server():
    with ForkServer() as running:
        yield running


def test_a_served_fcsim_sitl_is_forked_warm_reads_as_exec_d_and_stops_with_status_0(server, instances,
                                                                                    tmp_path: Path) -> None:
    n = instances()
    log = tmp_path / "sitl.log"
    with open(log, "wb") as out:
        proc = server.start("fcsim.cli", ["sitl", "--instance", str(n), "--gcs-target", "127.0.0.1:9",
                                          "--params", str(tmp_path / "params.json")], stdout=out, stderr=out)
    wait_for(lambda: "MAVLink: sysid" in log.read_text() and "[physics] instance" in log.read_text(), 60,
             what="the served instance to come up")
    assert parent_of(proc.pid) == server.process.pid
    assert command_line(proc.pid)[1:6] == ["-m", "fcsim.cli", "sitl", "--instance", str(n)]
    assert sorted(instance_processes(n)) == ["endpoint", "fc", "physics"]  # found by their command lines
    # Exec'd, `fcsim sitl` spends more than a CPU-second importing and warming up before it is up (1.2-1.7 s
    # measured); forked from the server, it had nothing of that left to do.
    assert cpu_s(proc.pid) < 0.5, cpu_s(proc.pid)
    assert proc.poll() is None
    proc.terminate()
    assert proc.wait(30) == 0, log.read_text()[-2000:]
    assert "fcsim sitl: stopped" in log.read_text()
    wait_for(lambda: not instance_processes(n), 30, what="the instance's processes to end")


def test_exit_statuses_and_the_requested_environment_reach_the_client(server, instances, tmp_path: Path) -> None:
    log = tmp_path / "bad.log"
    with open(log, "wb") as out:  # the instance number comes from the environment the request carries
        proc = server.start("fcsim.cli", ["sitl"], stdout=out, stderr=out, env={**os.environ, "FCSIM_INSTANCE": "900"})
    assert proc.wait(30) == 2
    assert log.read_text().strip() == "fcsim sitl: error: --instance must be within 0..500"

    n = instances()
    proc = server.start("fcsim.cli", ["sitl", "--instance", str(n), "--gcs-target", "127.0.0.1:9", "--params",
                                      str(tmp_path / "params.json")], stdout=subprocess.DEVNULL,
                        stderr=subprocess.DEVNULL)
    wait_for(lambda: len(instance_processes(n)) == 3, 60, what="the instance's processes")
    proc.kill()
    assert proc.wait(30) == -signal.SIGKILL
    wait_for(lambda: not instance_processes(n), 30, what="the processes of a killed launcher to die with it")

    # A module the server did not import is exec'd (firmware_py.forking.start), with the same outcome as ever.
    missing = server.start("fcsim.no_such_module", [], stderr=subprocess.DEVNULL)
    assert missing.wait(30) == 1
    with pytest.raises(ValueError, match="always dies"):
        server.start("fcsim.cli", ["--help"], dies_with_parent=False)


def test_a_killed_client_takes_the_server_and_its_instances_down(instances, tmp_path: Path) -> None:
    n = instances()
    client = textwrap.dedent(f"""
        import sys, time
        from fcsim.sitl.forkserver import ForkServer
        from fcsim.testing import instance_processes
        server = ForkServer()
        proc = server.start("fcsim.cli", ["sitl", "--instance", "{n}", "--gcs-target", "127.0.0.1:9",
                                          "--params", "{tmp_path / 'params.json'}"],
                            stdout=open("{tmp_path / 'sitl.log'}", "wb"), stderr=open("{tmp_path / 'sitl.log'}", "ab"))
        while len(instance_processes({n})) < 3:
            time.sleep(0.05)
        print(server.process.pid, proc.pid, *instance_processes({n}).values(), flush=True)
        time.sleep(600)
    """)
    proc = subprocess.Popen([sys.executable, "-c", client], cwd=REPO, stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout is not None
        pids = [int(p) for p in proc.stdout.readline().split()]
        assert len(pids) == 5, pids  # the server, the launcher, the physics, the flight controller, the endpoint
        proc.kill()
        proc.wait(30)
        for pid in pids:
            wait_for(lambda pid=pid: not running(pid), 30, what=f"process {pid} to end with its client")
    finally:
        proc.kill()
