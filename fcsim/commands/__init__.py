"""Subcommands of `fcsim`. Each module has `register(subparsers)`, which adds its parser and sets `run`."""

from fcsim.commands import bifilar, campaign, health, hover, paper, scenario, sitl

SUBCOMMANDS = [sitl, health, scenario, campaign, paper, hover, bifilar]
