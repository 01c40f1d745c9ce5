"""`fcsim bifilar` (placeholder, being written)."""

from __future__ import annotations

import argparse


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("bifilar", help="(being written)")
    p.set_defaults(run=lambda args: 0)
