"""Record a vehicle's telemetry to CSV until Ctrl-C or --duration seconds of vehicle time.

    python -m gcs_scripts.record --output flight.csv --duration 30 [--rate 50]
    python -m gcs_scripts.plot_flight flight.csv

One row per LOCAL_POSITION_NED, columns = gcs_scripts.client.Sample.FIELDS (vehicle time s; local NED position m
and velocity m/s about home; roll/pitch/yaw rad from the newest ATTITUDE; armed; PX4 mode name; HEARTBEAT
system_status). Each STATUSTEXT goes in as a comment line where it arrived, `# STATUSTEXT <time s> <severity>
<text>` (read the CSV with comment="#"). --rate asks for LOCAL_POSITION_NED and ATTITUDE at that rate (Hz) with
SET_MESSAGE_INTERVAL (0: leave the vehicle's rates alone).

Prints the path and the row count on stdout. Exit codes: 0 rows recorded; 1 none; 2 could not run (no heartbeat,
the rate request refused, the file not writable).
"""

from __future__ import annotations

import argparse
import csv
import time
from datetime import datetime
from pathlib import Path

from gcs_scripts.client import (
    EXIT_FAILED,
    EXIT_OK,
    Sample,
    VehicleError,
    add_connection_argument,
    bounded_float,
    connect,
    progress,
    run_main,
)

STATUSTEXT_TAG = "# STATUSTEXT"


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m gcs_scripts.record", description=__doc__.split("\n\n")[0],
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    add_connection_argument(parser)
    parser.add_argument("--output", type=Path, default=None,
                        help="CSV path (default flight-YYYYmmdd-HHMMSS.csv in the current directory)")
    parser.add_argument("--duration", type=bounded_float(0.0, 1e7), default=0.0, metavar="S",
                        help="stop after S seconds of vehicle time (default: until Ctrl-C)")
    parser.add_argument("--rate", type=bounded_float(0.0, 500.0), default=50.0, metavar="HZ",
                        help="ask for LOCAL_POSITION_NED and ATTITUDE at HZ (default 50; 0 = as streamed)")
    return parser


def _cell(value: object) -> object:
    return int(value) if isinstance(value, bool) else value


def run(args: argparse.Namespace) -> int:
    path = args.output or Path(f"flight-{datetime.now():%Y%m%d-%H%M%S}.csv")
    progress(f"connecting to {args.connect}")
    with connect(args.connect, args.timeout, signing_key=args.signing_key) as v:
        if args.rate > 0:
            v.request_position_rate(args.rate)
        v.wait_message("LOCAL_POSITION_NED", 5.0)
        try:
            fh = path.open("w", newline="")
        except OSError as exc:
            raise VehicleError(f"cannot write {path}: {exc}") from exc
        rows = 0
        with fh:
            writer = csv.writer(fh)
            writer.writerow(Sample.FIELDS)
            v.samples = []
            written_texts = len(v.texts)
            start = v.time_s
            end = start + args.duration if args.duration > 0 else None
            progress(f"recording to {path} from vehicle time {start:.2f} s"
                     + (f" for {args.duration:g} s" if end else " until Ctrl-C"))
            last_data = time.monotonic()
            try:
                while end is None or v.time_s < end:
                    v.pump(0.1)
                    for sample in v.samples:
                        writer.writerow([_cell(getattr(sample, f)) for f in Sample.FIELDS])
                    for text in v.texts[written_texts:]:
                        fh.write(f"{STATUSTEXT_TAG} {text.time_s:.3f} {text.severity} {text.text}\n")
                    written_texts = len(v.texts)
                    if v.samples:
                        last_data = time.monotonic()
                    elif time.monotonic() - last_data > args.timeout:
                        raise VehicleError(f"no telemetry for {args.timeout:g} s")
                    rows += len(v.samples)
                    v.samples.clear()
            except KeyboardInterrupt:
                progress("stopped (Ctrl-C)")
    print(f"{path} {rows} rows")
    return EXIT_OK if rows else EXIT_FAILED


def main(argv: list[str] | None = None) -> int:
    return run_main(run, build_parser(), argv)


if __name__ == "__main__":
    raise SystemExit(main())
