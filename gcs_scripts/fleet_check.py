"""Fly a fault-injection check on several vehicles at once and give one verdict (the Docker compose flight).

    python -m gcs_scripts.fleet_check udpin:0.0.0.0:14540 udpin:0.0.0.0:14541 udpin:0.0.0.0:14542
    python -m gcs_scripts.fleet_check --vehicles 3            # the same: instances 0..2's API links

Each vehicle, in a thread of its own, on its own connection: arm in Hold, take off to --height m, wait until it
holds there, inject the failure of --rotor (MAV_CMD_INJECT_FAILURE; the supervisor finds it from the IMU unless
FD_ANNOUNCE = 1), then judge the largest 3-D distance (m) from where it was when the command went, over
--hold s of vehicle time starting --settle s after the command; land, wait for the disarm, clear the failure.
A vehicle passes if that distance is at most --hold-within m and it landed and disarmed.

Prints one verdict line per vehicle (stdout; --json: one JSON object) and exits 0 if every vehicle passed,
1 if one did not, 2 if one could not be flown (no heartbeat, a command refused, a timeout, bad arguments).
"""

from __future__ import annotations

import argparse
import json
import math
import threading
import time

import numpy as np

from firmware_py.mavlink.ports import API_REMOTE_BASE
from firmware_py.mavlink.px4_modes import Px4Mode
from gcs_scripts.client import (
    EXIT_ERROR,
    EXIT_FAILED,
    EXIT_OK,
    CommandRefused,
    Vehicle,
    VehicleError,
    add_signing_argument,
    bounded_float,
    connect,
    progress,
    rotor_argument,
    run_main,
)
from gcs_scripts.scoring import max_deviation

ARM_RETRY_S = 1.0  # wall s between arming attempts while the pre-arm checks do not pass yet


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m gcs_scripts.fleet_check", description=__doc__.split("\n\n")[0],
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("connect", nargs="*", metavar="URL",
                        help="pymavlink connection strings, one per vehicle (e.g. udpin:0.0.0.0:14541)")
    parser.add_argument("--vehicles", type=int, metavar="N",
                        help=f"instead of URLs: instances 0..N-1, udpin:0.0.0.0:{API_REMOTE_BASE}+instance")
    parser.add_argument("--timeout", type=float, default=120.0,
                        help="wall s to wait for each vehicle's first heartbeat and for it to be ready to arm "
                        "(default 120: containers may still be starting)")
    parser.add_argument("--height", type=bounded_float(0.5, 50.0), default=2.0, help="take-off height, m (default 2)")
    parser.add_argument("--rotor", type=rotor_argument, default=4, help="rotor to fail, 1-4 (default 4)")
    parser.add_argument("--settle", type=bounded_float(0.0, 60.0), default=5.0,
                        help="vehicle s after the injection before the hold is judged (default 5)")
    parser.add_argument("--hold", type=bounded_float(0.5, 600.0), default=5.0,
                        help="vehicle s over which the hold is judged (default 5)")
    parser.add_argument("--hold-within", type=bounded_float(0.0, 100.0), default=0.5, metavar="M",
                        help="verdict: largest distance from the point of injection, m (default 0.5)")
    parser.add_argument("--json", action="store_true", help="print the results as one JSON object")
    add_signing_argument(parser)
    return parser


def urls(args: argparse.Namespace) -> list[str]:
    """The connection strings to fly (from the positional URLs or --vehicles)."""
    if args.connect and args.vehicles is not None:
        build_parser().error("give URLs or --vehicles, not both")
    if args.vehicles is not None:
        if not 1 <= args.vehicles <= 40:
            build_parser().error("--vehicles must be within 1..40")
        return [f"udpin:0.0.0.0:{API_REMOTE_BASE + i}" for i in range(args.vehicles)]
    if not args.connect:
        build_parser().error("give the vehicles' connection strings or --vehicles N")
    return list(args.connect)


