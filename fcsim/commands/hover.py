"""`fcsim hover`: the relaxed-hover equilibrium for a vehicle and a failure (placeholder, being written)."""

from __future__ import annotations

import argparse


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("hover", help="relaxed-hover equilibrium for a vehicle and a propeller failure")
    p.set_defaults(run=lambda args: 0)
