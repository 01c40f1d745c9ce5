"""Every motor failure type over MAVLink (pymavlink, one instance): injected in hover at 2 m, named in STATUSTEXT,
flown through without a crash; a partial loss estimated in telemetry (NAMED_VALUE_FLOAT LAMHATn); an intermittent
motor found and stopped. Units other than the motor stay UNSUPPORTED."""

from __future__ import annotations

import math

from fcsim.testing import start_sitl
from gcs_scripts.client import M, connect

WATCH_S = 3.0  # vehicle seconds each fault is flown
RECOVER_S = 2.0


def watch(v, seconds: float) -> tuple[float, float]:
    """(lowest height m, farthest horizontal distance m from where it was) over the next `seconds` of vehicle
    time."""
    start = v.position_ned()
    lowest, farthest = v.height_m, 0.0
    end = v.time_s + seconds
    while v.time_s < end:
        v.pump(0.05)
        north, east, _ = v.position_ned()
        lowest = min(lowest, v.height_m)
        farthest = max(farthest, math.hypot(north - start[0], east - start[1]))
    return lowest, farthest


def said(v, *words: str) -> bool:
    return any(all(w in text for w in words) for _, _, text in v.statustexts)


def test_every_motor_failure_type_is_simulated_named_and_flown_through() -> None:
    with start_sitl(speed="2") as sitl, connect(sitl.pymavlink_url, sysid=sitl.sysid) as v:
        assert v.command(M.MAV_CMD_INJECT_FAILURE, M.FAILURE_UNIT_SENSOR_GPS, M.FAILURE_TYPE_OFF, 0,
                         check=False) == M.MAV_RESULT_UNSUPPORTED
        assert v.param_set("SIM_MOT_EFF", 0.625) == 0.625  # exact in float32
        v.arm()
        v.takeoff(2.0)
        v.wait_height(2.0, 0.1, 30)
        v.wait_time(v.time_s + 1.0)
        for kind, rotor, label in ((M.FAILURE_TYPE_STUCK, 1, "stuck"), (M.FAILURE_TYPE_SLOW, 2, "slow (time"),
                                   (M.FAILURE_TYPE_DELAYED, 3, "delayed (delay 50 ms)"),
                                   (M.FAILURE_TYPE_GARBAGE, 4, "garbage")):
            assert v.inject_failure(rotor, failure_type=kind) == M.MAV_RESULT_ACCEPTED
            v.wait(lambda r=rotor, w=label: said(v, f"rotor {r} {w}"), 3.0, f"a STATUSTEXT on rotor {rotor} {label}")
            lowest, farthest = watch(v, WATCH_S)
            assert lowest > 1.0 and farthest < 1.5, (label, lowest, farthest)
            v.inject_failure(rotor, off=False)
            watch(v, RECOVER_S)
        # A partial loss: estimated and reported, four rotors kept.
        assert v.inject_failure(2, failure_type=M.FAILURE_TYPE_WRONG) == M.MAV_RESULT_ACCEPTED
        v.wait(lambda: said(v, "rotor 2 partial (effectiveness 0.625)"), 3.0, "the injection's STATUSTEXT")
        lowest, farthest = watch(v, WATCH_S)
        assert lowest > 1.5 and farthest < 0.5
        assert said(v, "rotor 2 partial loss: effectiveness")  # the flight controller's report
        estimate = v.wait_message("NAMED_VALUE_FLOAT", 2.0, lambda m: m.name == "LAMHAT2").value
        assert abs(estimate - 0.625) < 0.05, estimate
        assert v.wait_message("NAMED_VALUE_FLOAT", 2.0, lambda m: m.name == "LAMHAT1").value > 0.95
        v.inject_failure(2, off=False)
        watch(v, RECOVER_S)
        # An intermittent motor: found at a cut-out and stopped; the relaxed hover holds.
        assert v.inject_failure(1, failure_type=M.FAILURE_TYPE_INTERMITTENT) == M.MAV_RESULT_ACCEPTED
        v.wait(lambda: said(v, "rotor 1", "motor cut out"), 5.0, "the cut-out found")
        lowest, farthest = watch(v, 4.0)
        assert lowest > 1.0 and farthest < 1.0
        assert v.latest["HEARTBEAT"].system_status == M.MAV_STATE_CRITICAL
        v.land()
        v.wait_disarmed(60)
        assert abs(v.height_m) < 0.1
