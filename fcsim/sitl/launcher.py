"""Launcher of a SITL instance: starts the flight-controller and physics processes, watches them, stops them.

Children get SIGTERM if the launcher itself dies (Linux PR_SET_PDEATHSIG), so no orphan is ever left.
If one child exits unexpectedly, the other is stopped and the launcher reports which one died.
"""

from __future__ import annotations

import contextlib
import math
import os
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from fcsim.sitl import credentials
from fcsim.sitl.pacing import parse_speed
from fcsim.sitl.signals import stops_held
from firmware_py import forking
from firmware_py.transport import PortInUse, check_port_free, key, unix_endpoint, zenoh_port
from firmware_py.zenoh_auth import runtime_dir

if TYPE_CHECKING:  # the service needs none of these (the launcher of `fcsim sitl` stays light): scenarios do
    from fcsim.scenarios import Scenario
    from firmware_py.airframe import Airframe

PHYSICS_MODULE = "fcsim.sitl.physics_process"
FC_MODULE = "firmware_py.process"
ENDPOINT_MODULE = "firmware_py.mavlink.server"  # the flight controller's child
# What a launcher imports once to fork its processes instead of starting three interpreters (firmware_py.forking)
PROCESS_MODULES = (PHYSICS_MODULE, FC_MODULE, ENDPOINT_MODULE)

STOP_GRACE_S = 3.0
STACK_DUMP_S = 0.3  # time given to a process that would not stop to print its stacks before SIGKILL


class LaunchError(RuntimeError):
    """The instance could not start or a process died; the message names which and why."""


@dataclass(frozen=True)
class InstanceConfig:
    instance: int = 0
    vehicle: str = "mueller2014"
    controller: str = "lqi"
    seed: int = 0
    mode: str = "lockstep"  # or "realtime"
    speed: str = "1"  # lockstep pacing: "1", "N", "max"
    scenario: str | Scenario | None = None  # a name of fcsim.scenarios.SCENARIOS or a Scenario; None: the service
    plant: str | None = None  # an airframe .toml the physics flies instead of `vehicle` (a mismatched vehicle)
    pin: bool = False  # lockstep: run both processes on one core (see Instance.start)
    fc_args: tuple[str, ...] = ()  # more flight-controller process options (MAVLink: see firmware_py.process)

    def port_map(self) -> str:
        i = self.instance
        return "\n".join([
            f"fcsim SITL instance {i}: {self.mode}" + (f", speed {self.speed}" if self.mode == "lockstep" else "")
            + f"; vehicle {self.vehicle}" + (f" (flying {self.plant})" if self.plant else "")
            + f", controller {self.controller}, seed {self.seed}",
            f"  zenoh    physics tcp/127.0.0.1:{zenoh_port(i, 'physics')}   "
            f"flight controller tcp/127.0.0.1:{zenoh_port(i, 'fc')}",
            "  keys     " + "  ".join(key(i, t) for t in ("sensors", "actuators", "faults", "events", "truth")),
            self._mavlink_line(),
        ])

    def _mavlink_line(self) -> str:
        i = self.instance
        if "--no-mavlink" in self.fc_args:
            return f"  MAVLink  off (sysid would be {i + 1})"
        opts = dict(zip(self.fc_args[::2], self.fc_args[1::2], strict=False))
        bind = opts.get("--mavlink-bind", "127.0.0.1")
        gcs = opts.get("--gcs-target", "127.0.0.1:14550")
        api = opts.get("--api-target", f"127.0.0.1:{14540 + i}")
        return (f"  MAVLink  sysid {i + 1}: GCS link udp {bind}:{18570 + i} -> {gcs}, "
                f"API link udp {bind}:{14580 + i} -> {api}\n"
                f"           (QGroundControl listens on 14550; MAVSDK: udpin://0.0.0.0:{api.rsplit(':', 1)[-1]})")


_WARMED: set[tuple[str, str, str]] = set()  # (vehicle, plant, controller) warmed up in this launcher process


def warm_up_processes(config: InstanceConfig) -> None:
    """In a launcher with one thread (`fcsim sitl`, `fcsim scenario --processes`, a campaign's pool worker): import
    the instance's process modules here and run their warm-ups (numba's registries and compiled code loaded, the
    controllers designed), once per vehicle, plant and controller, so that the processes forked from here
    (firmware_py.forking) start with all of it done instead of each doing it again. Ctrl-C and SIGTERM are held
    back meanwhile (fcsim.sitl.signals). A vehicle that does not load is left to the processes to report."""
    if not forking.single_threaded():
        return  # the processes will be exec'd: nothing here would reach them
    key = (config.vehicle, config.plant or config.vehicle, config.controller)
    with stops_held():
        forking.preload(PROCESS_MODULES)
        if key in _WARMED:
            return
        from fcsim.sitl.physics_process import warm_up
        from firmware_py.airframe import AirframeError, load_airframe
        from firmware_py.flight_controller import ControllerSettings, FlightController

        try:
            plant, vehicle = load_airframe(key[1]), load_airframe(key[0])
        except (AirframeError, OSError):
            return
        warm_up(plant)
        FlightController(vehicle, ControllerSettings(reduced_attitude=config.controller)).prepare()
        _WARMED.add(key)


