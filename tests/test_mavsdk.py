"""Acceptance 1: MAVSDK-Python (the classic API, package mavsdk-grpc, with its bundled mavsdk_server) flies a running
fcsim over loopback, lockstep at --speed 1, unmodified: health, arm, takeoff, goto, offboard, mission, parameters,
failure injection (rotor 4 off: the vehicle holds), land and auto-disarm.

Each test starts its own fcsim instance (free ports from FCSIM_TEST_INSTANCE_BASE up) and its own mavsdk_server on
a free gRPC port; the server is killed when the test ends, and the fixture checks that none is left behind.
fcsim's rotors 1-4 (the paper's numbering) are MAVSDK's failure instances 1-4.
"""

from __future__ import annotations

import asyncio
import math
import os
import signal
import socket
from collections.abc import AsyncIterator, Callable, Coroutine, Iterator
from contextlib import asynccontextmanager, suppress
from pathlib import Path
from typing import Any, TypeVar

import pytest
from mavsdk_grpc import System
from mavsdk_grpc.failure import FailureError, FailureResult, FailureType, FailureUnit
from mavsdk_grpc.mission import MissionItem, MissionPlan
from mavsdk_grpc.offboard import PositionNedYaw
from mavsdk_grpc.param import ParamError, ParamResult
from mavsdk_grpc.telemetry import FlightMode, LandedState, PositionNed, StatusText, StatusTextType

from fcsim.testing import RunningSitl, start_sitl

T = TypeVar("T")
pytestmark = pytest.mark.filterwarnings("ignore:path is deprecated:DeprecationWarning")  # inside mavsdk_grpc

CONNECT_TIMEOUT_S = 20.0
EARTH_RADIUS_M = 6378137.0
TAKEOFF_HEIGHT_M = 2.0
ARRIVAL_TOLERANCE_M = 0.2
HOLD_TOLERANCE_M = 0.5
ROTOR = 4


# --- processes ------------------------------------------------------------------------------------------------
def _mavsdk_servers() -> list[int]:
    """Live mavsdk_server processes started by this (the pytest) process; zombies among them are reaped."""
    pids = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text()
            cmdline = (entry / "cmdline").read_bytes()
        except OSError:
            continue
        state, ppid = stat.rsplit(")", 1)[1].split()[:2]
        if int(ppid) != os.getpid() or b"mavsdk_server" not in cmdline:
            continue
        if state == "Z":
            with suppress(ChildProcessError, ProcessLookupError):
                os.waitpid(int(entry.name), os.WNOHANG)
        else:
            pids.append(int(entry.name))
    return pids


@pytest.fixture
def sitl() -> Iterator[RunningSitl]:
    """An fcsim instance for this test; afterwards, no mavsdk_server of ours may be left running."""
    with start_sitl() as running:
        yield running
    leftovers = _mavsdk_servers()
    for pid in leftovers:
        with suppress(ChildProcessError, ProcessLookupError):
            os.kill(pid, signal.SIGKILL)
    assert not leftovers, f"mavsdk_server processes left running (killed now): {leftovers}"


def _free_tcp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("0.0.0.0", 0))  # mavsdk_server's gRPC server listens on all interfaces
        return s.getsockname()[1]


@asynccontextmanager
async def connected(sitl: RunningSitl) -> AsyncIterator[System]:
    """A System connected to the instance's API link through a mavsdk_server of its own (killed on exit)."""
    drone = System(port=_free_tcp_port())
    try:
        # connect() returns only once mavsdk_server has seen a HEARTBEAT (it starts gRPC after discovery)
        await asyncio.wait_for(drone.connect(system_address=sitl.mavsdk_url), CONNECT_TIMEOUT_S)
        yield drone
    finally:
        server = drone._server_process  # mavsdk-grpc keeps the Popen here and kills it only in __del__ / atexit
        if server is not None:
            server.kill()
            server.wait(timeout=5.0)
            drone._stop_mavsdk_server = lambda: None  # type: ignore[method-assign]  # __del__: nothing left to do


