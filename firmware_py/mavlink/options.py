"""The MAVLink values of the flight-controller process's command line (--gcs-target, --api-target, --home), parsed
here for the process and for `fcsim sitl`, which checks them before it starts anything (so this module stays light:
no numpy, no pymavlink until a home is parsed)."""

from __future__ import annotations

import argparse
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from firmware_py.mavlink.geo import Home


def parse_host_port(text: str) -> tuple[str, int | None]:
    """HOST[:PORT] as (host, port or None); an empty host is 127.0.0.1."""
    host, _, port = text.rpartition(":") if ":" in text else (text, "", "")
    try:
        number = int(port) if port else None
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: the port is not a number") from None
    if number is not None and not 0 < number < 65536:
        raise argparse.ArgumentTypeError(f"{text!r}: port out of range")
    return host or "127.0.0.1", number


def parse_home(text: str) -> Home:
    """--home LAT,LON,ALT (deg, deg, m above mean sea level) as a Home."""
    from firmware_py.mavlink.geo import Home

    try:
        lat, lon, alt = (float(v) for v in text.split(","))
        if not (-90 <= lat <= 90 and -180 <= lon <= 180 and -1000 <= alt <= 10000):
            raise ValueError("latitude within -90..90, longitude within -180..180 deg, altitude -1000..10000 m")
        return Home(lat, lon, alt)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"{text!r}: expected LAT,LON,ALT ({exc})") from None
