"""The pymavlink ground-control scripts (gcs_scripts/*), each run end to end as a subprocess against a real fcsim
instance (fcsim.testing.start_sitl), checking exit codes and the figures they print.

One instance (lockstep, speed 4, LQI) serves the module: the scores do not depend on the wall clock (the paper
flight scores 0.136 m^2 at speed 2, 4 and max alike) and starting an instance costs seconds. Before each test
`vehicle` puts it back on the ground, disarmed, with every rotor working and failure injection allowed, so a test
that fails leaves nothing behind for the next.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

from fcsim.testing import RunningSitl, free_udp_port, start_sitl
from firmware_py.mavlink.px4_modes import Px4Mode
from gcs_scripts.client import EXIT_ERROR, EXIT_OK, connect

ROOT = Path(__file__).resolve().parents[1]
SPEED = "4"
LATE_S = 0.25 * float(SPEED)  # vehicle s a command may be late: a quarter second of wall clock


def run_script(name: str, *args: str, timeout: float = 120.0) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", f"gcs_scripts.{name}", *args], cwd=ROOT, capture_output=True,
                          text=True, timeout=timeout, env={**os.environ, "OPENBLAS_NUM_THREADS": "1"})


def spawn(name: str, *args: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", f"gcs_scripts.{name}", *args], cwd=ROOT, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            env={**os.environ, "OPENBLAS_NUM_THREADS": "1"})


def explain(result: subprocess.CompletedProcess) -> str:
    return f"exit {result.returncode}\nstdout:\n{result.stdout}\nstderr:\n{result.stderr}"


@pytest.fixture(scope="module")
def sitl() -> Iterator[RunningSitl]:
    with start_sitl(speed=SPEED, controller="lqi") as running:
        yield running


def _on_the_ground(sitl: RunningSitl) -> RunningSitl:
    """The instance on the ground, disarmed, every rotor working, SYS_FAILURE_EN 1, mode LOITER."""
    with connect(sitl.pymavlink_url, timeout=10.0, sysid=sitl.sysid) as v:
        v.wait_message("LOCAL_POSITION_NED", 5.0)
        if v.armed:
            if v.height_m > 0.1:
                v.land()
            v.wait_disarmed(60.0)
        v.param_set("SYS_FAILURE_EN", 1)
        v.inject_failure(0, off=False)
        v.set_mode(Px4Mode.LOITER)  # arming in AUTO.MISSION would fly the stored mission again
    return sitl


@pytest.fixture
def vehicle(sitl: RunningSitl) -> RunningSitl:
    return _on_the_ground(sitl)


# Both cases over MAVLink on the module's LQI instance (the four case-controller pairs are measured in
# benchmarks/RESULTS.md: `python -m gcs_scripts.fly_paper --case C --json` against `fcsim sitl --controller K`; MPC
# through the two processes is compared bit for bit with in-process in tests/test_sitl.py).
@pytest.mark.parametrize("case", [1, 2])
def test_fly_paper_reproduces_the_in_process_score(case: int, vehicle: RunningSitl, flights) -> None:
    """The paper's scenario over MAVLink, scored from telemetry alone, within 10 % of in-process. Both of case 2's
    rotors fail in one command (--mask), as in-process: two commands arrive some ticks apart, more on a loaded machine
    at --speed 4, and rotor 4 failing 50 ms after rotor 2 alone raises the in-process MSE3 by 5 % (0.1419 -> 0.149);
    with the suite's other worker flying beside it the gap once took the MAVLink flight 10.3 % over."""
    from fcsim.metrics import score

    mask = ("--mask",) if case == 2 else ()
    result = run_script("fly_paper", "--connect", vehicle.pymavlink_url, "--case", str(case), "--json", *mask)
    assert result.returncode == EXIT_OK, explain(result)
    flown = json.loads(result.stdout)
    reference = score(flights(f"paper-case{case}", "lqi").log)
    assert flown["samples"] == reference.samples == 2501 and flown["complete"]
    assert flown["mse3_m2"] == pytest.approx(reference.mse3, rel=0.10), (flown, reference.mse3)
    # Each axis within 0.02 m^2 of in-process (the x step carries most of the score). Not closer: the MAVLink flight
    # takes off, so its thrust-efficiency estimate at the failure is the one learned in flight, not the in-process
    # start's exact 1, and the score moves with it (MPC, case II: x 0.115 against 0.102 m^2, mse3 within 10 %).
    for axis in "xyz":
        assert abs(flown[f"mse_{axis}_m2"] - getattr(reference, f"mse_{axis}")) < 0.02, (axis, flown)
    assert flown["verdict"] == "PASS" and flown["disarmed"]
    assert 0.0 < flown["max_deviation_after_failure_m"] < 0.5
    # SET_MESSAGE_INTERVAL 100 Hz was honoured (the default is 30 Hz). Not nearer 100: at --speed 4 that is 400
    # datagrams a wall second, and a script descheduled by a loaded host loses some (74.6 Hz seen, steal at 15 %).
    assert flown["telemetry_rate_hz"] > 60.0
    lost = "rotor 4" if case == 1 else "rotor 2"
    assert any(lost in text for text in flown["failure_texts"]), flown["failure_texts"]
    # Each command on the vehicle's clock: never early, and late only by the time the script was off the CPU.
    # The vehicle does not wait for its ground station (nor does PX4's lockstep), so a script descheduled for a
    # quarter of a second on a loaded 2-core machine sends 1 s late in vehicle time at speed 4 (seen: 0.78 s); the
    # score above is unaffected, its reference steps when the command was sent.
    for name, when in (("failure", 1.0), ("north", 8.0), ("low", 16.0), ("land", 25.0)):
        assert when - 1e-6 <= flown["events_s"][name] < when + LATE_S, flown["events_s"]  # 1e-6: float sums


