"""The relay between the flight-controller process and its MAVLink endpoint process (firmware_py.mavlink.relay),
both ends in this process over a real socket pair."""

from __future__ import annotations

import dataclasses
import pickle
import time

import numpy as np
import pytest

from firmware_py.commander import FlightMode, LandedState
from firmware_py.control.phase import Phase
from firmware_py.frames import ActuatorFrame, SensorFrame, TruthFrame
from firmware_py.mavlink import relay
from firmware_py.mavlink.bridge import Request, VehicleState
from firmware_py.mavlink.commands import ACK_DEADLINE_S
from firmware_py.mavlink.params import ParamStore
from firmware_py.mavlink.px4_modes import Px4Mode
from firmware_py.mavlink.relay import Channel, ControlBridge, EndpointBridge, RelayClosed
from firmware_py.supervisor import Configuration


def state(time_s: float) -> VehicleState:
    z3 = np.zeros(3)
    sensor = SensorFrame(int(time_s * 500), time_s, z3, z3, np.array([1.0, 0, 0, 0]), z3, z3, np.zeros(4))
    act = ActuatorFrame(sensor.seq, np.zeros(4), False, False, 0, 0, z3, z3)
    return VehicleState(sensor, act, FlightMode.IDLE, LandedState.ON_GROUND, Configuration.NOMINAL, Phase.NOMINAL,
                        frozenset(), z3, 0.1, z3, 0, True, "", 5.0, Px4Mode.LOITER)


@pytest.fixture
def pair():
    fc_sock, ep_sock = Channel.pair()
    params = ParamStore()
    control = ControlBridge(Channel(fc_sock), params.set)
    endpoint = EndpointBridge(Channel(ep_sock))
    yield control, endpoint, params
    for ch in (control.channel, endpoint.channel):
        if not ch.closed:
            ch.close()


def settle() -> None:
    time.sleep(0.01)  # a local socket pair delivers at once; this only makes the test robust to scheduling


def test_a_command_is_carried_out_and_answered(pair):
    control, endpoint, _ = pair
    answers = []
    endpoint.post(Request("arm", (False,), lambda result, text: answers.append((result, text))))
    endpoint.flush()
    settle()
    [request] = control.take_requests()
    assert (request.verb, request.args) == ("arm", (False,))
    request.reply(1, "Arming denied: not on the ground")
    settle()
    endpoint.pump()
    assert answers == [(1, "Arming denied: not on the ground")]


def test_a_request_older_than_the_ack_deadline_is_not_carried_out(pair):
    control, endpoint, _ = pair
    answers = []
    endpoint.post(Request("land", (), lambda r, t: answers.append(r), time.monotonic() - ACK_DEADLINE_S - 0.1))
    endpoint.flush()
    settle()
    assert control.take_requests() == []  # the endpoint has answered TEMPORARILY_REJECTED itself
    settle()
    endpoint.pump()  # the loop's note that it dropped it lets the endpoint forget the request
    assert endpoint._replies == {}


def test_setpoints_of_one_poll_are_coalesced_and_sent_before_the_next_command(pair):
    control, endpoint, _ = pair
    for x in range(5):
        endpoint.post(Request("setpoint", (np.array([x, 0.0, 1.0]), None)))
    endpoint.post(Request("set_mode", (Px4Mode.OFFBOARD,), lambda r, t: None))
    endpoint.post(Request("setpoint", (np.array([9.0, 0.0, 1.0]), None)))
    endpoint.flush()
    settle()
    requests = control.take_requests()
    assert [r.verb for r in requests] == ["setpoint", "set_mode", "setpoint"]
    assert requests[0].args[0][0] == 4 and requests[2].args[0][0] == 9
    assert control.watch.last_setpoint_wall_s == requests[2].posted_wall_s  # the offboard-loss clock


