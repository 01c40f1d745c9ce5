"""The truth key fcsim/<instance>/truth: TRUTH wire frames, Simulator.truth_frame (the state without sensor noise),
the publisher that never waits for a receiver, and the physics process publishing it at 100 Hz of sim time.

Processes and zenoh sessions use instances 40..44 only (ports 7847..7896); the helpers come from test_sitl.
"""

from __future__ import annotations

import math
import re
import struct
import threading
import time

import numpy as np
import pytest
from conftest import HEADER, bad_variants, sensor_frame

from fcsim.physics.environment import TYPICAL_NOISE
from fcsim.physics.simulator import Simulator
from fcsim.runner import CONTROL_PERIOD_S
from firmware_py import wire
from firmware_py.airframe import load_airframe
from firmware_py.frames import TruthFrame
from firmware_py.transport import Inbox, LatestPublisher, key, open_session, publisher, zenoh_port

FIELDS = ("position_m", "velocity_m_s", "attitude", "angular_rate_rad_s", "specific_force_m_s2", "rotor_speed_rad_s")


def _truth_frame(seq: int = 5, position: tuple[float, float, float] = (1.0, -2.0, 3.0)) -> TruthFrame:
    return TruthFrame(seq, 0.01, np.array(position), np.array([0.5, 0.0, -0.25]), np.array([0.5, 0.5, 0.5, 0.5]),
                      np.array([0.01, -0.02, 0.03]), np.array([0.0, 0.1, 9.81]), np.array([400.0, 410.0, 0.0, 420.0]))


# --- wire ----------------------------------------------------------------------------------------------------------
def test_wire_truth_round_trip():
    frame = _truth_frame(seq=2**40 + 5)
    payload = wire.encode_truth(frame)
    assert len(payload) == HEADER + 21 * 8 and wire.kind_of(payload) is wire.Kind.TRUTH
    back = wire.decode_truth(payload)
    assert isinstance(back, TruthFrame) and back.seq == frame.seq and back.time_s == frame.time_s
    for name in FIELDS:
        got = getattr(back, name)
        assert np.array_equal(got, getattr(frame, name)), name
        assert got.flags.writeable, name  # an ordinary array (numba sees one array type)


def test_wire_truth_rejects_bad_frames_with_the_reason():
    good = wire.encode_truth(_truth_frame())
    non_finite = wire.encode_truth(_truth_frame(position=(0.0, math.nan, 0.0)))
    for payload, why in bad_variants(good, wire.Kind.TRUTH, non_finite):
        with pytest.raises(wire.WireError, match=re.escape(why)):
            wire.decode_truth(payload)
    with pytest.raises(wire.WireError, match="TRUTH: non-finite values"):
        wire.decode_truth(wire.encode_truth(_truth_frame(position=(math.inf, 0.0, 0.0))))
    # Same layout as SENSORS, but never taken for one, either way round.
    with pytest.raises(wire.WireError, match="expected a TRUTH frame, got kind 1"):
        wire.decode_truth(wire.encode_sensors(sensor_frame()))
    with pytest.raises(wire.WireError, match="expected a SENSORS frame, got kind 6"):
        wire.decode_sensors(good)
    with pytest.raises(wire.WireError, match="kind 99"):
        wire.decode_truth(good[:6] + struct.pack("<H", 99) + good[8:])


# --- Simulator.truth_frame -----------------------------------------------------------------------------------------
def _flying(seed: int = 3, noise=TYPICAL_NOISE) -> Simulator:
    """A simulator in hover with uneven thrust for a while: moving, turning, its rotors at different speeds."""
    airframe = load_airframe("mueller2014")
    sim = Simulator(airframe, seed=seed, noise=noise)
    sim.place_in_hover((1.0, 2.0, 3.0))
    sim.advance(airframe.weight_n / 4 * np.array([1.05, 0.95, 1.02, 0.99]), 0.1)
    return sim


def test_truth_frame_is_the_state_without_the_sensor_noise():
    sim = _flying()
    s = sim.state
    truth, sensors = sim.truth_frame(50), sim.sensor_frame(50)
    assert truth.seq == 50 and truth.time_s == sim.time_s == pytest.approx(0.1)
    assert np.array_equal(truth.position_m, s[0:3])
    assert np.array_equal(truth.velocity_m_s, s[3:6])
    assert np.array_equal(truth.angular_rate_rad_s, s[10:13])
    assert np.allclose(truth.attitude, s[6:10] / np.linalg.norm(s[6:10]), rtol=0, atol=1e-15)
    assert np.linalg.norm(truth.attitude) == pytest.approx(1.0, abs=1e-15)
    assert np.array_equal(truth.specific_force_m_s2, sim.specific_force_body())
    assert np.linalg.norm(truth.angular_rate_rad_s) > 0.01 and np.ptp(truth.rotor_speed_rad_s) > 1.0  # not trivial
    # The noisy sensors differ from the truth in every noisy reading; rotor speeds carry no noise.
    for name in FIELDS[:5]:
        assert not np.array_equal(getattr(sensors, name), getattr(truth, name)), name
    assert np.array_equal(sensors.rotor_speed_rad_s, truth.rotor_speed_rad_s)


