"""The `fcsim` command line: one entry point, one module per subcommand in fcsim.commands."""

from __future__ import annotations

import argparse
import gc
import os
import sys
from collections.abc import Sequence
from typing import NoReturn

from fcsim.commands.common import CommandError
from firmware_py.numerics import pin_blas_kernels  # noqa: E402 (no numpy behind it)

# Small-matrix BLAS calls are 10-20x slower at the tail with threads on 2 cores (docs/environment.md), and the
# kernels are pinned so that a flight is the same on every machine (firmware_py/numerics.py). Before numpy loads;
# the SITL processes inherit the environment.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MPLBACKEND", "Agg")
pin_blas_kernels()


def build_parser() -> argparse.ArgumentParser:
    from fcsim.commands import SUBCOMMANDS  # imported here so that `main` sees a Ctrl-C during the imports

    parser = argparse.ArgumentParser(
        prog="fcsim",
        description="Fault-tolerant quadrotor SITL: flies on after losing one or two opposing propellers.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for module in SUBCOMMANDS:
        module.register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    try:
        args = build_parser().parse_args(argv)
    except KeyboardInterrupt:  # Ctrl-C while starting up: nothing ran yet
        words = list(sys.argv[1:] if argv is None else argv)
        return 0 if words[:1] == ["sitl"] else 130  # stopping the service is never an error
    try:
        return int(args.run(args) or 0)
    except CommandError as exc:
        print(f"fcsim {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except BrokenPipeError:  # output piped into a command that stopped reading (e.g. `| head`)
        sys.stderr.close()
        return 0
    except KeyboardInterrupt:
        if args.command == "sitl":  # Ctrl-C is how the service is meant to stop, at any moment
            print("fcsim sitl: stopped", file=sys.stderr)
            return 0
        print(f"fcsim {args.command}: interrupted", file=sys.stderr)
        return 130


def console_main() -> NoReturn:
    """The `fcsim` command (and `python -m fcsim`): main, then the process's exit. Every object alive then goes to
    the collector's permanent generation first (gc.freeze), so the interpreter's last collections at shutdown skip
    them: after an in-process flight that is numba's and the flight's ~100,000 objects, traversed for nothing as the
    process ends (0.2-0.3 s of a 1.5 s `fcsim scenario`, docs/environment.md). The rest of the shutdown is as ever
    (files closed, atexit functions run). Not in `main`, which tests and other programs call in their own process."""
    status = main()
    gc.freeze()
    sys.exit(status)


if __name__ == "__main__":
    console_main()