def run(sitl: RunningSitl, flight: Callable[[System], Coroutine[Any, Any, None]]) -> None:
    """Run one async test body against a connected System; on failure, the tail of fcsim's log is in the report."""

    async def body() -> None:
        async with connected(sitl) as drone:
            await flight(drone)

    try:
        asyncio.run(body())
    except BaseException:
        print(f"--- fcsim output (tail) ---\n{sitl.output()[-4000:]}")
        raise


# --- waiting on telemetry streams -----------------------------------------------------------------------------
async def wait_until(stream: AsyncIterator[T], predicate: Callable[[T], bool], timeout: float, what: str) -> T:
    """The first value of `stream` that satisfies `predicate`; AssertionError (with the last value) on timeout."""
    last: list[T] = []

    async def scan() -> T:
        async for value in stream:
            if predicate(value):
                return value
            last[:] = [value]
        raise AssertionError(f"telemetry stream ended while waiting for {what}")

    try:
        return await asyncio.wait_for(scan(), timeout)
    except TimeoutError:
        seen = f"; last value: {last[0]}" if last else "; no value at all"
        raise AssertionError(f"timed out after {timeout:g} s waiting for {what}{seen}") from None


async def first(stream: AsyncIterator[T], what: str, timeout: float = 5.0) -> T:
    return await wait_until(stream, lambda _: True, timeout, what)


async def ned(drone: System) -> PositionNed:
    return (await first(drone.telemetry.position_velocity_ned(), "position_velocity_ned")).position


def distance(a: PositionNed, b: PositionNed) -> float:
    return math.dist((a.north_m, a.east_m, a.down_m), (b.north_m, b.east_m, b.down_m))


def shifted(p: PositionNed, north_m: float = 0.0, east_m: float = 0.0) -> PositionNed:
    return PositionNed(p.north_m + north_m, p.east_m + east_m, p.down_m)


async def wait_at(drone: System, target: PositionNed, timeout: float, what: str) -> PositionNed:
    """Until the vehicle is within ARRIVAL_TOLERANCE_M of `target` and nearly at rest."""
    sample = await wait_until(
        drone.telemetry.position_velocity_ned(),
        lambda s: distance(s.position, target) < ARRIVAL_TOLERANCE_M
        and math.hypot(s.velocity.north_m_s, s.velocity.east_m_s, s.velocity.down_m_s) < 0.3,
        timeout, what)
    return sample.position


def offset_deg(lat_deg: float, lon_deg: float, north_m: float, east_m: float) -> tuple[float, float]:
    """Latitude and longitude north_m / east_m away (flat earth: fine over metres)."""
    dlat = math.degrees(north_m / EARTH_RADIUS_M)
    dlon = math.degrees(east_m / (EARTH_RADIUS_M * math.cos(math.radians(lat_deg))))
    return lat_deg + dlat, lon_deg + dlon


async def collect(stream: AsyncIterator[T], into: list[T]) -> None:
    async for value in stream:
        into.append(value)


async def ready_to_fly(drone: System) -> None:
    await wait_until(drone.telemetry.health_all_ok(), bool, 20.0, "health_all_ok() == True")
    await wait_until(drone.telemetry.health(), lambda h: h.is_armable, 10.0, "health().is_armable")


async def take_off(drone: System, height_m: float) -> None:
    await drone.action.set_takeoff_altitude(height_m)
    assert await drone.action.get_takeoff_altitude() == pytest.approx(height_m)
    await drone.action.arm()
    await wait_until(drone.telemetry.armed(), bool, 5.0, "armed() == True")
    await drone.action.takeoff()
    await wait_until(drone.telemetry.in_air(), bool, 10.0, "in_air() == True")
    await wait_until(drone.telemetry.position(), lambda p: abs(p.relative_altitude_m - height_m) < 0.15, 20.0,
                     f"a relative altitude of {height_m:g} m")
    await wait_until(drone.telemetry.flight_mode(), lambda m: m == FlightMode.HOLD, 10.0,
                     "flight mode HOLD after the takeoff")


async def land_and_disarm(drone: System) -> None:
    await drone.action.land()
    await wait_until(drone.telemetry.armed(), lambda armed: not armed, 45.0, "auto-disarm after landing")
    await wait_until(drone.telemetry.landed_state(), lambda s: s == LandedState.ON_GROUND, 5.0,
                     "landed_state ON_GROUND")
    assert not await first(drone.telemetry.in_air(), "in_air")


