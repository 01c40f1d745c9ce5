"""fcsim speed benchmarks: physics alone, the paper scenario in-process, MPC solve times.

    make bench                                     # all sections, 3 repeats, table
    .venv/bin/python benchmarks/run.py --quick     # short smoke run (truncated scenarios, 1 repeat)
    .venv/bin/python benchmarks/run.py --only mpc --json
    .venv/bin/python benchmarks/run.py --check     # exit 1 if a target is missed

Measured at the default rates (physics 1 kHz, flight controller 500 Hz):
  physics   a hovering Simulator driven as the runner drives it (one sensor frame, then advance by one 2 ms
            controller period, per tick), and the bare jitted dynamics.integrate loop; real-time factor
            = simulated time / wall time, median of the repeats.
  scenario  paper-case1 and paper-case2 through fcsim.runner.run_scenario with LQI and with MPC; the wall time is
            RunResult.wall_time_s (the tick loop, including the reduced-attitude design at the failure), median
            of the repeats. One untimed warm-up run of each (scenario, controller) pair comes first, so numba
            compilation and cache loading are excluded.
  flood     a real-time flight (fcsim sitl --realtime) on three rotors (rotor 4 injected off over MAVLink)
            while gcs_scripts.flood sends FLOOD_RATE_PER_S datagrams/s (half valid MAVLink, half garbage) for 8 s
            to the API port: the loop's deadline overruns and period jitter, and the worst distance from the
            hold point in LOCAL_POSITION_NED.
  mpc       every ReducedAttitudeMPC.solve time from all OperatingPoint.mpc solvers (both families) of the
            flight controller's reduced-attitude controller, pooled over the timed MPC runs of each case;
            median, p99, max, number of solves and OSQP fallbacks (ReducedAttitudeMPC.failures).

This is a measurement, not a test: the exit code is 0 unless --check is given and a target is missed.
Progress goes to stderr; the table (or, with --json, a JSON document) goes to stdout.
"""

# ruff: noqa: E402  (the thread-count variables must be set before numpy is imported)
from __future__ import annotations

import os

# Before numpy is imported: BLAS threads make small-matrix calls much slower at the tail on 2 cores.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS"):
    os.environ.setdefault(_var, "1")
os.environ.setdefault("MPLBACKEND", "Agg")

from firmware_py.numerics import pin_blas_kernels

pin_blas_kernels()

import argparse
import datetime as _dt
import json
import math
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from fcsim.physics import dynamics as dyn
from fcsim.physics.simulator import PHYSICS_RATE_HZ, Simulator
from fcsim.runner import RunOutcome, run_scenario
from fcsim.scenarios import SCENARIOS
from firmware_py.airframe import load_airframe
from firmware_py.flight_controller import ControllerSettings, FlightController

REPO = Path(__file__).resolve().parent.parent
VEHICLE = "mueller2014"
CASES = ("paper-case1", "paper-case2")
CONTROLLERS = ("lqi", "mpc")
SECTIONS = ("physics", "scenario", "mpc", "sitl", "flood")

# Targets: (comparison, value).
PHYSICS_RTF_MIN = 200.0  # the target for the physics alone
SENSORS_RTF_MIN = 100.0  # our own floor for physics plus sensor simulation (noise, frames)
SCENARIO_RTF_MIN = {"lqi": 25.0, "mpc": 10.0}
MPC_P99_MAX_MS = 1.0
SITL_LOCKSTEP_RTF_MIN = 10.0  # paper scenario through two processes, LQI, --speed max
REALTIME_OVERRUN_MAX_PCT = 0.1  # real-time 500 Hz loop over 60 s
REALTIME_JITTER_P99_MAX_MS = 1.0
ROUND_TRIP_INFO_MS = 1.0  # no target in the issue: reported; flagged above 1 ms
FLOOD_OVERRUN_MAX_PCT = 1.0  # real-time flight on three rotors under >= 5,000 MAVLink datagrams/s
FLOOD_HOLD_MAX_M = 0.5
FLOOD_RATE_PER_S = 6000