def test_truth_frame_equals_the_sensor_frame_of_a_noise_free_simulator():
    from fcsim.physics.environment import NO_NOISE

    sim = _flying(noise=NO_NOISE)
    truth, sensors = sim.truth_frame(7), sim.sensor_frame(7)
    for name in FIELDS:
        assert np.array_equal(getattr(truth, name), getattr(sensors, name)), name


def test_truth_at_rest_on_the_ground_reads_plus_g_up():
    sim = Simulator(load_airframe("mueller2014"), noise=TYPICAL_NOISE)
    sim.advance(np.zeros(4), 0.5)
    truth = sim.truth_frame(250)
    assert np.allclose(truth.specific_force_m_s2, [0.0, 0.0, 9.81], atol=1e-9)
    assert np.allclose(truth.velocity_m_s, 0.0, atol=1e-12) and np.array_equal(truth.attitude, [1.0, 0.0, 0.0, 0.0])


def test_truth_frame_draws_no_random_numbers_and_changes_nothing():
    """A seeded noisy run is the same whether or not truth frames are taken at every tick."""
    plain, watched = _flying(seed=11), _flying(seed=11)
    cmd = np.full(4, plain.airframe.weight_n / 4)
    for k in range(100):
        watched.truth_frame(k)
        a, b = plain.sensor_frame(k), watched.sensor_frame(k)
        for name in FIELDS:
            assert np.array_equal(getattr(a, name), getattr(b, name)), (k, name)
        watched.truth_frame(k)
        plain.advance(cmd, CONTROL_PERIOD_S)
        watched.advance(cmd, CONTROL_PERIOD_S)
    assert np.array_equal(plain.state, watched.state)


# --- the publisher that never waits --------------------------------------------------------------------------------
def test_latest_publisher_never_waits_for_a_subscriber_that_stopped_reading(instances):
    """A plain put to a peer that stops reading blocks once the socket buffers fill (the low-latency transport
    ignores congestion control DROP); LatestPublisher.put returns at once, and the other keys keep flowing."""
    n = instances()
    ports = [zenoh_port(n, "physics"), zenoh_port(n, "fc"), zenoh_port(n, "physics") + 2]
    source = open_session([f"tcp/127.0.0.1:{ports[0]}"], [])
    stalled = open_session([f"tcp/127.0.0.1:{ports[1]}"], [f"tcp/127.0.0.1:{ports[0]}"])
    healthy = open_session([f"tcp/127.0.0.1:{ports[2]}"], [f"tcp/127.0.0.1:{ports[0]}"])
    release = threading.Event()
    got_truth: list[int] = []
    truth: LatestPublisher | None = None

    def stall(sample) -> None:  # zenoh's receive thread of that session stops here: nothing more is read
        got_truth.append(len(sample.payload.to_bytes()))
        release.wait(60.0)

    try:
        stalled.declare_subscriber(key(n, "truth"), stall)
        sensors = Inbox(healthy, key(n, "sensors"))
        truth = LatestPublisher(source, key(n, "truth"))
        put_sensors = publisher(source, key(n, "sensors"))
        time.sleep(1.0)  # the subscriptions reach the source
        payload = wire.encode_truth(_truth_frame()) * 20  # 3.7 kB: fill the socket buffers in a few thousand puts
        worst = 0.0
        for i in range(20000):
            started = time.perf_counter()
            truth.put(payload)
            worst = max(worst, time.perf_counter() - started)
            if i % 100 == 0:
                put_sensors(wire.encode_sensors(sensor_frame(seq=i)))
        time.sleep(0.2)
        seqs = [wire.decode_sensors(p).seq for p in sensors.drain()]
        print(f"\n20000 puts to a stalled subscriber: worst put {worst * 1e6:.0f} us, {truth.dropped} replaced")
        assert worst < 0.05, f"a put waited {worst:.3f} s"
        assert truth.dropped > 0  # the thread was stuck: newer payloads replaced the pending one
        assert seqs == list(range(0, 20000, 100)), "the other key stopped flowing"
        assert got_truth
    finally:
        release.set()
        if truth is not None:
            truth.close()
        for s in (healthy, stalled, source):
            s.close()
