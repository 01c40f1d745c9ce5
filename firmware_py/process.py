"""The flight-controller process of a SITL instance.

    python -m firmware_py.process --instance 0 [--vehicle V] [--controller lqi|mpc] [--script FILE]
                                  [--mode lockstep|realtime] [--no-mavlink] [--params FILE] ...

Lockstep: each sensor frame is answered with one actuator frame; a repeated frame (the physics re-requesting)
gets the same answer again without stepping, so a lost reply never advances time twice. The controller's
follow-up of a tick (FlightController.after_answer: failure detection) runs after its answer is sent, while the
physics integrates. The flight logic runs on the sensor frames' sim time. If no sensor frame arrives for
PHYSICS_TIMEOUT_S of wall-clock time the loss of the physics process is reported (stderr and an event), and again
when it comes back.
Real time: a fixed-rate loop on the monotonic clock steps on the newest sensor frame and counts deadline
overruns and loop-period jitter; the figures are printed as one JSON line ("fc stats: ...") at exit, with the CPU
time a hypervisor took from the machine meanwhile (host_steal_s: in a virtual machine, overruns come with it).
MAVLink (on unless --no-mavlink): the endpoint runs in a process of its own (firmware_py.mavlink.server), started
here and connected by a socket pair (firmware_py.mavlink.relay); the loop executes its requests between two
ticks and sends it the vehicle state. If the endpoint process dies, this process reports it and exits with
status 4 (the launcher then stops the instance). With MAVLink on it also subscribes to the physics' ground truth
(TRUTH frames), which goes into telemetry (HIL_STATE_QUATERNION) and never into the FlightController.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from firmware_py import forking, wire
from firmware_py.airframe import AirframeError, load_airframe
from firmware_py.events import Event, EventKind
from firmware_py.flight_controller import ControllerSettings, FlightController
from firmware_py.frames import SensorFrame, TruthFrame
from firmware_py.mavlink.autopilot import Autopilot
from firmware_py.mavlink.endpoint import EndpointConfig
from firmware_py.mavlink.geo import DEFAULT_HOME
from firmware_py.mavlink.link import LinkConfig, LinkError
from firmware_py.mavlink.mission_nav import nav_items
from firmware_py.mavlink.options import parse_home, parse_host_port
from firmware_py.mavlink.params import ParamStore
from firmware_py.mavlink.relay import Channel, ControlBridge, RelayClosed
from firmware_py.mavlink.signing import read_key_file
from firmware_py.motor_faults import MotorFailure, RotorFault
from firmware_py.script import CommandScript, ScriptError
from firmware_py.sequence import LockstepSequence, RealtimeSequence, Verdict
from firmware_py.service import FrameGate, host_steal_s, serve, settle_memory, timing_samples
from firmware_py.transport import FrameInbox, Inbox, PortInUse, instance_session, key, publisher
from firmware_py.zenoh_auth import CredentialError, default_directory

PHYSICS_TIMEOUT_S = 0.1
ENDPOINT_READY_S = 60.0  # wall s for the endpoint process to start (imports on a loaded machine)
ENDPOINT_STOP_S = 1.0  # wall s for its counters after "stop"
ENDPOINT_EXIT_S = 1.5  # then for its exit (a parameter save may be finishing; the launcher's grace is 3 s)
ENDPOINT_NICE = 5  # real time: the endpoint yields the cores to the loop and the physics
EXIT_ENDPOINT_LOST = 4


def log(msg: str) -> None:
    # One write per line: both processes of an instance may share one stderr.
    sys.stderr.write(f"[fc] {msg}\n")
    sys.stderr.flush()


class FlightControllerProcess:
    def __init__(self, args: argparse.Namespace) -> None:
        self.args = args
        airframe = load_airframe(args.vehicle)
        self.fc = FlightController(airframe, ControllerSettings(reduced_attitude=args.controller))
        self.script = CommandScript.load(args.script) if args.script else CommandScript([])
        self.autopilot: Autopilot | None = None
        self.bridge: ControlBridge | None = None
        self.channel: Channel | None = None
        self.endpoint_proc: subprocess.Popen | forking.ForkedProcess | None = None
        self.exit_code = 0
        try:
            if args.mavlink:
                self._spawn_endpoint(args)  # it starts while the controllers are prepared
            self.fc.prepare()  # before connecting: the physics waits for the first answer
            self.session = instance_session(args.instance, "fc", lockstep=args.mode == "lockstep",
                                            credentials=args.zenoh_credentials)
            self.sensors = FrameInbox(self.session, key(args.instance, "sensors"), spin=args.spin)
            self.faults = Inbox(self.session, key(args.instance, "faults"))
            self.put_actuators = publisher(self.session, key(args.instance, "actuators"))
            self.put_event = publisher(self.session, key(args.instance, "events"))
            self.put_fault = publisher(self.session, key(args.instance, "faults"))
            # Ground truth for HIL_STATE_QUATERNION only: it goes into telemetry, never into the FlightController.
            self.truth = Inbox(self.session, key(args.instance, "truth")) if args.mavlink else None
            self.latest_truth: TruthFrame | None = None
            if args.mavlink:
                self._connect_endpoint(args)
        except BaseException:
            self._stop_endpoint()
            raise
        settle_memory()
        self.stop = False
        self.gate = FrameGate(log)
        self.duplicates = 0
        self.physics_lost = False
        self.physics_ended = False  # the physics said the run is over: silence is not a loss
        self.stats: dict[str, float] = {}
        self.work_times = timing_samples()  # lockstep: from a new sensor frame to its answer sent (s)

    def _spawn_endpoint(self, args: argparse.Namespace) -> None:
        sysid = args.instance + 1
        mine, theirs = Channel.pair()
        endpoint_args = ["--relay-fd", str(theirs.fileno()), "--instance", str(args.instance),
                         "--nice", str(ENDPOINT_NICE if args.mode == "realtime" else 0)]
        try:
            self.endpoint_proc = forking.start("firmware_py.mavlink.server", endpoint_args,
                                               pass_fds=(theirs.fileno(),))
        finally:
            theirs.close()
        self.channel = Channel(mine)
        (gcs_host, gcs_port), (api_host, api_port) = args.gcs_target, args.api_target
        self.links = LinkConfig.px4_defaults(args.instance, args.mavlink_bind, gcs_host=gcs_host, gcs_port=gcs_port,
                                             api_host=api_host, api_port=api_port)
        self.fixed_params = {"MAV_SYS_ID": sysid}
        key = read_key_file(args.signing_key) if args.signing_key else None
        self.channel.send(("config", EndpointConfig(sysid, self.links, args.home, key), args.params,
                           self.fixed_params))

    def _connect_endpoint(self, args: argparse.Namespace) -> None:
        """Wait for the endpoint to be up (LinkError if it could not bind its ports), then wire the autopilot."""
        params = ParamStore(None, fixed=self.fixed_params)  # a copy: the endpoint owns the file
        self.bridge = bridge = ControlBridge(self.channel, params.set)
        try:
            message, earlier = self.channel.wait_for(("ready", "error"), ENDPOINT_READY_S)
        except RelayClosed:
            raise LinkError(f"the MAVLink endpoint process ended at start ({self._endpoint_status()})") from None
        if message is None:
            raise LinkError(f"the MAVLink endpoint process did not start within {ENDPOINT_READY_S:g} s")
        if message[0] == "error":
            raise LinkError(message[1])
        for m in earlier:
            bridge.apply(m)
        _, changed, warnings = message
        for name, value in changed.items():
            params.set(name, value)
        for text in warnings:
            log(f"parameters: {text}")
            bridge.events.put((4, f"Parameters: {text}"))  # MAV_SEVERITY_WARNING

        def send_fault(rotor: int, fault: RotorFault, announce: bool) -> None:
            self.put_fault(wire.encode_fault(wire.FaultCommand(rotor, fault, announce)))

        self.autopilot = ap = Autopilot(self.fc, params, bridge, send_fault)
        ground_z = self.fc.commander.ground_z_m
        bridge.on_mission = lambda items: ap.set_mission(nav_items(items, ground_z))
        gcs, api = self.links
        log(f"MAVLink: sysid {args.instance + 1} (endpoint process {self.endpoint_proc.pid}); GCS link "
            f"{gcs.bind[0]}:{gcs.bind[1]} -> {gcs.target[0]}:{gcs.target[1]}, API link {api.bind[0]}:{api.bind[1]} "
            f"-> {api.target[0]}:{api.target[1]}; parameters {args.params or '(not saved)'}")

    def _endpoint_status(self) -> str:
        proc = self.endpoint_proc
        code = proc.poll() if proc is not None else None
        if code is None and proc is not None:
            try:
                code = proc.wait(timeout=0.5)
            except subprocess.TimeoutExpired:
                return "still running"
        return f"killed by signal {-code}" if code is not None and code < 0 else f"exit status {code}"

    def _endpoint_lost(self) -> None:
        log(f"the MAVLink endpoint process ended ({self._endpoint_status()}): stopping")
        self.bridge = None
        self.autopilot = None
        self.exit_code = EXIT_ENDPOINT_LOST
        self.stop = True

    def _stop_endpoint(self) -> dict[str, int]:
        """Stop the endpoint process (it answers with its counters, returned) and reap it."""
        stats = self.bridge.close(ENDPOINT_STOP_S) if self.bridge is not None else {}
        if self.channel is not None:
            self.channel.close()  # the endpoint ends when the relay closes, if it was not asked to
        proc = self.endpoint_proc
        if proc is not None:
            try:
                proc.wait(timeout=ENDPOINT_EXIT_S)
            except subprocess.TimeoutExpired:
                log(f"the MAVLink endpoint process did not stop within {ENDPOINT_EXIT_S:g} s; its stacks follow "
                    "(faulthandler), then SIGKILL")
                proc.send_signal(signal.SIGUSR1)
                with contextlib.suppress(subprocess.TimeoutExpired):
                    proc.wait(timeout=0.3)
                proc.kill()
                proc.wait()
        return stats

    def _event(self, time_s: float, kind: EventKind, text: str) -> None:
        self.put_event(wire.encode_event(Event(time_s, kind, text)))

    def _publish_events(self) -> None:
        if not self.fc.events:
            return
        for event in self.fc.events:
            self.put_event(wire.encode_event(event))
        self.fc.events.clear()

    def _annunciations(self) -> None:
        """Faults announced on the faults key (the paper's annunciated failures) reach the supervisor."""
        for payload in self.faults.drain():
            cmd = self.gate.decode(wire.decode_fault, payload, "fault")
            if cmd is None:
                continue
            if cmd.annunciated and cmd.fault.kind is MotorFailure.OFF:
                self.fc.report_failure({cmd.rotor})

    def _decode(self, payload: bytes) -> SensorFrame | None:
        if wire.is_end(payload):
            self.physics_ended = True
            log("the physics process ended the run")
            return None
        return self.gate.decode(wire.decode_sensors, payload, "sensor")

    def _step(self, frame: SensorFrame) -> bytes:
        self.script.apply_due(self.fc, frame.time_s)
        self._annunciations()
        if self.autopilot is not None:
            try:
                self.autopilot.service()
            except RelayClosed:
                self._endpoint_lost()
        act = self.fc.answer(frame)  # the caller sends it, then calls fc.after_answer()
        if self.autopilot is not None and self.bridge is not None:
            truth = self._newest_truth() if self.bridge.wants_state(frame.time_s) else None
            self.autopilot.publish(frame, act, truth)
            self.bridge.exchange(frame.time_s)
        self._publish_events()
        return wire.encode_actuators(act, frame.time_s)

    def _newest_truth(self) -> TruthFrame | None:
        payloads = self.truth.drain() if self.truth is not None else []
        if payloads:  # only the newest is decoded
            self.latest_truth = self.gate.decode(wire.decode_truth, payloads[-1], "truth") or self.latest_truth
        return self.latest_truth

    def _check_physics(self, last_frame_wall: float, last_time_s: float) -> None:
        silent = time.monotonic() - last_frame_wall
        if not self.physics_lost and not self.physics_ended and silent >= PHYSICS_TIMEOUT_S:
            self.physics_lost = True
            log(f"physics process lost: no sensor frame for {silent * 1e3:.0f} ms (sim time {last_time_s:.3f} s)")
            self._event(last_time_s, EventKind.PHYSICS_LOST, "physics process lost: no sensor frames")

    def _found_physics(self, time_s: float) -> None:
        self.physics_ended = False
        if self.physics_lost:
            self.physics_lost = False
            log("physics process back")
            self._event(time_s, EventKind.PHYSICS_BACK, "physics process back")

    # --- lockstep ----------------------------------------------------------------------------------------
    def run_lockstep(self) -> int:
        sequence, answer = LockstepSequence(), b""
        last_wall, last_t = time.monotonic(), 0.0
        while not self.stop:
            payload = self.sensors.get(timeout=PHYSICS_TIMEOUT_S / 4)
            if payload is None:
                if sequence.last >= 0:
                    self._check_physics(last_wall, last_t)
                continue
            frame = self._decode(payload)
            if frame is None:
                continue
            verdict = sequence.verdict(frame.seq)
            if verdict is Verdict.REJECTED:
                self.gate.reject("sensor", f"sequence {frame.seq} while the lockstep is at {sequence.last}")
                continue
            last_wall, last_t = time.monotonic(), frame.time_s
            self._found_physics(frame.time_s)
            if verdict is Verdict.REPEAT:
                self.duplicates += 1
                self.put_actuators(answer)  # idempotent: the same answer again
                continue
            if verdict is Verdict.STALE:
                continue
            began = time.perf_counter()
            answer = self._step(frame)
            sequence.stepped(frame.seq)
            self.put_actuators(answer)
            self.work_times.append(time.perf_counter() - began)
            self.fc.after_answer()  # while the physics integrates
        if self.work_times:
            work = np.array(self.work_times) * 1e3
            self.stats = {"answer_ms_median": float(np.median(work)), "answer_ms_p99": float(np.percentile(work, 99))}
        return self.exit_code

    # --- real time ---------------------------------------------------------------------------------------
    def run_realtime(self) -> int:
        period = self.fc.dt
        start = time.monotonic()
        next_tick = start
        sequence = RealtimeSequence(period)
        last_wall, last_t = start, 0.0
        ticks = overruns = 0
        periods = timing_samples()  # the newest tick periods (s), for the jitter's p99
        worst_jitter = 0.0  # s, over the whole run
        prev = None
        steal_at_start = host_steal_s()
        while not self.stop:
            now = time.monotonic()
            if prev is not None:
                periods.append(now - prev)
                worst_jitter = max(worst_jitter, abs(now - prev - period))
            prev = now
            frame = None
            for payload in self.sensors.drain():
                decoded = self._decode(payload)
                if decoded is None:
                    continue
                verdict = sequence.verdict(decoded.seq, now)
                if verdict is Verdict.REJECTED:
                    self.gate.reject("sensor", f"sequence {decoded.seq} is ahead of the physics' clock")
                elif verdict is Verdict.NEW and (frame is None or decoded.seq > frame.seq):
                    frame = decoded
            if frame is not None:
                first = sequence.last < 0
                sequence.stepped(frame.seq, now)
                last_wall, last_t = now, frame.time_s
                self._found_physics(frame.time_s)
                self.put_actuators(self._step(frame))
                self.fc.after_answer()
                if first:  # statistics count from the first answered frame (start-up is not a deadline miss)
                    ticks = overruns = 0
                    periods.clear()
                    worst_jitter = 0.0
                    next_tick = time.monotonic()
                    steal_at_start = host_steal_s()
            elif sequence.last >= 0:
                self._check_physics(last_wall, last_t)
            ticks += 1
            next_tick += period
            delay = next_tick - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            else:
                overruns += 1
                if delay < -period:  # far behind: skip the missed ticks rather than bursting
                    next_tick = time.monotonic()
        jitter = np.abs(np.array(periods) - period) if periods else np.zeros(1)
        steal_now = host_steal_s()
        steal = None if steal_now is None or steal_at_start is None else round(steal_now - steal_at_start, 3)
        self.stats = {
            "ticks": ticks,
            "overruns": overruns,
            "overrun_fraction": overruns / max(ticks, 1),
            "period_jitter_p99_ms": float(np.percentile(jitter, 99) * 1e3),
            "period_jitter_max_ms": worst_jitter * 1e3,
            # CPU time the hypervisor took from this machine meanwhile (null where the kernel does not say)
            "host_steal_s": steal,
        }
        return self.exit_code

    def finish(self) -> None:
        self.gate.flush()
        stats = dict(self.stats, rejected_frames=self.gate.rejected, duplicate_frames=self.duplicates)
        if self.endpoint_proc is not None:
            stats["mavlink"] = self._stop_endpoint()
        sys.stderr.write(f"fc stats: {json.dumps(stats)}\n")
        sys.stderr.flush()
        self.sensors.close()
        self.session.close()


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m firmware_py.process", description=__doc__.splitlines()[0])
    p.add_argument("--instance", type=int, default=0, help="instance number (offsets ports and keys)")
    p.add_argument("--vehicle", default="mueller2014", help="airframe preset or .toml path")
    p.add_argument("--controller", choices=("lqi", "mpc"), default="lqi", help="reduced-attitude controller")
    p.add_argument("--script", help="timed command script (JSON, firmware_py.script)")
    p.add_argument("--mode", choices=("lockstep", "realtime"), default="lockstep")
    p.add_argument("--spin", action=argparse.BooleanOptionalAction, default=True,
                   help="lockstep: spin a moment for the next sensor frame before sleeping (an unpaced physics, "
                        "--speed max; the launcher turns it off when the physics paces)")
    p.add_argument("--zenoh-credentials", type=Path, metavar="DIR",
                   help="the instance's zenoh credentials (default $FCSIM_ZENOH_CREDENTIALS or the runtime "
                   "directory's fcsim-UID/instance-N, which fcsim sitl fills)")
    m = p.add_argument_group("MAVLink (PX4 SITL ports: GCS link 18570+N -> 14550, API link 14580+N -> 14540+N)")
    m.add_argument("--mavlink", action=argparse.BooleanOptionalAction, default=True, help="serve MAVLink")
    m.add_argument("--mavlink-bind", default="127.0.0.1", metavar="HOST",
                   help="address the MAVLink sockets bind to (0.0.0.0 in a container; default 127.0.0.1)")
    m.add_argument("--gcs-target", type=parse_host_port, default=("127.0.0.1", None), metavar="HOST[:PORT]",
                   help="where the GCS link sends (default 127.0.0.1:14550)")
    m.add_argument("--api-target", type=parse_host_port, default=("127.0.0.1", None), metavar="HOST[:PORT]",
                   help="where the API link sends (default 127.0.0.1:14540+N)")
    m.add_argument("--params", type=Path, default=None, metavar="FILE",
                   help="parameter file, kept across restarts (default: the instance's file in the state directory)")
    m.add_argument("--signing-key", type=Path, metavar="FILE",
                   help="MAVLink 2 signing key (64 hex digits, or a passphrase as MAVProxy's `signing setup`; the "
                   "file readable by this user only): preset it and turn signing on (MAV_SIGN_CFG 1)")
    m.add_argument("--home", type=parse_home, default=DEFAULT_HOME, metavar="LAT,LON,ALT",
                   help="home latitude, longitude (deg) and altitude (m AMSL) (default PX4's 47.397742,8.545594,488)")
    return p


def default_params_path(instance: int) -> Path:
    """$FCSIM_STATE_DIR or $XDG_STATE_HOME/fcsim (~/.local/state/fcsim), one file per instance."""
    base = os.environ.get("FCSIM_STATE_DIR") or os.path.join(
        os.environ.get("XDG_STATE_HOME") or os.path.expanduser("~/.local/state"), "fcsim")
    return Path(base) / f"instance-{instance}" / "params.json"


def main(argv: list[str] | None = None) -> int:
    forking.die_with_named_parent()  # when a launcher with threads exec'd this process
    args = build_parser().parse_args(argv)
    if args.params is None:
        args.params = default_params_path(args.instance)
    if args.zenoh_credentials is None:
        args.zenoh_credentials = default_directory(args.instance)
    if args.signing_key is not None:
        try:
            read_key_file(args.signing_key)
        except ValueError as exc:
            log(f"error: --signing-key: {exc}")
            return 2
    try:
        proc = FlightControllerProcess(args)
    except (AirframeError, ScriptError, PortInUse, LinkError, CredentialError, OSError) as exc:
        log(f"error: {exc}")
        return 2

    return serve(
        proc,
        args.mode,
        f"instance {args.instance}: {args.mode}, vehicle {args.vehicle}, controller {args.controller}",
        log,
    )


if __name__ == "__main__":
    sys.exit(main())