FULL_SIM_S = 25.0  # the paper scenario's length; also the physics benchmark's simulated time
QUICK_PHYSICS_S = 5.0
QUICK_SCENARIO_S = 6.0  # failure at 1 s, spin-up, then several seconds of reduced-attitude flight


def log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


@dataclass
class Line:
    """One row of the results table."""

    section: str
    name: str
    value: float
    unit: str  # "x real time", "ms", "%" or "m"
    target: float
    at_least: bool  # True: value >= target passes; False: value <= target passes
    details: dict = field(default_factory=dict)
    note: str = ""

    @property
    def passed(self) -> bool:
        return self.value >= self.target if self.at_least else self.value <= self.target

    def measured_text(self) -> str:
        if self.unit == "x real time":
            return f"{self.value:,.1f}x" if self.value < 100 else f"{self.value:,.0f}x"
        return f"{self.value:.3f} {self.unit}"

    def target_text(self) -> str:
        sign = ">=" if self.at_least else "<="
        suffix = "x" if self.unit == "x real time" else f" {self.unit}"
        return f"{sign} {self.target:g}{suffix}"


# --- physics ------------------------------------------------------------------------------------------------------
def _hover_sim(airframe) -> Simulator:
    scenario = SCENARIOS[CASES[0]]  # same noise and wind as the paper scenario, so sensor frames cost the same
    sim = Simulator(airframe, seed=0, wind=scenario.wind, noise=scenario.noise)
    sim.place_in_hover((0.0, 0.0, 2.0))
    return sim


def _time_simulator(airframe, sim_s: float, ctrl_dt: float, sensors: bool = True) -> float:
    sim = _hover_sim(airframe)
    cmd = np.full(4, airframe.weight_n / 4)
    ticks = int(round(sim_s / ctrl_dt))
    started = time.perf_counter()
    for k in range(ticks):
        if sensors:
            sim.sensor_frame(k)
        sim.advance(cmd, ctrl_dt)
    wall = time.perf_counter() - started
    if not np.all(np.isfinite(sim.state)) or abs(sim.state[2] - 2.0) > 0.5:
        raise RuntimeError(f"hover benchmark drifted: state {sim.state[:3]}")
    return wall


def _integrate_args(airframe):
    sim = _hover_sim(airframe)
    cmd = np.full(4, airframe.weight_n / 4)
    return sim.state.copy(), cmd, np.ones(4), sim.params, np.zeros(3), sim.dt


def _time_integrate_chunks(airframe, sim_s: float, ctrl_dt: float) -> float:
    x, cmd, lam, k, wind, dt = _integrate_args(airframe)
    steps = int(round(ctrl_dt / dt))
    chunks = int(round(sim_s / ctrl_dt))
    integrate = dyn.integrate
    started = time.perf_counter()
    for _ in range(chunks):
        integrate(x, cmd, lam, k, wind, dt, steps)
    return time.perf_counter() - started


def _time_integrate_single(airframe, sim_s: float, ctrl_dt: float) -> float:
    x, cmd, lam, k, wind, dt = _integrate_args(airframe)
    steps = int(round(sim_s / dt))
    started = time.perf_counter()
    dyn.integrate(x, cmd, lam, k, wind, dt, steps)
    return time.perf_counter() - started


