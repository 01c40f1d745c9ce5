"""Where a lockstep tick goes: paper-case1 (LQI) through the two SITL processes at --speed max, split into stages.

    .venv/bin/python benchmarks/lockstep_breakdown.py [--scenario paper-case1] [--controller lqi] [--json]

Each process stamps its sensor and actuator frames on the way (time.perf_counter_ns, CLOCK_MONOTONIC, which the
two processes share): the physics when its put of sensors k starts and returns, the flight controller when its
loop has the frame (FrameInbox.get returns) and when its put of actuators k starts and returns, and the physics
when its loop has the answer. The stamps are taken by wrappers around firmware_py.transport.FrameInbox and
publisher, installed at interpreter start through a sitecustomize module in a temporary directory (PYTHONPATH);
the processes' own code is unchanged. Stages are matched by time (the latest stamp before, the first after),
over the ticks after the first 200. The loop's own time (perf_counter) and its thread's CPU time
(time.thread_time_ns) are both given for the two compute stages: equal figures mean the code ran, not waited.
Stamping adds about 1 us a stamp. This is a measurement, not a test.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import textwrap
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
INSTANCE = 93  # benchmarks use 90-93; tests 11-43

# Installed into both processes (and the launcher, which records nothing) when FCSIM_BREAKDOWN names a directory.
SITECUSTOMIZE = textwrap.dedent("""
    import atexit, os, sys, time
    _out = os.environ.get("FCSIM_BREAKDOWN")
    if _out:
        import numpy as np
        import firmware_py.transport as T
        _wall, _cpu = {}, {}

        def _stamp(name):
            _wall.setdefault(name, []).append(time.perf_counter_ns())
            _cpu.setdefault(name, []).append(time.thread_time_ns())

        _init, _get, _publisher = T.FrameInbox.__init__, T.FrameInbox.get, T.publisher

        def _inbox_init(self, session, key_expr, *args, **kwargs):
            self._topic = key_expr.rsplit("/", 1)[-1]
            _init(self, session, key_expr, *args, **kwargs)

        def _inbox_get(self, timeout):
            payload = _get(self, timeout)
            if payload is not None:
                _stamp("taken_" + self._topic)
            return payload

        def _traced_publisher(session, key_expr, *args, **kwargs):
            put, topic = _publisher(session, key_expr, *args, **kwargs), key_expr.rsplit("/", 1)[-1]
            if topic not in ("sensors", "actuators"):
                return put

            def traced(payload):
                _stamp("put_" + topic)
                put(payload)
                _stamp("sent_" + topic)
            return traced

        T.FrameInbox.__init__, T.FrameInbox.get = _inbox_init, _inbox_get
        T.publisher = _traced_publisher

        @atexit.register
        def _save():
            role = "physics" if "physics_process" in " ".join(sys.argv) else "fc"
            if _wall:
                np.savez(os.path.join(_out, role + ".npz"),
                         **{k: np.array(v) for k, v in _wall.items()},
                         **{"cpu_" + k: np.array(v) for k, v in _cpu.items()})
""")

SKIP_TICKS = 200  # start-up: caches, the first answers
END_TICKS = 10  # the last ticks, whose later stamps (the next tick's) may be missing


def _latest_at_or_before(stamps: np.ndarray, events: np.ndarray) -> np.ndarray:
    return stamps[np.maximum(np.searchsorted(stamps, events, side="right") - 1, 0)]


def _index_after(stamps: np.ndarray, events: np.ndarray) -> np.ndarray:
    return np.minimum(np.searchsorted(stamps, events, side="left"), len(stamps) - 1)


def stages(physics: dict[str, np.ndarray], fc: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Per-tick durations (us) of each stage, from the two processes' stamps (ns)."""
    fc_taken, fc_put, fc_sent = fc["taken_sensors"], fc["put_actuators"], fc["sent_actuators"]
    n = min(len(fc_put), len(fc_taken))
    fc_taken, fc_put, fc_sent = fc_taken[:n], fc_put[:n], fc_sent[:n]
    ph_put = _latest_at_or_before(physics["put_sensors"], fc_taken)
    ph_sent = physics["sent_sensors"][_index_after(physics["sent_sensors"], ph_put)]
    i_taken = _index_after(physics["taken_actuators"], fc_put)
    ph_taken = physics["taken_actuators"][i_taken]
    i_next = _index_after(physics["put_sensors"], ph_taken + 1)
    ph_next = physics["put_sensors"][i_next]
    cpu_fc = fc["cpu_put_actuators"][:n] - fc["cpu_taken_sensors"][:n]
    cpu_physics = physics["cpu_put_sensors"][i_next] - physics["cpu_taken_actuators"][i_taken]
    out = {
        "physics put of sensors (returns)": ph_sent - ph_put,
        "sensors: physics put -> FC loop has the frame": fc_taken - ph_put,
        "FC loop: frame taken -> put of actuators": fc_put - fc_taken,
        "  the same, CPU time of the FC loop's thread": cpu_fc,
        "FC put of actuators (returns)": fc_sent - fc_put,
        "actuators: FC put -> physics loop has the answer": ph_taken - fc_put,
        "physics loop: answer taken -> put of sensors k+1": ph_next - ph_taken,
        "  the same, CPU time of the physics loop's thread": cpu_physics,
        "whole tick (put of sensors k -> k+1)": ph_next - ph_put,
    }
    return {name: d[SKIP_TICKS:-END_TICKS] / 1e3 for name, d in out.items()}


