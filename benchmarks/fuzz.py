"""Issue 18's fuzz benchmark: 10^6 fuzzed MAVLink messages and 10^5 fuzzed zenoh frames against a hovering
instance (lockstep at --speed 1), the same code as tests/test_fuzz.py (fcsim.fuzzing) at 100 and 10 times the
volume. Figures: messages sent, crashes (a process of the instance ended), stalls (telemetry gaps over 1 s of
wall time), the worst deviation of the hovering vehicle, each process's memory before and after; first a control
run of the same instance hovering without fuzzing (what memory and telemetry do anyway).

    .venv/bin/python benchmarks/fuzz.py [--mavlink 1000000] [--frames 100000] [--rate 5000] [--json]

Takes about 4 minutes at the defaults (the MAVLink rate sets it). A measurement, not a test: exit status 0.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from fcsim.fuzzing import fly_through, hovering, idle, send_frames, send_mavlink  # noqa: E402
from fcsim.testing import start_sitl  # noqa: E402
from firmware_py.service import host_steal_s  # noqa: E402

STALL_S = 1.0


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--mavlink", type=int, default=1_000_000, help="fuzzed MAVLink messages (default 10^6)")
    p.add_argument("--frames", type=int, default=100_000, help="fuzzed zenoh frames (default 10^5)")
    p.add_argument("--rate", type=float, default=5000.0, help="MAVLink messages per second (default 5000)")
    p.add_argument("--control", type=float, default=30.0, help="s of hovering without fuzzing first (default 30)")
    p.add_argument("--json", action="store_true")
    args = p.parse_args()
    rows = []
    steal = host_steal_s()
    with start_sitl(speed="1") as sitl, hovering(sitl) as v:
        for what, work in (("control", lambda: idle(args.control)),
                           ("MAVLink", lambda: send_mavlink(sitl, args.mavlink, args.rate)),
                           ("zenoh", lambda: send_frames(sitl, v, args.frames))):
            started = time.monotonic()
            print(f"fuzzing with {what} ...", file=sys.stderr, flush=True)
            report = fly_through(sitl, v, work)
            rows.append({"fuzzer": what, "sent": report.sent, "wall_s": round(time.monotonic() - started, 1),
                         "crashes": 0 if report.alive else 1, "stalls": int(report.longest_gap_s > STALL_S),
                         "longest_telemetry_gap_s": round(report.longest_gap_s, 3),
                         "worst_deviation_m": round(report.worst_deviation_m, 4),
                         "probe_ack_s": report.probe_ack_s and round(report.probe_ack_s, 4),
                         "memory_before_mb": {k: round(m, 1) for k, m in report.memory_before_mb.items()},
                         "memory_after_mb": {k: round(m, 1) for k, m in report.memory_after_mb.items()}})
        sitl.stop()
        stats = sitl.output().split("fc stats:", 1)[-1].splitlines()[0] if "fc stats:" in sitl.output() else "{}"
    now = host_steal_s()
    doc = {"machine": f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores",
           "host_steal_s": None if steal is None or now is None else round(now - steal, 2), "runs": rows,
           "fc_stats": json.loads(stats)}
    if args.json:
        print(json.dumps(doc, indent=2))
    else:
        for r in rows:
            print(f"{r['fuzzer']:8} {r['sent']}: crashes {r['crashes']}, stalls {r['stalls']} (longest gap "
                  f"{r['longest_telemetry_gap_s']} s), worst deviation {r['worst_deviation_m']} m, memory "
                  f"{r['memory_before_mb']} -> {r['memory_after_mb']} MB, {r['wall_s']} s")
        print(f"host steal {doc['host_steal_s']} s; fc stats {json.dumps(doc['fc_stats'])}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