def bench_physics(repeat: int, sim_s: float) -> list[Line]:
    airframe = load_airframe(VEHICLE)
    ctrl_dt = 1.0 / ControllerSettings().rate_hz
    variants: list[tuple[str, Callable[..., float], str]] = [
        ("physics: Simulator.advance, 2 ms chunks", lambda a, s, c: _time_simulator(a, s, c, sensors=False),
         "Simulator.advance(cmd, 2 ms) per tick, hovering: the physics alone (touchdown checks included)"),
        ("physics: Simulator, 2 ms chunks + sensor frame", _time_simulator,
         "Simulator.sensor_frame + Simulator.advance(cmd, 2 ms) per tick, hovering, typical sensor noise"),
        ("physics: bare dynamics.integrate, 2 ms chunks", _time_integrate_chunks,
         "dynamics.integrate(..., steps=2) called from Python once per 2 ms"),
        ("physics: bare dynamics.integrate, one call", _time_integrate_single,
         "one dynamics.integrate call for the whole simulated time (jitted loop only)"),
    ]
    lines = []
    for name, fn, how in variants:
        fn(airframe, 0.2, ctrl_dt)  # warm-up: numba compilation / cache load
        walls = []
        for i in range(repeat):
            walls.append(fn(airframe, sim_s, ctrl_dt))
            log(f"  {name}: run {i + 1}/{repeat}: {walls[-1] * 1e3:.1f} ms")
        wall = statistics.median(walls)
        floor = SENSORS_RTF_MIN if "sensor" in name else PHYSICS_RTF_MIN
        lines.append(Line("physics", name, sim_s / wall, "x real time", floor, True, {
            "sim_time_s": sim_s,
            "wall_time_s_median": wall,
            "wall_times_s": walls,
            "per_tick_us": wall / (sim_s / ctrl_dt) * 1e6,
            "how": how,
        }, note=f"{wall * 1e3:.0f} ms wall for {sim_s:g} s; {wall / (sim_s / ctrl_dt) * 1e6:.1f} us per 2 ms tick"))
    return lines


# --- scenarios ----------------------------------------------------------------------------------------------------
@dataclass
class ScenarioRun:
    wall_time_s: float
    sim_time_s: float
    outcome: RunOutcome
    solve_times_s: list[float]
    failures: int
    design_time_s: float  # spent in FlightController.report_failure (reduced-attitude design), part of wall_time_s


def _mpc_solvers(fc: FlightController) -> list:
    reduced = fc.reduced
    if reduced is None:
        return []
    solvers, seen = [], set()
    for family in (reduced.spin_up, reduced.flight):
        for point in family.points:
            if point.mpc is not None and id(point.mpc) not in seen:
                seen.add(id(point.mpc))
                solvers.append(point.mpc)
    return solvers


def _run_once(case: str, controller: str, sim_s: float | None) -> ScenarioRun:
    scenario = SCENARIOS[case]
    if sim_s is not None:
        scenario = replace(scenario, duration_s=sim_s)
    captured: list[FlightController] = []
    design = [0.0]

    def hook(fc: FlightController) -> None:
        captured.append(fc)
        report = fc.report_failure

        def timed_report(rotors) -> None:  # times the gain-schedule (and QP) design at the failure
            started = time.perf_counter()
            report(rotors)
            design[0] += time.perf_counter() - started

        fc.report_failure = timed_report

    result = run_scenario(scenario, controller=controller, vehicle=VEHICLE, on_controller=hook)
    solvers = _mpc_solvers(captured[0])
    times = [t for s in solvers for t in s.solve_times_s]
    t = result.log["t"]
    return ScenarioRun(result.wall_time_s, float(t[-1]) if len(t) else 0.0, result.outcome, times,
                       sum(s.failures for s in solvers), design[0])


class ScenarioRuns:
    """Warm-up + timed runs per (case, controller), shared by the scenario and mpc sections."""

    def __init__(self, repeat: int, sim_s: float | None) -> None:
        self.repeat = repeat
        self.sim_s = sim_s
        self._runs: dict[tuple[str, str], list[ScenarioRun]] = {}

    def get(self, case: str, controller: str) -> list[ScenarioRun]:
        key = (case, controller)
        if key not in self._runs:
            log(f"  {case} {controller}: warm-up run (not timed)")
            _run_once(case, controller, self.sim_s)
            runs = []
            for i in range(self.repeat):
                runs.append(_run_once(case, controller, self.sim_s))
                r = runs[-1]
                log(f"  {case} {controller}: run {i + 1}/{self.repeat}: {r.wall_time_s:.2f} s wall, "
                    f"{r.sim_time_s:g} s simulated, {r.outcome.name.lower()}")
            self._runs[key] = runs
        return self._runs[key]


