"""Issue 18, finding 3: MAVLink 2 signing, PX4-compatible and strict (firmware_py.mavlink.signing).

The rules in-process on frames pymavlink signs; then a real instance with pymavlink clients (signed, unsigned,
wrong key, replayed), the key surviving a restart, and MAVProxy's signing module.
"""

from __future__ import annotations

import hashlib
import json
import socket
import stat
import time
from pathlib import Path

import pytest
from test_mavproxy import MavProxy

from fcsim.testing import start_sitl
from firmware_py.mavlink.link import API_LOCAL_BASE
from firmware_py.mavlink.signing import REPLAY_WINDOW_S, TICKS_PER_S, Signing, Verdict, key_from_text, now_ticks
from gcs_scripts.client import M, VehicleError, connect

KEY = hashlib.sha256(b"fcsim test key").digest()
OTHER = hashlib.sha256(b"somebody else").digest()


def _frame(key: bytes | None, timestamp: int, message=None, sysid: int = 255, link_id: int = 0) -> bytes:
    mav = M.MAVLink(None, srcSystem=sysid, srcComponent=190)
    if key is not None:
        mav.signing.secret_key, mav.signing.sign_outgoing = key, True
        mav.signing.timestamp, mav.signing.link_id = timestamp, link_id
    message = message or M.MAVLink_command_long_message(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
    return bytes(message.pack(mav))


def test_signing_accepts_only_fresh_frames_signed_with_the_key():
    t = now_ticks()
    signing = Signing(KEY, enabled=True, timestamp=t)
    assert signing.admit(_frame(KEY, t + 1)) is Verdict.ACCEPTED
    assert signing.admit(_frame(KEY, t + 1)) is Verdict.REPLAYED  # the same frame again
    assert signing.admit(_frame(KEY, t)) is Verdict.REPLAYED  # older than the stream's last
    assert signing.admit(_frame(KEY, t + 2)) is Verdict.ACCEPTED
    assert signing.admit(_frame(OTHER, t + 3)) is Verdict.BAD_SIGNATURE
    assert signing.admit(_frame(None, 0)) is Verdict.UNSIGNED
    old = t - int((REPLAY_WINDOW_S + 1) * TICKS_PER_S)
    assert signing.admit(_frame(KEY, old, sysid=42)) is Verdict.STALE  # a new stream, more than a minute behind
    assert signing.admit(_frame(KEY, t + 5, sysid=42)) is Verdict.ACCEPTED


def test_a_forged_frame_cannot_lock_the_key_holder_out():
    """pymavlink records a stream's timestamp before it checks the signature; fcsim checks first."""
    t = now_ticks()
    signing = Signing(KEY, enabled=True, timestamp=t)
    assert signing.admit(_frame(OTHER, t + 10**9)) is Verdict.BAD_SIGNATURE
    assert signing.admit(_frame(KEY, t + 1)) is Verdict.ACCEPTED


def test_signing_on_without_a_key_refuses_all_but_setup_signing():
    signing = Signing(None, enabled=True)
    setup = M.MAVLink_setup_signing_message(1, 1, list(KEY), now_ticks())
    assert signing.admit(_frame(None, 0)) is Verdict.NO_KEY
    assert signing.admit(_frame(None, 0, setup)) is Verdict.ACCEPTED


def test_signing_off_allows_unsigned_frames_but_still_checks_signed_ones():
    signing = Signing(KEY, enabled=False, timestamp=now_ticks())
    assert signing.admit(_frame(None, 0)) is Verdict.ACCEPTED
    assert signing.admit(_frame(OTHER, now_ticks())) is Verdict.BAD_SIGNATURE


def test_key_files_are_hex_or_a_mavproxy_passphrase():
    assert key_from_text(KEY.hex() + "\n") == KEY
    assert key_from_text("my passphrase") == hashlib.sha256(b"my passphrase").digest()


# --- a real instance -------------------------------------------------------------------------------------------------
def _acked(v, command: int, *params: float, timeout: float = 3.0) -> int | None:
    """Send COMMAND_LONG once; its COMMAND_ACK result, None if none came."""
    p = list(params) + [0.0] * (7 - len(params))
    v.conn.mav.command_long_send(v.sysid, 1, command, 0, *p)
    try:
        return v.wait_message("COMMAND_ACK", timeout, lambda m: m.command == command).result
    except VehicleError:
        return None


def _stats(output: str) -> dict:
    return json.loads(output.split("fc stats:", 1)[1].splitlines()[0])["mavlink"]


def test_with_signing_on_a_signed_client_flies_and_others_are_ignored_and_counted():
    with start_sitl(signing_key=KEY) as sitl:
        with connect(sitl.pymavlink_url, sysid=sitl.sysid, signing_key=KEY) as v:
            assert v.latest["HEARTBEAT"].get_signed(), "the vehicle does not sign what it sends"
            unsigned = M.MAVLink(None, srcSystem=250, srcComponent=190)
            wrong = M.MAVLink(None, srcSystem=251, srcComponent=190)
            wrong.signing.secret_key, wrong.signing.sign_outgoing, wrong.signing.timestamp = OTHER, True, now_ticks()
            arm = M.MAVLink_command_long_message(sitl.sysid, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
            api = ("127.0.0.1", API_LOCAL_BASE + sitl.instance)
            with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as outsider:
                outsider.sendto(arm.pack(unsigned), api)
                outsider.sendto(arm.pack(wrong), api)
                time.sleep(1.0)
                v.pump(0.1)
                assert not v.armed, "an unsigned or wrong-key ARM was obeyed"
                # A signed ARM (another stream than the client's), captured and replayed after a disarm.
                signed = M.MAVLink(None, srcSystem=254, srcComponent=190)
                signed.signing.secret_key, signed.signing.sign_outgoing = KEY, True
                signed.signing.timestamp = now_ticks()
                captured = arm.pack(signed)
                outsider.sendto(captured, api)
                v.wait(lambda: v.armed, 5.0, "armed by a signed ARM")
                assert _acked(v, M.MAV_CMD_COMPONENT_ARM_DISARM, 0) == M.MAV_RESULT_ACCEPTED
                v.wait(lambda: not v.armed, 5.0, "disarmed")
                outsider.sendto(captured, api)  # the replay
                time.sleep(1.0)
                v.pump(0.1)
                assert not v.armed, "a replayed ARM was obeyed"
            v.arm()
            v.takeoff(1.0)
            v.wait_height(1.0, tolerance_m=0.1, timeout=20.0)
        sitl.stop()
        counts = _stats(sitl.output())
    print(f"\nsigning counters: { {k: v for k, v in counts.items() if 'sign' in k or k.endswith('replayed')} }")
    assert counts["api_unsigned"] >= 1 and counts["api_bad_signature"] >= 1 and counts["api_replayed"] >= 1


def test_the_key_set_over_mavlink_survives_a_restart_and_is_kept_private(tmp_path):
    params = tmp_path / "params.json"
    with start_sitl(params_path=params) as sitl, connect(sitl.pymavlink_url, sysid=sitl.sysid) as v:
        v.conn.mav.setup_signing_send(sitl.sysid, 1, list(KEY), now_ticks())  # unsigned: no key yet (first use)
        v.wait(lambda: any("Signing key set" in t.text for t in v.texts), 3.0, "Signing key set")
        v.conn.setup_signing(KEY, sign_outgoing=True)
        v.param_set("MAV_SIGN_CFG", 1)
    key_file = tmp_path / "signing.json"
    assert stat.S_IMODE(key_file.stat().st_mode) == 0o600
    saved = json.loads(key_file.read_text())
    assert saved["key"] == KEY.hex() and saved["timestamp"] > 0
    with start_sitl(params_path=params) as sitl:
        with connect(sitl.pymavlink_url, sysid=sitl.sysid) as v:  # unsigned
            assert _acked(v, M.MAV_CMD_COMPONENT_ARM_DISARM, 1) is None
            v.conn.mav.setup_signing_send(sitl.sysid, 1, list(OTHER), now_ticks())  # a new key, unsigned: refused
        with connect(sitl.pymavlink_url, sysid=sitl.sysid, signing_key=KEY) as v:
            assert _acked(v, M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_ACCEPTED
    assert json.loads(key_file.read_text())["key"] == KEY.hex()


def test_mavproxy_with_the_key_commands_the_vehicle(tmp_path: Path):
    passphrase = "fcsim-mavproxy-passphrase"  # MAVProxy takes one word
    with start_sitl(signing_key=key_from_text(passphrase)) as sitl:
        listener = connect(sitl.pymavlink_url, timeout=20.0, sysid=sitl.sysid)
        mavproxy = MavProxy(sitl.gcs_url, tmp_path)
        try:
            mavproxy.expect(r"online system (\d+)", 20.0, idle=listener.pump)
            mavproxy.send("module load signing")
            mavproxy.send(f"signing key {passphrase}")
            answer = mavproxy.expect(r"Got COMMAND_ACK: COMPONENT_ARM_DISARM: (\w+)", 10.0,
                                     mavproxy.send("arm throttle"), idle=listener.pump)
            assert answer[1] == "ACCEPTED", answer[0]
            listener.wait(lambda: listener.armed, 3.0, "armed by MAVProxy")
        except BaseException:
            print("\n".join(mavproxy.lines[-60:]))
            raise
        finally:
            mavproxy.close()
            listener.close()


@pytest.mark.parametrize("fcsim_sitl", [KEY], indirect=True)
def test_the_pytest_fixture_takes_a_key(fcsim_sitl):
    with connect(fcsim_sitl.pymavlink_url, sysid=fcsim_sitl.sysid, signing_key=KEY) as v:
        assert _acked(v, M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_ACCEPTED
    with connect(fcsim_sitl.pymavlink_url, sysid=fcsim_sitl.sysid) as v:
        assert _acked(v, M.MAV_CMD_COMPONENT_ARM_DISARM, 0) is None
