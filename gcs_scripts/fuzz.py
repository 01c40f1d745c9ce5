"""Fuzz a vehicle with CRC-valid MAVLink 2: every message type fcsim handles (and others it ignores) with random
fields, NaN, infinities and extreme integers among them, mixed with protocol sequences (mission upload, parameter
protocol, offboard entry). A robustness test for your own endpoint, not a flight.

    python -m gcs_scripts.fuzz --target 127.0.0.1:14580 --count 100000 --rate 5000 [--seed 1] [--moving]

By default (hover-safe) it never sends what would legitimately move or stop a hovering vehicle: no arming,
mode, take-off, landing, return, reposition, speed, termination, mission start or failure-injection commands, and
no parameter sets of NAV_DLL_ACT, COM_OBL_RC_ACT or MAV_SIGN_CFG; SETUP_SIGNING only for other systems. With
--moving those are fuzzed too, and the offboard-entry sequence ends in a DO_SET_MODE to OFFBOARD.
Exit status 0 after sending (the verdict is the vehicle's to give: watch it), 2 if it could not run.
"""

from __future__ import annotations

import argparse
import json
import random
import socket
import struct
import sys
import time
from collections.abc import Iterator

from firmware_py.mavlink.params import PARAMETERS
from gcs_scripts.client import EXIT_ERROR, EXIT_OK, M, host_port

# What fcsim's endpoint handles (firmware_py.mavlink.endpoint._dispatch), fuzzed most; the rest of the dialect too.
HANDLED = ("HEARTBEAT", "COMMAND_LONG", "COMMAND_INT", "PARAM_REQUEST_LIST", "PARAM_REQUEST_READ", "PARAM_SET",
           "MISSION_COUNT", "MISSION_ITEM_INT", "MISSION_ITEM", "MISSION_REQUEST_LIST", "MISSION_REQUEST_INT",
           "MISSION_REQUEST", "MISSION_ACK", "MISSION_CLEAR_ALL", "MISSION_SET_CURRENT",
           "SET_POSITION_TARGET_LOCAL_NED", "SET_POSITION_TARGET_GLOBAL_INT", "SET_ATTITUDE_TARGET", "PING",
           "TIMESYNC", "FILE_TRANSFER_PROTOCOL", "SETUP_SIGNING")
MOVING_COMMANDS = frozenset((M.MAV_CMD_COMPONENT_ARM_DISARM, M.MAV_CMD_DO_SET_MODE, M.MAV_CMD_NAV_TAKEOFF,
                             M.MAV_CMD_NAV_LAND, M.MAV_CMD_DO_LAND_START, M.MAV_CMD_NAV_RETURN_TO_LAUNCH,
                             M.MAV_CMD_DO_REPOSITION, M.MAV_CMD_DO_CHANGE_SPEED, M.MAV_CMD_DO_FLIGHTTERMINATION,
                             M.MAV_CMD_MISSION_START, M.MAV_CMD_INJECT_FAILURE))
KNOWN_COMMANDS = sorted(MOVING_COMMANDS | {M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAV_CMD_GET_MESSAGE_INTERVAL,
                                           M.MAV_CMD_REQUEST_MESSAGE, M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES,
                                           M.MAV_CMD_GET_HOME_POSITION})
MOVING_PARAMS = frozenset(("NAV_DLL_ACT", "COM_OBL_RC_ACT", "MAV_SIGN_CFG"))
F32_MAX = 3.4028234663852886e38
FLOATS = (0.0, -0.0, 1.0, -1.0, float("nan"), float("inf"), float("-inf"), F32_MAX, -F32_MAX, 1e-45, 1e30, -1e30,
          65535.0, 65536.0, 2.0**31, -(2.0**31), 1e6, 0.5)
INT_RANGES = {"int8_t": 8, "uint8_t": 8, "int16_t": 16, "uint16_t": 16, "int32_t": 32, "uint32_t": 32,
              "int64_t": 64, "uint64_t": 64}
