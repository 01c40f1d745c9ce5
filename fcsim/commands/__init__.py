"""Subcommands of `fcsim`. Each module has `register(subparsers)`, which adds its parser and sets `run`."""

from fcsim.commands import bifilar, hover, paper, scenario, sitl

SUBCOMMANDS = [sitl, scenario, paper, hover, bifilar]
