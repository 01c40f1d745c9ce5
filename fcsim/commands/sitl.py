"""`fcsim sitl`: the SITL service — physics and flight-controller processes over zenoh, until stopped."""

from __future__ import annotations

import argparse
import signal
import sys
import tempfile
from pathlib import Path

from fcsim.commands.common import CommandError, check_vehicle, env_default, env_flag, env_help


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("sitl", help="run the SITL service (physics + flight controller over zenoh)",
                       description="Start the physics and flight-controller processes of one instance, print "
                       "the port and key map, and run until Ctrl-C or SIGTERM (both processes are stopped). "
                       "Every option marked [env NAME] takes its default from that environment variable (for "
                       "containers); an argument on the command line wins.")
    p.add_argument("--vehicle", default=env_default("vehicle", "mueller2014"),
                   help="vehicle preset or .toml path (default mueller2014)" + env_help("vehicle"))
    p.add_argument("--plant", metavar="FILE.toml", default=env_default("plant", None),
                   help="airframe the physics flies instead of --vehicle, which the flight controller keeps "
                   "believing in (model mismatch: mass, inertia, motor lag, thrust_scale, cg_offset_m)"
                   + env_help("plant"))
    p.add_argument("--controller", choices=("lqi", "mpc"), default=env_default("controller", "lqi"),
                   help="reduced-attitude controller (default lqi)" + env_help("controller"))
    p.add_argument("--speed", default=env_default("speed", "1"),
                   help="lockstep pacing: 1 = real time, N = N x faster, max (default 1)" + env_help("speed"))
    p.add_argument("--realtime", action="store_true", default=None,
                   help="free-running real time instead of lockstep (physics on the wall clock)"
                   + env_help("realtime") + " (1/true/yes/on)")
    p.add_argument("--instance", type=int, default=env_default("instance", "0"),
                   help="instance N: offsets every port and key; sysid N + 1 (default 0)" + env_help("instance"))
    p.add_argument("--seed", type=int, default=env_default("seed", "0"),
                   help="seed of the sensor noise and gusts (default 0)" + env_help("seed"))
    p.add_argument("--scenario", help="fly this scenario instead of waiting on the ground")
    p.add_argument("--after-failure", choices=("exit", "wait"), default=env_default("after_failure", "exit"),
                   help="when a process dies: exit (stop the other, exit status 1; default) or wait (stop the "
                   "other and stay up until SIGTERM, then exit status 1: a container stays for its health check "
                   "and logs)" + env_help("after_failure"))
    m = p.add_argument_group("MAVLink (PX4 SITL ports; instance N: GCS link 18570+N -> 14550, API 14580+N -> 14540+N)")
    m.add_argument("--no-mavlink", action="store_true", help="no MAVLink endpoint (zenoh only)")
    m.add_argument("--mavlink-bind", metavar="HOST", default=env_default("mavlink_bind", None),
                   help="address the MAVLink sockets bind to (default 127.0.0.1; 0.0.0.0 in a container)"
                   + env_help("mavlink_bind"))
    m.add_argument("--gcs-target", metavar="HOST[:PORT]", default=env_default("gcs_target", None),
                   help="where the GCS link sends (default 127.0.0.1:14550)" + env_help("gcs_target"))
    m.add_argument("--api-target", metavar="HOST[:PORT]", default=env_default("api_target", None),
                   help="where the API link sends (default 127.0.0.1:14540+N)" + env_help("api_target"))
    m.add_argument("--params", metavar="FILE", help="parameter file kept across restarts (default "
                   "$FCSIM_STATE_DIR or ~/.local/state/fcsim/instance-N/params.json)")
    m.add_argument("--signing-key", metavar="FILE", default=env_default("signing_key", None),
                   help="MAVLink 2 signing key file (64 hex digits or a passphrase, readable by you only): signing "
                   "on, only messages signed with it are obeyed (docs/security.md)" + env_help("signing_key"))
    m.add_argument("--home", metavar="LAT,LON,ALT", help="home position (default PX4's 47.397742,8.545594,488)")
    p.set_defaults(run=run)


def fc_options(args: argparse.Namespace) -> tuple[str, ...]:
    """The MAVLink options, as the flight-controller process takes them."""
    out: list[str] = ["--no-mavlink"] if args.no_mavlink else []
    for name in ("mavlink_bind", "gcs_target", "api_target", "params", "home", "signing_key"):
        value = getattr(args, name)
        if value is not None:
            out += [f"--{name.replace('_', '-')}", str(value)]
    return tuple(out)


