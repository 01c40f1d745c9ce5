"""Parameter table, validation, MAVLink bytewise encoding and the persistent store."""

from __future__ import annotations

import json
import math
import struct
import threading
import time
from pathlib import Path

import pytest

from firmware_py.mavlink import param_file
from firmware_py.mavlink.params import (
    PARAMETERS,
    ParamError,
    ParamSpec,
    ParamStore,
    ParamType,
    decode_value,
    encode_value,
    spec_for,
)


def f32(x: float) -> float:
    """x rounded to float32, computed independently of the module under test."""
    return struct.unpack("<f", struct.pack("<f", x))[0]


EXPECTED_DEFAULTS = {
    "SYS_FAILURE_EN": 1, "FD_ANNOUNCE": 0, "MIS_TAKEOFF_ALT": 2.0, "RTL_RETURN_ALT": 2.0, "MPC_XY_CRUISE": 1.0,
    "MPC_Z_VEL_MAX_UP": 1.0, "MPC_LAND_SPEED": 0.5, "NAV_ACC_RAD": f32(0.2), "COM_DISARM_LAND": 2.0,
    "COM_DL_LOSS_T": 10, "NAV_DLL_ACT": 0, "COM_OF_LOSS_T": 1.0, "COM_OBL_RC_ACT": 0, "MAV_SYS_ID": 1,
    "MAV_SIGN_CFG": 0,
    "SIM_MOT_EFF": 0.5, "SIM_MOT_SLOW": 4.0, "SIM_MOT_DELAY": 50, "SIM_MOT_INT": 100,
}
WIDE_INT = ParamSpec("WIDE", ParamType.INT32, 0, -(2**31), 2**31 - 1)


@pytest.fixture
def path(tmp_path: Path) -> Path:
    return tmp_path / "params.json"


def test_param_type_values_are_mav_param_type() -> None:
    assert (ParamType.INT32, ParamType.REAL32) == (6, 9)


def test_defaults_and_index_order(path: Path) -> None:
    store = ParamStore(path)
    assert store.load() == []
    assert [spec.name for spec in PARAMETERS] == list(EXPECTED_DEFAULTS)
    assert len(store) == store.count == len(EXPECTED_DEFAULTS)
    for i, (name, default) in enumerate(EXPECTED_DEFAULTS.items()):
        spec, value = store.by_index(i)
        assert spec.name == name and store.index_of(name) == i
        assert value == default == store.get(name)
        assert type(value) is (int if spec.type is ParamType.INT32 else float)
    assert [(s.name, v) for s, v in store] == list(EXPECTED_DEFAULTS.items())
    assert not path.exists()


def test_names_fit_param_id() -> None:
    assert all(len(spec.name) <= 16 for spec in PARAMETERS)
    with pytest.raises(ValueError, match="1..16"):
        ParamSpec("SEVENTEEN_CHARS_X", ParamType.INT32, 0, 0, 1)


@pytest.mark.parametrize("index", [-1, len(PARAMETERS)])
def test_by_index_refuses_out_of_range(index: int) -> None:
    with pytest.raises(ParamError, match="no parameter with index"):
        ParamStore(None).by_index(index)


def test_real32_is_rounded_through_float32(path: Path) -> None:
    store = ParamStore(path)
    stored = store.set("MIS_TAKEOFF_ALT", 2.1)
    assert stored == f32(2.1) != 2.1
    assert store.get("MIS_TAKEOFF_ALT") == stored
    assert encode_value(spec_for("MIS_TAKEOFF_ALT"), stored) == stored


def test_int32_accepts_integral_float(path: Path) -> None:
    stored = ParamStore(path).set("COM_DL_LOSS_T", 20.0)
    assert stored == 20 and type(stored) is int


@pytest.mark.parametrize("value", [0, 1, -1, 5, -300, 2**31 - 1, -(2**31), 0x7FC00000, 0x7F800000])
def test_int32_bytewise_round_trip(value: int) -> None:
    wire = encode_value(WIDE_INT, value)
    assert struct.pack("<f", wire) == struct.pack("<i", value)
    assert decode_value(WIDE_INT, wire, ParamType.INT32) == value


