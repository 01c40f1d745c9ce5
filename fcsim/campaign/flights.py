"""Base flights of a campaign and the plan of one case: the scenario to fly, the vehicle flown and the one believed.

Every case flies its base flight up to the failure, then ends the same way, so that outcomes compare:

    t_f = failure_time_s   the rotors of `rotors` fail as failure_type says (off: they lose their propellers,
                           announced to the flight controller at once or left for its failure detector to find;
                           the other types are always for the flight controller to find), and the vehicle is told
                           to Hold where it is (as an operator or a failsafe would): the hold point is its position
                           at t_f
    t_f + hold_s           Land; the case ends when the vehicle has landed and disarmed (plus 1 s at rest), or at
                           duration_s

A nominal case (rotors "none") keeps the same timeline with no failure. A case with an upset starts in it, with
the failure at its first tick (t_f = 0). World frame x north, y west, z up; compass headings clockwise from north.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

from fcsim.campaign.axes import AXIS, parse_rotors
from fcsim.campaign.cases import Case
from fcsim.physics.environment import TYPICAL_NOISE, Wind
from fcsim.scenarios import SCENARIOS, Action, Arm, Failure, Hold, Land, Mission, Scenario, Takeoff, Velocity
from firmware_py.airframe import Airframe
from firmware_py.motor_faults import MotorFailure, RotorFault, parse_failure

LOWEST_START_M = 0.3  # a case flying from the air starts at least this high (m, centre of mass above ground)
MISSION_SIDE_M = 4.0  # the mission base flight's square loop (m)


@dataclass(frozen=True)
class Start:
    """The state a case starts in (None position: on the ground at the origin) and its actions before the
    failure."""

    position: tuple[float, float, float] | None
    velocity: tuple[float, float, float] = (0.0, 0.0, 0.0)
    attitude: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)
    rate: tuple[float, float, float] = (0.0, 0.0, 0.0)
    actions: tuple[Action, ...] = ()


@dataclass(frozen=True)
class BaseFlight:
    """A flight a campaign starts its cases from. `uses`: the flight-state axes it takes (the others must keep their
    defaults); `defaults`: its own defaults of axes whose AXES default is None; `start`: the case -> its start."""

    name: str
    description: str
    uses: frozenset[str]
    defaults: dict[str, object]
    start: Callable[[Case, Airframe], Start]


# Axes that describe the flight state at the failure: each base flight says which of them it takes.
STATE_AXES = frozenset({"speed_m_s", "heading_deg", "climb_m_s", "height_m", "initial_tilt_deg",
                        "initial_rate_rad_s"})


def compass(heading_deg: float) -> tuple[float, float]:
    """The horizontal unit vector (x north, y west) of a compass heading (deg, clockwise from north)."""
    h = math.radians(heading_deg)
    return math.cos(h), -math.sin(h)


def upset_attitude_and_rate(case: Case) -> tuple[tuple[float, float, float, float], tuple[float, float, float]]:
    """The upset a case starts in: tilted by initial_tilt_deg about a horizontal axis, spinning at
    initial_rate_rad_s about an axis; both axes drawn uniformly from the case's seed (a stream of its own)."""
    rng = np.random.default_rng([case.seed, 0x0005E7])
    azimuth = rng.uniform(0.0, 2.0 * math.pi)
    direction = rng.standard_normal(3)
    half = 0.5 * math.radians(case.initial_tilt_deg)
    attitude = (math.cos(half), math.sin(half) * math.cos(azimuth), math.sin(half) * math.sin(azimuth), 0.0)
    rate = case.initial_rate_rad_s * direction / np.linalg.norm(direction)
    return attitude, (float(rate[0]), float(rate[1]), float(rate[2]))


