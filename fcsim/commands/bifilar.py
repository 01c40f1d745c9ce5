"""`fcsim bifilar`: moment of inertia from a bifilar-pendulum measurement (docs/model.md: Eq 33 corrected).

    fcsim bifilar --mass M --separation D --length L (--period T [T ...] | --count N --duration S) [--json]

Prints I = m g d^2 T^2 / (16 pi^2 l_w) in kg m^2, and beside it the paper's printed form (4x larger),
labelled, for comparison.
"""

from __future__ import annotations

import argparse
import json

from fcsim.commands.common import CommandError
from firmware_py.units import GRAVITY


def register(sub: argparse._SubParsersAction) -> None:
    """Add the `bifilar` subcommand to the `fcsim` subparsers."""
    p = sub.add_parser(
        "bifilar",
        help="moment of inertia from a bifilar-pendulum measurement",
        description="Moment of inertia about the vertical axis of a vehicle hung level from two parallel "
        "wires: I = m g d^2 T^2 / (16 pi^2 l_w), d the separation between the wires. The paper's printed "
        "Eq 33 is 4x larger (valid only if d is the axis-to-wire distance); it is shown for comparison.",
    )
    p.add_argument("--mass", type=float, required=True, metavar="M", help="suspended mass, kg")
    p.add_argument("--separation", type=float, required=True, metavar="D",
                   help="distance between the two wires, m")
    p.add_argument("--length", type=float, required=True, metavar="L", help="wire length, m")
    timing = p.add_mutually_exclusive_group(required=True)
    timing.add_argument("--period", type=float, nargs="+", metavar="T",
                        help="measured period(s), s; several are averaged")
    timing.add_argument("--count", type=float, metavar="N",
                        help="number of full oscillations timed (with --duration)")
    p.add_argument("--duration", type=float, metavar="S", help="time taken by the --count oscillations, s")
    p.add_argument("--gravity", type=float, default=None, metavar="G",
                   help=f"local gravity, m/s^2 (default {GRAVITY:g}, the simulated world's)")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    """Compute and print the inertia; invalid values raise CommandError (exit status 2)."""
    from fcsim import bifilar

    g = bifilar.GRAVITY if args.gravity is None else args.gravity
    try:
        for option, value in (("--mass", args.mass), ("--separation", args.separation),
                              ("--length", args.length), ("--gravity", g)):
            bifilar.positive_finite(option, value)
        if args.count is not None:
            if args.duration is None:
                raise CommandError("--count needs --duration (the time taken by the oscillations, s)")
            bifilar.positive_finite("--count", args.count)
            bifilar.positive_finite("--duration", args.duration)
            period = bifilar.period_from_count(args.count, args.duration)
        else:
            if args.duration is not None:
                raise CommandError("--duration goes with --count, not with --period")
            for value in args.period:
                bifilar.positive_finite("--period", value)
            period = bifilar.mean_period(args.period)
        inertia = bifilar.bifilar_inertia(args.mass, args.separation, args.length, period, g)
        printed = bifilar.paper_printed_inertia(args.mass, args.separation, args.length, period, g)
    except ValueError as exc:
        raise CommandError(str(exc)) from exc

    if args.json:
        print(json.dumps({
            "inertia_kg_m2": inertia,
            "paper_printed_form_kg_m2": printed,
            "period_s": period,
            "mass_kg": args.mass,
            "wire_separation_m": args.separation,
            "wire_length_m": args.length,
            "gravity_m_s2": g,
            "formula": "I = m g d^2 T^2 / (16 pi^2 l_w), d = separation between the wires",
        }, indent=2))
    else:
        print(f"period T               {period:.6g} s")
        print(f"inertia I              {inertia:.6g} kg m^2"
              "  (m g d^2 T^2 / (16 pi^2 l_w), d = wire separation)")
        print(f"paper's printed Eq 33  {printed:.6g} kg m^2"
              "  (4x larger: valid only if d is the axis-to-wire distance)")
    return 0