def bench_scenario(runs: ScenarioRuns) -> list[Line]:
    lines = []
    for controller in CONTROLLERS:
        for case in CASES:
            rs = runs.get(case, controller)
            walls = [r.wall_time_s for r in rs]
            wall = statistics.median(walls)
            sim_s = statistics.median(r.sim_time_s for r in rs)
            outcomes = sorted({r.outcome.name.lower() for r in rs})
            design = statistics.median(r.design_time_s for r in rs)
            note = (f"{wall:.2f} s wall for {sim_s:g} s (min {min(walls):.2f}, max {max(walls):.2f}); "
                    f"of which {design:.2f} s design at the failure")
            if outcomes != ["completed"]:
                note += f"; outcome {'/'.join(outcomes)}"
            lines.append(Line("scenario", f"scenario: {case}, {controller.upper()}", sim_s / wall, "x real time",
                              SCENARIO_RTF_MIN[controller], True, {
                                  "sim_time_s": sim_s,
                                  "wall_time_s_median": wall,
                                  "wall_times_s": walls,
                                  "outcomes": [r.outcome.name.lower() for r in rs],
                                  "design_time_s_median": design,
                                  "warm_up_runs": 1,
                              }, note=note))
    return lines


def _mpc_line(name: str, rs: list[ScenarioRun]) -> Line:
    times_ms = np.array([t for r in rs for t in r.solve_times_s]) * 1e3
    failures = sum(r.failures for r in rs)
    if times_ms.size == 0:
        return Line("mpc", name, float("inf"), "ms", MPC_P99_MAX_MS, False, {"solves": 0}, note="no MPC solves")
    med, p99, mx = (float(v) for v in (np.median(times_ms), np.percentile(times_ms, 99), times_ms.max()))
    return Line("mpc", name, p99, "ms", MPC_P99_MAX_MS, False, {
        "median_ms": med,
        "p99_ms": p99,
        "max_ms": mx,
        "solves": int(times_ms.size),
        "runs": len(rs),
        "osqp_fallbacks": failures,
    }, note=f"p99; median {med:.3f} ms, max {mx:.3f} ms, {times_ms.size} solves in {len(rs)} run(s), "
            f"{failures} OSQP fallbacks")


def bench_mpc(runs: ScenarioRuns) -> list[Line]:
    per_case = {case: runs.get(case, "mpc") for case in CASES}
    lines = [_mpc_line(f"mpc: solve time, {case}", rs) for case, rs in per_case.items()]
    lines.append(_mpc_line("mpc: solve time, both cases", [r for rs in per_case.values() for r in rs]))
    return lines


# --- report -------------------------------------------------------------------------------------------------------
def _git_state() -> dict:
    def git(*args: str) -> str:
        try:
            return subprocess.run(["git", *args], cwd=REPO, capture_output=True, text=True, timeout=10).stdout
        except (OSError, subprocess.SubprocessError):
            return ""

    return {"commit": git("rev-parse", "--short", "HEAD").strip(),
            "modified": [ln[3:] for ln in git("status", "--porcelain").splitlines() if ln]}


def _cpu_model() -> str:
    try:
        for ln in Path("/proc/cpuinfo").read_text().splitlines():
            if ln.startswith("model name"):
                return ln.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def metadata(args, repeat: int) -> dict:
    import numba
    import osqp
    import scipy

    return {
        "date_utc": _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%d %H:%M"),
        "cpus": os.cpu_count(),
        "cpu_model": _cpu_model(),
        "load_average_at_start": [round(v, 2) for v in os.getloadavg()],
        "python": platform.python_version(),
        "versions": {"numpy": np.__version__, "scipy": scipy.__version__, "numba": numba.__version__,
                     "osqp": osqp.__version__},
        "physics_rate_hz": PHYSICS_RATE_HZ,
        "controller_rate_hz": ControllerSettings().rate_hz,
        "vehicle": VEHICLE,
        "repeat": repeat,
        "quick": args.quick,
        "sections": args.only or list(SECTIONS),
        "warm_up": "one untimed run before each timed set (numba compilation excluded)",
        "git": _git_state(),
    }


