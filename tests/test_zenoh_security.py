"""Issue 18, finding 1 and 5: nobody without the instance's credentials gets into its zenoh exchange, access control
limits each process to its own keys, the lockstep takes only the frame it waits for, and garbage costs bounded
logs and memory.

A peer without credentials, measured (zenoh 1.10): its TCP and Unix connections are closed during zenoh's
handshake, so it has no session with either process; what it publishes reaches only its own subscribers, and it
receives nothing of the instance's.
"""

from __future__ import annotations

import os
import stat
import time

import pytest

from fcsim.sitl import credentials
from fcsim.testing import instance_processes, start_sitl
from firmware_py import wire
from firmware_py.frames import ActuatorFrame
from firmware_py.mavlink.telemetry import EscStatus
from firmware_py.motor_faults import MotorFailure, RotorFault
from firmware_py.sequence import REALTIME_AHEAD_TICKS, LockstepSequence, RealtimeSequence, Verdict
from firmware_py.service import FIRST_REASONS, FrameGate
from firmware_py.transport import Inbox, observer_session, open_session, publisher, unix_endpoint, zenoh_port
from firmware_py.zenoh_auth import CredentialError, Role, default_directory, load, session_config
from gcs_scripts.client import M, connect

M.mavlink_map.setdefault(EscStatus.id, EscStatus)  # pymavlink 2.4.50 predates ESC_STATUS

HOLD_M = 0.1  # the hovering vehicle's allowed deviation while it is attacked (m)


def _endpoints(instance: int) -> list[str]:
    """Every endpoint an instance listens on: both TCP ports and both Unix sockets."""
    out = []
    for role in ("physics", "fc"):
        port = zenoh_port(instance, role)
        out.append(f"tcp/127.0.0.1:{port}")
        if (sock := unix_endpoint(port)) is not None:
            out.append(sock)
    return out


def _rss_kib(pid: int) -> int:
    with open(f"/proc/{pid}/status") as f:
        return int(f.read().split("VmRSS:")[1].split()[0])


def _zero_thrust(seq: int, time_s: float) -> bytes:
    return wire.encode_actuators(ActuatorFrame(seq, armed=True, flying=True), time_s)


def test_an_outsider_cannot_fail_a_rotor_stop_the_lockstep_or_fly_the_motors():
    """The attacks of the issue against a hovering instance, from a zenoh peer without credentials: one FAULT
    frame for rotor 3, SENSORS frames far ahead, zero-thrust ACTUATORS for every tick of the next 4 s."""
    with start_sitl(speed="1") as sitl, connect(sitl.pymavlink_url, sysid=sitl.sysid) as v:
        v.request_position_rate(50.0)
        v.arm()
        v.takeoff(2.0)
        v.wait_height(2.0, tolerance_m=0.05)
        v.wait_time(v.time_s + 2.0)
        start = v.position_ned()
        outsider = open_session([], _endpoints(sitl.instance))
        try:
            n = sitl.instance
            heard = Inbox(outsider, f"fcsim/{n}/sensors")
            put = {t: publisher(outsider, f"fcsim/{n}/{t}") for t in ("sensors", "actuators", "faults")}
            time.sleep(1.0)  # what a connection would need to be routed
            k = int(v.time_s / 0.002)
            put["faults"](wire.encode_fault(wire.FaultCommand(3, RotorFault(MotorFailure.OFF), annunciated=True)))
            ahead = wire.encode_sensors(wire.decode_sensors(wire.encode_readings(
                wire.Kind.SENSORS, k + 1000, (k + 1000) * 0.002, [0.0] * 6 + [1.0, 0, 0, 0] + [0.0] * 10)))
            put["sensors"](ahead)
            for seq in range(k, k + 2000):
                put["actuators"](_zero_thrust(seq, seq * 0.002))
            worst, until = 0.0, v.time_s + 3.0
            while v.time_s < until:
                v.pump(0.05)
                worst = max(worst, max(abs(a - b) for a, b in zip(start, v.position_ned(), strict=True)))
            assert list(outsider.info.peers_zid()) == [], "a peer without credentials has a session"
            theirs = [p for p in heard.drain() if p != ahead]  # (its own put reaches its own subscriber)
            assert theirs == [], "a peer without credentials received the instance's frames"
        finally:
            outsider.close()
        esc = v.wait_message("ESC_STATUS", timeout=2.0)
        assert min(esc.rpm) > 0, f"a rotor was stopped: ESC rpm {list(esc.rpm)}"
        assert worst < HOLD_M, f"the hovering vehicle moved {worst:.3f} m under attack"
        assert sitl.process.poll() is None, f"the instance stopped:\n{sitl.output()[-2000:]}"
        # The lockstep was not stopped: a silence of the physics a loaded machine may cause ends ("back").
        out = sitl.output()
        assert out.count("physics process lost") == out.count("physics process back"), out[-2000:]


