"""What the control loop and the MAVLink endpoint exchange: Requests, the VehicleState, events, link times.

The endpoint never touches the FlightController. It posts Requests (commands, setpoints) that the control
loop executes between two ticks, and it reads the newest VehicleState the control loop publishes after a
tick. The two run in separate processes; relay.py carries this interface between them (ControlBridge on the
flight controller's side, EndpointBridge on the endpoint's).
"""

from __future__ import annotations

import queue
from collections.abc import Callable
from dataclasses import dataclass, field
from itertools import accumulate

import numpy as np

from firmware_py.commander import FlightMode, LandedState
from firmware_py.control.phase import Phase
from firmware_py.frames import ActuatorFrame, SensorFrame, TruthFrame
from firmware_py.mavlink.px4_modes import Px4Mode
from firmware_py.supervisor import Configuration

Reply = Callable[[int, str], None]  # (MAV_RESULT, text for STATUSTEXT or "")


@dataclass(frozen=True)
class VehicleState:
    """What the flight controller knows after one tick (world frame x north, y west, z up; body FLU; SI)."""

    sensor: SensorFrame  # position, velocity, attitude, gyro, accelerometer, rotor speeds; sim time
    actuators: ActuatorFrame  # rotor thrust commands (N)
    mode: FlightMode
    landed_state: LandedState
    configuration: Configuration
    phase: Phase
    failed_rotors: frozenset[int]
    home: np.ndarray  # (3,) m, world: where the vehicle armed (the origin before that)
    ground_z_m: float  # centre-of-mass height when standing on the ground
    target: np.ndarray  # (3,) m, world: the position setpoint being flown
    mission_seq: int  # seq of the mission item being (or last) flown; the item count once the mission is done
    prearm_ok: bool
    prearm_reason: str
    thrust_max_n: float
    px4_mode: Px4Mode  # the mode HEARTBEAT reports
    truth: TruthFrame | None = None  # the physics' ground truth (newest TRUTH frame): telemetry only, never control
    # lambda_hat of rotors 1-4 (firmware_py.effectiveness) and its standard deviation
    effectiveness: tuple[float, float, float, float] = (1.0, 1.0, 1.0, 1.0)
    effectiveness_std: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)

    @property
    def time_s(self) -> float:
        return self.sensor.time_s

    @property
    def armed(self) -> bool:
        return self.actuators.armed

    def __reduce__(self) -> tuple:
        """Pickled (relay.py, 100 states per second of sim time) as one buffer of all its arrays' float64 values
        and a tuple of everything else: pickling its 18 small arrays one by one cost the two processes about
        0.2 ms a state. Unpickled bit for bit, each array a view of one fresh (writable) array."""
        s, a, t = self.sensor, self.actuators, self.truth
        arrays = [*_frame_arrays(s, _STATE_ARRAYS), *_frame_arrays(a, _ACTUATOR_ARRAYS), self.home, self.target]
        if t is not None:
            arrays += _frame_arrays(t, _STATE_ARRAYS)
        floats = np.concatenate(arrays, dtype=np.float64).tobytes()
        sizes = tuple(len(x) for x in arrays)
        rest = (s.seq, s.time_s, a.seq, a.armed, a.flying, a.mode, a.configuration,
                None if t is None else (t.seq, t.time_s), self.failed_rotors, self.ground_z_m, self.mission_seq,
                self.prearm_ok, self.prearm_reason, self.thrust_max_n, self.effectiveness, self.effectiveness_std,
                *(member.name for member in (self.mode, self.landed_state, self.configuration, self.phase,
                                             self.px4_mode)))  # names: an enum member by reference costs more
        return _unpickle_state, (floats, sizes, rest)


_STATE_ARRAYS = ("position_m", "velocity_m_s", "attitude", "angular_rate_rad_s", "specific_force_m_s2",
                 "rotor_speed_rad_s")  # SensorFrame's and TruthFrame's, in their order
_ACTUATOR_ARRAYS = ("thrust_cmd_n", "n_body", "n_bar", "effectiveness")


def _frame_arrays(frame: object, names: tuple[str, ...]) -> list[np.ndarray]:
    return [getattr(frame, name) for name in names]


def _unpickle_state(floats: bytes, sizes: tuple[int, ...], rest: tuple) -> VehicleState:
    """The VehicleState VehicleState.__reduce__ packed."""
    values = np.frombuffer(floats, dtype=np.float64).copy()
    ends = accumulate(sizes)
    arrays = [values[end - n:end] for n, end in zip(sizes, ends, strict=True)]
    (seq, time_s, act_seq, armed, flying, mode_code, config_code, truth_header, *fields) = rest
    sensor = SensorFrame(seq, time_s, *arrays[0:6])
    thrust, n_body, n_bar, effectiveness = arrays[6:10]
    actuators = ActuatorFrame(act_seq, thrust, armed, flying, mode_code, config_code, n_body, n_bar, effectiveness)
    truth = None if truth_header is None else TruthFrame(*truth_header, *arrays[12:18])
    (failed_rotors, ground_z_m, mission_seq, prearm_ok, prearm_reason, thrust_max_n, effectiveness_hat,
     effectiveness_std, mode, landed_state, configuration, phase, px4_mode) = fields
    return VehicleState(sensor, actuators, FlightMode[mode], LandedState[landed_state], Configuration[configuration],
                        Phase[phase], failed_rotors, arrays[10], ground_z_m, arrays[11], mission_seq, prearm_ok,
                        prearm_reason, thrust_max_n, Px4Mode[px4_mode], truth, effectiveness_hat, effectiveness_std)


@dataclass
class Request:
    """One thing the control loop must do: `verb` names a FlightController action (see commands.py)."""

    verb: str
    args: tuple = ()
    reply: Reply | None = None
    posted_wall_s: float = 0.0


@dataclass
class LinkWatch:
    """Wall-clock times (monotonic s) of what a ground station last sent, for the link-loss failsafes."""

    last_gcs_heartbeat_wall_s: float | None = None
    last_setpoint_wall_s: float | None = None


@dataclass
class Bridge:
    requests: queue.SimpleQueue[Request] = field(default_factory=queue.SimpleQueue)
    events: queue.SimpleQueue[tuple[int, str]] = field(default_factory=queue.SimpleQueue)  # (severity, text)
    reached: queue.SimpleQueue[int] = field(default_factory=queue.SimpleQueue)  # mission items reached (seq)
    state: VehicleState | None = None
    watch: LinkWatch = field(default_factory=LinkWatch)

    def wants_state(self, time_s: float) -> bool:
        """Whether a VehicleState of sim time time_s (s) is wanted; relay.ControlBridge wants one per state
        period only, so the loop builds no others."""
        return True

    def post(self, request: Request) -> None:
        self.requests.put(request)

    def take_requests(self) -> list[Request]:
        return _drain(self.requests)

    def take_events(self) -> list[tuple[int, str]]:
        return _drain(self.events)

    def take_reached(self) -> list[int]:
        return _drain(self.reached)


def _drain(q: queue.SimpleQueue) -> list:
    out = []
    while True:
        try:
            out.append(q.get_nowait())
        except queue.Empty:
            return out