def _check_mavlink_options(args: argparse.Namespace) -> None:
    """The flight controller's own checks of the MAVLink values, now (not after both processes started), as one
    line each."""
    from firmware_py.mavlink.options import parse_home, parse_host_port

    checks = (("--home", args.home, parse_home), ("--gcs-target", args.gcs_target, parse_host_port),
              ("--api-target", args.api_target, parse_host_port))
    for option, value, parse in checks:
        if value is not None:
            try:
                parse(value)
            except argparse.ArgumentTypeError as exc:
                raise CommandError(f"{option} {exc}") from None
    if args.signing_key is not None:
        from pathlib import Path

        from firmware_py.mavlink.signing import read_key_file

        try:
            read_key_file(Path(args.signing_key))
        except ValueError as exc:
            raise CommandError(f"--signing-key: {exc}") from None


def _interrupt(signum: int, _frame) -> None:
    raise KeyboardInterrupt


def run(args: argparse.Namespace) -> int:
    # Ctrl-C (SIGINT to the whole foreground group: the children get it too) and SIGTERM stop the service
    # cleanly with status 0 at any point, also while the processes are still starting.
    from fcsim.sitl.signals import terminal_foreground
    from firmware_py.forking import die_with_named_parent

    die_with_named_parent()  # started by fcsim.testing.start_sitl: die with the test

    signal.signal(signal.SIGTERM, _interrupt)
    try:
        with terminal_foreground():  # under `make sitl`, a Ctrl-C stops the service and make exits 0 with it
            _check_options(args)  # before the heavy imports: a mistyped option costs a tenth of a second
            _import_quietly()
            return _serve(args)
    except KeyboardInterrupt:
        print("fcsim sitl: stopped", file=sys.stderr)
        return 0


def _import_quietly() -> None:
    """Import the heavy modules with Ctrl-C and SIGTERM held back, then let a pending one through.

    A KeyboardInterrupt raised while a C extension initialises (numpy importing `datetime`) surfaces as an
    ImportError with a traceback instead of a clean stop. The mask is lifted before any process is spawned
    (children inherit it).
    """
    from fcsim.sitl.signals import stops_held

    with stops_held():  # a pending stop raises KeyboardInterrupt at the end of the block
        import numpy  # noqa: F401  (the airframe's check needs it)

        import fcsim.sitl.launcher  # noqa: F401


def _check_options(args: argparse.Namespace) -> None:
    """The options that need no airframe, scenario or numpy, as one line each (CommandError)."""
    from fcsim.sitl.pacing import parse_speed

    if args.instance < 0 or args.instance > 500:
        raise CommandError("--instance must be within 0..500")
    try:
        parse_speed(args.speed)
    except ValueError as exc:
        raise CommandError(str(exc)) from None
    if not 0 <= args.seed < 2**32:
        raise CommandError(f"--seed {args.seed}: expected a whole number within 0..{2**32 - 1}")
    _check_mavlink_options(args)


def _serve(args: argparse.Namespace) -> int:
    from fcsim.sitl.launcher import Instance, InstanceConfig, LaunchError

    if args.realtime is None:
        args.realtime = env_flag("realtime")
    check_vehicle(args.vehicle)
    if args.plant is not None:
        check_vehicle(args.plant)
        args.plant = str(Path(args.plant).resolve()) if Path(args.plant).suffix == ".toml" else args.plant
    if args.scenario:
        from fcsim.scenarios import SCENARIOS

        if args.scenario not in SCENARIOS:
            raise CommandError(f"unknown scenario {args.scenario!r}; available: {', '.join(SCENARIOS)}")
    options = fc_options(args)
    config = InstanceConfig(args.instance, args.vehicle, args.controller, args.seed,
                            "realtime" if args.realtime else "lockstep", args.speed, args.scenario, plant=args.plant,
                            fc_args=options)
    with tempfile.TemporaryDirectory(prefix="fcsim-sitl-") as tmp:
        instance = Instance(config, Path(tmp))
        try:
            instance.start()
            print(config.port_map(), flush=True)
            print("Ctrl-C stops both processes.", flush=True)
            code, message = instance.wait()
        except LaunchError as exc:
            instance.stop()
            raise CommandError(str(exc)) from None
        except KeyboardInterrupt:
            # A second Ctrl-C or a SIGTERM must not cut the stop short (children are SIGKILLed after a grace).
            signal.signal(signal.SIGINT, signal.SIG_IGN)
            signal.signal(signal.SIGTERM, signal.SIG_IGN)
            instance.stop()
            raise
        print(f"fcsim sitl: {message}", file=sys.stderr, flush=True)
        if code != 0 and args.after_failure == "wait":
            _wait_for_stop(code)
        return code


def _wait_for_stop(code: int) -> None:
    """--after-failure wait: both processes are down; stay up (a container stays, its health check fails, its
    logs remain) until SIGTERM or Ctrl-C, then let the caller exit with the failure's status `code`."""
    print(f"fcsim sitl: --after-failure wait: staying up until stopped (exit status {code} then)", file=sys.stderr,
          flush=True)
    try:
        while True:
            signal.pause()
    except KeyboardInterrupt:
        print("fcsim sitl: stopped after a failure", file=sys.stderr, flush=True)