@pytest.fixture
def authenticated(tmp_path):
    """(credentials, instance, sessions made) for sessions of each role on loopback, closed afterwards."""
    creds = load(credentials.create(tmp_path / "credentials"))
    sessions = []
    yield creds, 44, sessions
    for s in sessions:
        s.close()


def test_access_control_limits_each_role_to_its_own_keys(authenticated):
    creds, n, sessions = authenticated
    physics_port = zenoh_port(n, "physics")
    physics = open_session([f"tcp/127.0.0.1:{physics_port}"], [], session_config(creds, Role.PHYSICS, n))
    sessions.append(physics)
    topics = {t: f"fcsim/{n}/{t}" for t in ("sensors", "actuators", "faults", "events", "truth")}
    inboxes = {t: Inbox(physics, k) for t, k in topics.items()}
    fc = observer_session(n, creds, Role.FC, peers=("physics",))
    observer = observer_session(n, creds, peers=("physics",))
    sessions += [fc, observer]
    watching = Inbox(observer, topics["sensors"])
    got: dict[str, set[bytes]] = {t: set() for t in topics}
    watched: set[bytes] = set()
    deadline = time.monotonic() + 60.0  # declarations travel: slowly on a loaded machine
    while time.monotonic() < deadline and not (got["events"] and b"physics:sensors" in watched):
        for who, session in (("fc", fc), ("observer", observer)):  # again, until the allowed ones arrive
            for t, k in topics.items():
                session.put(k, f"{who}:{t}".encode())
        physics.put(topics["sensors"], b"physics:sensors")
        time.sleep(0.25)
        for t, inbox in inboxes.items():
            got[t].update(inbox.drain())
        watched.update(watching.drain())
    time.sleep(0.5)  # what is refused has had the time to arrive, were it let through
    for t, inbox in inboxes.items():
        got[t].update(inbox.drain())
    from_others = {t: {p for p in v if not p.startswith(b"physics:")} for t, v in got.items()}
    assert from_others == {"sensors": set(), "actuators": {b"fc:actuators"}, "faults": {b"fc:faults"},
                           "events": {b"fc:events"}, "truth": set()}
    assert b"physics:sensors" in watched, "an observer does not read the sensors"


def test_credentials_are_private_and_refused_when_not(tmp_path):
    directory = credentials.create(tmp_path / "c")
    assert stat.S_IMODE(directory.stat().st_mode) == 0o700
    for f in directory.iterdir():
        assert stat.S_IMODE(f.stat().st_mode) == 0o600, f
    creds = load(directory)
    assert len({creds.passwords[r] for r in Role}) == 3 and all(len(p) >= 32 for p in creds.passwords.values())
    assert load(credentials.create(tmp_path / "d")).passwords != creds.passwords  # fresh per instance
    os.chmod(directory / "credentials.json", 0o644)
    with pytest.raises(CredentialError, match="readable by it alone"):
        load(directory)
    with pytest.raises(CredentialError, match="no zenoh credentials"):
        load(tmp_path / "nothing")


