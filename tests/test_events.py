"""Typed events: a detected rotor loss flown in-process reports its kind, rotors and severity as data, and the
flight log keeps them through its files."""

from __future__ import annotations

from dataclasses import replace

import pytest

from fcsim.flightlog import FlightLog, WorldEvent
from fcsim.runner import run_scenario
from fcsim.scenarios import Failure, hover_loss
from firmware_py.events import Event, EventKind, Severity, mask_rotors, rotor_mask


@pytest.fixture(scope="module")
def detected_loss():
    """Hover, rotor 2 lost at 1 s and not announced: the failure detector must find it (4 s of flight)."""
    base = hover_loss((2,))
    scenario = replace(base, name="hover-loss-2-detected", duration_s=4.0, actions=(Failure(1.0, (2,), False),))
    return run_scenario(scenario)


def test_a_detected_loss_is_reported_as_typed_events(detected_loss):
    log = detected_loss.log
    injected = log.events_of(WorldEvent.FAILURE_INJECTED)
    detected = log.events_of(EventKind.FAILURE_DETECTED)
    lost = log.events_of(EventKind.ROTOR_LOST)
    assert [e.rotors for e in injected] == [frozenset({2})]
    assert [e.rotors for e in detected] == [frozenset({2})], [(e.time_s, e.text) for e in log.events]
    assert [e.rotors for e in lost] == [frozenset({2})]
    latency = detected[0].time_s - injected[0].time_s
    assert 0.0 < latency <= 0.05, latency
    assert lost[0].time_s == detected[0].time_s
    assert [e.kind for e in log.events_of(EventKind.PHASE)] == [EventKind.PHASE, EventKind.PHASE]


def test_event_kinds_survive_the_log_files(detected_loss, tmp_path):
    log = detected_loss.log
    log.save(tmp_path / "flight.npz")
    log.write_csv(tmp_path / "flight.csv")
    for back in (FlightLog.load(tmp_path / "flight.npz"), FlightLog.read_csv(tmp_path / "flight.csv")):
        assert [(e.time_s, e.kind, e.text, e.rotors) for e in back.events] == [
            (e.time_s, e.kind, e.text, e.rotors) for e in log.events]


def test_severity_and_codes_are_data():
    assert Event(0.0, EventKind.ROTOR_LOST, "rotor 4 lost").severity is Severity.CRITICAL
    assert Event(0.0, EventKind.MODE, "mode: holding position").severity is Severity.INFO
    assert int(Severity.CRITICAL) == 2 and int(Severity.INFO) == 6  # MAVLink's MAV_SEVERITY values
    codes = [k.code for k in EventKind]
    assert len(set(codes)) == len(codes) and all(0 < c < 256 for c in codes)
    assert all(EventKind.from_code(k.code) is k for k in EventKind)
    with pytest.raises(ValueError, match="no event kind has code 0"):
        EventKind.from_code(0)
    assert mask_rotors(rotor_mask({1, 3})) == frozenset({1, 3}) and rotor_mask({4}) == 0b1000
    with pytest.raises(ValueError, match="rotor must be 1..4"):
        rotor_mask({5})