def test_inject_failure_denied_when_disabled(vehicle: RunningSitl) -> None:
    with connect(vehicle.pymavlink_url, timeout=10.0, sysid=vehicle.sysid) as v:
        assert v.param_set("SYS_FAILURE_EN", 0) == 0
    result = run_script("inject_failure", "--connect", vehicle.pymavlink_url, "4")
    assert result.returncode == EXIT_ERROR, explain(result)
    assert "COMMAND_ACK INJECT_FAILURE: DENIED" in result.stdout, explain(result)
    assert "refused" in result.stderr and "DENIED" in result.stderr


def test_inject_failure_in_hover_holds_position(vehicle: RunningSitl) -> None:
    with connect(vehicle.pymavlink_url, timeout=10.0, sysid=vehicle.sysid) as v:
        v.wait_message("LOCAL_POSITION_NED", 5.0)
        north, east, _ = v.position_ned()  # where an earlier test landed (local NED's origin does not move)
        v.arm()
        v.takeoff(1.5)
        v.wait_settled((north, east, -1.5), tolerance_m=0.1, speed_m_s=0.1, hold_s=0.5, timeout=30.0)
    result = run_script("inject_failure", "--connect", vehicle.pymavlink_url, "4", "--watch", "7",
                        "--hold-within", "0.3", "--json")
    assert result.returncode == EXIT_OK, explain(result)
    out = json.loads(result.stdout)
    assert out["result"] == "ACCEPTED" and out["system_status"] in ("CRITICAL", "EMERGENCY"), out
    assert any("rotor 4" in t for t in out["statustexts"]), out
    assert out["max_distance_m"] < 0.3


def test_fly_mission_square_flies_and_lands(vehicle: RunningSitl) -> None:
    with connect(vehicle.pymavlink_url, timeout=10.0, sysid=vehicle.sysid) as v:
        v.wait_message("LOCAL_POSITION_NED", 5.0)
        start = v.position_ned()
    result = run_script("fly_mission", "--connect", vehicle.pymavlink_url, "--size", "1.5", "--height", "1.5",
                        "--json")
    assert result.returncode == EXIT_OK, explain(result)
    out = json.loads(result.stdout)
    assert out["items"] == 6 and out["missing"] == [] and out["disarmed"], out
    assert set(out["reached"]) >= {0, 1, 2, 3, 4}, out  # takeoff and the four corners
    north, east, down = out["final_position_ned_m"]
    assert abs(north - start[0]) < 0.2 and abs(east - start[1]) < 0.2 and abs(down) < 0.1, out  # back at the start
    assert "MISSION_ITEM_REACHED 4" in result.stderr


def test_record_then_plot(vehicle: RunningSitl, tmp_path: Path) -> None:
    csv_path = tmp_path / "flight.csv"
    recorder = spawn("record", "--connect", vehicle.pymavlink_url, "--output", str(csv_path))
    try:
        assert recorder.stderr is not None
        line = recorder.stderr.readline()
        while line and "recording to" not in line:
            line = recorder.stderr.readline()
        assert line, "record ended before it started recording"
        with connect(vehicle.gcs_url, timeout=10.0, sysid=vehicle.sysid) as v:  # the GCS link: API port is taken
            v.arm()
            v.takeoff(1.0)
            v.wait_height(1.0, 0.1, 30.0)
            v.inject_failure(4)
            v.wait_time(v.time_s + 1.0)
            v.land()
            v.wait_disarmed(60.0)
        recorder.send_signal(signal.SIGINT)  # record stops on Ctrl-C
        out, err = recorder.communicate(timeout=30)
    finally:
        recorder.kill()
    assert recorder.returncode == EXIT_OK, f"{out}\n{err}"
    path, rows, _ = out.split()
    assert Path(path) == csv_path and int(rows) > 200  # takeoff, failure, landing: > 4 vehicle s at 50 Hz
    lines = csv_path.read_text().splitlines()
    assert lines[0].split(",")[:4] == ["time_s", "north_m", "east_m", "down_m"]
    assert len([x for x in lines if not x.startswith("#")]) == int(rows) + 1
    assert any(x.startswith("# STATUSTEXT") and "rotor 4" in x for x in lines), lines[:5]

    plotted = run_script("plot_flight", str(csv_path))
    assert plotted.returncode == EXIT_OK, explain(plotted)
    png = Path(plotted.stdout.strip())
    assert png == csv_path.with_suffix(".png") and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "failure marker" in plotted.stderr and "0 failure marker" not in plotted.stderr, plotted.stderr


def test_bad_arguments_exit_2_with_a_clear_message(tmp_path: Path) -> None:
    quiet = f"udpin:127.0.0.1:{free_udp_port()}"
    cases = [
        (("inject_failure", "7"), "rotor must be 1-4"),
        (("fly_paper", "--case", "3"), "invalid choice"),
        (("fly_mission", "--connect", "udpin:no-such-host.invalid:14540"), "cannot open connection"),
        (("record", "--connect", quiet, "--timeout", "1"), "no autopilot heartbeat"),
        (("plot_flight", str(tmp_path / "missing.csv")), "cannot read"),
    ]
    procs = [(spawn(*args), args, message) for args, message in cases]
    for proc, args, message in procs:
        out, err = proc.communicate(timeout=60)
        assert proc.returncode == EXIT_ERROR, (args, proc.returncode, out, err)
        assert message in err, (args, err)
