"""Fly the paper's scenario over MAVLink and score it from telemetry alone.

    python -m gcs_scripts.fly_paper --connect udpin:127.0.0.1:14540 --case 1 [--json] [--max-mse3 0.2]

From the ground: ask for LOCAL_POSITION_NED (and ATTITUDE) at 100 Hz, arm, take off to --height (m above
where the vehicle stands; MAVLink heights are above the ground, the in-process scenario's 2 m is the centre of
mass's world z, a few cm apart, which changes no step size), wait until it has held the hover point for 3 s
(vehicle time), and call that vehicle time t0. Then, on the vehicle's clock:

    t0 + 1   INJECT_FAILURE: case 1 rotor 4; case 2 rotors 2 and 4 (two commands, or one bitmask with --mask)
    t0 + 8   DO_REPOSITION --north m north of the hover point (same height)
    t0 + 16  DO_REPOSITION down to --low m (same north/east)
    t0 + 25  NAV_LAND, then wait for the disarm

Scores (gcs_scripts.scoring, i.e. fcsim.metrics.score on the telemetry): MSE3 over [t0, t0 + 25] at 100 Hz of
|p_ref - p|^2, p_ref the step reference (hover point; +north at t0 + 8; low height at t0 + 16, each step at the
vehicle time its command was sent: a script descheduled on a loaded machine sends late, and the reference moves
with it, as the in-process scenario's reference moves with its commands), telemetry interpolated linearly;
per-axis MSE (x north, y west, z up), RMSE3, the largest distance from the hover point between the failure and the
reposition (t0 + 1 .. t0 + 8), touchdown and disarm.

By default FD_ANNOUNCE is set to 1 for the flight (the failure is announced to the supervisor, the paper's
assumption, as the in-process scenario does) and put back afterwards; --detect leaves it 0 so the supervisor
has to find the failure itself. The flight controller kind (LQI / MPC) is chosen when fcsim starts.

Exit codes: 0 MSE3 <= --max-mse3 and landed and disarmed; 1 not; 2 could not fly (no heartbeat, a command
refused, a timeout, bad arguments). Progress goes to stderr, results to stdout (--json: one JSON object).
"""

from __future__ import annotations

import argparse
import json
import math

import numpy as np

from firmware_py.mavlink.px4_modes import Px4Mode
from gcs_scripts.client import (
    EXIT_FAILED,
    EXIT_OK,
    M,
    Vehicle,
    VehicleError,
    add_connection_argument,
    bounded_float,
    connect,
    progress,
    run_main,
)
from gcs_scripts.scoring import max_deviation, score_telemetry

FAILURE_AT_S, NORTH_AT_S, LOW_AT_S, LAND_AT_S = 1.0, 8.0, 16.0, 25.0  # after t0, vehicle s (the paper's timeline)
CASE_ROTORS = {1: (4,), 2: (2, 4)}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m gcs_scripts.fly_paper", description=__doc__.split("\n\n")[0],
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    add_connection_argument(parser)
    parser.add_argument("--case", type=int, choices=(1, 2), default=1, help="1: rotor 4 lost; 2: rotors 2 and 4")
    parser.add_argument("--height", type=bounded_float(0.3, 50.0), default=2.0,
                        help="hover height above the ground, m (default 2)")
    parser.add_argument("--north", type=bounded_float(-20.0, 20.0), default=2.0,
                        help="reposition step north at t0+8, m (default 2)")
    parser.add_argument("--low", type=bounded_float(0.1, 50.0), default=0.5,
                        help="height after the step at t0+16, m (default 0.5)")
    parser.add_argument("--max-mse3", type=bounded_float(0.0, math.inf), default=0.2,
                        help="verdict threshold on MSE3, m^2 (default 0.2)")
    parser.add_argument("--mask", action="store_true", help="case 2: one INJECT_FAILURE with a rotor bitmask")
    parser.add_argument("--detect", action="store_true",
                        help="do not announce the failure (FD_ANNOUNCE 0): the supervisor must detect it")
    parser.add_argument("--keep-failure", action="store_true",
                        help="leave the rotor(s) failed after the landing (default: clear the failure)")
    parser.add_argument("--rate", type=bounded_float(1.0, 500.0), default=100.0,
                        help="LOCAL_POSITION_NED rate to ask for, Hz (default 100)")
    parser.add_argument("--json", action="store_true", help="print the results as one JSON object")
    return parser


class Timeline:
    """The scenario's clock: vehicle time t0 (s) and waits for t0 + offsets."""

    def __init__(self, v: Vehicle, t0: float) -> None:
        self.v, self.t0 = v, t0
        self.events: dict[str, float] = {}

    def at(self, offset_s: float, name: str, what: str) -> None:
        """Wait for vehicle time t0 + offset_s; note the vehicle time the action `name` is taken at."""
        self.v.wait_time(self.t0 + offset_s, timeout=120.0)
        self.events[name] = self.v.time_s
        progress(f"t0{self.v.time_s - self.t0:+.2f} s: {what}")


def fly(args: argparse.Namespace) -> int:
    progress(f"connecting to {args.connect}")
    with connect(args.connect, args.timeout, signing_key=args.signing_key) as v:
        progress(f"vehicle sysid {v.sysid}, mode {v.mode}")
        v.request_position_rate(args.rate)
        v.wait_message("LOCAL_POSITION_NED", 5.0)
        home = v.home()
        if v.armed:
            raise VehicleError("the vehicle is already armed: fly_paper starts from the ground")
        n0, e0, _ = v.position_ned()
        announce_before = v.param_get("FD_ANNOUNCE")
        announce = 0 if args.detect else 1
        if announce_before != announce:
            v.param_set("FD_ANNOUNCE", announce)
        try:
            return _fly(v, args, (n0, e0), home)
        finally:
            if announce_before != announce:
                v.param_set("FD_ANNOUNCE", announce_before)