# --- tests ----------------------------------------------------------------------------------------------------
def test_mavsdk_flight_offboard_rotor_failure_and_land(sitl: RunningSitl) -> None:
    """Takeoff to 2 m, goto 2 m north, offboard 1 m east, rotor 4 off (holds within 0.5 m, STATUSTEXT), land."""

    async def flight(drone: System) -> None:
        texts: list[StatusText] = []
        listener = asyncio.create_task(collect(drone.telemetry.status_text(), texts))
        await ready_to_fly(drone)
        await drone.param.set_param_int("SYS_FAILURE_EN", 1)
        await take_off(drone, TAKEOFF_HEIGHT_M)

        # goto_location: 2 m north at the same absolute altitude
        start, here = await ned(drone), await first(drone.telemetry.position(), "position")
        lat, lon = offset_deg(here.latitude_deg, here.longitude_deg, 2.0, 0.0)
        await drone.action.goto_location(lat, lon, here.absolute_altitude_m, 0.0)
        await wait_at(drone, shifted(start, north_m=2.0), 20.0, "arrival 2 m north after goto_location")

        # offboard: hold the current point, start, then 1 m east, stop (back to HOLD)
        start = await ned(drone)
        yaw_deg = (await first(drone.telemetry.attitude_euler(), "attitude_euler")).yaw_deg
        await drone.offboard.set_position_ned(PositionNedYaw(start.north_m, start.east_m, start.down_m, yaw_deg))
        await drone.offboard.start()
        await wait_until(drone.telemetry.flight_mode(), lambda m: m == FlightMode.OFFBOARD, 5.0, "OFFBOARD mode")
        await drone.offboard.set_position_ned(PositionNedYaw(start.north_m, start.east_m + 1.0, start.down_m,
                                                             yaw_deg))
        await wait_at(drone, shifted(start, east_m=1.0), 20.0, "arrival 1 m east in offboard")
        await drone.offboard.stop()
        await wait_until(drone.telemetry.flight_mode(), lambda m: m == FlightMode.HOLD, 5.0,
                         "HOLD after offboard.stop()")

        # rotor 4 off: the vehicle must hold where it was, and say so
        at_failure = await ned(drone)
        injected_us = (await first(drone.telemetry.attitude_euler(), "attitude_euler")).timestamp_us
        await drone.failure.inject(FailureUnit.SYSTEM_MOTOR, FailureType.OFF, ROTOR)
        track: list[Any] = []
        tracking = asyncio.create_task(collect(drone.telemetry.position_velocity_ned(), track))
        await wait_until(drone.telemetry.attitude_euler(), lambda a: a.timestamp_us >= injected_us + 5_000_000,
                         30.0, "5 s of vehicle time after the failure")  # sim time: the machine may be slow
        tracking.cancel()
        after = track[-1].position
        worst = max(distance(s.position, at_failure) for s in track)
        print(f"rotor {ROTOR} off: {distance(after, at_failure):.3f} m from the failure point after 5 s "
              f"(worst {worst:.3f} m, {len(track)} samples)")
        assert distance(after, at_failure) < HOLD_TOLERANCE_M, (
            f"5 s after rotor {ROTOR} failed the vehicle is {distance(after, at_failure):.2f} m from where it was "
            f"({at_failure} -> {after}; worst {worst:.2f} m)")
        print("status texts:", [(t.type.name, t.text) for t in texts])
        critical = [t for t in texts if t.type.value >= StatusTextType.CRITICAL.value]
        assert any(f"rotor {ROTOR}" in t.text.lower() for t in critical), (
            f"no CRITICAL STATUSTEXT names rotor {ROTOR}; status texts seen: {[(t.type, t.text) for t in texts]}")
        assert await first(drone.telemetry.flight_mode(), "flight_mode") == FlightMode.HOLD

        await land_and_disarm(drone)
        listener.cancel()

    run(sitl, flight)


