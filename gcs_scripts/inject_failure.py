"""Inject (or clear) a rotor failure with MAV_CMD_INJECT_FAILURE and show what the vehicle says.

    python -m gcs_scripts.inject_failure 4                       # rotor 4 off
    python -m gcs_scripts.inject_failure 2 4                     # rotors 2 and 4 (one command, bitmask)
    python -m gcs_scripts.inject_failure 0 --clear               # every rotor back on
    python -m gcs_scripts.inject_failure 4 --watch 10 --hold-within 0.5
    python -m gcs_scripts.inject_failure 3 --type wrong          # partial loss (effectiveness SIM_MOT_EFF)
    python -m gcs_scripts.inject_failure 1 --type intermittent   # also stuck, garbage, slow, delayed

Rotors are the paper's numbering 1-4 (fcsim's physics numbering); 0 = all. One rotor goes in param3 (instance,
as MAVSDK sends it), several as a bitmask in param4. Prints the COMMAND_ACK result and the STATUSTEXTs that
arrive within 2 s (wall). --watch S prints position (local NED, m), mode and HEARTBEAT system_status for S
seconds of vehicle time; --hold-within M then judges the largest distance (m, 3-D) from where the vehicle was
when the command was sent, counted from 5 s (vehicle time) after it.

Exit codes: 0 accepted (and held within M, if asked); 1 accepted but drifted more than M; 2 could not run (no
heartbeat, command refused, e.g. DENIED when SYS_FAILURE_EN = 0, bad arguments).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time

import numpy as np

from gcs_scripts.client import (
    EXIT_ERROR,
    EXIT_FAILED,
    EXIT_OK,
    RESULT_NAMES,
    M,
    Vehicle,
    VehicleError,
    add_connection_argument,
    bounded_float,
    connect,
    progress,
    rotor_argument,
    run_main,
)

SETTLE_S = 5.0  # --hold-within counts from this long after the injection, vehicle s
TEXT_WINDOW_S = 2.0  # STATUSTEXTs reported after the ACK, wall s
STATUS_NAMES = {v: k.removeprefix("MAV_STATE_") for k, v in vars(M).items() if k.startswith("MAV_STATE_")}
FAILURE_TYPES = ("off", "stuck", "garbage", "wrong", "slow", "delayed", "intermittent")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m gcs_scripts.inject_failure", description=__doc__.split("\n\n")[0],
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    add_connection_argument(parser)
    parser.add_argument("rotors", type=rotor_argument, nargs="+", metavar="ROTOR", help="rotor 1-4, 0 = all")
    parser.add_argument("--clear", action="store_true", help="clear the failure (FAILURE_TYPE_OK) instead")
    parser.add_argument("--type", choices=FAILURE_TYPES, default="off",
                        help="PX4 failure type (default off; wrong = partial loss, by SIM_MOT_EFF)")
    parser.add_argument("--watch", type=bounded_float(0.0, 3600.0), default=0.0, metavar="S",
                        help="then print position and status for S vehicle seconds")
    parser.add_argument("--hold-within", type=bounded_float(0.0, 100.0), default=None, metavar="M",
                        help=f"verdict: stays within M m of where it was, from {SETTLE_S:g} s after the command "
                        f"(needs --watch > {SETTLE_S:g})")
    parser.add_argument("--json", action="store_true", help="print the results as one JSON object")
    return parser


def run(args: argparse.Namespace) -> int:
    if args.hold_within is not None and args.watch <= SETTLE_S:
        build_parser().error(f"--hold-within needs --watch longer than {SETTLE_S:g} s")
    if 0 in args.rotors and len(args.rotors) > 1:
        build_parser().error("rotor 0 means all rotors: give it alone")
    progress(f"connecting to {args.connect}")
    with connect(args.connect, args.timeout, signing_key=args.signing_key) as v:
        v.wait_message("LOCAL_POSITION_NED", 5.0)
        start = np.array(v.position_ned())
        t_cmd = v.time_s
        v.samples = []
        what = "clear" if args.clear else "inject"
        progress(f"{what} failure of rotor(s) {' '.join(map(str, args.rotors))} at vehicle time {t_cmd:.2f} s")
        n_texts = len(v.texts)
        kind = M.FAILURE_TYPE_OK if args.clear else getattr(M, f"FAILURE_TYPE_{args.type.upper()}")
        result = v.inject_failure(args.rotors[0] if len(args.rotors) == 1 else args.rotors, check=False,
                                  failure_type=kind)
        name = RESULT_NAMES.get(result, str(result)).removeprefix("MAV_RESULT_")
        deadline = time.monotonic() + TEXT_WINDOW_S
        while time.monotonic() < deadline:
            v.pump()
        texts = [t.text for t in v.texts[n_texts:]]
        out = {"result": name, "statustexts": texts}
        if not args.json:
            print(f"COMMAND_ACK INJECT_FAILURE: {name}")
            for text in texts:
                print(f"statustext: {text}")
        if result != M.MAV_RESULT_ACCEPTED:
            if args.json:
                print(json.dumps(out))
            progress(f"error: the vehicle refused the failure injection: {name}")
            return EXIT_ERROR
        verdict = EXIT_OK
        if args.watch > 0:
            out.update(_watch(v, args, start, t_cmd))
            if args.hold_within is not None and not out["max_distance_m"] <= args.hold_within:
                verdict = EXIT_FAILED
        if args.json:
            print(json.dumps(out))
        return verdict


def _watch(v: Vehicle, args: argparse.Namespace, start: np.ndarray, t_cmd: float) -> dict:
    """Print a status line every 0.5 vehicle s until t_cmd + args.watch (stdout; stderr with --json); return the
    hold figures over the samples from t_cmd + SETTLE_S on."""
    end, next_line = t_cmd + args.watch, v.time_s
    wall_deadline = time.monotonic() + args.watch * 10 + 30
    while v.time_s < end:
        if time.monotonic() > wall_deadline:
            raise VehicleError(f"vehicle time stopped short of {end:.1f} s")
        v.pump()
        if v.time_s >= next_line:
            next_line += 0.5
            n, e, d = v.position_ned()
            hb = v.latest.get("HEARTBEAT")
            status = STATUS_NAMES.get(hb.system_status, "?") if hb else "?"
            line = f"t+{v.time_s - t_cmd:6.2f} s  N {n:7.3f}  E {e:7.3f}  D {d:7.3f} m  {v.mode:8s} {status}"
            print(line, file=sys.stderr if args.json else sys.stdout, flush=True)
    late = [s for s in v.samples or [] if s.time_s >= t_cmd + SETTLE_S]
    hb = v.latest.get("HEARTBEAT")
    out: dict = {"system_status": STATUS_NAMES.get(hb.system_status, "?") if hb else "?", "mode": v.mode}
    if late:
        d = np.array([(s.north_m, s.east_m, s.down_m) for s in late]) - start
        out.update(max_distance_m=float(np.linalg.norm(d, axis=1).max()),
                   max_horizontal_m=float(np.hypot(d[:, 0], d[:, 1]).max()), max_vertical_m=float(abs(d[:, 2]).max()))
    else:
        out.update(max_distance_m=math.nan, max_horizontal_m=math.nan, max_vertical_m=math.nan)
    if not args.json:
        print(f"max distance from the start point after {SETTLE_S:g} s: {out['max_distance_m']:.3f} m "
              f"(horizontal {out['max_horizontal_m']:.3f}, vertical {out['max_vertical_m']:.3f})")
        if args.hold_within is not None:
            ok = out["max_distance_m"] <= args.hold_within
            print(f"verdict {'PASS' if ok else 'FAIL'} (hold within {args.hold_within:g} m)")
    return out


def main(argv: list[str] | None = None) -> int:
    return run_main(run, build_parser(), argv)


if __name__ == "__main__":
    raise SystemExit(main())