def print_table(meta: dict, lines: list[Line]) -> None:
    print(f"fcsim benchmarks, {meta['date_utc']} UTC, {meta['cpus']} CPUs ({meta['cpu_model']}), "
          f"load {meta['load_average_at_start'][0]:.2f}, Python {meta['python']}, "
          + ", ".join(f"{k} {v}" for k, v in meta["versions"].items()))
    print(f"physics {meta['physics_rate_hz']} Hz, controller {meta['controller_rate_hz']} Hz, "
          f"vehicle {meta['vehicle']};"
          f" median of {meta['repeat']} repeat(s); each timed set follows one untimed warm-up run, so numba"
          " compilation is excluded")
    if meta["quick"]:
        print(f"QUICK MODE: physics {QUICK_PHYSICS_S:g} s, scenarios truncated to {QUICK_SCENARIO_S:g} s: "
              "smoke test only, figures are indicative")
    git = meta["git"]
    if git["commit"]:
        dirty = f", {len(git['modified'])} modified file(s)" if git["modified"] else ""
        print(f"tree: {git['commit']}{dirty}")
    print()
    w_name = max(len(ln.name) for ln in lines)
    w_meas = max(len(ln.measured_text()) for ln in lines)
    w_tgt = max(len(ln.target_text()) for ln in lines)
    print(f"{'benchmark':<{w_name}}  {'measured':>{w_meas}}  {'target':<{w_tgt}}  result  details")
    print("-" * (w_name + w_meas + w_tgt + 24))
    section = None
    for ln in lines:
        if section is not None and ln.section != section:
            print()
        section = ln.section
        print(f"{ln.name:<{w_name}}  {ln.measured_text():>{w_meas}}  {ln.target_text():<{w_tgt}}  "
              f"{'PASS' if ln.passed else 'FAIL':<6}  {ln.note}")
    failed = [ln for ln in lines if not ln.passed]
    print()
    print(f"{len(lines) - len(failed)}/{len(lines)} targets met" + (f"; missed: {', '.join(ln.name for ln in failed)}"
                                                                    if failed else ""))


def _steal_note(stats: dict) -> str:
    """The CPU time the hypervisor took during a real-time run ("fc stats" host_steal_s), for its note: on these
    virtual machines deadline overruns come in bursts, in the seconds with steal (RESULTS.md, 2026-12-20)."""
    steal = stats.get("host_steal_s")
    return "" if steal is None else f"; the hypervisor took {steal:.2f} s of CPU meanwhile"


