"""Subcommands of `fcsim`. Each module has `register(subparsers)`, which adds its parser and sets `run`."""

from fcsim.commands import bifilar, health, hover, paper, scenario, sitl

SUBCOMMANDS = [sitl, health, scenario, paper, hover, bifilar]