def in_process(scenario: str, controller: str) -> dict[str, float]:
    """CPU time (us) per tick of the flight controller (FlightController.answer and after_answer) and of the rest
    of the tick when the same scenario is flown in-process (fcsim.runner.run_scenario, after one untimed warm-up
    flight), for comparison."""
    import time

    from fcsim.runner import run_scenario
    from firmware_py.flight_controller import FlightController

    methods, spent = {name: getattr(FlightController, name) for name in ("answer", "after_answer")}, [0]

    def timed(method):
        def call(self, *args):
            began = time.thread_time_ns()
            try:
                return method(self, *args)
            finally:
                spent[0] += time.thread_time_ns() - began
        return call

    run_scenario(scenario, controller=controller)
    for name, method in methods.items():
        setattr(FlightController, name, timed(method))
    try:
        began = time.thread_time_ns()
        result = run_scenario(scenario, controller=controller)
        total = time.thread_time_ns() - began
    finally:
        for name, method in methods.items():
            setattr(FlightController, name, method)
    ticks = len(result.log)
    return {"fc_step_us": spent[0] / ticks / 1e3, "rest_us": (total - spent[0]) / ticks / 1e3}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--scenario", default="paper-case1")
    p.add_argument("--controller", default="lqi", choices=("lqi", "mpc"))
    p.add_argument("--json", action="store_true", help="print a JSON document instead of the table")
    args = p.parse_args(argv)
    from fcsim.scenarios import SCENARIOS
    from fcsim.sitl.launcher import run_in_processes

    with tempfile.TemporaryDirectory(prefix="fcsim-breakdown-") as tmp:
        (Path(tmp) / "sitecustomize.py").write_text(SITECUSTOMIZE)
        env = {
            "FCSIM_BREAKDOWN": tmp,
            "PYTHONPATH": os.pathsep.join(filter(None, [tmp, str(REPO), os.environ.get("PYTHONPATH")])),
        }
        os.environ.update(env)  # read by the two processes the launcher starts; this one is not traced
        sys.stderr.write(f"{args.scenario} ({args.controller}) through two processes, lockstep, --speed max ...\n")
        with open(os.devnull, "w") as quiet:
            result = run_in_processes(
                args.scenario, controller=args.controller, instance=INSTANCE, speed="max", stderr=quiet
            )
        physics, fc = (dict(np.load(Path(tmp) / f"{role}.npz")) for role in ("physics", "fc"))
    table = stages(physics, fc)
    rtf = SCENARIOS[args.scenario].duration_s / result.wall_time_s
    summary = {
        "scenario": args.scenario,
        "controller": args.controller,
        "real_time_factor": rtf,
        "ticks": int(len(next(iter(table.values())))),
        "stages_us": {
            k: {"median": float(np.median(v)), "p90": float(np.percentile(v, 90)), "mean": float(v.mean())}
            for k, v in table.items()
        },
    }
    sys.stderr.write("the same in-process, for comparison ...\n")
    summary["in_process_cpu_us_per_tick"] = in_process(args.scenario, args.controller)
    if args.json:
        print(json.dumps(summary, indent=2))
        return 0
    print(
        f"{args.scenario}, {args.controller}, lockstep --speed max: {summary['real_time_factor']:.1f}x real time "
        f"({summary['ticks']} ticks after the first {SKIP_TICKS})"
    )
    print(f"{'stage':52s} {'median':>8s} {'p90':>8s} {'mean':>8s}  (us)")
    for name, s in summary["stages_us"].items():
        print(f"{name:52s} {s['median']:8.1f} {s['p90']:8.1f} {s['mean']:8.1f}")
    cmp = summary["in_process_cpu_us_per_tick"]
    print(
        f"in-process, CPU per tick (mean): the flight controller's tick {cmp['fc_step_us']:.1f} us, "
        f"the rest of the tick {cmp['rest_us']:.1f} us"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