def test_credentials_default_directory_follows_the_environment(monkeypatch, tmp_path):
    monkeypatch.setenv("FCSIM_ZENOH_CREDENTIALS", str(tmp_path))
    assert default_directory(3) == tmp_path
    monkeypatch.delenv("FCSIM_ZENOH_CREDENTIALS")
    monkeypatch.setenv("XDG_RUNTIME_DIR", str(tmp_path))
    assert default_directory(3) == tmp_path / f"fcsim-{os.getuid()}" / "instance-3"


# --- the lockstep takes only the frame it waits for (independent of authentication) --------------------------------
def test_lockstep_rejects_a_sequence_far_ahead_and_keeps_taking_the_real_frames():
    seq = LockstepSequence()
    assert seq.verdict(0) is Verdict.NEW
    seq.stepped(0)
    for k in range(1, 5):
        assert seq.verdict(k) is Verdict.NEW
        seq.stepped(k)
    assert seq.verdict(1004) is Verdict.REJECTED  # one frame 1000 ahead is not adopted
    assert seq.verdict(5) is Verdict.NEW  # the real next frame is still taken
    assert seq.verdict(4) is Verdict.REPEAT and seq.verdict(2) is Verdict.STALE
    assert seq.verdict(0) is Verdict.STALE  # a "restart" would lock the real frames out


def test_real_time_rejects_a_sequence_ahead_of_the_wall_clock():
    seq = RealtimeSequence(0.002)
    assert seq.verdict(1000, 0.0) is Verdict.REJECTED  # before the first frame: only the physics' tick 0 is near
    seq.stepped(0, 10.0)
    assert seq.verdict(1000, 10.1) is Verdict.REJECTED  # 0.1 s in, the physics is at tick ~50
    assert seq.verdict(49 + REALTIME_AHEAD_TICKS, 10.1) is Verdict.NEW
    assert seq.verdict(1000, 12.0) is Verdict.NEW  # after 2 s it can be there
    seq.stepped(40, 10.1)
    assert seq.verdict(39, 10.1) is Verdict.STALE


def test_rejected_frames_are_counted_but_logged_a_few_lines_only():
    lines: list[str] = []
    gate = FrameGate(lines.append)
    for i in range(16_000):
        assert gate.decode(wire.decode_sensors, b"garbage %d" % i, "sensor") is None
    gate.flush()
    assert gate.rejected == 16_000
    assert len(lines) <= FIRST_REASONS + 3, lines
    assert sum(len(line) for line in lines) < 2000
    assert lines[0].startswith("rejected sensor frame: SENSORS:")  # the first reasons in full
    assert "15995 more frames (sensor 15995); 16000 in all" in lines[-1]


def test_large_payloads_cost_bounded_memory_and_are_dropped_unread(tmp_path):
    """The flight controller's stand-in for the physics (credentials of the physics: the worst a peer inside can do)
    floods the flight controller with 1 MB payloads on its sensor and fault keys."""
    with start_sitl(speed="1") as sitl:
        n = sitl.instance
        fc_pid = instance_processes(n)["fc"]
        peer = observer_session(n, load(default_directory(n)), Role.PHYSICS, peers=("fc",))
        try:
            time.sleep(1.0)
            before = _rss_kib(fc_pid)
            big = b"FCSM" + os.urandom(1 << 20)
            for i in range(200):
                peer.put(f"fcsim/{n}/{'sensors' if i % 2 else 'faults'}", big)
            time.sleep(2.0)
            grown_mib = (_rss_kib(fc_pid) - before) / 1024
        finally:
            peer.close()
        print(f"\nflight controller RSS after 200 MB of 1 MB payloads: {grown_mib:+.1f} MiB")
        assert sitl.process.poll() is None
        assert grown_mib < 40, f"the flight controller grew by {grown_mib:.1f} MiB"
