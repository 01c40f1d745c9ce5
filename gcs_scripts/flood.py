"""Flood a vehicle's MAVLink port with valid and garbage datagrams, to test that nothing it does is disturbed.

    python -m gcs_scripts.flood --target 127.0.0.1:14580 --rate 5000 --duration 10

Sends --rate datagrams per second (wall clock, in 5 ms batches) to the vehicle's UDP port for --duration s:
a --garbage share of random bytes, truncated frames and frames with a bad CRC; the rest valid MAVLink 2 from
system 200: heartbeats, PINGs, parameter reads, COMMAND_LONG for another system, SET_POSITION_TARGET with NaNs,
and unknown message ids. Prints what it sent as JSON on stdout. fcsim's API link listens on 14580 + instance,
its GCS link on 18570 + instance.
Exit codes: 0 sent; 2 bad arguments.
"""

# ruff: noqa: E402
from __future__ import annotations

import argparse
import json
import math
import os
import random
import socket
import time

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil

from gcs_scripts.client import EXIT_OK, bounded_float, host_port, progress

M = mavutil.mavlink
BATCH_S = 0.005


def datagrams(target_sysid: int, seed: int) -> tuple[list[bytes], list[bytes]]:
    """(valid, garbage) datagrams to cycle through."""
    mav = M.MAVLink(None, srcSystem=200, srcComponent=190)
    msgs = [
        mav.heartbeat_encode(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0),
        mav.ping_encode(123, 1, 0, 0),
        mav.param_request_read_encode(target_sysid, 1, b"MIS_TAKEOFF_ALT", -1),
        mav.param_request_read_encode(target_sysid, 1, b"NO_SUCH_PARAM", -1),
        mav.command_long_encode(target_sysid + 50, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0),
        mav.set_position_target_local_ned_encode(0, target_sysid, 1, M.MAV_FRAME_LOCAL_NED, 0x0DF8, math.nan,
                                                 0, -1, 0, 0, 0, 0, 0, 0, 0, 0),
        mav.system_time_encode(0, 0),
    ]
    valid = []
    for msg in msgs:
        valid.append(msg.pack(mav))
        mav.seq = (mav.seq + 1) % 256
    unknown = bytearray(valid[0])
    unknown[7:10] = (60001).to_bytes(3, "little")  # a message id nobody defines (its CRC is then wrong, too)
    rng = random.Random(seed)
    garbage = [bytes(rng.getrandbits(8) for _ in range(rng.randint(1, 280))) for _ in range(16)]
    garbage += [v[: len(v) // 2] for v in valid]  # truncated frames
    garbage += [v[:-1] + bytes([v[-1] ^ 0x5A]) for v in valid]  # bad CRC
    garbage.append(bytes(unknown))
    return valid, garbage


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m gcs_scripts.flood", description=__doc__.split("\n\n")[0],
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--target", type=host_port, default=("127.0.0.1", 14580), metavar="HOST:PORT",
                        help="the vehicle's UDP port (default 127.0.0.1:14580: instance 0's API link)")
    parser.add_argument("--sysid", type=int, default=1, help="the vehicle's system id (default 1)")
    parser.add_argument("--rate", type=bounded_float(1, 200000), default=5000.0, help="datagrams per second")
    parser.add_argument("--duration", type=bounded_float(0.1, 3600), default=10.0, help="seconds (wall)")
    parser.add_argument("--garbage", type=bounded_float(0, 1), default=0.5, help="share of garbage (0..1)")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    valid, garbage = datagrams(args.sysid, args.seed)
    rng = random.Random(args.seed)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    per_batch = args.rate * BATCH_S
    sent = {"valid": 0, "garbage": 0, "send_errors": 0}
    progress(f"flooding {args.target[0]}:{args.target[1]} at {args.rate:g}/s for {args.duration:g} s")
    start = time.monotonic()
    owed = 0.0
    batch = 0
    while time.monotonic() - start < args.duration:
        owed += per_batch
        for _ in range(int(owed)):
            bad = rng.random() < args.garbage
            data = rng.choice(garbage if bad else valid)
            try:
                sock.sendto(data, args.target)
                sent["garbage" if bad else "valid"] += 1
            except OSError:
                sent["send_errors"] += 1
        owed -= int(owed)
        batch += 1
        delay = start + batch * BATCH_S - time.monotonic()
        if delay > 0:
            time.sleep(delay)
    elapsed = time.monotonic() - start
    sent["seconds"] = round(elapsed, 3)
    sent["rate_per_s"] = round((sent["valid"] + sent["garbage"]) / elapsed, 1)
    print(json.dumps(sent))
    return EXIT_OK


if __name__ == "__main__":
    raise SystemExit(main())