def bench_sitl(repeat: int, quick: bool) -> list[Line]:
    """The paper scenario through the two SITL processes in lockstep, and the real-time loop over 60 s."""
    from fcsim.sitl.launcher import run_in_processes

    lines: list[Line] = []
    walls, medians, p99s = [], [], []
    for i in range(repeat):
        result = run_in_processes("paper-case1", controller="lqi", instance=90, speed="max",
                                  stderr=subprocess.DEVNULL)
        rtt = result.log.metadata["round_trip_ms"]
        walls.append(result.wall_time_s)
        medians.append(rtt["median"])
        p99s.append(rtt["p99"])
        log(f"  sitl lockstep paper-case1 LQI: run {i + 1}/{repeat}: {result.wall_time_s:.2f} s wall, "
            f"round trip median {rtt['median']:.3f} ms")
    wall = statistics.median(walls)
    lines.append(Line("sitl", "sitl: paper-case1 lockstep, 2 processes, LQI", FULL_SIM_S / wall, "x real time",
                      SITL_LOCKSTEP_RTF_MIN, True, {"wall_times_s": walls},
                      note=f"{wall:.2f} s wall for 25 s (the loop, from the first answered frame)"))
    lines.append(Line("sitl", "sitl: zenoh round trip per step, median", statistics.median(medians), "ms",
                      ROUND_TRIP_INFO_MS, False, {"medians_ms": medians},
                      note="sensors published -> actuators received, flight-controller step included"))
    lines.append(Line("sitl", "sitl: zenoh round trip per step, p99", statistics.median(p99s), "ms",
                      ROUND_TRIP_INFO_MS, False, {"p99s_ms": p99s}))
    scenario = "hover-loss-4" if quick else "endurance-loss-4"
    cmd = [sys.executable, "-m", "fcsim.cli", "sitl", "--realtime", "--instance", "91", "--scenario", scenario]
    log(f"  sitl real time: {scenario} (wall-clock paced) ...")
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=180)
    stats_line = next((ln for ln in proc.stderr.splitlines() if ln.startswith("fc stats:")), None)
    if stats_line is None:
        raise RuntimeError(f"real-time run printed no statistics:\n{proc.stderr[-2000:]}")
    stats = json.loads(stats_line.split(":", 1)[1])
    # Only a flight that ran the scenario to its end counts (one that ended early has few ticks to miss).
    done = next((ln for ln in proc.stderr.splitlines() if ln.startswith("[physics] done:")), "no '[physics] done' line")
    ran_out = proc.returncode == 0 and RunOutcome.COMPLETED.value in done
    note = f"{stats['overruns']} of {stats['ticks']} ticks ({scenario}){_steal_note(stats)}"
    if not ran_out:
        kept = Path(tempfile.mkstemp(prefix="fcsim-bench-realtime-", suffix=".log")[1])
        kept.write_text(proc.stderr)
        note += f"; NOT COUNTED: exit status {proc.returncode}, {done.removeprefix('[physics] ')} (stderr: {kept})"
        log(f"  sitl real time: the flight did not run to its end; its stderr is in {kept}")
    lines.append(Line("sitl", "sitl: real time 500 Hz, deadline overruns",
                      100 * stats["overrun_fraction"] if ran_out else math.nan, "%", REALTIME_OVERRUN_MAX_PCT, False,
                      stats, note=note))
    lines.append(Line("sitl", "sitl: real time 500 Hz, loop-period jitter p99",
                      stats["period_jitter_p99_ms"] if ran_out else math.nan, "ms", REALTIME_JITTER_P99_MAX_MS, False,
                      stats, note=f"max {stats['period_jitter_max_ms']:.1f} ms"))
    return lines