ProcessStarter = Callable[..., "subprocess.Popen | forking.ChildProcess"]  # forking.start's signature


class Instance:
    """The two processes of one SITL instance.

    start: what starts a process, with firmware_py.forking.start's signature and a Popen-like result (default that
    function: a fork of this launcher, or a new interpreter); a test passes its fork server's `start`
    (fcsim.sitl.forkserver), and the warm-up here is then the server's."""

    def __init__(self, config: InstanceConfig, workdir: Path, log_out: Path | None = None,
                 stderr=None, start: ProcessStarter = forking.start) -> None:
        self.config = config
        self.workdir = workdir
        self.log_out = log_out
        self.stderr = stderr
        self._start_process = start
        self.procs: dict[str, subprocess.Popen | forking.ChildProcess] = {}  # role -> its process
        self.credentials: Path | None = None  # the instance's zenoh credentials
        self._made_credentials = False

    def _make_credentials(self) -> Path:
        """The zenoh credentials both processes use: $FCSIM_ZENOH_CREDENTIALS as given (two hosts), else fresh ones
        in the user's runtime directory (where `fcsim health` finds them), or in the work directory where that
        cannot be written; removed at stop."""
        given = os.environ.get("FCSIM_ZENOH_CREDENTIALS")
        if given:
            return Path(given)
        self._made_credentials = True
        try:
            return credentials.create(runtime_dir() / f"instance-{self.config.instance}")
        except OSError:
            return credentials.create(self.workdir / "zenoh-credentials")

    def start(self) -> None:
        c = self.config
        for role in ("physics", "fc"):
            try:
                check_port_free(zenoh_port(c.instance, role))
            except PortInUse as exc:
                raise LaunchError(f"instance {c.instance}: {exc}") from exc
        if self._start_process is forking.start:
            warm_up_processes(c)
        self.credentials = self._make_credentials()
        common = ["--instance", str(c.instance), "--vehicle", c.vehicle, "--controller", c.controller,
                  "--mode", c.mode, "--zenoh-credentials", str(self.credentials)]
        fc_args = [*common, *c.fc_args]
        if not math.isinf(parse_speed(c.speed)):
            fc_args.append("--no-spin")  # the physics paces: a frame comes every 2 ms / speed, no use spinning
        phys_args = [*common, "--seed", str(c.seed), "--speed", c.speed]
        if c.plant:
            phys_args += ["--plant", c.plant]
        if c.scenario:
            from fcsim.scenarios import SCENARIOS, controller_commands, scenario_to_json
            from firmware_py.script import CommandScript

            scenario = SCENARIOS[c.scenario] if isinstance(c.scenario, str) else c.scenario
            script = self.workdir / f"instance{c.instance}_script.json"
            script.write_text(CommandScript(controller_commands(scenario)).to_json())
            fc_args += ["--script", str(script)]
            if isinstance(c.scenario, str):
                phys_args += ["--scenario", c.scenario]
            else:
                scenario_file = self.workdir / f"instance{c.instance}_scenario.json"
                scenario_file.write_text(scenario_to_json(scenario))
                phys_args += ["--scenario-file", str(scenario_file)]
        if self.log_out:
            phys_args += ["--log-out", str(self.log_out)]
        # In lockstep the two processes take turns and never run at once. On one core the hand-over is a local
        # wake-up instead of a cross-core one: on the virtual machine of 2026-12-15 that halved the round trip,
        # on that of 2026-12-18 (zenoh on one worker thread) it lengthened it by 15-25 %. Off by default.
        cpu = self._core() if c.pin and c.mode == "lockstep" else None
        # Children start with SIGINT blocked (the mask survives exec): a Ctrl-C to the terminal's process group
        # reaches the launcher alone, which then stops both children in order with SIGTERM. It also keeps a
        # Ctrl-C from landing in a child between fork and exec. A Ctrl-C meanwhile is delivered right after.
        old_mask = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
        try:
            self.procs["flight controller"] = self._start_process(FC_MODULE, fc_args, stderr=self.stderr,
                                                                  dies_with_parent=True)
            self.procs["physics"] = self._start_process(PHYSICS_MODULE, phys_args, stderr=self.stderr,
                                                        dies_with_parent=True)
            if cpu is not None:
                for proc in self.procs.values():
                    with contextlib.suppress(OSError):  # the process may already have exited
                        os.sched_setaffinity(proc.pid, {cpu})
        finally:
            signal.pthread_sigmask(signal.SIG_SETMASK, old_mask)

    def _core(self) -> int | None:
        """The core of this instance's pair: instance N on allowed core N mod count."""
        try:
            cores = sorted(os.sched_getaffinity(0))
        except OSError:
            return None
        return cores[self.config.instance % len(cores)] if cores else None

    def wait(self, scenario_done_ok: bool = True) -> tuple[int, str]:
        """Block until the instance ends. Returns (exit status, message). In scenario mode a clean exit of the
        physics process ends the instance normally; any other exit of either process is a failure."""
        while True:
            # A KeyboardInterrupt raised inside Popen.poll() can leave the Popen's waitpid lock taken, and the stop
            # that follows then blocks for ever with zombie children (seen under load): stops wait for the end.
            with stops_held():
                for name, proc in self.procs.items():
                    code = proc.poll()
                    if code is None:
                        continue
                    if name == "physics" and code == 0 and self.config.scenario and scenario_done_ok:
                        self.stop()
                        return 0, "scenario finished"
                    self.stop()
                    how = f"killed by signal {-code}" if code < 0 else f"exited with status {code}"
                    return 1, f"instance {self.config.instance}: the {name} process {how}"
            time.sleep(0.02)  # a Ctrl-C or SIGTERM held back arrives here (KeyboardInterrupt from `with`'s exit)

    def stop(self) -> None:
        """SIGTERM both, SIGKILL what is still running after STOP_GRACE_S (after it printed its stacks: a
        process that does not stop is a bug to be found)."""
        for proc in self.procs.values():
            if proc.poll() is None:
                proc.send_signal(signal.SIGTERM)
        deadline = time.monotonic() + STOP_GRACE_S
        for name, proc in self.procs.items():
            try:
                proc.wait(timeout=max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                sys.stderr.write(f"instance {self.config.instance}: the {name} process did not stop within "
                                 f"{STOP_GRACE_S:g} s; its threads' stacks follow (faulthandler), then SIGKILL\n")
                with contextlib.suppress(ProcessLookupError):
                    proc.send_signal(signal.SIGUSR1)
                with contextlib.suppress(subprocess.TimeoutExpired):
                    proc.wait(timeout=STACK_DUMP_S)
                if proc.poll() is None:
                    proc.kill()
                    proc.wait()
        if self._made_credentials and self.credentials is not None:
            credentials.remove(self.credentials)
            self._made_credentials = False
        self._remove_sockets()

    def _remove_sockets(self) -> None:
        """The Unix socket files (and zenoh's lock files) a killed process left: both processes are down, and no
        other instance can have this number (its ports would be in use)."""
        for role in ("physics", "fc"):
            endpoint = unix_endpoint(zenoh_port(self.config.instance, role))
            if endpoint is not None:
                path = endpoint.removeprefix("unixsock-stream/")
                for leftover in (path, path + ".lock"):
                    with contextlib.suppress(FileNotFoundError):
                        os.unlink(leftover)

    @property
    def pids(self) -> dict[str, int]:
        return {name: p.pid for name, p in self.procs.items()}


def run_in_processes(scenario: str | Scenario, *, controller: str = "lqi", vehicle: str = "mueller2014",
                     seed: int = 0, instance: int = 0, speed: str = "max", stderr=None, mavlink: bool = False,
                     plant: Airframe | None = None, start: ProcessStarter = forking.start):
    """Fly a scenario (a name or a Scenario) through the two SITL processes in lockstep; returns a
    fcsim.runner.RunResult. plant: the vehicle the physics flies, if not `vehicle` (the flight controller's);
    start: what starts the processes (Instance)."""
    from fcsim.flightlog import FlightLog
    from fcsim.physics.simulator import Touchdown
    from fcsim.runner import RunOutcome, RunResult
    from firmware_py.airframe import airframe_toml

    with tempfile.TemporaryDirectory(prefix="fcsim-sitl-") as tmp:
        log_path = Path(tmp) / "flight.npz"
        plant_file = None
        if plant is not None:
            plant_file = Path(tmp) / "plant.toml"
            plant_file.write_text(airframe_toml(plant))
        config = InstanceConfig(instance, vehicle, controller, seed, "lockstep", speed, scenario,
                                plant=str(plant_file) if plant_file else None,
                                fc_args=() if mavlink else ("--no-mavlink",))
        inst = Instance(config, Path(tmp), log_out=log_path, stderr=stderr, start=start)
        started = time.perf_counter()
        try:
            inst.start()
            code, message = inst.wait()
        finally:
            inst.stop()
        if code != 0 or not log_path.exists():
            raise LaunchError(message if code else f"instance {instance}: no flight log was written")
        log = FlightLog.load(log_path)
    meta = log.metadata
    touchdowns = [Touchdown(**{**t, "attitude": tuple(t["attitude"])}) for t in meta.get("touchdowns", [])]
    wall = float(meta.get("loop_wall_s", time.perf_counter() - started))
    name = scenario if isinstance(scenario, str) else scenario.name
    return RunResult(name, vehicle, controller, seed, log, touchdowns, RunOutcome[meta["outcome"]], wall)