OFFBOARD_MODE = (M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 6.0)  # DO_SET_MODE param1, param2 (PX4 main mode OFFBOARD)


class MavlinkFuzzer:
    """An endless stream of MAVLink 2 frames (bytes, CRC-valid) for one target system, reproducible from `seed`."""

    def __init__(self, sysid: int, seed: int = 0, moving: bool = False) -> None:
        self.sysid = sysid
        self.moving = moving
        self.rng = random.Random(seed)
        self.mav = M.MAVLink(None, srcSystem=200, srcComponent=190)
        self.classes = {name: M.mavlink_map[getattr(M, f"MAVLINK_MSG_ID_{name}")] for name in HANDLED}
        self.others = [c for c in M.mavlink_map.values() if c.msgname not in HANDLED]
        self.params = [s.name for s in PARAMETERS if moving or s.name not in MOVING_PARAMS]

    # --- values --------------------------------------------------------------------------------------------
    def _number(self, kind: str) -> float | int:
        rng = self.rng
        if kind in ("float", "double"):
            value = rng.choice(FLOATS) if rng.random() < 0.5 else rng.uniform(-1e4, 1e4)
            return value if kind == "double" or abs(value) <= F32_MAX or value != value else F32_MAX
        bits = INT_RANGES[kind]
        low, high = (0, 2**bits - 1) if kind.startswith("u") else (-(2 ** (bits - 1)), 2 ** (bits - 1) - 1)
        return rng.choice((low, high, 0, 1, low + 1, high - 1)) if rng.random() < 0.5 else rng.randint(low, high)

    def _field(self, kind: str, length: int):
        if kind == "char":
            return bytes(self.rng.randrange(256) for _ in range(self.rng.randint(0, length or 1)))
        if length:
            return [self._number(kind) for _ in range(length)]
        return self._number(kind)

    def random_message(self, cls) -> M.MAVLink_message:
        values = [self._field(t, n) for t, n in zip(cls.fieldtypes, cls.array_lengths, strict=True)]
        msg = cls(*values)
        self._aim(msg)
        return msg

    def _aim(self, msg: M.MAVLink_message) -> None:
        """Mostly at this vehicle (target_system), and never what would move it unless `moving`."""
        if hasattr(msg, "target_system"):
            msg.target_system = self.sysid if self.rng.random() < 0.85 else self.rng.randrange(256)
        if hasattr(msg, "target_component") and self.rng.random() < 0.8:
            msg.target_component = self.rng.choice((0, 1))
        if msg.get_type() in ("COMMAND_LONG", "COMMAND_INT"):
            msg.command = self.rng.choice(KNOWN_COMMANDS) if self.rng.random() < 0.7 else self.rng.randrange(65536)
            if not self.moving and msg.command in MOVING_COMMANDS:
                msg.command = M.MAV_CMD_GET_MESSAGE_INTERVAL
        elif msg.get_type() == "PARAM_SET" and self.rng.random() < 0.7:
            msg.param_id = self.rng.choice(self.params).encode()
        elif msg.get_type() == "SETUP_SIGNING" and not self.moving:
            msg.target_system = (self.sysid + 1 + self.rng.randrange(254)) % 256 or 255

    # --- sequences -------------------------------------------------------------------------------------------
    def _mission_upload(self) -> Iterator[M.MAVLink_message]:
        count = self.rng.choice((0, 1, 3, 12, 65535)) if self.rng.random() < 0.5 else self.rng.randint(0, 30)
        yield M.MAVLink_mission_count_message(self.sysid, 1, count, 0)
        for seq in range(min(count, 30)):
            item = self.random_message(self.classes["MISSION_ITEM_INT"])
            item.seq, item.target_system, item.mission_type = seq, self.sysid, 0
            yield item

    def _param_protocol(self) -> Iterator[M.MAVLink_message]:
        yield M.MAVLink_param_request_list_message(self.sysid, 1)
        yield M.MAVLink_param_request_read_message(self.sysid, 1, b"", self.rng.randint(-1, 40))
        name = self.rng.choice(self.params)
        yield M.MAVLink_param_request_read_message(self.sysid, 1, name.encode(), -1)
        yield M.MAVLink_param_set_message(self.sysid, 1, name.encode(), self._number("float"),
                                          self.rng.choice((6, 9, self.rng.randrange(256))))

    def _offboard_entry(self) -> Iterator[M.MAVLink_message]:
        for _ in range(self.rng.randint(1, 8)):
            yield self.random_message(self.classes[self.rng.choice(("SET_POSITION_TARGET_LOCAL_NED",
                                                                    "SET_ATTITUDE_TARGET",
                                                                    "SET_POSITION_TARGET_GLOBAL_INT"))])
        if self.moving:
            yield M.MAVLink_command_long_message(self.sysid, 1, M.MAV_CMD_DO_SET_MODE, 0, *OFFBOARD_MODE,
                                                 0, 0, 0, 0, 0)

    def messages(self) -> Iterator[M.MAVLink_message]:
        sequences = (self._mission_upload, self._param_protocol, self._offboard_entry)
        while True:
            roll = self.rng.random()
            if roll < 0.1:
                yield from self.rng.choice(sequences)()
            elif roll < 0.9:
                yield self.random_message(self.classes[self.rng.choice(HANDLED)])
            else:
                yield self.random_message(self.rng.choice(self.others))

    def frames(self) -> Iterator[bytes]:
        """The messages packed (sequence numbers counting, CRC valid). A value pymavlink cannot pack (a field
        outside its C type after all) is skipped."""
        for msg in self.messages():
            try:
                yield bytes(msg.pack(self.mav))
            except (struct.error, OverflowError, TypeError, ValueError):
                continue
            self.mav.seq = (self.mav.seq + 1) % 256


