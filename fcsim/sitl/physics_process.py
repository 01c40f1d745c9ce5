"""The physics process of a SITL instance: owns time in lockstep, free-runs on the wall clock in real time.

    python -m fcsim.sitl.physics_process --instance 0 [--scenario NAME] [--mode lockstep|realtime] ...

Lockstep: publish the sensor frame of tick k, wait for the actuator frame answering k, integrate one controller
period, repeat. A reply that does not come within RESEND_S is re-requested by publishing the same sensor frame
again (the flight controller answers a repeated frame with the same actuator frame), so sim time never jumps.
Without an answer for PEER_TIMEOUT_S the flight controller is reported dead and the process exits with status 3.
Real time: after a first answered frame, free-run on the wall clock: publish sensors at the start of each
period, integrate at its end with the newest command (held if none came).
Both modes: every TRUTH_EVERY ticks (100 Hz of sim time) the true state of the tick (a TRUTH frame, no sensor
noise) goes out on fcsim/<instance>/truth from a publisher thread, right after that tick's sensor frame. It never
waits for a receiver (a slow one misses frames) and draws no random numbers: lockstep runs stay bit-identical.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np

from fcsim.flightlog import WorldEvent
from fcsim.runner import CONTROL_PERIOD_S, ScenarioWorld
from fcsim.scenarios import SCENARIOS, scenario_from_json, service_scenario
from fcsim.sitl.pacing import Pacer, parse_speed
from firmware_py import forking, wire
from firmware_py.airframe import AirframeError, load_airframe
from firmware_py.frames import ActuatorFrame
from firmware_py.service import FrameGate, serve, settle_memory, timing_samples
from firmware_py.transport import FrameInbox, Inbox, LatestPublisher, PortInUse, instance_session, key, publisher
from firmware_py.zenoh_auth import CredentialError, default_directory

RESEND_S = 0.02
PEER_TIMEOUT_S = 1.0
STARTUP_TIMEOUT_S = 30.0
REALTIME_MARGIN_S = 0.0003  # integrate this long before the period ends
EXIT_PEER_LOST = 3
TRUTH_PERIOD_S = 0.01  # sim time between TRUTH frames, s
TRUTH_EVERY = round(TRUTH_PERIOD_S / CONTROL_PERIOD_S)  # ticks between TRUTH frames (5 at the 2 ms period)


def log(msg: str) -> None:
    # One write per line: both processes of an instance may share one stderr.
    sys.stderr.write(f"[physics] {msg}\n")
    sys.stderr.flush()


def warm_up(airframe) -> None:
    """Load the compiled physics (gusts and sensor noise on), and a world tick logged and not (a service), once
    before the first frame, so tick 0 -> 1 takes no longer than any other (on a fresh machine numba compiles here,
    and the flight controller would report a silent physics)."""
    from fcsim.physics.environment import TYPICAL_NOISE, Wind
    from fcsim.physics.simulator import Simulator

    sim = Simulator(airframe, noise=TYPICAL_NOISE, wind=Wind(gust_std_m_s=0.5))
    sim.place_in_hover((0.0, 0.0, 2.0))
    sim.sensor_frame(0)
    sim.advance(np.full(4, airframe.weight_n / 4), CONTROL_PERIOD_S)
    sim.place_in_hover((0.0, 0.0, 0.05))  # and a touchdown: the rotors stopped just above the ground
    for _ in range(int(1.0 / CONTROL_PERIOD_S)):
        sim.advance(np.zeros(4), CONTROL_PERIOD_S)
        if sim.touchdowns:
            break
    for record in (True, False):  # a tick of a logged world and of a service's (no log: state_checks alone)
        world = ScenarioWorld(service_scenario(), airframe, 0, "lqi")
        world.record = record
        world.after_tick(0.0, ActuatorFrame(0), last=False)


class PhysicsProcess:
    def __init__(self, args: argparse.Namespace) -> None:
        self.args = args
        self.instance = args.instance
        airframe = load_airframe(args.plant or args.vehicle)
        if args.scenario_file:
            self.scenario = scenario_from_json(Path(args.scenario_file).read_text())
        else:
            self.scenario = SCENARIOS[args.scenario] if args.scenario else service_scenario()
        warm_up(airframe)
        self.world = ScenarioWorld(self.scenario, airframe, args.seed, args.controller)
        settle_memory()
        # The service runs until stopped: keep no flight log unless one was asked for.
        self.world.record = bool(args.scenario or args.scenario_file or args.log_out)
        self.session = instance_session(args.instance, "physics", lockstep=args.mode == "lockstep",
                                        credentials=args.zenoh_credentials or default_directory(args.instance))
        self.put_sensors = publisher(self.session, key(args.instance, "sensors"))
        self.actuators = FrameInbox(self.session, key(args.instance, "actuators"), spin=math.isinf(args.speed))
        self.faults = Inbox(self.session, key(args.instance, "faults"))
        self.events = Inbox(self.session, key(args.instance, "events"))
        self.truth = LatestPublisher(self.session, key(args.instance, "truth"))
        self.gate = FrameGate(log)
        self.resends = 0
        self.stop = False
        self._started: float | None = None
        self._ended = False  # the run came to its end (the scenario's, or an outcome such as a crash)
        self.round_trips = timing_samples()  # wall time from publishing sensors k to receiving actuators k (s), k > 0

    # --- shared per tick ---------------------------------------------------------------------------------
    def _apply_external_faults(self, t: float) -> None:
        for payload in self.faults.drain():
            cmd = self.gate.decode(wire.decode_fault, payload, "fault")
            if cmd is None:
                continue
            self.world.sim.set_fault(cmd.rotor, cmd.fault)
            self.world.log.add_event(t, f"fault: rotor {cmd.rotor} {cmd.fault.describe()}", WorldEvent.FAULT,
                                     frozenset({cmd.rotor}))

    def _sensors(self, k: int) -> bytes:
        """The SENSORS payload of tick k: the simulator's noisy readings now (draws the tick's noise)."""
        sim = self.world.sim
        return wire.encode_readings(wire.Kind.SENSORS, k, sim.time_s, sim.sensor_readings())

    def _publish_truth(self, k: int) -> None:
        """On every TRUTH_EVERY-th tick, hand the true state of tick k to the truth publisher (returns at once),
        while anyone subscribes to it (the flight controller does when it serves MAVLink)."""
        if k % TRUTH_EVERY == 0 and self.truth.wanted:
            sim = self.world.sim
            self.truth.put(wire.encode_readings(wire.Kind.TRUTH, k, sim.time_s, sim.truth_readings()))

    def _collect_events(self) -> None:
        for payload in self.events.drain():
            event = self.gate.decode(wire.decode_event, payload, "event")
            if event is not None:
                self.world.add_controller_events((event,))

    # --- lockstep ----------------------------------------------------------------------------------------
    def _await_actuators(self, k: int, sensors: bytes) -> ActuatorFrame | None:
        waited = 0.0
        # The first answer may take a while: the flight controller starts and connects.
        limit = STARTUP_TIMEOUT_S if k == 0 else PEER_TIMEOUT_S
        while not self.stop:
            payload = self.actuators.get(timeout=RESEND_S)
            if payload is None:
                waited += RESEND_S
                if waited >= limit:
                    return None
                self.resends += 1
                self.put_sensors(sensors)  # re-request: the same frame again
                continue
            decoded = self.gate.decode(wire.decode_actuators, payload, "actuator")
            if decoded is None:
                continue
            if decoded[0].seq == k:
                return decoded[0]
            if decoded[0].seq > k:  # an answer to a frame not sent yet: never adopted
                self.gate.reject("actuator", f"answer to sequence {decoded[0].seq} while waiting for {k}")
            # an older (duplicate) answer: ignore it
        return None

    def run_lockstep(self) -> int:
        pacer = Pacer(self.args.speed)
        self._started = None
        duration = self.scenario.duration_s
        ticks = math.inf if math.isinf(duration) else int(round(duration / CONTROL_PERIOD_S))
        k = 0
        while not self.stop:
            t = k * CONTROL_PERIOD_S
            self.world.before_tick(t)
            self._apply_external_faults(t)
            sensors = self._sensors(k)
            sent = time.perf_counter()
            self.put_sensors(sensors)
            self._publish_truth(k)
            act = self._await_actuators(k, sensors)
            if k > 0:  # the first answer waits for the flight controller to start
                self.round_trips.append(time.perf_counter() - sent)
            else:
                self._started = time.monotonic()  # the loop's speed is timed from the first answer
                pacer = Pacer(self.args.speed)
            if act is None:
                if self.stop:
                    break
                log(f"flight controller lost: no actuator frame for {PEER_TIMEOUT_S:g} s at t = {t:.3f} s")
                return EXIT_PEER_LOST
            self._collect_events()
            if self.world.after_tick(t, act, last=k >= ticks):
                self._ended = True
                break
            k += 1
            pacer.wait_until(k * CONTROL_PERIOD_S)
        return 0

    # --- real time ---------------------------------------------------------------------------------------
    def run_realtime(self) -> int:
        period = CONTROL_PERIOD_S
        # Handshake as in lockstep for tick 0, so the wall clock starts once the flight controller answers.
        self.world.before_tick(0.0)
        sensors = self._sensors(0)
        self.put_sensors(sensors)
        self._publish_truth(0)
        first = self._await_actuators(0, sensors)
        if first is None:
            if self.stop:
                return 0
            log("flight controller never answered")
            return EXIT_PEER_LOST
        latest = first
        start = self._started = time.monotonic()
        duration = self.scenario.duration_s
        last_heard = start
        if self.world.after_tick(0.0, latest, last=False):
            self._ended = True
            return 0
        k = 1
        while not self.stop:
            t = k * period
            if t > duration:
                self._ended = True
                break
            self.world.before_tick(t)
            self._apply_external_faults(t)
            self.put_sensors(self._sensors(k))
            self._publish_truth(k)
            # Let the flight controller answer within this period, then integrate it with the newest command.
            delay = start + (k + 1) * period - REALTIME_MARGIN_S - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            for payload in self.actuators.drain():
                decoded = self.gate.decode(wire.decode_actuators, payload, "actuator")
                if decoded is None or decoded[0].seq <= latest.seq:
                    continue
                if decoded[0].seq > k:  # answers a sensor frame not published yet
                    self.gate.reject("actuator", f"answer to sequence {decoded[0].seq} at tick {k}")
                    continue
                latest, last_heard = decoded[0], time.monotonic()
            if time.monotonic() - last_heard > PEER_TIMEOUT_S:
                log(f"flight controller lost: no actuator frame for {PEER_TIMEOUT_S:g} s at t = {t:.3f} s")
                return EXIT_PEER_LOST
            self._collect_events()
            if self.world.after_tick(t, latest, last=False):
                self._ended = True
                break
            k += 1
        return 0

    def finish(self) -> None:
        self.gate.flush()
        self.put_sensors(wire.encode_end(self.world.sim.steps))
        self.truth.close()
        w = self.world
        loop_s = time.monotonic() - self._started if self._started else float("nan")
        rtt = np.array(self.round_trips) * 1e3 if self.round_trips else np.full(1, np.nan)
        w.log.metadata.update(
            round_trip_ms={
                "median": float(np.median(rtt)),
                "p99": float(np.percentile(rtt, 99)),
                "max": float(rtt.max()),
            }
        )
        if self.args.mode == "lockstep":  # real time measures no round trips
            log(
                f"lockstep round trip (sensors out -> actuators in): median {np.median(rtt):.3f} ms, "
                f"p99 {np.percentile(rtt, 99):.3f} ms, max {rtt.max():.1f} ms"
            )
        w.log.metadata.update(
            loop_wall_s=loop_s,
            outcome=w.outcome.name,
            rejected_frames=self.gate.rejected,
            resends=self.resends,
            truth_dropped=self.truth.dropped,  # TRUTH frames replaced by a newer one before they went out
            touchdowns=[t.__dict__ for t in w.sim.touchdowns],
            mode=self.args.mode,
        )
        if self.args.log_out:
            w.log.save(Path(self.args.log_out))
        # A run stopped by a signal did not run to its end, whatever the outcome so far says.
        ended = w.outcome.value if self._ended or not self.stop else "stopped (SIGTERM or SIGINT)"
        log(
            f"done: {ended}; sim time {w.sim.time_s:.3f} s in {loop_s:.2f} s wall "
            f"({w.sim.time_s / loop_s:.1f}x real time); {self.resends} re-requests, "
            f"{self.gate.rejected} rejected frames"
        )
        self.actuators.close()
        self.session.close()


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m fcsim.sitl.physics_process", description=__doc__.splitlines()[0])
    p.add_argument("--instance", type=int, default=0, help="instance number (offsets ports and keys)")
    p.add_argument("--vehicle", default="mueller2014", help="airframe preset or .toml path")
    p.add_argument("--controller", default="lqi", help="recorded in the log's metadata")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--scenario", help="fly this scenario's physics side (default: the service, from the ground)")
    p.add_argument("--scenario-file", help="fly the scenario of this JSON file (fcsim.scenarios.scenario_to_json)")
    p.add_argument("--plant", help="airframe .toml the physics flies instead of --vehicle (the flight controller's "
                   "vehicle): a mismatched true vehicle")
    p.add_argument("--mode", choices=("lockstep", "realtime"), default="lockstep")
    p.add_argument("--speed", type=parse_speed, default=math.inf, help="lockstep pacing: 1, N or max")
    p.add_argument("--log-out", help="write the flight log (.npz, exact) here at the end")
    p.add_argument("--zenoh-credentials", type=Path, metavar="DIR",
                   help="the instance's zenoh credentials (default $FCSIM_ZENOH_CREDENTIALS or the runtime "
                   "directory's fcsim-UID/instance-N, which fcsim sitl fills)")
    return p


def main(argv: list[str] | None = None) -> int:
    forking.die_with_named_parent()  # when a launcher with threads exec'd this process
    args = build_parser().parse_args(argv)
    if args.instance < 0:
        log("--instance must be >= 0")
        return 2
    try:
        proc = PhysicsProcess(args)
    except (AirframeError, KeyError, PortInUse, CredentialError, OSError, ValueError) as exc:
        log(f"error: {exc}")
        return 2

    return serve(
        proc,
        args.mode,
        f"instance {args.instance}: {args.mode}, vehicle {args.vehicle}"
        + (f" (flying {args.plant})" if args.plant else "") + f", scenario {proc.scenario.name}",
        log,
    )


if __name__ == "__main__":
    sys.exit(main())
