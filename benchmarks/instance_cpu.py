"""The CPU an SITL instance costs: to come up, and per second of wall clock while it stands on the ground, by process.

    .venv/bin/python benchmarks/instance_cpu.py                    # speeds 1 and 4, 3 instances each, a table
    .venv/bin/python benchmarks/instance_cpu.py --speed 2 --repeat 5 --idle-s 20 --json
    .venv/bin/python benchmarks/instance_cpu.py --controller mpc --speed 1 --repeat 2

Each instance is started as the tests start one (fcsim.testing.start_sitl: `fcsim sitl`, lockstep at --speed, LQI
or --controller, MAVLink on); "boot" is the CPU time (user + system, /proc/PID/stat) each process has used when the
instance is ready, "idle" what each uses over the next --idle-s seconds of wall clock, disarmed on the ground, as cores
(CPU s per wall s), and how much each process's resident memory grew meanwhile (MB; a long --idle-s at a high
--speed shows whether it levels off). The median over --repeat instances is reported. The test suite is mostly
this: about 70 instances come up in `make test`, and each stands or flies for tens of seconds
(benchmarks/RESULTS.md).
A measurement, not a test: progress on stderr, the table (or JSON) on stdout.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time

from fcsim.testing import instance_processes, start_sitl

PROCESSES = ("launcher", "physics", "fc", "endpoint")
PARTS = {"boot": "CPU s to come up", "idle": "cores on the ground", "growth": "MB more meanwhile"}


def cpu_s(pid: int) -> float:
    """User + system CPU seconds of a process so far."""
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def rss_mb(pid: int) -> float:
    """Resident memory of a process (MB)."""
    with open(f"/proc/{pid}/status") as f:
        return next(int(line.split()[1]) for line in f if line.startswith("VmRSS")) / 1024


def measure(speed: str, idle_s: float, controller: str = "lqi") -> dict[str, dict[str, float]]:
    """{"boot": {process: CPU s}, "idle": {process: cores}, "growth": {process: MB}} of one instance."""
    with start_sitl(speed=speed, controller=controller) as sitl:
        pids = {**instance_processes(sitl.instance), "launcher": sitl.process.pid}
        boot = {name: cpu_s(pid) for name, pid in pids.items()}
        memory = {name: rss_mb(pid) for name, pid in pids.items()}
        time.sleep(idle_s)
        idle = {name: (cpu_s(pid) - boot[name]) / idle_s for name, pid in pids.items()}
        growth = {name: rss_mb(pid) - memory[name] for name, pid in pids.items()}
    return {"boot": boot, "idle": idle, "growth": growth}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--speed", action="append", help="lockstep speed (may be given more than once; default 1, 4)")
    parser.add_argument("--repeat", type=int, default=3, help="instances per speed, the median is reported")
    parser.add_argument("--idle-s", type=float, default=10.0, help="wall seconds measured on the ground")
    parser.add_argument("--controller", choices=("lqi", "mpc"), default="lqi", help="reduced-attitude controller")
    parser.add_argument("--json", action="store_true", help="print a JSON document instead of the table")
    args = parser.parse_args(argv)
    if args.repeat < 1 or args.idle_s <= 0:
        parser.error("--repeat must be at least 1 and --idle-s positive")
    results = {}
    for speed in args.speed or ["1", "4"]:
        runs = []
        for i in range(args.repeat):
            print(f"speed {speed}: instance {i + 1}/{args.repeat} ...", file=sys.stderr, flush=True)
            runs.append(measure(speed, args.idle_s, args.controller))
        results[speed] = {part: {p: statistics.median(r[part][p] for r in runs) for p in PROCESSES}
                          for part in PARTS}
    if args.json:
        print(json.dumps({"idle_s": args.idle_s, "repeat": args.repeat, "controller": args.controller,
                          "speeds": results}, indent=2))
        return 0
    print(f"{'speed':>5}  {'what':<22}" + "".join(f"{p:>10}" for p in PROCESSES) + f"{'total':>10}")
    for speed, r in results.items():
        for part, unit in PARTS.items():
            row = r[part]
            print(f"{speed:>5}  {unit:<22}" + "".join(f"{row[p]:>10.2f}" for p in PROCESSES)
                  + f"{sum(row.values()):>10.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