def test_int32_bytewise_special_floats() -> None:
    assert 0.0 < encode_value(WIDE_INT, 1) < 1.2e-38  # denormal
    assert math.isnan(encode_value(WIDE_INT, -1))
    assert math.isnan(encode_value(WIDE_INT, 0x7FC00000))


def test_every_int32_table_value_survives_the_wire() -> None:
    for spec in (s for s in PARAMETERS if s.type is ParamType.INT32):
        for value in range(spec.minimum, spec.maximum + 1):
            if not spec.choices or value in dict(spec.choices):
                assert decode_value(spec, encode_value(spec, value), ParamType.INT32) == value


def test_decode_real32_typed_set_of_int32_param() -> None:
    spec = spec_for("COM_DL_LOSS_T")
    assert decode_value(spec, 30.0, ParamType.REAL32) == 30
    with pytest.raises(ParamError, match="not an integer"):
        decode_value(spec, 30.5, ParamType.REAL32)


def test_decode_real32() -> None:
    assert decode_value(spec_for("MPC_XY_CRUISE"), f32(1.3), ParamType.REAL32) == f32(1.3)


@pytest.mark.parametrize(
    ("name", "value", "message"),
    [
        ("MIS_TAKEOFF_ALT", 60.0, r"MIS_TAKEOFF_ALT = 60 m is out of range: allowed 0\.5 \.\. 50 m"),
        ("COM_DL_LOSS_T", 1, r"out of range: allowed 5 \.\. 300 s"),
        ("MIS_TAKEOFF_ALT", 1e39, "out of range"),
        ("MIS_TAKEOFF_ALT", math.nan, "NaN"),
        ("MIS_TAKEOFF_ALT", math.inf, "infinity"),
        ("MIS_TAKEOF_ALT", 3.0, "unknown parameter 'MIS_TAKEOF_ALT' .did you mean MIS_TAKEOFF_ALT"),
        ("NAV_DLL_ACT", 2.5, "NAV_DLL_ACT = 2.5 is not an integer"),
        ("NAV_DLL_ACT", 4, r"not an option fcsim supports; use one of 0 \(disabled\)"),
        ("MIS_TAKEOFF_ALT", "3", "expected a number, got str"),
        ("MAV_SYS_ID", 3, "read-only"),
    ],
)
def test_refused_set_changes_nothing(path: Path, name: str, value: object, message: str) -> None:
    store = ParamStore(path)
    store.set("MPC_XY_CRUISE", 2.0)
    before_file, before_values = path.read_bytes(), list(store)
    with pytest.raises(ParamError, match=message):
        store.set(name, value)
    assert path.read_bytes() == before_file
    assert list(store) == before_values