def _steady(case: Case, airframe: Airframe) -> Start:
    """Flying a straight line at (speed_m_s along heading_deg, climb_m_s), reaching (0, 0, height_m) at the failure;
    or, with an upset, starting there in it."""
    north, west = compass(case.heading_deg)
    v = (case.speed_m_s * north, case.speed_m_s * west, case.climb_m_s)
    t_f = case.failure_time_s
    position = (-v[0] * t_f, -v[1] * t_f, case.height_m - v[2] * t_f)
    if position[2] < LOWEST_START_M:
        raise ValueError(f"height_m {case.height_m:g} with climb_m_s {case.climb_m_s:g} and failure_time_s "
                         f"{t_f:g} starts at {position[2]:.2f} m, below {LOWEST_START_M} m")
    attitude, rate = upset_attitude_and_rate(case) if case.upset else ((1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    actions = (Velocity(0.0, v),) if any(v) else ()
    return Start(position, v, attitude, rate, actions)


def _takeoff(case: Case, airframe: Airframe) -> Start:
    """From the ground at the origin: arm, take off to height_m (centre of mass above the ground)."""
    altitude = case.height_m - airframe.leg_height_m
    return Start(None, actions=(Arm(0.0), Takeoff(0.1, altitude)))


def _landing(case: Case, airframe: Airframe) -> Start:
    """Hovering at height_m, landing from 0.5 s on."""
    return Start((0.0, 0.0, case.height_m), actions=(Land(0.5),))


def _mission(case: Case, airframe: Airframe) -> Start:
    """A square loop of MISSION_SIDE_M at height_m from the origin, first leg along heading_deg, at speed_m_s."""
    north, west = compass(case.heading_deg)
    left = (-west, north)  # a quarter turn counter-clockwise seen from above
    s, h = MISSION_SIDE_M, case.height_m
    corners = ((s * north, s * west), (s * (north + left[0]), s * (west + left[1])), (s * left[0], s * left[1]),
               (0.0, 0.0))
    waypoints = tuple((x, y, h) for x, y in corners)
    return Start((0.0, 0.0, h), actions=(Mission(0.0, waypoints, case.speed_m_s),))


def _named(scenario: Scenario) -> Callable[[Case, Airframe], Start]:
    """A scenario of fcsim.scenarios flown up to the failure: its start and its actions before failure_time_s (its
    own failure is replaced by the case's)."""

    def start(case: Case, airframe: Airframe) -> Start:
        before = tuple(a for a in scenario.actions if a.time_s < case.failure_time_s and not isinstance(a, Failure))
        return Start(scenario.start_position, scenario.start_velocity, scenario.start_attitude, scenario.start_rate,
                     before)

    return start


def _named_defaults(scenario: Scenario) -> dict[str, object]:
    failure = next((a for a in scenario.actions if isinstance(a, Failure)), None)
    rotors = ",".join(map(str, sorted(failure.rotors))) if failure is not None else "none"
    return {"rotors": rotors, "failure_time_s": failure.time_s if failure is not None else 1.0,
            "speed_m_s": 0.0, "climb_m_s": 0.0}


def _base_flights() -> dict[str, BaseFlight]:
    generic = {"rotors": "4", "failure_time_s": 1.0, "speed_m_s": 0.0, "climb_m_s": 0.0}
    flights = [
        BaseFlight("hover", "hovering (speed and climb 0 unless the axes say)", STATE_AXES, generic, _steady),
        BaseFlight("cruise", "flying a straight leg at speed_m_s (default 5 m/s) along heading_deg", STATE_AXES,
                   {**generic, "speed_m_s": 5.0}, _steady),
        BaseFlight("climb", "climbing at climb_m_s (default 1 m/s)", STATE_AXES, {**generic, "climb_m_s": 1.0},
                   _steady),
        BaseFlight("descent", "descending at climb_m_s (default -1 m/s)", STATE_AXES,
                   {**generic, "climb_m_s": -1.0}, _steady),
        BaseFlight("takeoff", "taking off from the ground to height_m; the failure during the climb (default 1.5 s)",
                   frozenset({"height_m"}), {**generic, "failure_time_s": 1.5}, _takeoff),
        BaseFlight("landing", "landing from height_m (from 0.5 s on); the failure during the descent (default 2 s)",
                   frozenset({"height_m"}), {**generic, "failure_time_s": 2.0}, _landing),
        BaseFlight("mission", f"a {MISSION_SIDE_M:g} m square waypoint loop at height_m, first leg along "
                   "heading_deg, at speed_m_s (default 2 m/s); the failure at 4 s by default",
                   frozenset({"height_m", "heading_deg", "speed_m_s"}),
                   {**generic, "failure_time_s": 4.0, "speed_m_s": 2.0}, _mission),
    ]
    out = {f.name: f for f in flights}
    for name, scenario in SCENARIOS.items():
        out[name] = BaseFlight(name, f"the scenario {name} up to the failure: {scenario.description}",
                               frozenset(), _named_defaults(scenario), _named(scenario))
    return out


BASE_FLIGHTS: dict[str, BaseFlight] = _base_flights()


@dataclass(frozen=True)
class FlightPlan:
    """What flying a case takes: the scenario (the whole timeline, with the standard ending), the vehicle flown
    (plant) and the one the flight controller believes in (model), and the timeline's instants (s)."""

    scenario: Scenario
    plant: Airframe
    model: Airframe
    failed: frozenset[int]
    announced: bool
    failure_time_s: float
    land_time_s: float
    fault: RotorFault = RotorFault(MotorFailure.OFF)  # what happens to the rotors of `failed`


def as_flown(case: Case) -> Case:
    """The case as it is flown: only a partial failure has an effectiveness (the others keep the axis's default, so
    that they do not repeat); with an upset the failure is at the first tick (failure_time_s 0); a steady climb
    that would have started below LOWEST_START_M fails sooner, as soon as it can have climbed to height_m."""
    if case.failure_type != "partial" and case.effectiveness != AXIS["effectiveness"].default:
        case = replace(case, effectiveness=AXIS["effectiveness"].default)
    if case.upset:
        return replace(case, failure_time_s=0.0) if case.failure_time_s != 0.0 else case
    if BASE_FLIGHTS[case.scenario].start is _steady and case.climb_m_s > 0.0:
        latest = math.floor(1e3 * (case.height_m - LOWEST_START_M) / case.climb_m_s) / 1e3
        if case.failure_time_s > latest:
            return replace(case, failure_time_s=latest)
    return case


def plant_of(model: Airframe, case: Case) -> Airframe:
    """The vehicle a case flies: its model with the case's mismatch applied (ValueError naming what is wrong)."""
    if (case.mass_scale, case.inertia_scale, case.thrust_coeff_scale, case.torque_coeff_scale,
            case.motor_lag_scale, case.cg_offset_m) == (1.0, 1.0, 1.0, 1.0, 1.0, 0.0):
        return model
    return model.with_changes(
        mass_kg=model.mass_kg * case.mass_scale,
        inertia_kg_m2=model.inertia_kg_m2 * case.inertia_scale,
        thrust_scale=model.thrust_scale * case.thrust_coeff_scale,
        torque_coefficient_m=model.torque_coefficient_m * case.torque_coeff_scale,
        motor_time_constant_s=model.motor_time_constant_s * case.motor_lag_scale,
        cg_offset_m=(model.cg_offset_m + np.array([case.cg_offset_m, 0.0, 0.0])).tolist(),
    )


def wind_of(case: Case) -> Wind:
    """The case's wind: from wind_heading_deg at wind_m_s, gusts, drag."""
    north, west = compass(case.wind_heading_deg)
    mean = (-case.wind_m_s * north, -case.wind_m_s * west, 0.0)  # it blows toward the opposite heading
    return Wind(mean_m_s=mean, gust_std_m_s=case.gust_std_m_s, drag_n_s_m=case.drag_n_s_m)


def plan_flight(case: Case, model: Airframe) -> FlightPlan:
    """The plan of a case (ValueError if the case cannot be flown as given, e.g. it would start underground)."""
    base = BASE_FLIGHTS[case.scenario]
    start = base.start(case, model)
    failed = parse_rotors(case.rotors)
    kind = parse_failure(case.failure_type)
    fault = RotorFault(kind, case.effectiveness if kind is MotorFailure.PARTIAL else math.nan)
    announced = case.detection == "announced" and kind is MotorFailure.OFF
    t_f, t_land = case.failure_time_s, case.failure_time_s + case.hold_s
    ending: tuple[Action, ...] = (Hold(t_f), Land(t_land))
    if failed:
        ending = (Failure(t_f, tuple(sorted(failed)), announced, fault.kind, fault.value), *ending)
    scenario = Scenario(
        name=case.case_id, description=f"campaign case on {base.name}: {base.description}",
        duration_s=case.duration_s, actions=(*start.actions, *ending), start_position=start.position,
        start_velocity=start.velocity, start_attitude=start.attitude, start_rate=start.rate, noise=TYPICAL_NOISE,
        wind=wind_of(case), end_when_disarmed=True,
    )
    return FlightPlan(scenario, plant_of(model, case), model, failed, announced, t_f, t_land, fault)


def with_defaults(base: BaseFlight, values: dict[str, object]) -> dict[str, object]:
    """values with the base flight's own defaults filled in where an axis's default is None."""
    return {k: (base.defaults[k] if v is None else v) for k, v in values.items()}

