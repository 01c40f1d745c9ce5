"""Upload a mission, fly it in AUTO.MISSION, and check that every item was reached and the vehicle landed.

    python -m gcs_scripts.fly_mission --size 2 --height 1.5                  # built-in square, then land
    python -m gcs_scripts.fly_mission --waypoints plan.json --end rtl        # your waypoints, then RTL
    python -m gcs_scripts.fly_mission --fail-rotor 4 --fail-at-item 2        # lose rotor 4 on the way to item 2

The plan is a NAV_TAKEOFF to the first height, the waypoints (NAV_WAYPOINT), and NAV_LAND at the last waypoint
(--end land) or NAV_RETURN_TO_LAUNCH (--end rtl); every item in frame GLOBAL_RELATIVE_ALT_INT (heights above
home). The built-in square starts where the vehicle stands: north --size m, east --size m, back west, back south
(local NED about home, m). A --waypoints JSON file holds a list of local NED points [north, east, down] in m
(down negative in the air), or objects {"north": .., "east": .., "down": ..}.

It uploads with MISSION_COUNT / MISSION_REQUEST_INT / MISSION_ITEM_INT / MISSION_ACK (gcs_scripts.client
upload_mission), arms, starts with DO_SET_MODE AUTO.MISSION (main 4, sub 4, as MAVSDK does), prints
MISSION_CURRENT and MISSION_ITEM_REACHED as they come, and waits for the disarm. With --fail-rotor R
--fail-at-item K it injects the failure of rotor R when MISSION_CURRENT first reaches item K.

Exit codes: 0 every item reached and disarmed on the ground; 1 not; 2 could not run (no heartbeat, upload or
command refused, bad arguments or plan file).
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

from firmware_py.mavlink.px4_modes import Px4Mode
from gcs_scripts.client import (
    EXIT_FAILED,
    EXIT_OK,
    M,
    MissionItem,
    Vehicle,
    VehicleError,
    add_connection_argument,
    bounded_float,
    connect,
    progress,
    rotor_argument,
    run_main,
)

LANDED_HEIGHT_M = 0.15  # on the ground: the final height above home is below this, m
NAN4 = (math.nan, math.nan, math.nan, math.nan)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m gcs_scripts.fly_mission", description=__doc__.split("\n\n")[0],
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    add_connection_argument(parser)
    parser.add_argument("--waypoints", type=Path, metavar="JSON", help="local NED waypoints (m); default: a square")
    parser.add_argument("--size", type=bounded_float(0.1, 100.0), default=2.0, help="square side, m (default 2)")
    parser.add_argument("--height", type=bounded_float(0.3, 50.0), default=1.5,
                        help="square height above home, m (default 1.5)")
    parser.add_argument("--end", choices=("land", "rtl"), default="land", help="last item (default land)")
    parser.add_argument("--fail-rotor", type=rotor_argument, metavar="R", help="inject a failure of rotor R (1-4)")
    parser.add_argument("--fail-at-item", type=int, default=1, metavar="K",
                        help="... when MISSION_CURRENT first reaches item K (default 1)")
    parser.add_argument("--strict", action="store_true",
                        help="the final land/RTL item must be reported by MISSION_ITEM_REACHED too")
    parser.add_argument("--json", action="store_true", help="print the results as one JSON object")
    return parser


def load_waypoints(path: Path) -> list[tuple[float, float, float]]:
    """Local NED waypoints (m) from a JSON list of [n, e, d] or {"north", "east", "down"} objects."""
    try:
        raw = json.loads(path.read_text())
        points = [(float(p["north"]), float(p["east"]), float(p["down"])) if isinstance(p, dict)
                  else (float(p[0]), float(p[1]), float(p[2])) for p in raw]
    except (OSError, ValueError, KeyError, IndexError, TypeError) as exc:
        raise VehicleError(f"cannot read waypoints from {path}: {exc}") from exc
    if not points or not all(math.isfinite(c) for p in points for c in p):
        raise VehicleError(f"{path}: needs at least one finite [north, east, down] waypoint")
    if any(-d < 0.3 for _, _, d in points):
        raise VehicleError(f"{path}: every waypoint must be at least 0.3 m up (down <= -0.3)")
    return points


def square(origin: tuple[float, float], size_m: float, height_m: float) -> list[tuple[float, float, float]]:
    n, e = origin
    d = -height_m
    return [(n + size_m, e, d), (n + size_m, e + size_m, d), (n, e + size_m, d), (n, e, d)]


def plan(v: Vehicle, waypoints: list[tuple[float, float, float]], end: str) -> list[MissionItem]:
    """NAV_TAKEOFF (to the first height, where the vehicle stands), the waypoints, then land or RTL."""
    n0, e0, _ = v.position_ned()
    items = [v.global_item(M.MAV_CMD_NAV_TAKEOFF, n0, e0, -waypoints[0][2], NAN4)]
    items += [v.global_item(M.MAV_CMD_NAV_WAYPOINT, n, e, -d) for n, e, d in waypoints]
    if end == "land":
        n, e, _ = waypoints[-1]
        items.append(v.global_item(M.MAV_CMD_NAV_LAND, n, e, 0.0, NAN4))
    else:
        items.append(MissionItem(M.MAV_CMD_NAV_RETURN_TO_LAUNCH, M.MAV_FRAME_MISSION, NAN4, 0, 0, 0.0))
    return items


def run(args: argparse.Namespace) -> int:
    if args.fail_rotor == 0:
        build_parser().error("--fail-rotor must be 1-4 here")
    progress(f"connecting to {args.connect}")
    with connect(args.connect, args.timeout, signing_key=args.signing_key) as v:
        v.wait_message("LOCAL_POSITION_NED", 5.0)
        if v.armed:
            raise VehicleError("the vehicle is already armed: fly_mission starts from the ground")
        n0, e0, _ = v.position_ned()
        waypoints = load_waypoints(args.waypoints) if args.waypoints else square((n0, e0), args.size, args.height)
        items = plan(v, waypoints, args.end)
        if args.fail_rotor is not None and not 0 <= args.fail_at_item < len(items):
            build_parser().error(f"--fail-at-item must be 0..{len(items) - 1} for this plan")
        progress(f"uploading {len(items)} items")
        v.upload_mission(items)
        progress("arming and starting the mission (DO_SET_MODE AUTO.MISSION)")
        reached: list[int] = []
        current: list[int] = []
        state = {"failed_at": None, "mission_state": None}
        n_texts = [len(v.texts)]

        def on_message(msg) -> None:
            kind = msg.get_type()
            if kind == "MISSION_ITEM_REACHED" and msg.seq not in reached:
                reached.append(msg.seq)
                progress(f"t {v.time_s:7.2f} s  MISSION_ITEM_REACHED {msg.seq}")
            elif kind == "STATUSTEXT" and len(v.texts) > n_texts[0]:
                progress(f"t {v.time_s:7.2f} s  STATUSTEXT {v.texts[-1].text}")
                n_texts[0] = len(v.texts)
            elif kind == "MISSION_CURRENT":
                state["mission_state"] = getattr(msg, "mission_state", None)
                if not current or current[-1] != msg.seq:
                    current.append(msg.seq)
                    progress(f"t {v.time_s:7.2f} s  MISSION_CURRENT {msg.seq}/{getattr(msg, 'total', '?')}")

        v.on_message = on_message
        v.arm()
        v.set_mode(Px4Mode.MISSION)
        if args.fail_rotor is not None:
            v.wait(lambda: args.fail_at_item in current, 120.0, f"MISSION_CURRENT {args.fail_at_item}")
            progress(f"t {v.time_s:7.2f} s  inject failure of rotor {args.fail_rotor}")
            v.inject_failure(args.fail_rotor)
            state["failed_at"] = v.time_s
        v.wait_disarmed(timeout=180.0)
        for _ in range(10):
            v.pump()
        v.on_message = None
        height = v.height_m
        on_ground = not v.armed and height < LANDED_HEIGHT_M
        missing = [k for k in range(len(items)) if k not in reached]
        inferred = []
        if not args.strict and missing == [len(items) - 1] and on_ground:
            # fcsim sends no MISSION_ITEM_REACHED for a final NAV_LAND / RTL (bug GCS-1): landing and disarming
            # there is what completing that item means, so count it.
            inferred, missing = missing, []
        ok = not missing and on_ground
        result = {"items": len(items), "reached": reached, "missing": missing, "inferred_by_landing": inferred,
                  "mission_state": state["mission_state"],
                  "disarmed": not v.armed, "final_position_ned_m": list(v.position_ned()),
                  "failure_injected_at_s": state["failed_at"], "verdict": "PASS" if ok else "FAIL"}
        if args.json:
            print(json.dumps(result))
        else:
            print(f"items {len(items)}, reached {reached}" + (f", NOT reached {missing}" if missing else "")
                  + (f", item {inferred[0]} counted as done by the landing (no MISSION_ITEM_REACHED)"
                     if inferred else ""))
            n, e, d = v.position_ned()
            print(f"disarmed {not v.armed} at N {n:.2f} E {e:.2f} m, height {-d:.2f} m; "
                  f"mission_state {state['mission_state']}")
            print(f"verdict {result['verdict']}")
        return EXIT_OK if ok else EXIT_FAILED


def main(argv: list[str] | None = None) -> int:
    return run_main(run, build_parser(), argv)


if __name__ == "__main__":
    raise SystemExit(main())
