"""Issue 18, findings 2, 4, 6 and 7 (MAVLink side and command line): one bad command costs itself alone and is
answered, parameter lists are streamed at a bounded rate per peer, a PARAM_SET is echoed only once it is on disk,
implausible setpoints are refused with a STATUSTEXT, and bad `fcsim sitl` options give one line."""

from __future__ import annotations

import contextlib
import json
import math
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from fcsim.testing import instance_processes, start_sitl
from firmware_py.mavlink.link import API_LOCAL_BASE
from firmware_py.mavlink.param_protocol import LIST_RATE_HZ
from firmware_py.mavlink.params import PARAMETERS
from gcs_scripts.client import M, VehicleError, connect

REPO = Path(__file__).resolve().parent.parent


def _sender(sysid: int = 255, v1: bool = False) -> M.MAVLink:
    mav = M.MAVLink(None, srcSystem=sysid, srcComponent=190)
    if v1:
        mav.WIRE_PROTOCOL_VERSION = "1.0"
    return mav


def test_set_parameter_is_echoed_only_once_it_is_on_disk_and_survives_sigkill(tmp_path):
    params = tmp_path / "params.json"
    stale = tmp_path / ".params.json.abc123.tmp"
    stale.write_text("{")  # what a write killed midway leaves
    for trial in range(2):
        with start_sitl(params_path=params) as sitl:
            assert not stale.exists(), "a stale temporary parameter file was left at start"
            with connect(sitl.pymavlink_url, sysid=sitl.sysid) as v:
                value = 3.0 + trial
                started = time.monotonic()
                assert v.param_set("MPC_XY_CRUISE", value) == pytest.approx(value)
                echo_s = time.monotonic() - started
            # SIGKILL every process of the instance right after the echo
            for pid in instance_processes(sitl.instance).values():
                os.kill(pid, signal.SIGKILL)
            sitl.process.wait(10)
        saved = json.loads(params.read_text())["values"]
        print(f"\ntrial {trial}: echo after {echo_s * 1e3:.1f} ms; saved {saved}")
        assert saved["MPC_XY_CRUISE"] == pytest.approx(value)


@pytest.mark.parametrize("args, says", [
    (["--seed", "-1"], "--seed -1: expected a whole number within 0..4294967295"),
    (["--home", "1,2"], "--home '1,2': expected LAT,LON,ALT"),
    (["--home", "91,0,0"], "--home '91,0,0': expected LAT,LON,ALT"),
    (["--gcs-target", "host:port"], "--gcs-target 'host:port': the port is not a number"),
    (["--api-target", "host:70000"], "--api-target 'host:70000': port out of range"),
])
def test_bad_sitl_options_are_one_line_and_status_2(args, says):
    proc = subprocess.run([sys.executable, "-m", "fcsim.cli", "sitl", "--instance", "38", *args], cwd=REPO,
                          capture_output=True, text=True, timeout=60, stdin=subprocess.DEVNULL)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and says in lines[0], proc.stderr


# The tests of the module's instance on the ground (conftest.ground_sitl) last: it starts at the first of them and
# stops with the module, so it does not idle through the tests above, which start instances of their own or none.
@pytest.mark.parametrize("param1", [1e6, -1.0, math.inf, -math.inf, 70000.0])
def test_a_bad_command_is_answered_and_costs_the_next_one_nothing(vehicle, ground_sitl, param1):
    """GET_MESSAGE_INTERVAL with param1 outside 0..65535 (or infinite) and a REQUEST_MESSAGE in the same datagram:
    both are acknowledged (before: no ACK for either)."""
    mav = _sender()
    bad = M.MAVLink_command_long_message(ground_sitl.sysid, 1, M.MAV_CMD_GET_MESSAGE_INTERVAL, 0, param1,
                                         0, 0, 0, 0, 0, 0)
    good = M.MAVLink_command_long_message(ground_sitl.sysid, 1, M.MAV_CMD_REQUEST_MESSAGE, 0,
                                          M.MAVLINK_MSG_ID_AUTOPILOT_VERSION, 0, 0, 0, 0, 0, 0)
    acks: dict[int, int] = {}
    vehicle.on_message = lambda m: acks.update({m.command: m.result}) if m.get_type() == "COMMAND_ACK" else None
    api = ("127.0.0.1", API_LOCAL_BASE + ground_sitl.instance)
    vehicle.conn.port.sendto(bad.pack(mav) + good.pack(mav), api)  # one datagram
    with contextlib.suppress(VehicleError):
        vehicle.wait(lambda: len(acks) >= 2, 3.0, "two COMMAND_ACKs")
    assert acks.get(M.MAV_CMD_GET_MESSAGE_INTERVAL) == M.MAV_RESULT_DENIED, acks
    assert acks.get(M.MAV_CMD_REQUEST_MESSAGE) == M.MAV_RESULT_ACCEPTED, acks


def test_param_request_list_floods_are_not_amplified(ground_sitl):
    """3,300 one-datagram MAVLink 1 PARAM_REQUEST_LISTs (before: ~46,000 PARAM_VALUE replies, the whole list per
    datagram); now each peer's list restarts instead of multiplying, and values go out at LIST_RATE_HZ."""
    mav = _sender(v1=True)
    request = M.MAVLink_param_request_list_message(ground_sitl.sysid, 1).pack(mav)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    target = ("127.0.0.1", API_LOCAL_BASE + ground_sitl.instance)
    parser = M.MAVLink(None)
    parser.robust_parsing = True
    values = 0
    names: set[str] = set()
    every = {spec.name for spec in PARAMETERS}

    def read(timeout_s: float) -> None:
        """Take what has arrived (waiting up to timeout_s for it): replies are read while the flood goes out, or the
        socket's buffer fills with the early ones and drops the last list (seen once under load)."""
        nonlocal values
        sock.settimeout(timeout_s)
        while True:
            try:
                data = sock.recv(65535)
            except (TimeoutError, BlockingIOError):
                return
            for msg in parser.parse_buffer(data) or []:
                if msg.get_type() == "PARAM_VALUE":
                    values += 1
                    names.add(msg.param_id)
            sock.settimeout(0.0)

    started = time.monotonic()
    for i in range(3300):
        sock.sendto(request, target)
        if i % 10 == 0:
            time.sleep(0.001)
            read(0.0)
    # The last list goes out in full: count for 1 s more, and on until it has (an endpoint starved on a loaded
    # machine still has requests to read; seen: 1.5 s), at most 10 s.
    quiet, end = time.monotonic() + 1.0, time.monotonic() + 10.0
    while (names != every or time.monotonic() < quiet) and time.monotonic() < end:
        read(0.01)
    took = time.monotonic() - started
    sock.close()
    print(f"\n3300 PARAM_REQUEST_LIST datagrams in {took:.2f} s drew {values} PARAM_VALUE")
    assert names == every  # the list still comes whole
    assert values <= LIST_RATE_HZ * took + len(PARAMETERS), values
    assert values < 3300  # fewer replies than requests: no amplification at all


def test_a_setpoint_of_1e30_m_is_refused_with_a_statustext(vehicle, ground_sitl):
    vehicle.conn.mav.set_position_target_local_ned_send(0, ground_sitl.sysid, 1, M.MAV_FRAME_LOCAL_NED,
                                                        0b110111111000, 1e30, 0.0, -2.0, 0, 0, 0, 0, 0, 0, 0, 0)
    vehicle.wait(lambda: any("refused" in t.text for t in vehicle.texts), 3.0, "a STATUSTEXT refusing it")
    refusal = next(t.text for t in vehicle.texts if "refused" in t.text)
    assert "from home" in refusal, refusal
