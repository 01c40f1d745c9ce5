"""Mission protocol, vehicle side: upload, download, clear, set current (in memory: message objects, fake clock)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink

from firmware_py.mavlink.geo import DEFAULT_HOME, Home, world_from_global
from firmware_py.mavlink.mission import MissionProtocol
from firmware_py.mavlink.mission_items import MissionKind
from firmware_py.mavlink.mission_upload import MAX_RETRIES, RETRY_INTERVAL_S

GCS = ("127.0.0.1", 14550)  # opaque peer objects, as the endpoint would pass them
API = ("127.0.0.1", 14540)
GCS_ID = (255, 190)
API_ID = (245, 0)
REL_INT = mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
NAN = math.nan


class FakeClock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


class Vehicle:
    """A MissionProtocol with captured replies; `feed` sends a message as a client would (packed and decoded)."""

    def __init__(self, home: Home = DEFAULT_HOME, **kwargs) -> None:
        self.clock = FakeClock()
        self.sent: list[tuple[mavlink.MAVLink_message, object]] = []  # since the last `replies()`
        self.peers: list[object] = []  # every reply's peer
        self.current_calls: list[int] = []
        self.protocol = MissionProtocol(
            lambda: home, self._send, self.clock,
            on_set_current=self.current_calls.append, **kwargs,
        )  # fmt: skip

    def _send(self, msg: mavlink.MAVLink_message, peer: object) -> None:
        self.sent.append((msg, peer))
        self.peers.append(peer)

    def feed(self, msg: mavlink.MAVLink_message, peer: object = GCS, ids: tuple[int, int] = GCS_ID) -> bool:
        mav = mavlink.MAVLink(None, srcSystem=ids[0], srcComponent=ids[1])
        wire = mav.decode(bytearray(msg.pack(mav)))
        return self.protocol.handle(wire, peer)

    def replies(self) -> list[mavlink.MAVLink_message]:
        out = [msg for msg, _ in self.sent]
        self.sent.clear()
        return out

    def wait(self, seconds: float, step: float = 0.01) -> None:
        for _ in range(round(seconds / step)):
            self.clock.t += step
            self.protocol.tick()


def wp(
    seq: int,
    lat: float,
    lon: float,
    alt: float,
    command: int = mavlink.MAV_CMD_NAV_WAYPOINT,
    frame: int = REL_INT,
    params: tuple[float, float, float, float] = (0.0, 0.0, 0.0, NAN),
    current: int = 0,
) -> mavlink.MAVLink_message:
    """MISSION_ITEM_INT (lat/lon in degrees, converted to 1e-7 deg)."""
    return mavlink.MAVLink_mission_item_int_message(
        1, 1, seq, frame, command, current, 1, *params, round(lat * 1e7), round(lon * 1e7), alt
    )


H = DEFAULT_HOME
FOUR_ITEMS = [
    wp(0, H.lat_deg, H.lon_deg, 5.0, mavlink.MAV_CMD_NAV_TAKEOFF),
    wp(1, H.lat_deg + 0.0004, H.lon_deg, 10.0, params=(2.0, 0.5, 0.0, 90.0)),
    wp(2, H.lat_deg + 0.0004, H.lon_deg + 0.0005, 12.5),
    wp(3, H.lat_deg, H.lon_deg + 0.0005, 0.0, mavlink.MAV_CMD_NAV_LAND),
]


def count(n: int, mission_type: int = mavlink.MAV_MISSION_TYPE_MISSION) -> mavlink.MAVLink_message:
    return mavlink.MAVLink_mission_count_message(1, 1, n, mission_type)


def upload(vehicle: Vehicle, items: list[mavlink.MAVLink_message]) -> list[mavlink.MAVLink_message]:
    """Run a full upload answering each request; returns every reply."""
    vehicle.feed(count(len(items)))
    replies = vehicle.replies()
    for item in items:
        vehicle.feed(item)
        replies += vehicle.replies()
    return replies


def assert_ack(msg: mavlink.MAVLink_message, result: int, mission_type: int = mavlink.MAV_MISSION_TYPE_MISSION) -> None:
    assert msg.get_type() == "MISSION_ACK"
    assert (msg.type, msg.mission_type, msg.target_system, msg.target_component) == (result, mission_type, *GCS_ID)


def same(a: float, b: float) -> bool:
    return a == b or (math.isnan(a) and math.isnan(b))


def test_upload_requests_each_item_then_acks_and_stores_world_positions() -> None:
    vehicle = Vehicle()
    replies = upload(vehicle, FOUR_ITEMS)
    assert [m.get_type() for m in replies] == ["MISSION_REQUEST_INT"] * 4 + ["MISSION_ACK"]
    assert [m.seq for m in replies[:4]] == [0, 1, 2, 3]
    assert all((m.target_system, m.target_component) == GCS_ID for m in replies)
    assert vehicle.peers == [GCS] * 5
    assert_ack(replies[-1], mavlink.MAV_MISSION_ACCEPTED)

    mission = vehicle.protocol.mission
    assert [item.kind for item in mission] == [
        MissionKind.TAKEOFF, MissionKind.WAYPOINT, MissionKind.WAYPOINT, MissionKind.LAND
    ]  # fmt: skip
    for item, msg in zip(mission, FOUR_ITEMS, strict=True):
        expected = world_from_global(H, msg.x * 1e-7, msg.y * 1e-7, msg.z, relative=True)
        np.testing.assert_allclose(item.xyz, expected, atol=1e-6)
    np.testing.assert_allclose(mission[1].xyz, [44.5, 0.0, 10.0], atol=0.1)  # 0.0004 deg north, 10 m up
    assert mission[2].xyz[1] == pytest.approx(-37.7, abs=0.1)  # east is -y
    assert (mission[1].hold_time_s, mission[1].acceptance_radius_m, mission[1].yaw_deg) == (2.0, 0.5, 90.0)
    assert math.isnan(mission[2].yaw_deg) and math.isnan(mission[2].acceptance_radius_m)
    assert (vehicle.protocol.version, vehicle.protocol.current) == (1, 0)


def test_download_returns_the_uploaded_items() -> None:
    vehicle = Vehicle()
    upload(vehicle, FOUR_ITEMS)
    vehicle.feed(mavlink.MAVLink_mission_request_list_message(1, 1))
    (reply,) = vehicle.replies()
    assert (reply.get_type(), reply.count, reply.target_system) == ("MISSION_COUNT", 4, 255)
    for sent in FOUR_ITEMS:
        vehicle.feed(mavlink.MAVLink_mission_request_int_message(1, 1, sent.seq))
        (got,) = vehicle.replies()
        assert got.get_type() == "MISSION_ITEM_INT"
        for name in ("seq", "frame", "command", "autocontinue", "x", "y", "z", "mission_type"):
            assert getattr(got, name) == getattr(sent, name), name
        assert all(same(getattr(got, f"param{i}"), getattr(sent, f"param{i}")) for i in range(1, 5))
        assert got.current == (sent.seq == 0)
    vehicle.feed(mavlink.MAVLink_mission_ack_message(1, 1, mavlink.MAV_MISSION_ACCEPTED))
    vehicle.feed(mavlink.MAVLink_mission_request_int_message(1, 1, 9))
    assert_ack(vehicle.replies()[0], mavlink.MAV_MISSION_INVALID_SEQUENCE)


def test_download_serves_the_snapshot_taken_at_request_list() -> None:
    vehicle = Vehicle()
    upload(vehicle, FOUR_ITEMS)
    vehicle.feed(mavlink.MAVLink_mission_request_list_message(1, 1))
    upload(vehicle, FOUR_ITEMS[:1])  # another mission arrives during the download
    vehicle.feed(mavlink.MAVLink_mission_request_int_message(1, 1, 3))
    (got,) = vehicle.replies()
    assert (got.get_type(), got.command) == ("MISSION_ITEM_INT", mavlink.MAV_CMD_NAV_LAND)


def test_lost_item_is_requested_again_after_the_retry_interval() -> None:
    vehicle = Vehicle()
    vehicle.feed(count(2))
    assert [m.seq for m in vehicle.replies()] == [0]
    vehicle.wait(RETRY_INTERVAL_S - 0.02)
    assert vehicle.replies() == []
    vehicle.wait(0.03)
    (again,) = vehicle.replies()
    assert (again.get_type(), again.seq) == ("MISSION_REQUEST_INT", 0)
    vehicle.feed(FOUR_ITEMS[0])
    assert [m.seq for m in vehicle.replies()] == [1]
    vehicle.feed(FOUR_ITEMS[0])  # duplicate of an old item: ask for the expected one
    assert [(m.get_type(), m.seq) for m in vehicle.replies()] == [("MISSION_REQUEST_INT", 1)]
    vehicle.feed(FOUR_ITEMS[1])
    assert_ack(vehicle.replies()[-1], mavlink.MAV_MISSION_ACCEPTED)
    assert len(vehicle.protocol.mission) == 2


def test_upload_that_times_out_is_cancelled_and_the_old_mission_kept() -> None:
    vehicle = Vehicle()
    upload(vehicle, FOUR_ITEMS)
    vehicle.feed(count(3))
    vehicle.feed(FOUR_ITEMS[0])
    vehicle.replies()
    vehicle.wait(RETRY_INTERVAL_S * (MAX_RETRIES + 1) - 0.02)
    assert [(m.get_type(), m.seq) for m in vehicle.replies()] == [("MISSION_REQUEST_INT", 1)] * MAX_RETRIES
    vehicle.wait(0.03)
    (ack,) = vehicle.replies()
    assert_ack(ack, mavlink.MAV_MISSION_OPERATION_CANCELLED)
    vehicle.wait(1.0)
    assert vehicle.replies() == []
    assert (len(vehicle.protocol.mission), vehicle.protocol.version, vehicle.protocol.uploading) == (4, 1, False)


@pytest.mark.parametrize(
    ("bad_item", "result"),
    [
        (wp(1, H.lat_deg, H.lon_deg, 5.0, frame=mavlink.MAV_FRAME_BODY_FRD), mavlink.MAV_MISSION_UNSUPPORTED_FRAME),
        (wp(1, H.lat_deg, H.lon_deg, 5.0, frame=mavlink.MAV_FRAME_MISSION), mavlink.MAV_MISSION_UNSUPPORTED_FRAME),
        (wp(1, H.lat_deg, H.lon_deg, 5.0, command=mavlink.MAV_CMD_DO_SET_SERVO), mavlink.MAV_MISSION_UNSUPPORTED),
        (wp(1, H.lat_deg, H.lon_deg, math.inf), mavlink.MAV_MISSION_INVALID_PARAM7),
        (wp(1, H.lat_deg, H.lon_deg, 5.0, params=(-1.0, 0, 0, 0)), mavlink.MAV_MISSION_INVALID_PARAM1),
        (wp(1, H.lat_deg, H.lon_deg, 5.0, params=(0, math.inf, 0, 0)), mavlink.MAV_MISSION_INVALID_PARAM2),
        (wp(1, 0.0, 0.0, 5.0), mavlink.MAV_MISSION_INVALID_PARAM5_X),  # a waypoint 5000 km away
        (wp(1, H.lat_deg, H.lon_deg, 5.0, mavlink.MAV_CMD_NAV_LOITER_TIME, params=(NAN, 0, 0, 0)),
         mavlink.MAV_MISSION_INVALID_PARAM1),
        (wp(1, 0, 0, 0, mavlink.MAV_CMD_DO_CHANGE_SPEED, mavlink.MAV_FRAME_MISSION, (1, NAN, -1, 0)),
         mavlink.MAV_MISSION_INVALID_PARAM2),
        (mavlink.MAVLink_mission_item_message(1, 1, 1, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT,
         mavlink.MAV_CMD_NAV_WAYPOINT, 0, 1, 0, 0, 0, 0, NAN, H.lon_deg, 5.0), mavlink.MAV_MISSION_INVALID_PARAM5_X),
    ],
)  # fmt: skip
def test_rejected_item_acks_its_reason_and_keeps_the_old_mission(
    bad_item: mavlink.MAVLink_message, result: int
) -> None:
    vehicle = Vehicle()
    upload(vehicle, FOUR_ITEMS)
    replies = upload(vehicle, [FOUR_ITEMS[0], bad_item, FOUR_ITEMS[2]])
    assert [m.get_type() for m in replies[:3]] == ["MISSION_REQUEST_INT", "MISSION_REQUEST_INT", "MISSION_ACK"]
    assert_ack(replies[2], result)
    assert (len(vehicle.protocol.mission), vehicle.protocol.version, vehicle.protocol.uploading) == (4, 1, False)
    assert vehicle.protocol.mission[3].kind is MissionKind.LAND


def test_clear_all() -> None:
    vehicle = Vehicle()
    upload(vehicle, FOUR_ITEMS)
    assert vehicle.feed(mavlink.MAVLink_mission_clear_all_message(1, 1))
    assert_ack(vehicle.replies()[0], mavlink.MAV_MISSION_ACCEPTED)
    assert (vehicle.protocol.mission, vehicle.protocol.version) == ((), 2)
    vehicle.feed(mavlink.MAVLink_mission_request_list_message(1, 1))
    assert vehicle.replies()[0].count == 0


def test_count_zero_clears() -> None:
    vehicle = Vehicle()
    upload(vehicle, FOUR_ITEMS)
    vehicle.feed(count(0))
    assert_ack(vehicle.replies()[0], mavlink.MAV_MISSION_ACCEPTED)
    assert (vehicle.protocol.mission, vehicle.protocol.version) == ((), 2)


def test_legacy_mission_item_is_accepted_and_answered_in_kind() -> None:
    vehicle = Vehicle()
    lat, lon = H.lat_deg + 0.0002, H.lon_deg - 0.0003

    def legacy(seq: int, command: int, frame: int, alt: float) -> mavlink.MAVLink_message:
        return mavlink.MAVLink_mission_item_message(1, 1, seq, frame, command, 0, 1, 0, 0, 0, NAN, lat, lon, alt)

    replies = upload(vehicle, [
        legacy(0, mavlink.MAV_CMD_NAV_WAYPOINT, mavlink.MAV_FRAME_GLOBAL, H.alt_m_amsl + 7.0),
        legacy(1, mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH, mavlink.MAV_FRAME_MISSION, 0.0),
    ])  # fmt: skip
    assert [m.get_type() for m in replies] == ["MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"]
    assert_ack(replies[-1], mavlink.MAV_MISSION_ACCEPTED)
    waypoint, rtl = vehicle.protocol.mission
    lat32, lon32 = np.float32(lat), np.float32(lon)  # MISSION_ITEM carries float32 degrees
    np.testing.assert_allclose(waypoint.xyz, world_from_global(H, lat32, lon32, H.alt_m_amsl + 7, False), atol=1e-6)
    assert (rtl.kind, rtl.position) == (MissionKind.RETURN_TO_LAUNCH, None)
    vehicle.feed(mavlink.MAVLink_mission_request_message(1, 1, 0))
    (got,) = vehicle.replies()
    assert (got.get_type(), got.frame, np.float32(got.x), np.float32(got.y)) == ("MISSION_ITEM", 0, lat32, lon32)
    assert got.z == pytest.approx(H.alt_m_amsl + 7.0)


def test_local_ned_takeoff_without_position_and_change_speed() -> None:
    vehicle = Vehicle()
    items = [
        wp(0, 0, 0, 3.0, mavlink.MAV_CMD_NAV_TAKEOFF),  # lat = lon = 0: take off where it stands
        mavlink.MAVLink_mission_item_int_message(
            1, 1, 1, mavlink.MAV_FRAME_LOCAL_NED, mavlink.MAV_CMD_NAV_WAYPOINT, 0, 1, 0, 0, 0, 0, 10_000, -20_000, -5.0
        ),  # 1 m north, 2 m west, 5 m up (x, y in 1e-4 m)
        wp(2, 0, 0, 0, mavlink.MAV_CMD_DO_CHANGE_SPEED, mavlink.MAV_FRAME_MISSION, (1.0, 3.5, -1.0, 0.0)),
    ]
    assert_ack(upload(vehicle, items)[-1], mavlink.MAV_MISSION_ACCEPTED)
    takeoff, local, speed = vehicle.protocol.mission
    assert math.isnan(takeoff.position[0]) and math.isnan(takeoff.position[1]) and takeoff.position[2] == 3.0
    np.testing.assert_allclose(local.xyz, [1.0, 2.0, 5.0])
    assert (speed.kind, speed.speed_m_s, speed.position) == (MissionKind.CHANGE_SPEED, 3.5, None)
    for sent in items:
        vehicle.feed(mavlink.MAVLink_mission_request_int_message(1, 1, sent.seq))
        (got,) = vehicle.replies()
        assert (got.frame, got.x, got.y, got.z) == (sent.frame, sent.x, sent.y, sent.z)


def test_set_current() -> None:
    vehicle = Vehicle()
    upload(vehicle, FOUR_ITEMS)
    assert vehicle.feed(mavlink.MAVLink_mission_set_current_message(1, 1, 2))
    (reply,) = vehicle.replies()
    assert (reply.get_type(), reply.seq, reply.total) == ("MISSION_CURRENT", 2, 4)
    assert (vehicle.protocol.current, vehicle.current_calls, vehicle.protocol.version) == (2, [2], 1)
    vehicle.feed(mavlink.MAVLink_mission_set_current_message(1, 1, 4))
    (reply,) = vehicle.replies()
    assert (reply.get_type(), reply.severity) == ("STATUSTEXT", mavlink.MAV_SEVERITY_CRITICAL)
    assert (vehicle.protocol.current, vehicle.current_calls) == (2, [2])
    vehicle.feed(mavlink.MAVLink_mission_request_int_message(1, 1, 2))
    assert vehicle.replies()[0].current == 1


def test_item_flagged_current_becomes_current() -> None:
    vehicle = Vehicle()
    items = list(FOUR_ITEMS)
    items[1] = wp(1, H.lat_deg + 0.0004, H.lon_deg, 10.0, current=1)
    upload(vehicle, items)
    assert vehicle.protocol.current == 1


def test_second_uploader_is_refused_while_busy() -> None:
    vehicle = Vehicle()
    vehicle.feed(count(2))
    vehicle.replies()
    vehicle.feed(count(1), peer=API, ids=API_ID)
    ((ack, peer),) = vehicle.sent
    assert (ack.type, ack.target_system, peer) == (mavlink.MAV_MISSION_ERROR, API_ID[0], API)
    vehicle.replies()
    vehicle.feed(FOUR_ITEMS[0])
    vehicle.feed(FOUR_ITEMS[1])
    assert_ack(vehicle.replies()[-1], mavlink.MAV_MISSION_ACCEPTED)


def test_lost_final_ack_is_sent_again() -> None:
    vehicle = Vehicle()
    upload(vehicle, FOUR_ITEMS)
    vehicle.feed(FOUR_ITEMS[3])
    assert_ack(vehicle.replies()[0], mavlink.MAV_MISSION_ACCEPTED)
    assert vehicle.protocol.version == 1


def test_client_wanting_legacy_requests_gets_them() -> None:
    vehicle = Vehicle()
    vehicle.feed(count(1))
    vehicle.replies()
    vehicle.feed(mavlink.MAVLink_mission_ack_message(1, 1, mavlink.MAV_MISSION_UNSUPPORTED))
    assert [(m.get_type(), m.seq) for m in vehicle.replies()] == [("MISSION_REQUEST", 0)]


def test_client_cancel_keeps_the_old_mission() -> None:
    vehicle = Vehicle()
    upload(vehicle, FOUR_ITEMS)
    vehicle.feed(count(2))
    vehicle.feed(mavlink.MAVLink_mission_ack_message(1, 1, mavlink.MAV_MISSION_OPERATION_CANCELLED))
    assert (vehicle.protocol.uploading, len(vehicle.protocol.mission)) == (False, 4)


def test_fence_and_rally_look_empty() -> None:
    vehicle = Vehicle()
    fence, rally = mavlink.MAV_MISSION_TYPE_FENCE, mavlink.MAV_MISSION_TYPE_RALLY
    vehicle.feed(mavlink.MAVLink_mission_request_list_message(1, 1, fence))
    (reply,) = vehicle.replies()
    assert (reply.get_type(), reply.count, reply.mission_type) == ("MISSION_COUNT", 0, fence)
    vehicle.feed(count(0, rally))
    assert_ack(vehicle.replies()[0], mavlink.MAV_MISSION_ACCEPTED, rally)
    vehicle.feed(mavlink.MAVLink_mission_clear_all_message(1, 1, fence))
    assert_ack(vehicle.replies()[0], mavlink.MAV_MISSION_ACCEPTED, fence)
    vehicle.feed(count(3, fence))
    assert_ack(vehicle.replies()[0], mavlink.MAV_MISSION_UNSUPPORTED, fence)


def test_clear_all_types_clears_the_mission() -> None:
    vehicle = Vehicle()
    upload(vehicle, FOUR_ITEMS)
    vehicle.feed(mavlink.MAVLink_mission_clear_all_message(1, 1, mavlink.MAV_MISSION_TYPE_ALL))
    assert_ack(vehicle.replies()[0], mavlink.MAV_MISSION_ACCEPTED, mavlink.MAV_MISSION_TYPE_ALL)
    assert vehicle.protocol.mission == ()


def test_other_messages_and_other_targets_are_not_consumed() -> None:
    vehicle = Vehicle(system_id=1)
    heartbeat = mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3)
    assert not vehicle.feed(heartbeat)
    assert not vehicle.feed(mavlink.MAVLink_mission_request_list_message(2, 1))  # another vehicle's
    assert vehicle.feed(mavlink.MAVLink_mission_request_list_message(1, 190))  # MAV_COMP_ID_MISSIONPLANNER
    assert vehicle.feed(mavlink.MAVLink_mission_request_list_message(0, 0))  # broadcast
    assert len(vehicle.replies()) == 2


def test_too_many_items_is_no_space() -> None:
    vehicle = Vehicle(max_items=3)
    vehicle.feed(count(4))
    assert_ack(vehicle.replies()[0], mavlink.MAV_MISSION_NO_SPACE)
