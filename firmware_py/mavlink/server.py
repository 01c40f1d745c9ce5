"""The MAVLink endpoint process of a SITL instance, started by its flight-controller process.

    python -m firmware_py.mavlink.server --relay-fd FD [--instance N] [--nice N]

MAVLink work never delays the control loop because it runs here, in another interpreter: decoding a flood of
datagrams costs this process's time, not the loop's. The flight controller sends the configuration over the
relay (relay.py) first; this process then loads the parameters (it owns the parameter file), binds the links and
answers ("ready", parameter values, warnings), or ("error", reason) if it cannot (a port in use).

It ends when the flight controller asks it to ("stop"; it answers with its counters), when the relay closes
(the flight controller exited or died: no orphan is left), on SIGTERM, or when its parent dies (PR_SET_PDEATHSIG).
SIGINT is ignored: a Ctrl-C reaches the flight controller, which stops this process in order. It runs on every
core (not on the core its flight controller may be pinned to) and, with --nice, at a lower priority.
"""

from __future__ import annotations

import argparse
import contextlib
import faulthandler
import os
import signal
import socket
import sys
from pathlib import Path

from firmware_py.forking import die_with_parent
from firmware_py.mavlink.endpoint import EndpointConfig, MavlinkEndpoint
from firmware_py.mavlink.link import LinkError
from firmware_py.mavlink.params import ParamStore
from firmware_py.mavlink.relay import Channel, EndpointBridge, RelayClosed
from firmware_py.mavlink.signing import KEY_FILE, KeyStore
from firmware_py.service import lock_memory

CONFIG_TIMEOUT_S = 30.0
PARAMS_CLOSE_S = 5.0  # wall s to finish a parameter save at exit (a slow disk)


def log(msg: str) -> None:
    sys.stderr.write(f"[mavlink] {msg}\n")
    sys.stderr.flush()


def _detach_from_parent_limits(nice: int) -> None:
    """Die with the parent; run on any core; lower the priority by `nice`."""
    die_with_parent(signal.SIGTERM)
    with contextlib.suppress(OSError, AttributeError):
        os.sched_setaffinity(0, range(os.cpu_count() or 1))
    if nice:
        with contextlib.suppress(OSError):
            os.nice(nice)


def serve(channel: Channel, parent_pid: int) -> int:
    message, _ = channel.wait_for(("config",), CONFIG_TIMEOUT_S)
    if message is None:
        log(f"no configuration from the flight controller within {CONFIG_TIMEOUT_S:g} s")
        return 2
    _, config, params_path, fixed = message
    assert isinstance(config, EndpointConfig)
    params = ParamStore(params_path, fixed=fixed)
    warnings = params.load()
    bridge = EndpointBridge(channel)
    params.on_change = lambda name, value: channel.send(("params", {name: value}))

    def save_failed(text: str) -> None:  # (in the writer's thread: the event queue is thread-safe)
        log(text)
        bridge.events.put((4, f"Parameters {text}"))  # MAV_SEVERITY_WARNING

    params.write_behind(save_failed)
    try:
        keys = KeyStore(Path(params_path).parent / KEY_FILE if params_path else None)
        endpoint = MavlinkEndpoint(config, bridge, params, lambda items: channel.send(("mission", items)), log, keys)
    except LinkError as exc:
        channel.send(("error", str(exc)))
        channel.flush()
        return 2
    changed = {spec.name: value for spec, value in params if value != spec.default and not spec.read_only}
    channel.send(("ready", changed, warnings))
    terminated = False

    def on_sigterm(_signum: int, _frame: object) -> None:
        nonlocal terminated
        terminated = True

    signal.signal(signal.SIGTERM, on_sigterm)
    try:
        endpoint.run(lambda: terminated or os.getppid() != parent_pid)
    except RelayClosed:
        pass  # the flight controller is gone: so are we
    finally:
        endpoint.close()
    channel.send(("stats", endpoint.stats()))
    channel.flush()
    if not params.close(PARAMS_CLOSE_S):
        log(f"the parameter file could not be written within {PARAMS_CLOSE_S:g} s; the last change may be lost")
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m firmware_py.mavlink.server", description=__doc__.splitlines()[0])
    parser.add_argument("--relay-fd", type=int, required=True, help="this end of the relay socket pair (inherited)")
    parser.add_argument("--instance", type=int, default=0, help="the SITL instance (for ps and the logs)")
    parser.add_argument("--nice", type=int, default=0, help="lower this process's priority by N")
    args = parser.parse_args(argv)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    faulthandler.register(signal.SIGUSR1)  # `kill -USR1 <pid>` prints the stack of a hung endpoint
    parent = os.getppid()
    _detach_from_parent_limits(args.nice)
    log(lock_memory())
    try:
        sock = socket.socket(fileno=args.relay_fd)
    except OSError as exc:
        log(f"error: --relay-fd {args.relay_fd}: {exc}")
        return 2
    try:
        return serve(Channel(sock), parent)
    except RelayClosed:
        log("the flight controller closed the relay before the endpoint was up")
        return 2


if __name__ == "__main__":
    sys.exit(main())
