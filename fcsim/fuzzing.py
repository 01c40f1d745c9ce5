"""Fuzz a hovering fcsim instance and measure what it did meanwhile (issue 18): the suite (tests/test_fuzz.py)
and the benchmark (benchmarks/fuzz.py) run the same code, with 10^4 and 10^6 messages.

    with start_sitl() as sitl, hovering(sitl) as v:
        report = fly_through(sitl, v, lambda: send_mavlink(sitl, 10_000))

A Report gives the worst deviation of the vehicle from where it hovered (m, LOCAL_POSITION_NED), the longest
wall-clock gap in its telemetry (a stall), whether a command is still answered at the end, and each process's
resident memory before and after (MB).
"""

from __future__ import annotations

import contextlib
import json
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field

from fcsim.sitl.frame_fuzz import TOWARDS_FC, TOWARDS_PHYSICS, FrameFuzzer
from fcsim.testing import RunningSitl, instance_processes
from firmware_py.mavlink.link import API_LOCAL_BASE
from firmware_py.transport import observer_session
from firmware_py.zenoh_auth import Role, default_directory, load
from gcs_scripts.client import CommandRefused, M, Vehicle, connect

FRAMES_PER_BURST = 500  # zenoh frames, then a 20 ms pause: ~10^4 frames in a few seconds


@dataclass
class Report:
    sent: dict = field(default_factory=dict)
    worst_deviation_m: float = 0.0
    longest_gap_s: float = 0.0
    probe_ack_s: float | None = None  # a REQUEST_MESSAGE's answer after the fuzzing (None: none came)
    memory_before_mb: dict[str, float] = field(default_factory=dict)
    memory_after_mb: dict[str, float] = field(default_factory=dict)
    alive: bool = True

    @property
    def growth_mb(self) -> dict[str, float]:
        return {k: round(self.memory_after_mb[k] - v, 2) for k, v in self.memory_before_mb.items()}


def rss_mb(pid: int) -> float:
    with open(f"/proc/{pid}/status") as f:
        return int(f.read().split("VmRSS:")[1].split()[0]) / 1024


@contextlib.contextmanager
def hovering(sitl: RunningSitl, height_m: float = 2.0) -> Iterator[Vehicle]:
    """A pymavlink client of the instance, its vehicle taken off and settled at height_m."""
    with connect(sitl.pymavlink_url, sysid=sitl.sysid) as v:
        v.request_position_rate(50.0)
        _busy_retry(v.arm)
        _busy_retry(lambda: v.takeoff(height_m))
        v.wait_height(height_m, tolerance_m=0.05)
        north, east, _ = v.position_ned()
        v.wait_settled((north, east, -height_m), tolerance_m=0.03, speed_m_s=0.05, hold_s=1.0, timeout=20.0)
        yield v


def _busy_retry(command: Callable[[], None], attempts: int = 10) -> None:
    """A command again while the vehicle answers TEMPORARILY_REJECTED (its loop did not take the command within
    0.4 s of wall time: a busy host), then as it comes."""
    for _ in range(attempts - 1):
        try:
            return command()
        except CommandRefused as exc:
            if exc.result != M.MAV_RESULT_TEMPORARILY_REJECTED:
                raise
            time.sleep(0.5)
    command()


def fly_through(sitl: RunningSitl, v: Vehicle, work: Callable[[], dict]) -> Report:
    """Run work() in a thread while watching the vehicle; then probe the endpoint and measure memory."""
    pids = instance_processes(sitl.instance)
    report = Report(memory_before_mb={name: rss_mb(pid) for name, pid in pids.items()})
    start, done = v.position_ned(), threading.Event()

    def run() -> None:
        try:
            report.sent = work()
        finally:
            done.set()

    thread = threading.Thread(target=run, name="fuzzer")
    thread.start()
    last = time.monotonic()
    while not done.is_set():
        seen = v.latest.get("LOCAL_POSITION_NED")
        v.pump(0.05)
        now = time.monotonic()
        if v.latest.get("LOCAL_POSITION_NED") is not seen:
            report.longest_gap_s, last = max(report.longest_gap_s, now - last), now
        deviation = max(abs(a - b) for a, b in zip(start, v.position_ned(), strict=True))
        report.worst_deviation_m = max(report.worst_deviation_m, deviation)
    thread.join()
    report.memory_after_mb = {name: rss_mb(pid) for name, pid in pids.items()}
    asked = time.monotonic()
    v.conn.mav.command_long_send(sitl.sysid, 1, M.MAV_CMD_REQUEST_MESSAGE, 0, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION,
                                 0, 0, 0, 0, 0, 0)
    with contextlib.suppress(Exception):
        v.wait_message("COMMAND_ACK", 2.0, lambda m: m.command == M.MAV_CMD_REQUEST_MESSAGE)
        report.probe_ack_s = time.monotonic() - asked
    report.alive = sitl.process.poll() is None and set(instance_processes(sitl.instance)) == set(pids)
    return report


def send_mavlink(sitl: RunningSitl, count: int, rate: float = 2500.0, seed: int = 18) -> dict:
    """count hover-safe fuzzed MAVLink frames to the instance's API link: gcs_scripts.fuzz in a process of its own,
    so that making frames never holds up the watching client (a telemetry gap is then the vehicle's)."""
    command = [sys.executable, "-m", "gcs_scripts.fuzz", "--target", f"127.0.0.1:{API_LOCAL_BASE + sitl.instance}",
               "--sysid", str(sitl.sysid), "--count", str(count), "--rate", str(rate), "--seed", str(seed)]
    done = subprocess.run(command, capture_output=True, text=True, timeout=60 + 2 * count / rate, check=True)
    return json.loads(done.stdout)


def idle(seconds: float) -> dict:
    """No fuzzing: the control run (what memory and telemetry do meanwhile anyway)."""
    time.sleep(seconds)
    return {"idle_s": seconds}


def send_frames(sitl: RunningSitl, v: Vehicle, count: int, seed: int = 18) -> dict:
    """count fuzzed zenoh frames (fcsim.sitl.frame_fuzz) from stand-ins holding the instance's credentials: as the
    physics towards the flight controller, as the flight controller towards the physics."""
    n = sitl.instance
    credentials = load(default_directory(n))
    as_physics = observer_session(n, credentials, Role.PHYSICS, peers=("fc",))
    as_fc = observer_session(n, credentials, Role.FC, peers=("physics",))
    sent = 0
    try:
        pubs = {**{t: as_physics.declare_publisher(f"fcsim/{n}/{t}") for t in TOWARDS_FC},
                **{f"{t} to physics": as_fc.declare_publisher(f"fcsim/{n}/{t}") for t in TOWARDS_PHYSICS}}
        time.sleep(1.0)  # the sessions and declarations travel
        near = int(v.time_s / 0.002)
        for name, payload in FrameFuzzer(seed).frames(tuple(pubs), near):
            pubs[name].put(payload)
            sent += 1
            if sent % FRAMES_PER_BURST == 0:
                time.sleep(0.02)
                near = int(v.time_s / 0.002)
            if sent >= count:
                break
    finally:
        as_physics.close()
        as_fc.close()
    return {"frames": sent}