def send(target: tuple[str, int], count: int, rate: float, sysid: int, seed: int, moving: bool = False) -> dict:
    """Send `count` fuzzed frames at `rate` per second (one frame a datagram); returns what was sent."""
    fuzzer = MavlinkFuzzer(sysid, seed, moving)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.setblocking(False)
    sent = errors = 0
    started = time.monotonic()
    for frame in fuzzer.frames():
        if sent >= count:
            break
        try:
            sock.sendto(frame, target)
        except OSError:  # a full buffer, or ICMP refused for an earlier datagram
            errors += 1
        sent += 1
        with_drain(sock)
        ahead = started + sent / rate - time.monotonic()
        if ahead > 0.001:
            time.sleep(ahead)
    sock.close()
    return {"sent": sent, "send_errors": errors, "seconds": round(time.monotonic() - started, 2)}


def with_drain(sock: socket.socket) -> None:
    """Read (and drop) what the vehicle answered, so its replies never back up."""
    while True:
        try:
            sock.recv(65535)
        except (BlockingIOError, ConnectionRefusedError):
            return


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m gcs_scripts.fuzz", description=__doc__.splitlines()[0])
    p.add_argument("--target", type=host_port, default=("127.0.0.1", 14580), metavar="HOST:PORT",
                   help="the vehicle's MAVLink port (default 127.0.0.1:14580, instance 0's API link)")
    p.add_argument("--sysid", type=int, default=1, help="the vehicle's system id (default 1)")
    p.add_argument("--count", type=int, default=10_000, help="frames to send (default 10000)")
    p.add_argument("--rate", type=float, default=2000.0, help="frames per second (default 2000)")
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    p.add_argument("--moving", action="store_true", help="also what legitimately moves or stops the vehicle")
    args = p.parse_args(argv)
    if args.count < 0 or args.rate <= 0 or not 0 < args.sysid < 256:
        print("error: --count >= 0, --rate > 0 and --sysid within 1..255", file=sys.stderr)
        return EXIT_ERROR
    print(json.dumps(send(args.target, args.count, args.rate, args.sysid, args.seed, args.moving)))
    return EXIT_OK


if __name__ == "__main__":
    sys.exit(main())