def test_mavsdk_mission(sitl: RunningSitl) -> None:
    """A 3-waypoint mission flown from the ground: progress to 3/3, is_mission_finished, at the last waypoint."""
    legs = ((2.0, 0.0), (2.0, 2.0), (0.0, 2.0))  # (north, east) m from the start, all at 2 m

    async def flight(drone: System) -> None:
        await ready_to_fly(drone)
        start = await ned(drone)
        here = await first(drone.telemetry.position(), "position")
        items = []
        for north_m, east_m in legs:
            lat, lon = offset_deg(here.latitude_deg, here.longitude_deg, north_m, east_m)
            items.append(MissionItem(lat, lon, TAKEOFF_HEIGHT_M, math.nan, False, math.nan, math.nan,
                                     MissionItem.CameraAction.NONE, math.nan, math.nan, 0.3, math.nan, math.nan,
                                     MissionItem.VehicleAction.NONE))
        await drone.mission.upload_mission(MissionPlan(items))
        await drone.action.arm()
        progress: list[tuple[int, int]] = []

        def record(p: Any) -> bool:
            progress.append((p.current, p.total))
            return p.current == p.total == len(legs)

        await drone.mission.start_mission()
        await wait_until(drone.telemetry.flight_mode(), lambda m: m == FlightMode.MISSION, 5.0, "MISSION mode")
        await wait_until(drone.mission.mission_progress(), record, 60.0, f"mission progress {len(legs)}/{len(legs)}")
        print(f"mission progress seen: {progress}")
        assert await drone.mission.is_mission_finished()
        currents = [c for c, _ in progress]
        assert currents == sorted(currents), f"mission progress went backwards: {progress}"
        assert {1, 2} <= set(currents), f"mission progress skipped a waypoint: {progress}"
        north_m, east_m = legs[-1]
        last = PositionNed(start.north_m + north_m, start.east_m + east_m, start.down_m - TAKEOFF_HEIGHT_M)
        assert distance(await ned(drone), last) < HOLD_TOLERANCE_M, "the mission did not end at its last waypoint"

    run(sitl, flight)


def test_mavsdk_params_and_failure_injection_disabled(sitl: RunningSitl) -> None:
    """Parameters through MAVSDK (int and float, types kept), and SYS_FAILURE_EN = 0 refuses failure injection."""

    async def flight(drone: System) -> None:
        await drone.param.set_param_int("SYS_FAILURE_EN", 0)
        assert await drone.param.get_param_int("SYS_FAILURE_EN") == 0
        with pytest.raises(FailureError) as refused:
            await drone.failure.inject(FailureUnit.SYSTEM_MOTOR, FailureType.OFF, ROTOR)
        assert refused.value._result.result in (FailureResult.Result.DISABLED, FailureResult.Result.DENIED)

        await drone.param.set_param_int("SYS_FAILURE_EN", 1)
        assert await drone.param.get_param_int("SYS_FAILURE_EN") == 1
        await drone.param.set_param_float("MIS_TAKEOFF_ALT", 3.5)
        assert await drone.param.get_param_float("MIS_TAKEOFF_ALT") == pytest.approx(3.5)
        assert await drone.action.get_takeoff_altitude() == pytest.approx(3.5)
        with pytest.raises(ParamError) as wrong:
            await drone.param.set_param_int("MIS_TAKEOFF_ALT", 3)
        assert wrong.value._result.result == ParamResult.Result.WRONG_TYPE
        assert await drone.param.get_param_float("MIS_TAKEOFF_ALT") == pytest.approx(3.5), (
            "an INT32 PARAM_SET refused as WRONG_TYPE still changed the REAL32 MIS_TAKEOFF_ALT (PX4 sets nothing)")

        everything = await drone.param.get_all_params()
        ints = {p.name: p.value for p in everything.int_params}
        floats = {p.name: p.value for p in everything.float_params}
        assert ints.get("SYS_FAILURE_EN") == 1
        assert floats.get("MIS_TAKEOFF_ALT") == pytest.approx(3.5)
        assert {"COM_DISARM_LAND", "NAV_DLL_ACT", "MPC_XY_CRUISE"} <= set(ints) | set(floats)

    run(sitl, flight)