def test_failed_write_changes_nothing(path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    store = ParamStore(path)
    store.set("MPC_XY_CRUISE", 2.0)
    before = path.read_bytes()

    def refuse(*_: object) -> None:
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(param_file.os, "replace", refuse)
    with pytest.raises(ParamError, match="MPC_XY_CRUISE not changed: could not save"):
        store.set("MPC_XY_CRUISE", 3.0)
    assert store.get("MPC_XY_CRUISE") == 2.0
    assert path.read_bytes() == before
    assert sorted(p.name for p in path.parent.iterdir()) == ["params.json"]


def test_values_persist_across_stores(path: Path) -> None:
    store = ParamStore(path)
    store.set("MIS_TAKEOFF_ALT", 3.3)
    store.set("NAV_DLL_ACT", 2)
    reloaded = ParamStore(path)
    assert reloaded.load() == []
    assert list(reloaded) == list(store)
    assert reloaded.get("MIS_TAKEOFF_ALT") == f32(3.3)
    doc = json.loads(path.read_text())
    assert doc == {"format": "fcsim-params", "version": 1, "values": {"MIS_TAKEOFF_ALT": f32(3.3), "NAV_DLL_ACT": 2}}


def test_setting_the_default_again_removes_it_from_the_file(path: Path) -> None:
    store = ParamStore(path)
    store.set("NAV_DLL_ACT", 2)
    store.set("NAV_DLL_ACT", 0)
    assert json.loads(path.read_text())["values"] == {}


def test_atomic_write_leaves_no_temp_files(path: Path) -> None:
    store = ParamStore(path)
    for k in range(5):
        store.set("MPC_XY_CRUISE", 1.5 + k * 0.5)
    assert sorted(p.name for p in path.parent.iterdir()) == ["params.json"]


def test_missing_directory_is_created(tmp_path: Path) -> None:
    path = tmp_path / "not" / "yet" / "params.json"
    store = ParamStore(path)
    assert store.load() == []
    store.set("COM_OF_LOSS_T", 2.0)
    assert ParamStore(path).load() == [] and path.is_file()


def test_memory_only_store(tmp_path: Path) -> None:
    store = ParamStore(None)
    assert store.load() == []
    assert store.set("COM_OF_LOSS_T", 2.0) == 2.0
    assert list(tmp_path.iterdir()) == []


def test_fixed_read_only_value() -> None:
    assert ParamStore(None, fixed={"MAV_SYS_ID": 3}).get("MAV_SYS_ID") == 3
    with pytest.raises(ValueError, match="not read-only"):
        ParamStore(None, fixed={"MIS_TAKEOFF_ALT": 3.0})


def _doc(values: object) -> bytes:
    return json.dumps({"format": "fcsim-params", "version": 1, "values": values}).encode()


@pytest.mark.parametrize(
    ("content", "message"),
    [
        (b"\x00\xff\xfe garbage \x80", "not valid JSON"),
        (b'{"format": "fcsim-params", "version": 1, "values": {"MIS_TAKE', "not valid JSON"),
        (b"[1, 2, 3]", "not a fcsim-params version 1 file"),
        (b'{"format": "fcsim-params", "version": 2, "values": {}}', "not a fcsim-params version 1 file"),
        (_doc([1, 2]), "not a fcsim-params version 1 file"),
        (_doc({"MIS_TAKEOFF_ALT": "high"}), "expected a number, got str 'high'; using the default 2"),
        (_doc({"MIS_TAKEOFF_ALT": 500}), "out of range"),
        (_doc({"NAV_DLL_ACT": 4}), "not an option"),
        (b'{"format": "fcsim-params", "version": 1, "values": {"MIS_TAKEOFF_ALT": NaN}}', "NaN"),
        (_doc({"NO_SUCH_PARAM": 1}), "unknown parameter 'NO_SUCH_PARAM' dropped"),
        (_doc({"MAV_SYS_ID": 7}), "read-only parameter 'MAV_SYS_ID' dropped"),
    ],
)
def test_bad_file_gives_warnings_and_defaults(path: Path, content: bytes, message: str) -> None:
    path.write_bytes(content)
    store = ParamStore(path, fixed={"MAV_SYS_ID": 2})
    warnings = store.load()
    assert any(message in w for w in warnings), warnings
    assert any("moved to" in w for w in warnings), warnings
    assert list(store) == list(ParamStore(None, fixed={"MAV_SYS_ID": 2}))
    aside = list(path.parent.glob("params.json.corrupt-*"))
    assert len(aside) == 1 and aside[0].read_bytes() == content
    assert ParamStore(path).load() == []  # replaced by a clean file


def test_bad_entries_do_not_discard_good_ones(path: Path) -> None:
    path.write_bytes(_doc({"MIS_TAKEOFF_ALT": "high", "MPC_XY_CRUISE": 2.0, "BOGUS": 1}))
    store = ParamStore(path)
    assert len(store.load()) == 3
    assert store.get("MPC_XY_CRUISE") == 2.0
    reloaded = ParamStore(path)
    assert reloaded.load() == [] and reloaded.get("MPC_XY_CRUISE") == 2.0


def test_concurrent_sets_are_all_persisted(path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    real_fsync = param_file.os.fsync

    def slow_fsync(fd: int) -> None:  # widens the window between taking the values and replacing the file
        time.sleep(0.002)
        real_fsync(fd)

    monkeypatch.setattr(param_file.os, "fsync", slow_fsync)
    store = ParamStore(path)
    names = ["MIS_TAKEOFF_ALT", "RTL_RETURN_ALT", "MPC_XY_CRUISE", "MPC_Z_VEL_MAX_UP", "COM_OF_LOSS_T"]

    def worker(name: str) -> None:
        for k in range(15):
            store.set(name, 1.1 + 0.1 * k)
            store.get(name)

    threads = [threading.Thread(target=worker, args=(name,)) for name in names]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    reloaded = ParamStore(path)
    assert reloaded.load() == []
    assert list(reloaded) == list(store)
    assert all(store.get(name) == f32(1.1 + 0.1 * 14) for name in names)


def test_write_behind_set_does_not_wait_for_a_slow_disk(path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """The endpoint's mode: an fsync stuck behind other processes' writeback (seen: seconds) must not hold set();
    close() then writes the newest values."""
    real_fsync = param_file.os.fsync

    def stuck_fsync(fd: int) -> None:
        time.sleep(0.5)
        real_fsync(fd)

    monkeypatch.setattr(param_file.os, "fsync", stuck_fsync)
    errors: list[str] = []
    store = ParamStore(path)
    store.write_behind(errors.append)
    began = time.monotonic()
    for k in range(5):
        store.set("MPC_XY_CRUISE", 1.5 + 0.5 * k)
    store.set("NAV_DLL_ACT", 3)
    assert time.monotonic() - began < 0.2  # five saves would take 2.5 s
    assert store.close(10.0)
    reloaded = ParamStore(path)
    assert reloaded.load() == [] and list(reloaded) == list(store)
    assert reloaded.get("MPC_XY_CRUISE") == 3.5 and reloaded.get("NAV_DLL_ACT") == 3
    assert errors == []


def test_write_behind_reports_a_failed_save_and_keeps_the_value(path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    def refuse(*_: object) -> None:
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(param_file.os, "replace", refuse)
    errors: list[str] = []
    store = ParamStore(path)
    store.write_behind(errors.append)
    assert store.set("MPC_XY_CRUISE", 3.0) == 3.0
    assert store.close(5.0)
    assert store.get("MPC_XY_CRUISE") == 3.0 and not path.exists()
    assert len(errors) == 1 and "not saved" in errors[0] and "No space left" in errors[0]


def test_a_list_and_an_echo_say_while_they_are_going_out(tmp_path):
    """The endpoint rounds every POLL_S only while a list is streamed or an echo waits for the disk (idle it waits
    IDLE_POLL_S): both say so, and stop saying so once done."""
    from firmware_py.mavlink.link import mavlink
    from firmware_py.mavlink.param_protocol import DurableEchoes, ParamLists, handle_param_message

    store = ParamStore(tmp_path / "params.json")
    store.write_behind(on_error=lambda text: None)
    lists, echoes, sent = ParamLists(store), DurableEchoes(store), []
    assert not lists.streaming and not echoes.waiting
    request = mavlink.MAVLink_param_request_list_message(1, 1)
    assert handle_param_message(request, store, sent.append, print, lists, "peer", echoes)
    assert lists.streaming
    deadline = time.monotonic() + 10.0
    while lists.streaming and time.monotonic() < deadline:
        lists.tick()
        time.sleep(0.002)
    assert not lists.streaming and len(sent) == store.count
    spec = next(s for s in PARAMETERS if not s.read_only and s.type == mavlink.MAV_PARAM_TYPE_REAL32)
    set_it = mavlink.MAVLink_param_set_message(1, 1, spec.name.encode(), float(spec.default), spec.type)
    before = len(sent)
    handle_param_message(set_it, store, sent.append, print, lists, "peer", echoes)
    assert echoes.waiting == (len(sent) == before)  # waiting for the writer's thread, or already echoed
    while echoes.waiting and time.monotonic() < deadline:
        echoes.tick()
        time.sleep(0.002)
    assert not echoes.waiting and len(sent) == before + 1 and sent[-1].get_type() == "PARAM_VALUE"
    assert store.close()
