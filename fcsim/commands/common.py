"""What every `fcsim` subcommand shares: the user-facing error, the vehicle check, the environment defaults of
options, and text tables. `fcsim/cli.py` and each `fcsim/commands/*` module import it; it imports neither (so
there is no import circle), and nothing heavy at import time (`fcsim --help` stays fast)."""

from __future__ import annotations

import os


class CommandError(Exception):
    """A user-facing error: printed as one line, exit status 2."""


ENVIRONMENT = {  # option -> the environment variable that gives its default (a command-line argument wins)
    "instance": "FCSIM_INSTANCE",
    "vehicle": "FCSIM_VEHICLE",
    "plant": "FCSIM_PLANT",
    "controller": "FCSIM_CONTROLLER",
    "speed": "FCSIM_SPEED",
    "realtime": "FCSIM_REALTIME",
    "seed": "FCSIM_SEED",
    "after_failure": "FCSIM_AFTER_FAILURE",
    "mavlink_bind": "FCSIM_MAVLINK_BIND",
    "gcs_target": "FCSIM_GCS_TARGET",
    "api_target": "FCSIM_API_TARGET",
    "signing_key": "FCSIM_SIGNING_KEY",
}
TRUE_WORDS, FALSE_WORDS = ("1", "true", "yes", "on"), ("", "0", "false", "no", "off")


def env_default(option: str, default: str | None) -> str | None:
    """The default of `option`: its environment variable (ENVIRONMENT) if set, else `default`."""
    return os.environ.get(ENVIRONMENT[option], default)


def env_flag(option: str) -> bool:
    """A switch's default from its environment variable: 1/true/yes/on or 0/false/no/off (any case)."""
    value = (env_default(option, "") or "").strip().lower()
    if value not in TRUE_WORDS + FALSE_WORDS:
        raise CommandError(f"{ENVIRONMENT[option]}={value!r}: expected 1/true/yes/on or 0/false/no/off")
    return value in TRUE_WORDS


def env_help(option: str) -> str:
    """The ' [env NAME]' suffix of an option's help."""
    return f" [env {ENVIRONMENT[option]}]"


def check_vehicle(vehicle: str) -> None:
    """Raise CommandError unless `vehicle` names a shipped preset or a valid airframe .toml file."""
    from firmware_py.airframe import AirframeError, load_airframe

    try:
        load_airframe(vehicle)
    except AirframeError as exc:
        raise CommandError(str(exc)) from None


def format_table(headers: tuple[str, ...], rows: list[tuple[str, ...]], left: int = 2) -> str:
    """Text columns two spaces apart: the first `left` left-aligned (labels), the rest right-aligned."""
    widths = [max(len(str(c)) for c in col) for col in zip(headers, *rows, strict=True)]

    def line(cells: tuple[str, ...]) -> str:
        pairs = enumerate(zip(cells, widths, strict=True))
        parts = [f"{c:<{w}}" if i < left else f"{c:>{w}}" for i, (c, w) in pairs]
        return "  ".join(parts).rstrip()

    rule = "  ".join("-" * w for w in widths)
    return "\n".join([line(headers), rule] + [line(r) for r in rows])