def _fly(v: Vehicle, args: argparse.Namespace, origin: tuple[float, float], home) -> int:
    n0, e0 = origin
    hover = (n0, e0, -args.height)
    north = (n0 + args.north, e0, -args.height)
    low = (n0 + args.north, e0, -args.low)
    v.samples = []
    progress(f"arming and taking off to {args.height:g} m (home {home.lat_deg:.6f}, {home.lon_deg:.6f})")
    v.set_mode(Px4Mode.LOITER)  # arming in AUTO.MISSION would start a stored mission (as PX4 does)
    v.arm()
    v.takeoff(args.height)
    v.wait_settled(hover, tolerance_m=0.05, speed_m_s=0.05, hold_s=3.0, timeout=60.0)
    clock = Timeline(v, v.time_s)
    progress(f"settled: t0 = {clock.t0:.3f} s (vehicle time)")
    rotors = CASE_ROTORS[args.case]
    clock.at(FAILURE_AT_S, "failure", f"inject failure of rotor(s) {rotors}")
    if args.mask or len(rotors) == 1:
        v.inject_failure(rotors if len(rotors) > 1 else rotors[0])
    else:
        for r in rotors:
            v.inject_failure(r)
    clock.at(NORTH_AT_S, "north", f"reposition {args.north:g} m north")
    v.goto_ned(*north)
    clock.at(LOW_AT_S, "low", f"descend to {args.low:g} m")
    v.goto_ned(*low)
    clock.at(LAND_AT_S, "land", "land")
    v.land()
    v.wait_disarmed(timeout=60.0)
    clock.events["disarm"] = v.time_s
    progress(f"disarmed at t0{v.time_s - clock.t0:+.2f} s")
    if not args.keep_failure:
        progress("clearing the injected failure (so the vehicle can arm again)")
        v.inject_failure(0, off=False, check=False)
    for _ in range(20):  # a few more samples on the ground
        v.pump()
    return _report(v, args, clock.t0, (hover, north, low), clock.events)


def _touchdown(t: np.ndarray, ned: np.ndarray, vd: np.ndarray, after_s: float) -> tuple[float, float]:
    """(time s, descent speed m/s) of the first sample after after_s within 2 cm of the resting height."""
    rest = ned[-1, 2]
    idx = np.nonzero((t > after_s) & (ned[:, 2] >= rest - 0.02))[0]
    if idx.size == 0:
        return math.nan, math.nan
    k = idx[0]
    return float(t[k]), float(vd[max(k - 1, 0)])


def _report(v: Vehicle, args: argparse.Namespace, t0: float, points, events: dict) -> int:
    hover, north, low = points
    s = v.samples or []
    t = np.array([x.time_s for x in s])
    ned = np.array([(x.north_m, x.east_m, x.down_m) for x in s])
    vd = np.array([x.vd_m_s for x in s])
    scores = score_telemetry(t, ned, [(t0, hover), (events["north"], north), (events["low"], low)], t0,
                             t0 + LAND_AT_S)
    deviation = max_deviation(t, ned, hover, t0 + FAILURE_AT_S, t0 + NORTH_AT_S)
    td_time, td_speed = _touchdown(t, ned, vd, events["land"])
    failures = [x.text for x in v.texts if x.severity <= M.MAV_SEVERITY_CRITICAL]
    landed = not v.armed and abs(ned[-1, 2]) < 0.1
    passed = scores.complete and scores.mse3 <= args.max_mse3 and landed
    result = {
        "case": args.case, "t0_s": t0, "events_s": {k: x - t0 for k, x in events.items()},
        "mse3_m2": scores.mse3, "mse_x_m2": scores.mse_x, "mse_y_m2": scores.mse_y, "mse_z_m2": scores.mse_z,
        "rmse3_m": scores.rmse3, "samples": scores.samples, "complete": scores.complete,
        "telemetry_rate_hz": (len(t) - 1) / (t[-1] - t[0]) if len(t) > 1 else 0.0,
        "max_deviation_after_failure_m": deviation,
        "touchdown_s": td_time - t0, "touchdown_speed_m_s": td_speed, "disarmed": not v.armed,
        "landed_position_ned_m": ned[-1].tolist(), "failure_texts": failures,
        "max_mse3_m2": args.max_mse3, "verdict": "PASS" if passed else "FAIL",
    }
    if args.json:
        print(json.dumps(result))
    else:
        print(f"MSE3 {scores.mse3:.4f} m^2 over {scores.samples} samples (t0..t0+25 s at 100 Hz)")
        print(f"MSE x {scores.mse_x:.4f}  y {scores.mse_y:.4f}  z {scores.mse_z:.4f} m^2")
        print(f"RMSE3 {scores.rmse3:.4f} m")
        print(f"max deviation after failure {deviation:.4f} m (t0+1..t0+8 s from the hover point)")
        print(f"touchdown t0+{td_time - t0:.2f} s at {td_speed:.2f} m/s; disarmed {not v.armed} at "
              f"t0+{events['disarm'] - t0:.2f} s")
        for text in failures:
            print(f"statustext: {text}")
        print(f"verdict {result['verdict']} (MSE3 {scores.mse3:.4f} {'<=' if passed else 'vs'} {args.max_mse3:g} "
              f"m^2, landed and disarmed {landed})")
    return EXIT_OK if passed else EXIT_FAILED


def main(argv: list[str] | None = None) -> int:
    return run_main(fly, build_parser(), argv)


if __name__ == "__main__":
    raise SystemExit(main())
