"""The SITL service: the physics and flight-controller processes over zenoh on loopback, no mocks.

Every test takes free instance numbers from the `instances` fixture (conftest.py), so tests never share ports or
keys, and checks that no process of its instance is left behind (the fixture also kills and reports any). The
wire-frame unit tests at the end need no process.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import pty
import re
import select
import signal
import struct
import subprocess
import sys
import threading
import time
from contextlib import suppress

import numpy as np
import pytest
from conftest import (
    HEADER,
    REPO,
    STARTUP_S,
    actuator_frame,
    bad_variants,
    instance_pids,
    launch_sitl,
    physics_sim_time,
    probe,
    sensor_frame,
    service,
    text,
    wait_exchanging,
    wait_for,
    wait_gone,
    wait_sitl_up,
)

from fcsim import metrics
from fcsim.cli import main as fcsim_main
from fcsim.runner import run_scenario
from fcsim.scenarios import SCENARIOS
from fcsim.sitl.launcher import run_in_processes
from fcsim.testing import process_starter
from firmware_py import wire
from firmware_py.events import Event, EventKind
from firmware_py.motor_faults import MotorFailure, RotorFault
from firmware_py.service import FIRST_REASONS
from firmware_py.transport import Inbox, key, publisher, zenoh_port
from firmware_py.zenoh_auth import Role


# --- 1, 2: determinism: through the processes = in-process --------------------------------------------------------
@pytest.mark.parametrize(("scenario", "seed", "controller"), [("paper-case1", 0, "lqi"), ("paper-case2", 7, "mpc")])
def test_lockstep_processes_match_in_process_runner(instances, flights, scenario, seed, controller):
    instance = instances()
    ref = flights(scenario, controller, seed=seed)
    started = time.perf_counter()
    run = run_in_processes(scenario, controller=controller, seed=seed, instance=instance, speed="max",
                           stderr=subprocess.DEVNULL, start=process_starter())
    wall = time.perf_counter() - started
    print(f"\n{scenario} seed {seed}: {wall:.1f} s wall through the processes ({run.wall_time_s:.1f} s loop), "
          f"{ref.wall_time_s:.1f} s in-process; round trip {run.log.metadata['round_trip_ms']}")
    assert run.outcome is ref.outcome
    assert run.log.data.shape == ref.log.data.shape
    assert np.array_equal(run.log.data, ref.log.data), (
        f"max position difference {np.abs(run.log.data[:, 1:4] - ref.log.data[:, 1:4]).max()} m")
    # The flight's events match; process-health events (a stall seen on the wall clock, e.g. while a fresh
    # machine compiles) are about the processes, not the flight, and may come on top.
    process_health = (EventKind.PHYSICS_LOST, EventKind.PHYSICS_BACK)
    flight_events = [(e.time_s, e.kind, e.text, e.rotors) for e in run.log.events if e.kind not in process_health]
    assert flight_events == [(e.time_s, e.kind, e.text, e.rotors) for e in ref.log.events]
    assert metrics.score(run.log).mse3 == metrics.score(ref.log).mse3
    assert run.log.metadata["rejected_frames"] == 0
    assert not instance_pids(instance)


def test_three_instances_at_once_match_a_solo_run(instances):
    numbers = [instances() for _ in range(3)]
    # paper-case1's first 9 s (the failure at 1 s, the step north at 8 s): what the three share is the machine, so the
    # scenario's last 16 s would add time, not evidence
    scenario = dataclasses.replace(SCENARIOS["paper-case1"], name="paper-case1-9s", duration_s=9.0)
    solo = run_scenario(scenario)
    results: dict[int, object] = {}

    def fly(n: int) -> None:
        try:
            results[n] = run_in_processes(scenario, instance=n, speed="max", stderr=subprocess.DEVNULL,
                                          start=process_starter())
        except Exception as exc:  # reported below, in the test's thread
            results[n] = exc

    started = time.perf_counter()
    threads = [threading.Thread(target=fly, args=(n,)) for n in numbers]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=180)
    print(f"\nthree instances of paper-case1 (9 s) at once: {time.perf_counter() - started:.1f} s wall")
    for n in numbers:
        run = results.get(n)
        assert not isinstance(run, Exception) and run is not None, f"instance {n}: {run!r}"
        assert np.array_equal(run.log.data, solo.log.data), f"instance {n} differs from the solo run"
        assert run.outcome is solo.outcome
        assert not instance_pids(n)


# --- 3: process faults ---------------------------------------------------------------------------------------------
def test_physics_killed_is_detected_by_the_flight_controller_within_200ms(instances, tmp_path):
    n = instances()
    errlog = tmp_path / "stderr.log"
    with service(n, errlog, tmp_path) as inst:
        physics, fc = inst.procs["physics"], inst.procs["flight controller"]
        os.kill(physics.pid, signal.SIGKILL)
        killed = time.monotonic()
        wait_for(lambda: "physics process lost" in text(errlog), 2.0, 0.0005, "the FC to report the loss")
        latency = time.monotonic() - killed
        physics.wait(5)
        assert fc.poll() is None, "the flight controller must keep running (and report) without its physics"
        reported = re.search(r"physics process lost: no sensor frame for (\d+) ms", text(errlog))
        assert reported, text(errlog)
        print(f"\nphysics SIGKILL -> FC report: {latency * 1e3:.1f} ms wall (the FC says: {reported.group(1)} ms "
              "without a sensor frame)")
        code, message = inst.wait()
    assert latency <= 0.2
    assert code != 0 and "physics" in message and "signal 9" in message
    assert not instance_pids(n)


def test_flight_controller_killed_is_detected_and_named(instances, tmp_path):
    n = instances()
    errlog = tmp_path / "stderr.log"
    with service(n, errlog, tmp_path) as inst:
        physics, fc = inst.procs["physics"], inst.procs["flight controller"]
        os.kill(fc.pid, signal.SIGKILL)
        killed = time.monotonic()
        # The physics process notices by itself (no answer for PEER_TIMEOUT_S) and exits with status 3 ...
        code = physics.wait(5)
        noticed = time.monotonic() - killed
        assert code == 3
        assert "flight controller lost" in text(errlog)
        # ... and the launcher names what died and fails.
        code, message = inst.wait()
        print(f"\nFC SIGKILL -> physics exits by itself after {noticed:.2f} s; launcher: {message!r}")
    assert code != 0
    assert "flight controller" in message and "signal 9" in message
    assert not instance_pids(n)


def test_mavlink_endpoint_killed_stops_the_instance_and_is_named(instances, tmp_path):
    n = instances()
    errlog = tmp_path / "stderr.log"
    with service(n, errlog, tmp_path) as inst:
        endpoint = next(pid for pid, cmd in instance_pids(n).items() if "firmware_py.mavlink.server" in cmd)
        os.kill(endpoint, signal.SIGKILL)
        code, message = inst.wait()
    print(f"\nendpoint SIGKILL -> launcher: {message!r}")
    assert code != 0
    assert "flight controller" in message and "status 4" in message  # process.EXIT_ENDPOINT_LOST
    assert "the MAVLink endpoint process ended (killed by signal 9)" in text(errlog)
    assert not instance_pids(n)


def test_a_killed_process_leaves_no_socket_file_behind(instances, tmp_path):
    """Issue 18: a SIGKILLed process cannot remove its Unix socket; the launcher does, once both are down."""
    from firmware_py.transport import unix_endpoint

    n = instances()
    sockets = [unix_endpoint(zenoh_port(n, role)).removeprefix("unixsock-stream/") for role in ("physics", "fc")]
    with service(n, tmp_path / "stderr.log", tmp_path) as inst:
        wait_for(lambda: all(os.path.exists(s) for s in sockets), STARTUP_S, what="both socket files")
        os.kill(inst.procs["physics"].pid, signal.SIGKILL)
        code, message = inst.wait()
    assert code == 1 and "physics" in message
    assert not any(os.path.exists(s) or os.path.exists(s + ".lock") for s in sockets)


def test_launcher_names_a_killed_flight_controller_at_once(instances, tmp_path):
    n = instances()
    errlog = tmp_path / "stderr.log"
    with service(n, errlog, tmp_path) as inst:
        os.kill(inst.procs["flight controller"].pid, signal.SIGKILL)
        killed = time.monotonic()
        code, message = inst.wait()
        took = time.monotonic() - killed
        print(f"\nFC SIGKILL -> launcher done after {took:.2f} s: {message!r}")
    assert code != 0 and "flight controller" in message
    # The launcher polls its children: it stopped the physics process (a clean exit on SIGTERM) before that
    # noticed the silence by itself (PEER_TIMEOUT_S, exit status 3).
    assert inst.procs["physics"].returncode == 0, errlog.read_text()[-6000:]  # with its stacks if it hung
    assert took < 3.0
    # The MAVLink endpoint of the SIGKILLed flight controller ends by itself once its relay socket closes.
    wait_gone(n, 10.0)


@pytest.mark.parametrize(("signame", "to_group"), [("SIGINT", True), ("SIGTERM", False)])
def test_fcsim_sitl_stops_cleanly_on_ctrl_c_and_sigterm(instances, tmp_path, signame, to_group):
    n = instances()
    proc, out, err = launch_sitl(n, tmp_path)
    try:
        wait_sitl_up(proc, out, err)
        wait_exchanging(n)
        children = instance_pids(n)
        assert len(children) == 4, children  # the launcher, physics, flight controller and MAVLink endpoint
        sent = time.monotonic()
        if to_group:  # Ctrl-C: the terminal signals the whole foreground process group
            os.killpg(proc.pid, signal.SIGINT)
        else:
            proc.send_signal(getattr(signal, signame))
        code = proc.wait(10)
        took = time.monotonic() - sent
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    left = instance_pids(n)
    print(f"\nfcsim sitl {signame}{' to the group' if to_group else ''}: exit {code} after {took:.2f} s")
    assert code == 0, text(err)
    assert not left, f"left behind: {left}"
    assert took < 5.0
    assert "Traceback" not in text(err)
    assert "fcsim sitl: stopped" in text(err)
    assert "sim time" in text(err) and physics_sim_time(err) > 0  # it was flying in lockstep when stopped
    assert "[physics] done: stopped (SIGTERM or SIGINT); sim time" in text(err)  # not "ran to its end"
    port_map = text(out)
    for role in ("physics", "fc"):
        assert f"tcp/127.0.0.1:{zenoh_port(n, role)}" in port_map
    assert key(n, "sensors") in port_map and f"sysid {n + 1}" in port_map


def _stopped(pid: int) -> bool:
    """The process is stopped (state T in /proc/PID/stat), e.g. by a Ctrl-Z."""
    with suppress(OSError), open(f"/proc/{pid}/stat") as f:
        return f.read().rsplit(")", 1)[1].split()[0] == "T"
    return False


def test_make_sitl_in_a_terminal_stops_on_ctrl_c_and_make_exits_0(instances):
    """The quick start as typed: `make sitl` in a terminal, then Ctrl-C. The terminal signals its foreground
    process group; make would die of a SIGINT (status 130), so the launcher takes the foreground for itself (and
    ignores Ctrl-Z, which would stop it alone and leave make waiting)."""
    n = instances()
    pid, terminal = pty.fork()
    if pid == 0:  # the child: a new session with the pseudo-terminal as its controlling terminal
        os.environ["FCSIM_INSTANCE"] = str(n)
        os.execvp("make", ["make", "-C", str(REPO), "--no-print-directory", "sitl"])
    shown = bytearray()

    def read(timeout: float) -> bool:
        """Append what the terminal shows within timeout (s) to `shown`; False once it is closed."""
        if select.select([terminal], [], [], timeout)[0]:
            try:
                shown.extend(os.read(terminal, 65536))
            except OSError:  # EIO: every process on the terminal has ended
                return False
        return True

    try:
        wait_for(lambda: read(0.05) and b"Ctrl-C stops" in shown and len(instance_pids(n)) == 3, STARTUP_S,
                 what=lambda: f"make sitl to come up:\n{shown.decode(errors='replace')}")
        wait_exchanging(n)
        os.write(terminal, b"\x1a")  # Ctrl-Z: ignored (a stopped service would leave make waiting for ever)
        time.sleep(0.3)
        assert not [p for p in instance_pids(n) if _stopped(p)], "Ctrl-Z stopped the service under make"
        os.write(terminal, b"\x03")  # Ctrl-C, as typed
        status = None
        deadline = time.monotonic() + 20.0
        while status is None and time.monotonic() < deadline:
            read(0.05)
            done, code = os.waitpid(pid, os.WNOHANG)
            status = code if done else None
        for _ in range(20):  # what the terminal still holds
            if not read(0.05):
                break
        assert status is not None, f"make did not exit within 20 s of Ctrl-C:\n{shown.decode(errors='replace')}"
    finally:
        with suppress(ProcessLookupError, ChildProcessError):
            os.kill(pid, signal.SIGKILL)
            os.waitpid(pid, 0)
        os.close(terminal)
    output = shown.decode(errors="replace")
    assert os.waitstatus_to_exitcode(status) == 0, output
    assert "fcsim sitl: stopped" in output and "Traceback" not in output
    wait_gone(n, 1.0)


def test_fcsim_sitl_ctrl_c_while_starting_exits_0(instances, tmp_path):
    """Ctrl-C while the launcher is still importing (before its processes are up) is a clean stop too."""
    n = instances()
    proc, out, err = launch_sitl(n, tmp_path)
    try:
        # numpy is loaded once the launcher is inside `fcsim sitl` (importing the launcher module).
        def importing() -> bool:
            with suppress(OSError), open(f"/proc/{proc.pid}/maps") as f:
                return "_multiarray_umath" in f.read()
            return False

        wait_for(importing, STARTUP_S, 0.002, "the launcher to load numpy")
        os.killpg(proc.pid, signal.SIGINT)
        code = proc.wait(10)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert code == 0, text(err)
    wait_gone(n, 1.0)


def test_sigkill_of_the_launcher_takes_its_processes_down(instances, tmp_path):
    n = instances()
    proc, out, err = launch_sitl(n, tmp_path)
    try:
        wait_sitl_up(proc, out, err)
        wait_exchanging(n)
        proc.kill()
        killed = time.monotonic()
        proc.wait(5)
        wait_gone(n, 3.0)
        took = time.monotonic() - killed
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    print(f"\nlauncher SIGKILL -> both processes gone after {took:.3f} s (PR_SET_PDEATHSIG)")
    assert took <= 3.0
    # They got SIGTERM and ended cleanly (their end-of-run lines), they were not killed.
    assert "fc stats:" in text(err) and "[physics] done:" in text(err)


# --- 4: a port already in use --------------------------------------------------------------------------------------
@pytest.mark.parametrize("role", ["physics", "fc"])
def test_port_in_use_is_a_clear_error_not_a_hang(instances, role):
    import socket

    n = instances()
    port = zenoh_port(n, role)
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", port))
        s.listen()
        started = time.monotonic()
        proc = subprocess.run([sys.executable, "-m", "fcsim.cli", "sitl", "--instance", str(n)], cwd=REPO,
                              capture_output=True, text=True, timeout=30, stdin=subprocess.DEVNULL)
        took = time.monotonic() - started
        module = "fcsim.sitl.physics_process" if role == "physics" else "firmware_py.process"
        alone = subprocess.run([sys.executable, "-m", module, "--instance", str(n)], cwd=REPO,
                               capture_output=True, text=True, timeout=60, stdin=subprocess.DEVNULL)
    print(f"\nport {port} ({role}) in use: fcsim sitl exits {proc.returncode} after {took:.2f} s: "
          f"{proc.stderr.strip()!r}")
    assert proc.returncode == 2
    assert f"port {port}" in proc.stderr and "in use" in proc.stderr
    assert alone.returncode == 2, alone.stderr
    assert f"port {port}" in alone.stderr and "in use" in alone.stderr
    assert not instance_pids(n)


# --- 5: bad frames -------------------------------------------------------------------------------------------------
def test_bad_frames_are_rejected_with_a_reason_and_the_processes_keep_running(instances, tmp_path):
    n = instances()
    errlog = tmp_path / "stderr.log"
    bad_sensors = bad_variants(wire.encode_sensors(sensor_frame()), wire.Kind.SENSORS,
                                wire.encode_sensors(sensor_frame(position=(math.nan, 0.0, 0.0))))
    bad_actuators = bad_variants(wire.encode_actuators(actuator_frame(), 0.014), wire.Kind.ACTUATORS,
                                  wire.encode_actuators(actuator_frame(thrust=(1.0, math.inf, 1.0, 1.0)), 0.014))
    bad_faults = [
        (wire.encode_fault_fields(7, MotorFailure.OFF, 0.0, True), "FAULT: rotor 7 is not 1..4"),
        (wire.encode_fault_fields(2, MotorFailure.PARTIAL, 1.5, True),
         "FAULT: partial effectiveness must be within 0..1, got 1.5"),
        (wire.encode_fault_fields(2, MotorFailure.PARTIAL, math.nan, True), "FAULT: partial effectiveness nan"),
    ]
    bad_events = [(wire.encode_event(Event(1.0, EventKind.MODE, "hello")) + b"!",
                   "EVENT: text length 5 does not match the 6 bytes")]
    with (service(n, errlog, tmp_path) as inst, probe(n) as session,
          probe(n, Role.PHYSICS, ("fc",)) as as_physics, probe(n, Role.FC, ("physics",)) as as_fc):
        sensors = Inbox(session, key(n, "sensors"))
        assert sensors.get(5.0) is not None
        # each frame goes where its key's publisher is allowed to send it (firmware_py.zenoh_auth)
        put = {topic: publisher(as_physics, key(n, topic)) for topic in ("sensors", "faults")}
        put |= {f"{topic} to physics": publisher(as_fc, key(n, topic)) for topic in ("actuators", "faults", "events")}
        time.sleep(1.0)  # our publishers' declarations reach both peers (slow under load)
        for topics, cases in ((("sensors",), bad_sensors), (("actuators to physics",), bad_actuators),
                              (("faults", "faults to physics"), bad_faults), (("events to physics",), bad_events)):
            for payload, _ in cases:
                for topic in topics:
                    put[topic](payload)
        # Each process logs its first FIRST_REASONS rejections with their reason (in arrival order, which the two
        # keys do not fix), then only counts them (FrameGate: bounded logs).
        expected = {"fc": [("sensor", why) for _, why in bad_sensors] + [("fault", why) for _, why in bad_faults],
                    "physics": [("actuator", why) for _, why in bad_actuators]
                    + [("fault", why) for _, why in bad_faults] + [("event", why) for _, why in bad_events]}

        def reasons(who: str) -> list[str]:
            return [line for line in text(errlog).splitlines() if line.startswith(f"[{who}] rejected ")
                    and " frame: " in line]

        wait_for(lambda: all(len(reasons(who)) >= FIRST_REASONS for who in expected), 10.0,
                 what=lambda: f"{FIRST_REASONS} rejections with reasons from each process in\n{text(errlog)}")
        for who, cases in expected.items():
            for line in reasons(who):
                assert any(f"rejected {what} frame: " in line and why in line for what, why in cases), line
        # Both still run, still in lockstep: new sensor frames keep coming, in sequence.
        sensors.drain()
        seqs = []
        while len(seqs) < 20:
            payload = sensors.get(2.0)
            assert payload is not None, "the lockstep exchange stopped after the bad frames"
            with suppress(wire.WireError):  # our own bad frames also reach our subscriber
                seqs.append(wire.decode_sensors(payload).seq)
        assert all(p.poll() is None for p in inst.procs.values())
        assert seqs[-1] > seqs[0]
    log = text(errlog)
    fc_stats = json.loads(log.split("fc stats:", 1)[1].splitlines()[0])
    assert fc_stats["rejected_frames"] == len(bad_sensors) + len(bad_faults)
    physics_rejected = int(re.search(r"(\d+) rejected frames", log).group(1))
    assert physics_rejected == len(bad_actuators) + len(bad_faults) + len(bad_events)
    for who, total in (("fc", fc_stats["rejected_frames"]), ("physics", physics_rejected)):  # the summary at exit
        assert f"[{who}] rejected {total - FIRST_REASONS} more frames" in log and f"{total} in all" in log
    assert "Traceback" not in log
    assert not instance_pids(n)


# --- 6: scenarios through the processes from the command line -----------------------------------------------------
def test_fcsim_scenario_processes_forks_them_and_writes_the_in_process_flight_log(instances, tmp_path, capsys):
    """`fcsim scenario --processes`, a command of one thread, forks the instance's processes from itself
    (firmware_py.forking: a forked process's command line is the title it wrote, one word with spaces in
    /proc/PID/cmdline) and writes the flight log of the in-process flight, byte for byte."""
    n = instances()
    args = ["scenario", "hover-loss-4", "--json", "--no-plots"]
    assert fcsim_main([*args, "--out", str(tmp_path / "inproc")]) == 0
    inproc = json.loads(capsys.readouterr().out)
    cli = subprocess.Popen([sys.executable, "-m", "fcsim", *args, "--processes", "--instance", str(n), "--out",
                            str(tmp_path / "sitl")], stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    try:
        wait_for(lambda: len(instance_pids(n)) == 2, STARTUP_S, what="the instance's two processes")
        for pid in instance_pids(n):
            if pid != cli.pid:
                with open(f"/proc/{pid}/cmdline", "rb") as f:
                    words = f.read().rstrip(b"\0").split(b"\0")
                assert len(words) == 1 and b" -m " in words[0], f"not forked: {words}"
        stdout, _ = cli.communicate(timeout=STARTUP_S)
    finally:
        cli.kill()
    assert cli.returncode == 0
    sitl = json.loads(stdout)
    assert sitl["runs"][0]["outcome"] == "COMPLETED"
    assert sitl["runs"][0]["scores"] == inproc["runs"][0]["scores"]
    log = "hover-loss-4_lqi.csv"
    assert (tmp_path / "sitl" / log).read_bytes() == (tmp_path / "inproc" / log).read_bytes()
    assert not instance_pids(n)


# --- wire frames (no process) --------------------------------------------------------------------------------------
def test_wire_sensors_round_trip():
    assert HEADER == 16  # magic, version, kind, seq (the module docstring says so)
    frame = sensor_frame(seq=123456789)
    back = wire.decode_sensors(wire.encode_sensors(frame))
    assert back.seq == frame.seq and back.time_s == frame.time_s
    for name in ("position_m", "velocity_m_s", "attitude", "angular_rate_rad_s", "specific_force_m_s2",
                 "rotor_speed_rad_s"):
        assert np.array_equal(getattr(back, name), getattr(frame, name)), name


def test_wire_sensors_from_the_simulators_readings_are_the_sensor_frames_bytes():
    """The physics process encodes its readings array directly: the same bytes as the SensorFrame of the same
    draws, so the flight controller decodes the same frame (the array's layout is the wire's)."""
    from fcsim.physics.environment import TYPICAL_NOISE
    from fcsim.physics.simulator import Simulator
    from firmware_py.airframe import load_airframe

    airframe = load_airframe("mueller2014")
    by_frame, by_readings = (Simulator(airframe, seed=3, noise=TYPICAL_NOISE) for _ in range(2))
    for sim in (by_frame, by_readings):
        sim.place_in_hover((0.5, -0.2, 2.0))
        sim.advance(np.array([2.0, 2.1, 1.9, 2.0]), 0.01)
    for k in range(3):  # each call draws the next noise in both
        frame_bytes = wire.encode_sensors(by_frame.sensor_frame(k))
        assert wire.encode_readings(wire.Kind.SENSORS, k, by_readings.time_s, by_readings.sensor_readings()) \
            == frame_bytes
    assert wire.encode_readings(wire.Kind.TRUTH, 9, by_frame.time_s, by_frame.truth_readings()) \
        == wire.encode_truth(by_frame.truth_frame(9))
    with pytest.raises(ValueError, match=r"shape \(19,\)"):
        wire.encode_readings(wire.Kind.SENSORS, 0, 0.0, np.zeros(19))
    with pytest.raises(ValueError, match="ACTUATORS readings"):
        wire.encode_readings(wire.Kind.ACTUATORS, 0, 0.0, np.zeros(20))


def test_wire_actuators_round_trip():
    frame = actuator_frame(seq=2**40)
    back, t = wire.decode_actuators(wire.encode_actuators(frame, 12.5))
    assert t == 12.5 and back.seq == frame.seq
    assert np.array_equal(back.thrust_cmd_n, frame.thrust_cmd_n)
    assert np.array_equal(back.n_body, frame.n_body) and np.array_equal(back.n_bar, frame.n_bar)
    assert np.array_equal(back.effectiveness, frame.effectiveness)
    assert (back.armed, back.flying, back.mode, back.configuration) == (True, True, 3, 2)


def test_wire_fault_and_event_round_trip():
    for cmd in (wire.FaultCommand(4, RotorFault(MotorFailure.OFF)),
                wire.FaultCommand(1, RotorFault(MotorFailure.PARTIAL, 0.25), annunciated=False)):
        assert wire.decode_fault(wire.encode_fault(cmd, seq=3)) == cmd
    for event in (Event(3.25, EventKind.MODE, ""),
                  Event(3.25, EventKind.ROTOR_LOST, "rotor 2, 4 lost: reduced attitude", frozenset({2, 4})),
                  Event(0.5, EventKind.FAILURE_DETECTED, "ünïcødé ✈", frozenset({1, 2, 3, 4}))):
        assert wire.decode_event(wire.encode_event(event)) == event
    long = Event(0.0, EventKind.PHASE, "x" * (wire.MAX_TEXT + 100))
    assert wire.decode_event(wire.encode_event(long)) == Event(0.0, EventKind.PHASE, "x" * wire.MAX_TEXT)


@pytest.mark.parametrize("kind", ["sensors", "actuators"])
def test_wire_rejects_bad_frames_with_the_reason(kind):
    if kind == "sensors":
        good = wire.encode_sensors(sensor_frame())
        bad = wire.encode_sensors(sensor_frame(position=(0.0, math.inf, 0.0)))
        decode, k = wire.decode_sensors, wire.Kind.SENSORS
    else:
        good = wire.encode_actuators(actuator_frame(), 0.0)
        bad = wire.encode_actuators(actuator_frame(thrust=(math.nan, 1.0, 1.0, 1.0)), 0.0)
        decode, k = wire.decode_actuators, wire.Kind.ACTUATORS
    decode(good)
    for payload, why in bad_variants(good, k, bad):
        with pytest.raises(wire.WireError, match=re.escape(why)):
            decode(payload)
    with pytest.raises(wire.WireError, match="kind 99"):
        decode(good[:6] + struct.pack("<H", 99) + good[8:])


def test_wire_rejects_bad_fault_and_event_frames():
    with pytest.raises(wire.WireError, match="rotor 0 is not 1..4"):
        wire.decode_fault(wire.encode_fault_fields(0, MotorFailure.OFF, 0.0, True))
    for lam in (-0.1, 1.01, math.nan, math.inf):
        with pytest.raises(wire.WireError, match="effectiveness"):
            wire.decode_fault(wire.encode_fault_fields(1, MotorFailure.PARTIAL, lam, True))
    with pytest.raises(wire.WireError, match="body of"):
        wire.decode_fault(wire.encode_fault(wire.FaultCommand(1, RotorFault(MotorFailure.OFF)))[:-1])
    event = wire.encode_event(Event(1.0, EventKind.MODE, "hello"))
    with pytest.raises(wire.WireError, match="text length 5 does not match the 4 bytes"):
        wire.decode_event(event[:-1])
    with pytest.raises(wire.WireError, match="text length 5 does not match the 6 bytes"):
        wire.decode_event(event + b"!")
    with pytest.raises(wire.WireError, match="EVENT: truncated"):
        wire.decode_event(event[:25])
    with pytest.raises(wire.WireError, match="expected a EVENT frame"):
        wire.decode_event(wire.encode_fault(wire.FaultCommand(1, RotorFault(MotorFailure.OFF))))
    with pytest.raises(wire.WireError, match="wire version 1"):
        wire.decode_event(event[:4] + struct.pack("<H", 1) + event[6:])
    n = wire.MAX_TEXT + 1
    too_long = event[:HEADER] + struct.pack("<dBBH", 0.0, EventKind.MODE.code, 0, n) + b"y" * n
    with pytest.raises(wire.WireError, match="text length"):
        wire.decode_event(too_long)
    with pytest.raises(wire.WireError, match="no event kind has code 200"):
        wire.decode_event(event[:HEADER] + struct.pack("<dBBH", 0.0, 200, 0, 0))
    with pytest.raises(wire.WireError, match="rotor mask 0x10"):
        wire.decode_event(event[:HEADER] + struct.pack("<dBBH", 0.0, EventKind.MODE.code, 0x10, 0))


def test_service_processes_lock_their_memory_when_allowed():
    """mlockall (MCL_ONFAULT) where CAP_IPC_LOCK or an unlimited RLIMIT_MEMLOCK allows it, so a page-out of idle
    memory never stalls a loop on a disk read; otherwise a clear sentence and nothing locked."""
    code = ("from firmware_py.service import lock_memory, has_capability, CAP_IPC_LOCK\n"
            "import resource\n"
            "allowed = has_capability(CAP_IPC_LOCK) or "
            "resource.getrlimit(resource.RLIMIT_MEMLOCK)[0] == resource.RLIM_INFINITY\n"
            "print(allowed, lock_memory(), sep='|')\n"
            "print(next(ln for ln in open('/proc/self/status') if ln.startswith('VmLck')))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=REPO, check=True).stdout
    allowed, sentence = out.splitlines()[0].split("|")
    locked_kb = int(out.splitlines()[1].split()[1])
    if allowed == "True":
        assert sentence.startswith("memory locked") and locked_kb > 10_000, out
    else:
        assert sentence.startswith("memory not locked") and locked_kb == 0, out


def test_host_steal_is_the_kernels_steal_time_in_seconds():
    """The real-time loop's statistics report the CPU time the hypervisor took (overruns come with it in a VM):
    the eighth field of /proc/stat's cpu line, in clock ticks, as seconds that never decrease."""
    from firmware_py.service import host_steal_s

    before = host_steal_s()
    with open("/proc/stat") as f:
        fields = f.readline().split()
    after = host_steal_s()
    assert fields[0] == "cpu" and before is not None
    assert before <= int(fields[8]) / os.sysconf("SC_CLK_TCK") <= after


@pytest.mark.parametrize("before", [None, "", "(app: (worker_threads: 2))"])
def test_lockstep_runtime_leaves_a_users_zenoh_runtime_alone(monkeypatch: pytest.MonkeyPatch, before: str | None):
    from firmware_py import transport

    if before is None:
        monkeypatch.delenv("ZENOH_RUNTIME", raising=False)
    else:
        monkeypatch.setenv("ZENOH_RUNTIME", before)
    transport.use_lockstep_runtime()
    # Unset or empty (which would make zenoh panic) becomes the one-worker runtime; a user's own value stays.
    assert os.environ["ZENOH_RUNTIME"] == (before or transport.LOCKSTEP_RUNTIME)
