"""`fcsim health`: is an instance up, its flight controller answering its physics process? (a container's
HEALTHCHECK).

It joins the instance's zenoh peers as a third peer (connecting to both local ports, as a probe in the tests
does) and waits for both halves of the lockstep exchange: a sensor frame (fcsim/N/sensors, from the physics
process) and an actuator frame (fcsim/N/actuators, the flight controller's answer). Exit status 0 if both arrive
within the timeout, 1 if not (the line printed says which half was missing), 2 for bad arguments.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from fcsim.commands.common import CommandError, env_default
from firmware_py.zenoh_auth import CredentialError, Credentials, CredentialsMissing, default_directory, load


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("health", help="check that an instance's two processes are exchanging frames",
                       description=__doc__.split("\n\n")[0].replace("\n", " "))
    p.add_argument("--instance", type=int, default=env_default("instance", "0"),
                   help="instance N (default 0) [env FCSIM_INSTANCE]")
    p.add_argument("--timeout", type=float, default=2.0, help="seconds to wait for both frames (default 2)")
    p.add_argument("--json", action="store_true", help="print the result as one JSON object")
    p.add_argument("--zenoh-credentials", metavar="DIR", help="the instance's zenoh credentials (default "
                   "$FCSIM_ZENOH_CREDENTIALS or the runtime directory's fcsim-UID/instance-N)")
    p.set_defaults(run=run)


def await_credentials(directory: Path, deadline: float) -> Credentials:
    """The credentials in `directory`, waiting until `deadline` (time.monotonic(), s) for them to appear: a probe
    started beside `fcsim sitl` (an image build, a container's first health check) may look before the launcher
    has made them. CredentialsMissing after the deadline; any other CredentialError at once."""
    while True:
        try:
            return load(directory)
        except CredentialsMissing:
            if time.monotonic() >= deadline:
                raise
            time.sleep(0.05)


RELOAD_EVERY_S = 0.25  # while frames are missing, the probe looks this often whether the credentials were renewed


def probe(instance: int, timeout_s: float, credentials: str | None = None) -> dict[str, float | None]:
    """Seconds (wall) until the first sensor and the first actuator frame arrived, None for one that did not
    arrive within timeout_s (s). The probe's zenoh session connects to 127.0.0.1 at the instance's two ports, as
    an observer (zenoh_auth: it reads, never writes) with the instance's credentials. While a frame is missing it
    reads the credentials again every RELOAD_EVERY_S and reconnects with new ones: a probe started beside `fcsim
    sitl` may have read those an instance of the same number left behind (killed, it could not remove them)
    before the launcher replaced them."""
    started = time.monotonic()
    deadline = started + timeout_s
    arrived: dict[str, float | None] = {"sensors": None, "actuators": None}
    directory = Path(credentials) if credentials else default_directory(instance)
    held: Credentials | None = await_credentials(directory, deadline)
    while held is not None:
        held = _listen(instance, held, directory, arrived, started, deadline)
    return arrived


def _listen(instance: int, held: Credentials, directory: Path, arrived: dict[str, float | None], started: float,
            deadline: float) -> Credentials | None:
    """Fill `arrived` (s since `started`) until both frames came or the deadline; returns the renewed credentials
    to listen with instead, if the launcher replaced `held` meanwhile, else None."""
    from firmware_py.transport import Inbox, key, observer_session

    session = observer_session(instance, held)
    try:
        inboxes = {topic: Inbox(session, key(instance, topic)) for topic in arrived}
        look_at = time.monotonic() + RELOAD_EVERY_S
        while None in arrived.values() and time.monotonic() < deadline:
            for topic, inbox in inboxes.items():
                if arrived[topic] is None and inbox.get(0.01) is not None:
                    arrived[topic] = round(time.monotonic() - started, 3)
            if time.monotonic() >= look_at:
                look_at += RELOAD_EVERY_S
                try:
                    current = load(directory)
                except CredentialError:  # being replaced, or gone: keep listening with what we hold
                    continue
                if current != held:
                    return current
        return None
    finally:
        session.close()


def run(args: argparse.Namespace) -> int:

    if not 0 <= args.instance <= 500:
        raise CommandError("--instance must be within 0..500")
    if not 0 < args.timeout <= 600:
        raise CommandError("--timeout must be within (0, 600] s")
    try:
        arrived = probe(args.instance, args.timeout, args.zenoh_credentials)
    except Exception as exc:  # zenoh could not even open a session: unhealthy, with the reason
        arrived, error = {"sensors": None, "actuators": None}, f"{type(exc).__name__}: {exc}"
    else:
        error = None
    healthy = None not in arrived.values()
    if args.json:
        print(json.dumps({"instance": args.instance, "healthy": healthy, "first_frame_s": arrived, "error": error}))
    else:
        missing = [f"no {t} frame ({'physics' if t == 'sensors' else 'flight controller'})"
                   for t, s in arrived.items() if s is None]
        verdict = "healthy" if healthy else "unhealthy: " + ", ".join(missing) + f" within {args.timeout:g} s"
        print(f"fcsim instance {args.instance}: {verdict}" + (f" ({error})" if error else ""))
    return 0 if healthy else 1
