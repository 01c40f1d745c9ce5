"""Fly an fcsim vehicle with MAVSDK-Python from the host (the README's Docker example; `make docker-test` runs it).

    python docker/mavsdk_fly.py udpin://0.0.0.0:14540 [--height 2]

The vehicle's API link sends to this host's port (14540 + instance): MAVSDK listens there (udpin) and answers
to the address the datagrams came from. Needs MAVSDK-Python's classic API with its bundled mavsdk_server (the
`mavsdk-grpc` package of the dev extras; `mavsdk<4` works the same with `from mavsdk import System`).
Flight: wait until healthy, arm, take off to --height m, hold 3 s, land, wait for the disarm.
Exit status 0 if it flew and disarmed, 1 if not (the reason printed).
"""

from __future__ import annotations

import argparse
import asyncio
import socket
import sys

from mavsdk_grpc import System

TIMEOUT_S = 90.0  # wall s for each stage


def _free_tcp_port() -> int:
    """A port for mavsdk_server's gRPC server (it listens on all interfaces), so that it meets no other one."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("0.0.0.0", 0))
        return s.getsockname()[1]


async def _first(stream, predicate, what: str):
    async def scan():
        async for value in stream:
            if predicate(value):
                return value
        raise RuntimeError(f"telemetry ended while waiting for {what}")

    try:
        return await asyncio.wait_for(scan(), TIMEOUT_S)
    except TimeoutError:
        raise RuntimeError(f"timed out after {TIMEOUT_S:g} s waiting for {what}") from None


async def fly(url: str, height_m: float) -> None:
    drone = System(port=_free_tcp_port())
    try:
        print(f"connecting to {url}", flush=True)
        await asyncio.wait_for(drone.connect(system_address=url), TIMEOUT_S)
        await _first(drone.core.connection_state(), lambda s: s.is_connected, "the connection")
        await _first(drone.telemetry.health(), lambda h: h.is_global_position_ok and h.is_home_position_ok
                     and h.is_armable, "a healthy, armable vehicle")
        await drone.action.set_takeoff_altitude(height_m)
        print("arming and taking off", flush=True)
        await drone.action.arm()
        await drone.action.takeoff()
        pos = await _first(drone.telemetry.position(), lambda p: p.relative_altitude_m > height_m - 0.2,
                           f"a height of {height_m:g} m")
        print(f"at {pos.relative_altitude_m:.2f} m; holding 3 s, then landing", flush=True)
        await asyncio.sleep(3.0)
        await drone.action.land()
        await _first(drone.telemetry.armed(), lambda armed: not armed, "the disarm after landing")
        print("landed and disarmed", flush=True)
    finally:
        server = drone._server_process  # mavsdk-grpc kills its mavsdk_server only at exit: do it now
        if server is not None:
            server.kill()
            server.wait(timeout=5.0)
            drone._stop_mavsdk_server = lambda: None


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("url", help="MAVSDK address, e.g. udpin://0.0.0.0:14540 (14540 + instance)")
    parser.add_argument("--height", type=float, default=2.0, help="take-off height, m (default 2)")
    args = parser.parse_args()
    try:
        asyncio.run(fly(args.url, args.height))
    except Exception as exc:  # mavsdk's ActionError, our RuntimeError, a timeout: one line, status 1
        print(f"error: {type(exc).__name__}: {exc}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