def bench_flood(quick: bool) -> list[Line]:
    """A MAVLink flood during a real-time flight after a rotor failure (the MAVLink issue's acceptance 4)."""

    from fcsim.testing import start_sitl
    from gcs_scripts.client import connect

    seconds = 4 if quick else 8
    log(f"  flood: {FLOOD_RATE_PER_S}/s for {seconds} s during a real-time flight on three rotors ...")
    with start_sitl(extra=("--realtime",), instance=92) as sitl, connect(sitl.pymavlink_url, sysid=sitl.sysid) as v:
        v.arm()
        v.takeoff(2.0)
        v.wait_height(2.0, 0.1, 30)
        v.inject_failure(4)
        v.wait_time(v.time_s + 5.0)  # the recovery transient is over
        hold, started, worst = v.position_ned(), v.time_s, 0.0
        flood = subprocess.Popen([sys.executable, "-m", "gcs_scripts.flood", "--target",
                                  f"127.0.0.1:{14580 + sitl.instance}", "--sysid", str(sitl.sysid), "--rate",
                                  str(FLOOD_RATE_PER_S), "--duration", str(seconds)], stdout=subprocess.PIPE,
                                 text=True)
        while flood.poll() is None:
            v.pump(0.05)
            if v.time_s > started:
                worst = max(worst, math.dist(hold, v.position_ned()))
        sent = json.loads(flood.stdout.read())
        sitl.stop()
        stats = json.loads(next(ln for ln in sitl.output().splitlines() if ln.startswith("fc stats:"))[9:])
    bad = stats["mavlink"].get("api_bad", 0)
    note = (f"{stats['overruns']} of {stats['ticks']} ticks; {sent['rate_per_s']:.0f} datagrams/s "
            f"({sent['valid']} valid, {sent['garbage']} garbage); {bad} counted bad by the endpoint"
            f"{_steal_note(stats)}")
    return [
        Line("flood", "flood: real time 500 Hz on 3 rotors, deadline overruns", 100 * stats["overrun_fraction"], "%",
             FLOOD_OVERRUN_MAX_PCT, False, {"sent": sent, "stats": stats}, note=note),
        Line("flood", "flood: loop-period jitter p99", stats["period_jitter_p99_ms"], "ms",
             REALTIME_JITTER_P99_MAX_MS, False, note=f"max {stats['period_jitter_max_ms']:.1f} ms"),
        Line("flood", "flood: worst distance from the hold point", worst, "m", FLOOD_HOLD_MAX_M, False),
    ]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description="fcsim speed benchmarks: physics real-time factor, paper scenario (LQI and MPC) real-time "
        "factor, MPC solve times. Measurement only: exit code 0 unless --check is given.",
        epilog="Targets: physics >= 200x real time; scenario >= 25x (LQI), >= 10x (MPC); MPC p99 <= 1 ms.",
    )
    parser.add_argument("--quick", action="store_true",
                        help=f"short smoke mode: {QUICK_PHYSICS_S:g} s of physics, scenarios truncated to "
                        f"{QUICK_SCENARIO_S:g} s, 1 repeat unless --repeat is given")
    parser.add_argument("--json", action="store_true", help="print a JSON document instead of the table")
    parser.add_argument("--repeat", type=int, default=None, metavar="N",
                        help="timed repeats per measurement, the median is reported (default 3; 1 with --quick)")
    parser.add_argument("--only", choices=SECTIONS, action="append",
                        help="run only this section (may be given more than once)")
    parser.add_argument("--check", action="store_true", help="exit 1 if any target is missed")
    args = parser.parse_args(argv)
    repeat = args.repeat if args.repeat is not None else (1 if args.quick else 3)
    if repeat < 1:
        parser.error("--repeat must be at least 1")
    sections = args.only or list(SECTIONS)

    meta = metadata(args, repeat)
    physics_s = QUICK_PHYSICS_S if args.quick else FULL_SIM_S
    runs = ScenarioRuns(repeat, QUICK_SCENARIO_S if args.quick else None)
    lines: list[Line] = []
    started = time.perf_counter()
    if "physics" in sections:
        log("physics ...")
        lines += bench_physics(repeat, physics_s)
    if "scenario" in sections:
        log("scenario ...")
        lines += bench_scenario(runs)
    if "mpc" in sections:
        log("mpc ...")
        lines += bench_mpc(runs)
    if "sitl" in sections:
        log("sitl ...")
        lines += bench_sitl(1 if args.quick else repeat, args.quick)
    if "flood" in sections:
        log("flood ...")
        lines += bench_flood(args.quick)
    meta["benchmark_wall_time_s"] = round(time.perf_counter() - started, 1)
    log(f"done in {meta['benchmark_wall_time_s']:.0f} s")

    if args.json:
        doc = {"meta": meta, "results": [
            {"section": ln.section, "name": ln.name, "value": ln.value, "unit": ln.unit,
             "target": ln.target, "comparison": ">=" if ln.at_least else "<=", "pass": ln.passed,
             "details": ln.details} for ln in lines]}
        print(json.dumps(doc, indent=2))
    else:
        print_table(meta, lines)
    return 1 if args.check and not all(ln.passed for ln in lines) else 0


if __name__ == "__main__":
    sys.exit(main())
