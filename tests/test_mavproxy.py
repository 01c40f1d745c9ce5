"""Acceptance 1 with MAVProxy: the stock, headless MAVProxy on fcsim's GCS link loads the parameter list, changes
modes, arms, takes off with its own `takeoff` command, lands and disarms; a pymavlink listener on the API link checks
what the vehicle really does (HEARTBEAT mode and armed bit, LOCAL_POSITION_NED, EXTENDED_SYS_STATE).

MAVProxy gets its commands on stdin (no --daemon: a daemon never reads stdin; --cmd runs before the link is up), and
runs in a temporary directory (it writes mav.tlog and friends to its cwd). PX4 modes are set with
`long DO_SET_MODE 1 <main> <sub>`: `mode POSCTL` is broken against PX4 in this MAVProxy/pymavlink pair.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

from fcsim.testing import RunningSitl, start_sitl
from gcs_scripts.client import M, Vehicle, connect

TAKEOFF_HEIGHT_M = 2.0


class MavProxy:
    """A headless MAVProxy process driven through its stdin; its output lines are collected by a thread."""

    def __init__(self, master: str, cwd: Path) -> None:
        self.lines: list[str] = []
        self._changed = threading.Condition()
        self.proc = subprocess.Popen([sys.executable, "-m", "MAVProxy.mavproxy", f"--master={master}"], cwd=cwd,
                                     stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                     text=True, env={**os.environ, "PYTHONUNBUFFERED": "1"})
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            with self._changed:
                self.lines.append(line.rstrip("\n"))
                self._changed.notify_all()

    def send(self, command: str) -> int:
        """Type one command line; returns the output position to expect its answer from."""
        assert self.proc.stdin is not None
        mark = len(self.lines)
        self.proc.stdin.write(command + "\n")
        self.proc.stdin.flush()
        return mark

    def expect(self, pattern: str, timeout: float, since: int = 0, idle: Callable[[], None] | None = None
               ) -> re.Match[str]:
        """The first output line from index `since` on that matches `pattern`; `idle` runs while waiting."""
        regex, deadline, seen = re.compile(pattern), time.monotonic() + timeout, since
        while time.monotonic() < deadline:
            with self._changed:
                new = self.lines[seen:]
            for line in new:
                if match := regex.search(line):
                    return match
            seen += len(new)
            if self.proc.poll() is not None and not self._reader.is_alive():
                break
            if idle is not None:
                idle()
            else:
                with self._changed:
                    self._changed.wait(0.1)
        raise AssertionError(f"MAVProxy printed no line matching {pattern!r} within {timeout:g} s "
                             f"(rc {self.proc.poll()}); its output:\n" + "\n".join(self.lines[-60:]))

    def close(self) -> None:
        """End of input: MAVProxy quits on stdin EOF (`exit` only works with its requireexit setting)."""
        if self.proc.poll() is None:
            try:
                assert self.proc.stdin is not None
                self.proc.stdin.close()
                self.proc.wait(timeout=5.0)
            except (OSError, subprocess.TimeoutExpired):
                self.proc.kill()
                self.proc.wait()
        self._reader.join(timeout=2.0)


@pytest.fixture
def sitl() -> Iterator[RunningSitl]:
    with start_sitl() as running:
        yield running


def test_mavproxy_params_modes_arm_takeoff_land_disarm(sitl: RunningSitl, tmp_path: Path) -> None:
    listener = connect(sitl.pymavlink_url, timeout=20.0, sysid=sitl.sysid)
    mavproxy = MavProxy(sitl.gcs_url, tmp_path)
    try:
        fly(mavproxy, listener, sitl.sysid)
    except BaseException:
        print(f"--- fcsim output (tail) ---\n{sitl.output()[-3000:]}\n--- MAVProxy output ---")
        print("\n".join(mavproxy.lines[-80:]))
        raise
    finally:
        mavproxy.close()
        listener.close()
    assert (tmp_path / "mav.tlog").stat().st_size > 0  # MAVProxy logged in its own directory, not ours


def fly(mavproxy: MavProxy, v: Vehicle, sysid: int) -> None:
    def ack(line: str, name: str) -> None:
        """Type `line`; MAVProxy must report the vehicle's final COMMAND_ACK for `name` as ACCEPTED."""
        answer = mavproxy.expect(rf"Got COMMAND_ACK: {name}: (?!IN_PROGRESS)(\w+)", 5.0, mavproxy.send(line),
                                 idle=v.pump)
        assert answer[1] == "ACCEPTED", f"{line!r}: {answer[0]}"

    assert int(mavproxy.expect(r"online system (\d+)", 20.0, idle=v.pump)[1]) == sysid
    v.conn.mav.param_request_read_send(sysid, 1, b"SYS_FAILURE_EN", -1)
    count = v.wait_message("PARAM_VALUE", 5.0, lambda m: m.param_id == "SYS_FAILURE_EN").param_count
    assert int(mavproxy.expect(r"Received (\d+) parameters", 30.0, idle=v.pump)[1]) == count

    # no auto-disarm in this flight, so that the disarm at the end is MAVProxy's
    mavproxy.send("param set COM_DISARM_LAND -1")
    wait_param(v, "COM_DISARM_LAND", -1.0, 5.0)

    for main, sub, name in ((3, 0, "POSCTL"), (4, 3, "LOITER")):
        ack(f"long DO_SET_MODE 1 {main} {sub}", "DO_SET_MODE")
        v.wait(lambda name=name: v.mode == name, 3.0, f"HEARTBEAT mode {name} after MAVProxy's DO_SET_MODE")

    ack("arm throttle", "COMPONENT_ARM_DISARM")
    v.wait(lambda: v.armed, 3.0, "the armed bit in HEARTBEAT")
    mavproxy.expect(r"\bARMED\b", 3.0, idle=v.pump)

    ack(f"takeoff {TAKEOFF_HEIGHT_M:g}", "NAV_TAKEOFF")
    v.wait_height(TAKEOFF_HEIGHT_M, tolerance_m=0.15, timeout=20.0)
    v.wait(lambda: v.mode == "LOITER", 10.0, "LOITER (hold) after the takeoff")
    time.sleep(1.0)
    v.pump()
    assert abs(v.height_m - TAKEOFF_HEIGHT_M) < 0.15, f"not holding {TAKEOFF_HEIGHT_M:g} m: {v.height_m:.2f} m"

    ack("long NAV_LAND", "NAV_LAND")
    v.wait(lambda: v.mode == "LAND", 3.0, "LAND mode after NAV_LAND")
    v.wait(lambda: getattr(v.latest.get("EXTENDED_SYS_STATE"), "landed_state", None) == M.MAV_LANDED_STATE_ON_GROUND,
           30.0, "landed_state ON_GROUND")
    assert v.height_m < 0.3, f"landed at a height of {v.height_m:.2f} m"
    landed_s = v.time_s  # vehicle (sim) time
    v.wait(lambda: v.time_s - landed_s > 2.5 or not v.armed, 15.0, "2.5 s of vehicle time on the ground")
    assert v.armed, "auto-disarmed although MAVProxy set COM_DISARM_LAND = -1 (the default delay is 2 s)"
    ack("disarm", "COMPONENT_ARM_DISARM")
    v.wait(lambda: not v.armed, 3.0, "disarmed after MAVProxy's disarm")
    mavproxy.expect(r"\bDISARMED\b", 3.0, idle=v.pump)


def wait_param(v: Vehicle, name: str, value: float, timeout: float) -> None:
    """Until the vehicle reports `name` = `value` (read over the API link)."""
    deadline, got = time.monotonic() + timeout, None
    while time.monotonic() < deadline:
        got = v.param_get(name)
        if got == value:
            return
        v.pump(0.2)
    raise AssertionError(f"{name} is {got}, not {value:g}, {timeout:g} s after MAVProxy's param set")
