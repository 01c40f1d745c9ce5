"""Campaign benchmarks: the CPU a case costs, campaign throughput on 1 and 2 workers, and the command line's start-up.

    .venv/bin/python benchmarks/campaign.py              # all three, the table on stdout
    .venv/bin/python benchmarks/campaign.py --only case --json

  case        CPU time (time.process_time) of fly_case for 15 s flights in-process, warm (controllers designed and
              code compiled by an untimed first case): hover with rotor 4 lost (LQI and MPC, detected) and a
              nominal cruise; median of the repeats. Target: under 0.3 s of one core for 15 s of flight (LQI).
  throughput  a fixed 64-case sample of campaigns/envelope.toml (the first 64 of its cases) flown by a local pool of 1
              and of 2 workers: cases per minute, per minute per core, and the scaling from 1 to 2 workers.
  startup     wall time of `fcsim --help` and of `fcsim scenario paper-case1 --json --no-plots` (median of 5 runs).
              Targets: under 0.3 s and under 1.5 s.

The machine's steal (hypervisor) time over each measurement is reported beside it: these are 2-core VMs whose
neighbours take CPU at times. A measurement, not a test: exit code 0 unless --check is given and a target is missed.
"""

# ruff: noqa: E402  (the thread-count variables must be set before numpy is imported)
from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS"):
    os.environ.setdefault(_var, "1")
os.environ.setdefault("MPLBACKEND", "Agg")

from firmware_py.numerics import pin_blas_kernels as _pin

_pin()

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

from fcsim.campaign import LocalPool, expand, load_spec, parse_spec
from fcsim.campaign.flight import fly_case, warm_up
from firmware_py.service import host_steal_s

REPO = Path(__file__).resolve().parent.parent
SECTIONS = ("case", "throughput", "startup")
CASE_CPU_MAX_S = 0.3  # for 15 s of flight, LQI
HELP_MAX_S = 0.3
SCENARIO_MAX_S = 1.5
FLIGHT_S = 15.0

CASE_SPEC = """
[campaign]
name = "bench"
scenario = "hover"
duration_s = 15.0
seed = 7
hold_s = 4.0
[axes]
rotors = ["4", "none"]
controller = ["lqi", "mpc"]
"""


def log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def _steal() -> float:
    value = host_steal_s()
    return float("nan") if value is None else value


def bench_case(repeat: int) -> list[dict]:
    """CPU seconds of one 15 s case, by controller and failure (the whole 15 s flown: no landing cuts it short)."""
    out = []
    cases = expand(parse_spec(CASE_SPEC))
    warm_up(cases)
    for case in cases:
        fly_case(case)  # untimed: the first flight of a kind loads what the next ones reuse
        cpu, flown = [], []
        steal = _steal()
        for seed in range(repeat):
            started = time.process_time()
            row = fly_case(replace(case, seed=seed, hold_s=FLIGHT_S + 1.0, duration_s=FLIGHT_S))
            cpu.append(time.process_time() - started)
            flown.append(row["flight_time_s"])
        label = f"{'rotor 4 lost' if case.rotors == '4' else 'nominal'}, {case.controller}"
        median = statistics.median(cpu)
        out.append({"name": f"case cpu ({label})", "value": median, "unit": "s per 15 s of flight",
                    "target": CASE_CPU_MAX_S if case.controller == "lqi" else None,
                    "details": {"runs": repeat, "min": min(cpu), "max": max(cpu), "flight_s": statistics.median(flown),
                                "us_per_tick": 1e6 * median / (FLIGHT_S * 500), "steal_s": _steal() - steal}})
    return out


def bench_throughput(cases_n: int) -> list[dict]:
    spec = load_spec(REPO / "campaigns" / "envelope.toml")
    subset = expand(spec)[:cases_n]
    rates = {}
    out = []
    for workers in (1, 2):
        steal = _steal()
        started = time.monotonic()
        LocalPool(workers).run(subset, lambda row: None)  # the backend alone: no store, no plots
        wall = time.monotonic() - started
        rates[workers] = 60.0 * len(subset) / wall
        out.append({"name": f"throughput, {workers} worker{'s' * (workers > 1)}", "value": rates[workers],
                    "unit": "cases/min", "target": None,
                    "details": {"cases": len(subset), "wall_s": wall, "per_core": rates[workers] / workers,
                                "steal_s": _steal() - steal}})
    out.append({"name": "scaling 1 -> 2 workers", "value": rates[2] / rates[1], "unit": "x", "target": None,
                "details": {}})
    return out


def bench_startup(repeat: int) -> list[dict]:
    fcsim = str(Path(sys.executable).parent / "fcsim")
    commands = {"fcsim --help": ([fcsim, "--help"], HELP_MAX_S),
                "fcsim scenario paper-case1 --json --no-plots": (
                    [fcsim, "scenario", "paper-case1", "--json", "--no-plots", "--out", tempfile.mkdtemp()],
                    SCENARIO_MAX_S)}
    out = []
    for name, (argv, target) in commands.items():
        subprocess.run(argv, capture_output=True, check=True)  # warm the file cache
        times = []
        steal = _steal()
        for _ in range(repeat):
            started = time.perf_counter()
            subprocess.run(argv, capture_output=True, check=True)
            times.append(time.perf_counter() - started)
        out.append({"name": name, "value": statistics.median(times), "unit": "s", "target": target,
                    "details": {"runs": repeat, "min": min(times), "max": max(times), "steal_s": _steal() - steal}})
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", choices=SECTIONS, action="append", help="run only this section (repeatable)")
    parser.add_argument("--repeat", type=int, default=5, help="timed repeats (default 5)")
    parser.add_argument("--cases", type=int, default=64, help="throughput: cases of the envelope flown (default 64)")
    parser.add_argument("--json", action="store_true", help="print JSON instead of the table")
    parser.add_argument("--check", action="store_true", help="exit 1 if a target is missed")
    args = parser.parse_args(argv)
    sections = args.only or list(SECTIONS)
    lines: list[dict] = []
    runs = {"case": lambda: bench_case(args.repeat), "throughput": lambda: bench_throughput(args.cases),
            "startup": lambda: bench_startup(args.repeat)}
    for section, run in runs.items():
        if section in sections:
            log(f"{section} ...")
            lines += run()
    for line in lines:
        line["pass"] = None if line["target"] is None else line["value"] <= line["target"]
    if args.json:
        print(json.dumps(lines, indent=2))
    else:
        for line in lines:
            verdict = {None: "", True: "PASS", False: "FAIL"}[line["pass"]]
            target = f"<= {line['target']:g}" if line["target"] is not None else ""
            details = ", ".join(f"{k} {v:.3g}" if isinstance(v, float) else f"{k} {v}"
                                for k, v in line["details"].items())
            print(f"{line['name']:<48} {line['value']:9.3f} {line['unit']:<22} {target:<8} {verdict:<4}  {details}")
    return 1 if args.check and any(line["pass"] is False for line in lines) else 0


if __name__ == "__main__":
    sys.exit(main())
