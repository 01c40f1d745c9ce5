"""Scripted flights: a start, a timeline of actions, a duration. World frame z up, metres, seconds.

The paper's scenario (docs/scoring.md): hover at (0, 0, 2) m on four rotors; the failure at t = 1 s
(Case I: rotor 4; Case II: rotors 2 and 4); x steps to 2 m at t = 8 s; z steps to 0.5 m at t = 16 s; to t = 25 s.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field, fields

from fcsim.physics.environment import TYPICAL_NOISE, SensorNoise, Wind
from firmware_py.motor_faults import MotorFailure, RotorFault
from firmware_py.script import TimedCommand


@dataclass(frozen=True)
class Action:
    time_s: float


@dataclass(frozen=True)
class Failure(Action):
    """A fault of these rotors in the physics: by default the propellers lost (lambda = 0), else any motor failure
    type (firmware_py.motor_faults: kind and its parameter, NaN = the kind's default). Only a lost propeller (OFF)
    can be annunciated to the supervisor at once (the paper's assumption); other faults are for the flight
    controller to find."""

    rotors: tuple[int, ...] = ()
    annunciated: bool = True
    kind: MotorFailure = MotorFailure.OFF
    value: float = math.nan

    def __post_init__(self) -> None:  # the parameter resolved (NaN: the default), so equal failures compare equal
        fault = RotorFault(MotorFailure(self.kind), self.value)
        object.__setattr__(self, "kind", fault.kind)
        object.__setattr__(self, "value", fault.value)

    @property
    def fault(self) -> RotorFault:
        return RotorFault(self.kind, self.value)

    @property
    def announced(self) -> bool:
        """Whether the supervisor is told at once (annunciated, and a lost propeller)."""
        return self.annunciated and self.kind is MotorFailure.OFF


@dataclass(frozen=True)
class Goto(Action):
    position: tuple[float, float, float] = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class Takeoff(Action):
    altitude_m: float = 1.0


@dataclass(frozen=True)
class Land(Action):
    pass


@dataclass(frozen=True)
class Hold(Action):
    """Hold the position the vehicle is at (as a ground station's Hold does)."""


@dataclass(frozen=True)
class Velocity(Action):
    """Fly a velocity (m/s, world) as an offboard setpoint, until another command."""

    velocity_m_s: tuple[float, float, float] = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class Mission(Action):
    """Fly waypoints (m, world) one after another at a horizontal cruise speed (m/s), holding at the last."""

    waypoints: tuple[tuple[float, float, float], ...] = ()
    speed_m_s: float = 2.0


@dataclass(frozen=True)
class Arm(Action):
    pass


@dataclass(frozen=True)
class Scenario:
    name: str
    description: str
    duration_s: float
    actions: tuple[Action, ...]
    start_position: tuple[float, float, float] | None = (0.0, 0.0, 2.0)  # None: on the ground at the origin
    # The rest of the start state, in the air (start_position set): velocity (m/s, world), attitude (unit quaternion
    # w, x, y, z, body -> world) and body rates (rad/s, body FLU). Rotors start at the thrust that carries the weight.
    start_velocity: tuple[float, float, float] = (0.0, 0.0, 0.0)
    start_attitude: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)
    start_rate: tuple[float, float, float] = (0.0, 0.0, 0.0)
    noise: SensorNoise = TYPICAL_NOISE
    wind: Wind = field(default_factory=Wind)
    scored: bool = False  # scored as in docs/scoring.md
    end_when_disarmed: bool = False
    settle_s: float = 1.0  # with end_when_disarmed: keep simulating this long after the disarm (rotors stopped)
    until_stopped: bool = False  # the service: a crash or a lost vehicle is logged, the simulation goes on


def paper_case(case: int) -> Scenario:
    rotors = (4,) if case == 1 else (2, 4)
    what = "rotor 4" if case == 1 else "rotors 2 and 4"
    return Scenario(
        name=f"paper-case{case}",
        description=f"the paper's Case {'I' if case == 1 else 'II'}: hover at 2 m, {what} lost at 1 s, "
        "x to 2 m at 8 s, z to 0.5 m at 16 s, until 25 s",
        duration_s=25.0,
        actions=(Failure(1.0, rotors), Goto(8.0, (2.0, 0.0, 2.0)), Goto(16.0, (2.0, 0.0, 0.5))),
        scored=True,
    )


def hover_loss(rotors: tuple[int, ...]) -> Scenario:
    label = "-".join(str(r) for r in rotors)
    return Scenario(
        name=f"hover-loss-{label}",
        description=f"hover at (0, 0, 2) m, rotor(s) {', '.join(map(str, rotors))} lost at 1 s, hold until 20 s",
        duration_s=20.0,
        actions=(Failure(1.0, rotors),),
    )


def land_after_failure(case: int) -> Scenario:
    rotors = (4,) if case == 1 else (2, 4)
    return Scenario(
        name=f"land-case{case}",
        description=f"hover at 2 m, rotor(s) {', '.join(map(str, rotors))} lost at 1 s, down to 0.5 m at 6 s, "
        "land at 12 s, disarm on touchdown",
        duration_s=30.0,
        actions=(Failure(1.0, rotors), Goto(6.0, (0.0, 0.0, 0.5)), Land(12.0)),
        end_when_disarmed=True,
    )


def takeoff_and_land() -> Scenario:
    return Scenario(
        name="takeoff-land",
        description="four rotors: arm on the ground, take off to 2 m, fly 2 m north, land, disarm",
        duration_s=30.0,
        actions=(Arm(0.5), Takeoff(1.0, 2.0), Goto(6.0, (2.0, 0.0, 2.0)), Land(12.0)),
        start_position=None,
        end_when_disarmed=True,
    )


def controller_commands(scenario: Scenario) -> list[TimedCommand]:
    """The flight controller's side of a scenario as a timed command script (JSON-able, for another process)."""
    commands = []
    if scenario.start_position is not None:
        commands.append(TimedCommand(-math.inf, "start_in_flight", tuple(scenario.start_position)))
    for a in scenario.actions:
        if isinstance(a, Failure) and a.announced:
            commands.append(TimedCommand(a.time_s, "report_failure", tuple(float(r) for r in a.rotors)))
        elif isinstance(a, Goto):
            commands.append(TimedCommand(a.time_s, "goto", tuple(a.position)))
        elif isinstance(a, Takeoff):
            commands.append(TimedCommand(a.time_s, "takeoff", (a.altitude_m,)))
        elif isinstance(a, Land):
            commands.append(TimedCommand(a.time_s, "land"))
        elif isinstance(a, Arm):
            commands.append(TimedCommand(a.time_s, "arm"))
        elif isinstance(a, Hold):
            commands.append(TimedCommand(a.time_s, "hold"))
        elif isinstance(a, Velocity):
            commands.append(TimedCommand(a.time_s, "offboard_velocity", tuple(a.velocity_m_s)))
        elif isinstance(a, Mission):
            flat = tuple(c for w in a.waypoints for c in w)
            commands.append(TimedCommand(a.time_s, "mission", (a.speed_m_s, *flat)))
    return commands


def service_scenario() -> Scenario:
    """The SITL service: on the ground at the origin, no script, until stopped."""
    return Scenario(name="sitl", description="SITL service: on the ground, commanded from outside, until stopped",
                    duration_s=math.inf, actions=(), start_position=None, until_stopped=True)


def endurance() -> Scenario:
    return Scenario(
        name="endurance-loss-4",
        description="hover at (0, 0, 2) m for 60 s, rotor 4 lost at 5 s (the real-time loop benchmark)",
        duration_s=60.0,
        actions=(Failure(5.0, (4,)),),
    )


def _all() -> dict[str, Scenario]:
    scenarios = [
        paper_case(1),
        paper_case(2),
        takeoff_and_land(),
        land_after_failure(1),
        land_after_failure(2),
    ]
    scenarios += [hover_loss((r,)) for r in (1, 2, 3, 4)] + [hover_loss((1, 3)), hover_loss((2, 4))]
    scenarios.append(endurance())
    return {s.name: s for s in scenarios}


SCENARIOS: dict[str, Scenario] = _all()


# --- scenarios as data files (a scenario flown by another process) -------------------------------------------

_ACTIONS = {cls.__name__: cls for cls in (Failure, Goto, Takeoff, Land, Arm, Hold, Velocity, Mission)}


def scenario_to_json(scenario: Scenario) -> str:
    """A scenario as JSON text that scenario_from_json reads back into an equal scenario."""
    doc = asdict(scenario)
    doc["actions"] = [{"type": type(a).__name__, **asdict(a)} for a in scenario.actions]
    return json.dumps(doc, allow_nan=True)


def _tuples(value):
    return tuple(_tuples(v) for v in value) if isinstance(value, list) else value


def scenario_from_json(text: str) -> Scenario:
    """The scenario of scenario_to_json's text (ValueError if it is not one)."""
    try:
        doc = json.loads(text)
        actions = []
        for item in doc.pop("actions"):
            cls = _ACTIONS[item.pop("type")]
            actions.append(cls(**{k: _tuples(v) for k, v in item.items()}))
        noise = SensorNoise(**doc.pop("noise"))
        wind = doc.pop("wind")
        wind = Wind(**{**wind, "mean_m_s": tuple(wind["mean_m_s"])})
        values = {f.name: _tuples(doc[f.name]) for f in fields(Scenario) if f.name in doc}
        return Scenario(**{**values, "actions": tuple(actions), "noise": noise, "wind": wind})
    except (KeyError, TypeError, ValueError, AttributeError) as exc:
        raise ValueError(f"not a scenario file: {exc}") from None