def arm_when_ready(v: Vehicle, timeout_s: float) -> None:
    """Arm in Hold, retrying while the pre-arm checks fail (a vehicle that just started); timeout_s wall s."""
    deadline = time.monotonic() + timeout_s
    v.set_mode(Px4Mode.LOITER)  # arming in AUTO.MISSION would start a stored mission (as PX4 does)
    while True:
        try:
            v.arm()
            return
        except CommandRefused:
            if time.monotonic() > deadline:
                raise
            retry = time.monotonic() + ARM_RETRY_S
            while time.monotonic() < retry:
                v.pump()


def fly(url: str, args: argparse.Namespace) -> dict:
    """One vehicle's check; the result (verdict PASS / FAIL / ERROR, figures in m and vehicle s)."""
    out: dict = {"connect": url, "sysid": None, "verdict": "ERROR", "max_distance_m": math.nan}

    def say(text: str) -> None:
        progress(f"[{url} sysid {out['sysid']}] {text}")

    try:
        with connect(url, args.timeout, signing_key=args.signing_key) as v:
            out["sysid"] = v.sysid
            v.wait_message("LOCAL_POSITION_NED", 10.0)
            if v.armed:
                raise VehicleError("the vehicle is already armed: fleet_check starts from the ground")
            n0, e0, _ = v.position_ned()
            say(f"arming and taking off to {args.height:g} m")
            arm_when_ready(v, args.timeout)
            v.takeoff(args.height)
            v.wait_settled((n0, e0, -args.height), tolerance_m=0.1, speed_m_s=0.1, hold_s=2.0, timeout=90.0)
            start, t_cmd = v.position_ned(), v.time_s
            v.samples = []
            say(f"holding at {args.height:g} m: rotor {args.rotor} off at vehicle time {t_cmd:.2f} s")
            v.inject_failure(args.rotor)
            t_from, t_to = t_cmd + args.settle, t_cmd + args.settle + args.hold
            v.wait_time(t_to, timeout=args.settle + args.hold + 120.0)
            s = v.samples
            out["max_distance_m"] = max_deviation([x.time_s for x in s],
                                                  np.array([(x.north_m, x.east_m, x.down_m) for x in s]),
                                                  start, t_from, t_to)
            say(f"largest distance {out['max_distance_m']:.3f} m over vehicle time {t_from:.1f}..{t_to:.1f} s; "
                "landing")
            v.land()
            v.wait_disarmed(timeout=120.0)
            out["landed_disarmed"] = True
            out["height_at_end_m"] = round(v.height_m, 3)
            v.inject_failure(0, off=False, check=False)  # so that it can arm again
            held = out["max_distance_m"] <= args.hold_within
            out["verdict"] = "PASS" if held else "FAIL"
            say(f"landed and disarmed: {out['verdict']}")
    except VehicleError as exc:
        out["error"] = str(exc)
        say(f"error: {exc}")
    return out


def run(args: argparse.Namespace) -> int:
    targets = urls(args)
    results: list[dict] = [{} for _ in targets]

    def worker(k: int) -> None:
        results[k] = fly(targets[k], args)

    threads = [threading.Thread(target=worker, args=(k,), name=f"vehicle-{k}", daemon=True)
               for k in range(len(targets))]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    verdicts = [r.get("verdict", "ERROR") for r in results]
    overall = EXIT_ERROR if "ERROR" in verdicts else EXIT_FAILED if "FAIL" in verdicts else EXIT_OK
    if args.json:
        print(json.dumps({"vehicles": results, "passed": overall == EXIT_OK}))
    else:
        for r in results:
            why = r.get("error") or f"largest distance {r['max_distance_m']:.3f} m (limit {args.hold_within:g} m)"
            print(f"vehicle sysid {r.get('sysid')} ({r['connect']}): {r['verdict']}: {why}", flush=True)
        print(f"fleet verdict: {'PASS' if overall == EXIT_OK else 'FAIL'} "
              f"({verdicts.count('PASS')} of {len(verdicts)} passed)", flush=True)
    return overall


def main(argv: list[str] | None = None) -> int:
    return run_main(run, build_parser(), argv)


if __name__ == "__main__":
    raise SystemExit(main())
