"""`fcsim hover`: the relaxed-hover equilibrium for a vehicle and a propeller failure.

    fcsim hover --failed 4                       # mueller2014, rotor 4 lost, rho = 0.5
    fcsim hover --vehicle paper_table2 --failed 2,4 --json
    fcsim hover --vehicle path/to/airframe.toml --failed 1 --rho 0.4

Frames: body FLU (z along the rotor axes); rotors r1 = (l,0,0), r2 = (0,l,0), r3 = (-l,0,0), r4 = (0,-l,0).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from typing import TYPE_CHECKING

from fcsim.commands.common import CommandError

if TYPE_CHECKING:  # imported lazily at run time: scipy is only needed when the command runs
    from firmware_py.airframe import Airframe
    from firmware_py.control.hover import RelaxedHover

DESCRIPTION = """\
Solve the relaxed-hover equilibrium (Mueller & D'Andrea) after the loss of one propeller (case I) or two
opposing ones (case II): constant body rate omega, thrust direction n parallel to omega, (sum F) n_z = m g.
Prints the rotor thrusts F (N), the body rate omega (rad/s, body FLU), the primary axis n (unit, body axes,
n_z > 0), epsilon = 1/|omega| (s) and the coupling constant c (1/s) of the reduced-attitude model."""


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "hover",
        help="relaxed-hover equilibrium for a vehicle and a propeller failure",
        description=DESCRIPTION,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "--vehicle",
        default="mueller2014",
        help="airframe preset (mueller2014, paper_table2) or path to a .toml airframe (default: %(default)s)",
    )
    p.add_argument(
        "--failed",
        required=True,
        metavar="ROTORS",
        help="lost rotor(s), 1-based: one rotor (e.g. 4) or an opposing pair (2,4 or 1,3)",
    )
    p.add_argument(
        "--rho",
        default="0.5",
        metavar="RHO",
        help="case I: thrust of the rotor opposite the lost one relative to its neighbours, 0 <= rho < 1 "
        "(default: %(default)s; ignored for a pair)",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    """Solve and print the equilibrium; raise CommandError (exit 2) on bad input."""
    from firmware_py.airframe import AirframeError, load_airframe
    from firmware_py.control.hover import HoverError, solve_relaxed_hover

    failed = parse_failed(args.failed, CommandError)
    rho = parse_rho(args.rho, CommandError)
    try:
        airframe = load_airframe(args.vehicle)
    except AirframeError as exc:
        raise CommandError(str(exc)) from exc
    try:
        hover = solve_relaxed_hover(airframe, failed, rho=rho)
    except HoverError as exc:
        raise CommandError(str(exc)) from exc

    limits = (airframe.thrust_min_n, airframe.thrust_max_n)
    within = all(limits[0] <= hover.thrust_n[i - 1] <= limits[1] for i in hover.running)
    if args.json:
        print(json.dumps(as_json(airframe.name, hover, within)))
    else:
        print(as_text(airframe, hover))
        if not within:
            print(
                f"warning: a running rotor is outside the thrust limits "
                f"[{airframe.thrust_min_n:g}, {airframe.thrust_max_n:g}] N",
                file=sys.stderr,
            )
    return 0


def parse_failed(text: str, error: type[Exception]) -> list[int]:
    """Parse "4" -> [4], "2,4" -> [2, 4]; raise `error` for anything that is not comma-separated integers."""
    parts = [part.strip() for part in str(text).split(",")]
    try:
        return [int(part) for part in parts]
    except ValueError:
        raise error(
            f"--failed expects rotor numbers 1..4 separated by commas (e.g. 4 or 2,4), got {text!r}"
        ) from None


def parse_rho(text: str, error: type[Exception]) -> float:
    """A finite float in [0, 1); raise `error` otherwise."""
    try:
        rho = float(text)
    except ValueError:
        raise error(f"--rho expects a number in [0, 1), got {text!r}") from None
    if not (math.isfinite(rho) and 0.0 <= rho < 1.0):
        raise error(f"--rho must be in [0, 1), got {text}")
    return rho


def as_json(vehicle: str, hover: RelaxedHover, within_limits: bool) -> dict:
    """The JSON object of `fcsim hover --json` (rho is null for a pair, where it does not apply)."""
    return {
        "vehicle": vehicle,
        "failed": list(hover.failed),
        "case": hover.case,
        "rho": hover.rho if hover.opposite is not None else None,
        "thrust_n": [float(v) for v in hover.thrust_n],
        "omega_rad_s": [float(v) for v in hover.omega_rad_s],
        "axis": [float(v) for v in hover.axis],
        "epsilon": float(hover.epsilon),
        "spin_rate_rad_s": hover.spin_rate_magnitude_rad_s,
        "coupling_constant": float(hover.coupling_constant),
        "omega_sum_rad_s": float(hover.omega_sum_rad_s),
        "within_thrust_limits": within_limits,
    }


def as_text(airframe: Airframe, hover: RelaxedHover) -> str:
    """A small readable table of the equilibrium."""
    lost = ", ".join(str(i) for i in hover.failed)
    if hover.opposite is not None:
        title = f"case I (one rotor lost: {lost}), rho = {hover.rho:g}"
    else:
        title = f"case II (two opposing rotors lost: {lost})"
    cells = [("lost" if i in hover.failed else f"{hover.thrust_n[i - 1]:.4f}") for i in range(1, 5)]
    p, q, r = hover.omega_rad_s
    nx, ny, nz = hover.axis
    sense = "counter-clockwise" if r > 0 else "clockwise"
    lines = [
        f"relaxed hover of {airframe.name}: {title}",
        "",
        "  rotor         " + "".join(f"{i:>10d}" for i in range(1, 5)),
        "  F [N]         " + "".join(f"{c:>10s}" for c in cells),
        f"  total thrust  {hover.total_thrust_n:10.4f} N   (weight {airframe.weight_n:.4f} N)",
        "",
        f"  omega [rad/s] p = {p:9.4f}   q = {q:9.4f}   r = {r:9.4f}",
        f"  spin |omega|  {hover.spin_rate_magnitude_rad_s:9.4f} rad/s  ({sense} seen from above)",
        f"  axis n        ({nx:.4f}, {ny:.4f}, {nz:.4f})   tilt from body z {hover.tilt_deg:.2f} deg",
        f"  epsilon       {hover.epsilon:.5f} s",
        f"  c (coupling)  {hover.coupling_constant:.4f} 1/s",
        f"  omega_sum     {hover.omega_sum_rad_s:.2f} rad/s (signed rotor speeds)",
    ]
    return "\n".join(lines)