def test_the_state_is_sent_when_due_in_sim_time_and_only_the_newest_is_read(pair):
    control, endpoint, _ = pair
    endpoint.set_state_period(0.01)
    settle()
    control.take_requests()
    assert control.state_period_s == 0.01
    sent = 0
    for k in range(50):  # 0.1 s of 2 ms ticks
        control.state = state(k * 0.002)
        before = control._state_due_s
        control.exchange(k * 0.002)
        sent += control._state_due_s != before
    assert sent == 10
    settle()
    endpoint.pump()
    assert endpoint.state is not None and endpoint.state.time_s == pytest.approx(0.09)


def assert_same(a: object, b: object) -> None:
    """Equal field by field, recursively; arrays of the same dtype, shape and bytes, and writable."""
    assert type(a) is type(b), (a, b)
    if dataclasses.is_dataclass(a):
        for f in dataclasses.fields(a):
            assert_same(getattr(a, f.name), getattr(b, f.name))
    elif isinstance(a, np.ndarray):
        assert (a.dtype, a.shape, a.tobytes()) == (b.dtype, b.shape, b.tobytes()) and b.flags.writeable, (a, b)
    else:
        assert a == b, (a, b)


@pytest.mark.parametrize("with_truth", [False, True])
def test_a_vehicle_state_crosses_bit_for_bit(with_truth: bool):
    """VehicleState pickles as one buffer of its arrays' values (bridge.py): every field comes back the same, to the
    bit, with and without the physics' ground truth."""
    rng = np.random.default_rng(3)
    arrays = lambda *sizes: [rng.normal(size=n) for n in sizes]  # noqa: E731
    sensor = SensorFrame(1234, 2.468, *arrays(3, 3, 4, 3, 3, 4))
    act = ActuatorFrame(1234, *arrays(4), True, True, FlightMode.HOLD.code, int(Configuration.ONE_ROTOR_LOST),
                        *arrays(3, 3, 4))
    truth = TruthFrame(1233, 2.466, *arrays(3, 3, 4, 3, 3, 4)) if with_truth else None
    original = VehicleState(sensor, act, FlightMode.HOLD, LandedState.IN_AIR, Configuration.ONE_ROTOR_LOST,
                            Phase.REDUCED, frozenset({4}), *arrays(3), 0.1, *arrays(3), 2, False,
                            "rotor 4 lost", 3.8, Px4Mode.LOITER, truth, (1.0, 0.9, 1.0, 0.0), (0.0, 0.01, 0.0, 0.0))
    assert_same(original, pickle.loads(pickle.dumps(original, protocol=pickle.HIGHEST_PROTOCOL)))


def test_events_reached_items_parameters_and_link_times_cross(pair):
    control, endpoint, params = pair
    control.events.put((2, "rotor 4 lost"))
    control.reached.put(3)
    control.exchange(0.0)
    endpoint.watch.last_gcs_heartbeat_wall_s = 123.0
    endpoint.channel.send(("params", {"NAV_DLL_ACT": 3}))
    endpoint.flush()
    settle()
    endpoint.pump()
    control.take_requests()
    assert endpoint.take_events() == [(2, "rotor 4 lost")] and endpoint.take_reached() == [3]
    assert params.get("NAV_DLL_ACT") == 3 and control.watch.last_gcs_heartbeat_wall_s == 123.0


def test_a_peer_that_does_not_read_never_blocks_the_writer(pair, monkeypatch):
    control, endpoint, _ = pair
    monkeypatch.setattr(relay, "MAX_BACKLOG", 100)
    big = "x" * 60_000
    began = time.monotonic()
    for k in range(400):  # ~24 MB: far more than the socket buffers hold
        control.channel.send(("event", 6, f"{k} {big}"))
        control.state = state(k * 0.01)
        control.exchange(k * 0.01)
    assert time.monotonic() - began < 5.0
    assert control.channel.dropped > 0 and len(control.channel._backlog) <= 101
    assert sum(d[:1] == relay.STATE_TAG for d in control.channel._backlog) <= 1  # a waiting state is replaced


def test_the_end_of_the_other_process_is_seen(pair):
    control, endpoint, _ = pair
    endpoint.channel.close()
    with pytest.raises(RelayClosed):
        control.take_requests()
    control.exchange(0.0)  # sending to a closed peer is not an error (the receive side reports it)
