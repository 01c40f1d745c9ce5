"""A MAVLink flood during a real-time flight after a rotor failure (the issue's acceptance 4).

In a module of its own: a real-time loop's deadlines must not share the machine with another test's instance
(the module-scoped instance of test_mavlink.py would run beside it)."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import pytest
from conftest import skip_if_stolen
from mavlink_helpers import ACK_LIMIT_S, timed_ack

from fcsim.testing import start_sitl
from gcs_scripts.client import M, connect


@pytest.mark.realtime
def test_a_flood_of_mavlink_does_not_disturb_a_real_time_flight_after_a_failure():
    """>= 5,000 datagrams/s, valid and garbage, on the API port while flying on three rotors in real time:
    telemetry flows, commands are still answered, the vehicle holds within 0.5 m, and the control loop keeps
    its rate: <= 1 % deadline overruns (the endpoint is a process of its own; measured 0.01 %, see
    benchmarks/RESULTS.md)."""
    with start_sitl(extra=("--realtime",)) as sitl, connect(sitl.pymavlink_url, sysid=sitl.sysid) as v:
        v.arm()
        v.takeoff(2.0)
        v.wait_height(2.0, 0.1, 30)
        v.inject_failure(4)
        v.wait_time(v.time_s + 3.0)  # the recovery transient is over
        hold = v.position_ned()
        # the flooder stands for another host: niced, so that on two cores it does not take the loop's CPU itself
        flood = subprocess.Popen(["nice", "-n", "19", sys.executable, "-m", "gcs_scripts.flood", "--target",
                                  f"127.0.0.1:{14580 + sitl.instance}", "--sysid", str(sitl.sysid), "--rate", "6000",
                                  "--duration", "6"], stdout=subprocess.PIPE, text=True)
        worst, samples, started = 0.0, 0, v.time_s
        while flood.poll() is None:
            v.pump(0.05)
            if "LOCAL_POSITION_NED" in v.latest and v.time_s > started:
                worst = max(worst, math.dist(hold, v.position_ned()))
                samples += 1
        sent = json.loads(flood.stdout.read())
        assert sent["rate_per_s"] >= 5000, sent
        assert samples > 100 and v.time_s - started > 4.5  # telemetry kept flowing
        assert worst < 0.5, worst
        result, delay = timed_ack(v, M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
        assert result == M.MAV_RESULT_ACCEPTED and delay <= ACK_LIMIT_S
        sitl.stop()
        stats = json.loads(next(line for line in sitl.output().splitlines() if line.startswith("fc stats:"))[9:])
    if stats["overrun_fraction"] > 0.01:  # overruns come with the hypervisor's steal (docs/environment.md)
        skip_if_stolen(stats.get("host_steal_s"), stats["ticks"] * 0.002, "during the flight")  # 500 Hz ticks
    assert stats["overrun_fraction"] <= 0.01, stats
    assert stats["host_steal_s"] >= 0, stats  # what a hypervisor took meanwhile (these are virtual machines)
    assert stats["mavlink"]["api_bad"] > 10000 and stats["mavlink"]["api_valid"] > 10000, stats["mavlink"]
