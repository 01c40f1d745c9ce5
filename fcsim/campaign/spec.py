"""The campaign spec (TOML): parsed and checked up front, every key, before anything is flown or written.

    [campaign]
    name = "envelope"          # required: the campaign's name
    scenario = "hover"         # required: the base flight (fcsim.campaign.flights.BASE_FLIGHTS)
    duration_s = 15.0          # required: the longest a case flies, s
    seed = 0                   # required: the seed of the sampling, and of every case without a `seed` axis
    samples = 2000             # optional: draw this many cases from the axes; without it the axes form a grid
    sampler = "sobol"          # optional: "sobol" (scrambled, default) or "lhs" (Latin hypercube)
    hold_s = 8.0               # optional: hold this long after the failure, then land (s, default 8)

    [axes]                     # each axis (fcsim.campaign.axes.AXES): a list, or {min = a, max = b}
    rotors = ["4", "2,4"]      # a list: grid values, or the choices a sample draws from
    speed_m_s = {min = 0.0, max = 5.0}   # a range: sampled uniformly (needs `samples`)

    [plots]                    # optional
    maps = [["speed_m_s", "height_m"]]   # survival maps: pairs of swept axes (default: the first swept pairs)

A bad spec raises SpecError with one line naming the file and the key.
"""

from __future__ import annotations

import itertools
import math
import tomllib
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from fcsim.campaign.axes import AXES, AXIS, Axis, ValueKind
from fcsim.campaign.cases import Case, significant
from fcsim.campaign.flights import BASE_FLIGHTS, STATE_AXES, as_flown, plan_flight, with_defaults

CAMPAIGN_KEYS = {"name": True, "scenario": True, "duration_s": True, "seed": True, "samples": False,
                 "sampler": False, "hold_s": False}  # key -> required
SAMPLERS = ("sobol", "lhs")
DEFAULT_HOLD_S = 8.0
HOLD_MIN_S = 2.5  # the hold must be longer than the window its error is measured over (scoring.HOLD_WINDOW_S)
MAX_CASES = 1_000_000


class SpecError(ValueError):
    """A campaign spec that cannot be flown; the message is one line naming the file and the key."""


@dataclass(frozen=True)
class Range:
    """A sampled axis range, both ends included."""

    low: float
    high: float


@dataclass(frozen=True)
class Spec:
    """A checked campaign spec. `axes`: the swept axes in the spec's order, each a tuple of values or a Range."""

    name: str
    scenario: str
    duration_s: float
    seed: int
    samples: int | None
    sampler: str
    hold_s: float
    axes: dict[str, tuple | Range]
    maps: tuple[tuple[str, str], ...]
    source: str  # the spec's text, copied beside the results

    @property
    def swept(self) -> list[str]:
        """Axes that take more than one value."""
        return [name for name, values in self.axes.items() if isinstance(values, Range) or len(values) > 1]


def load_spec(path: str | Path) -> Spec:
    """Read and check a spec file (SpecError on any problem)."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise SpecError(f"{path}: cannot read the spec: {exc.strerror or exc}") from None
    except UnicodeDecodeError:
        raise SpecError(f"{path}: not a text file") from None
    return parse_spec(text, str(path))


def parse_spec(text: str, where: str = "<spec>") -> Spec:
    """Check a spec's TOML text (SpecError naming `where` and the key)."""
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise SpecError(f"{where}: not valid TOML: {exc}") from None
    _only(doc, {"campaign", "axes", "plots"}, where, "top level: unknown table")
    campaign = _table(doc, "campaign", where, required=True)
    _only(campaign, set(CAMPAIGN_KEYS), where, "[campaign]: unknown key")
    for key, required in CAMPAIGN_KEYS.items():
        if required and key not in campaign:
            raise SpecError(f"{where}: [campaign] {key} is missing")

    name = _text(campaign, "name", where)
    scenario = _text(campaign, "scenario", where)
    if scenario not in BASE_FLIGHTS:
        raise SpecError(f"{where}: [campaign] scenario {scenario!r} is not a base flight; "
                        f"available: {', '.join(BASE_FLIGHTS)}")
    duration = _number(campaign, "duration_s", where, low=0.1, high=3600.0)
    seed = int(_number(campaign, "seed", where, low=0, high=2**63 - 1, integer=True))
    samples = campaign.get("samples")
    if samples is not None:
        samples = int(_number(campaign, "samples", where, low=1, high=MAX_CASES, integer=True))
    sampler = campaign.get("sampler", "sobol")
    if sampler not in SAMPLERS:
        raise SpecError(f"{where}: [campaign] sampler must be one of {', '.join(SAMPLERS)}, got {sampler!r}")
    if "sampler" in campaign and samples is None:
        raise SpecError(f"{where}: [campaign] sampler needs samples")
    hold = _number(campaign, "hold_s", where, low=HOLD_MIN_S, high=3600.0) if "hold_s" in campaign else DEFAULT_HOLD_S

    axes = _axes(_table(doc, "axes", where), where, scenario, samples)
    spec = Spec(name, scenario, duration, seed, samples, sampler, hold, axes, (), text)
    plots = _table(doc, "plots", where)
    _only(plots, {"maps"}, where, "[plots]: unknown key")
    maps = _maps(plots.get("maps"), spec, where)
    spec = Spec(name, scenario, duration, seed, samples, sampler, hold, axes, maps, text)
    _check_cases(spec, where)
    return spec


def _axes(table: dict, where: str, scenario: str, samples: int | None) -> dict[str, tuple | Range]:
    out: dict[str, tuple | Range] = {}
    for name, value in table.items():
        axis = AXIS.get(name)
        if axis is None:
            raise SpecError(f"{where}: [axes] {name}: unknown axis; known: {', '.join(AXIS)}")
        out[name] = _axis_values(axis, value, where, samples)
    flights = out.get("scenario", (scenario,))
    for name in flights:
        if name not in BASE_FLIGHTS:
            raise SpecError(f"{where}: [axes] scenario: {name!r} is not a base flight; "
                            f"available: {', '.join(BASE_FLIGHTS)}")
    taken = set().union(*(BASE_FLIGHTS[f].uses for f in flights))
    for name in out:
        if name in STATE_AXES and name not in taken:
            which = f"the base flight {flights[0]!r} does not take it" if len(flights) == 1 else (
                "none of the base flights takes it")
            raise SpecError(f"{where}: [axes] {name}: {which} (taken: {', '.join(sorted(taken)) or 'none'})")
    return out


def _axis_values(axis: Axis, value: object, where: str, samples: int | None) -> tuple | Range:
    key = f"[axes] {axis.name}"
    if isinstance(value, dict):
        if axis.kind is ValueKind.TEXT:
            raise SpecError(f"{where}: {key}: a {{min, max}} range needs a numeric axis; give a list of names")
        _only(value, {"min", "max"}, where, f"{key}: unknown key in the range")
        if set(value) != {"min", "max"}:
            raise SpecError(f"{where}: {key}: a range needs both min and max")
        low, high = (_checked(axis, value[k], where, key) for k in ("min", "max"))
        if low > high:
            raise SpecError(f"{where}: {key}: min {low:g} is greater than max {high:g}")
        if samples is None:
            raise SpecError(f"{where}: {key}: a {{min, max}} range is sampled: set [campaign] samples")
        return Range(float(low), float(high))
    if not isinstance(value, list):
        raise SpecError(f"{where}: {key}: expected a list of values or {{min = a, max = b}}, got {value!r}")
    if not value:
        raise SpecError(f"{where}: {key}: the list is empty")
    values = tuple(_checked(axis, v, where, key) for v in value)
    if samples is None and len(set(values)) != len(values):
        raise SpecError(f"{where}: {key}: the list repeats a value (a repeat weighs a value only when sampled)")
    return values


def _checked(axis: Axis, value: object, where: str, key: str) -> object:
    try:
        return axis.check(value)
    except ValueError as exc:
        raise SpecError(f"{where}: {key}: {exc}") from None


def _maps(value: object, spec: Spec, where: str) -> tuple[tuple[str, str], ...]:
    """The survival maps to draw: the spec's, else every pair of the first three swept axes."""
    if value is None:
        swept = spec.swept[:3]
        return tuple(itertools.combinations(swept, 2))
    if not isinstance(value, list) or not all(isinstance(p, list) and len(p) == 2 for p in value):
        raise SpecError(f"{where}: [plots] maps must be a list of [axis, axis] pairs")
    for x, y in value:
        for name in (x, y):
            if name not in spec.swept:
                raise SpecError(f"{where}: [plots] maps: {name!r} is not a swept axis of this spec "
                                f"(swept: {', '.join(spec.swept) or 'none'})")
        if x == y:
            raise SpecError(f"{where}: [plots] maps: [{x!r}, {y!r}] pairs an axis with itself")
    return tuple((str(x), str(y)) for x, y in value)


# --- expansion ---------------------------------------------------------------------------------------------


def expand(spec: Spec) -> list[Case]:
    """The spec's cases: the full grid of its lists, or `samples` draws from its axes (a scrambled Sobol or Latin
    hypercube sequence seeded by the campaign seed: the same cases on every machine). In spec order; no duplicates
    (a sample that repeats an earlier case is dropped)."""
    fixed = {"duration_s": spec.duration_s, "hold_s": spec.hold_s}
    defaults = {axis.name: axis.default for axis in AXES}
    defaults["seed"] = spec.seed if defaults["seed"] is None else defaults["seed"]
    cases, seen = [], set()
    for point in _points(spec):
        base = BASE_FLIGHTS[point.get("scenario", spec.scenario)]
        # Flight-state axes the case's base flight does not take keep their defaults.
        taken = {k: v for k, v in point.items() if k not in STATE_AXES or k in base.uses}
        values = with_defaults(base, {**defaults, **taken, "scenario": base.name})
        case = as_flown(Case(**fixed, **values))
        if case not in seen:
            seen.add(case)
            cases.append(case)
    return cases


def _points(spec: Spec) -> list[dict[str, object]]:
    names = list(spec.axes)
    if spec.samples is None:
        return [dict(zip(names, combo, strict=True)) for combo in itertools.product(*spec.axes.values())]
    if not names:
        return [{}]
    unit = _unit_samples(spec.sampler, len(names), spec.samples, spec.seed)
    points = []
    for row in unit:
        point = {}
        for name, u in zip(names, row, strict=True):
            values = spec.axes[name]
            if isinstance(values, Range):
                point[name] = _from_unit(AXIS[name], values, float(u))
            else:
                point[name] = values[min(int(u * len(values)), len(values) - 1)]
        points.append(point)
    return points


def _unit_samples(sampler: str, dims: int, n: int, seed: int) -> np.ndarray:
    from scipy.stats import qmc

    rng = np.random.default_rng(seed)
    engine = qmc.Sobol(dims, scramble=True, rng=rng) if sampler == "sobol" else qmc.LatinHypercube(dims, rng=rng)
    with warnings.catch_warnings():  # Sobol's balance warning for n not a power of 2: n is the user's choice
        warnings.simplefilter("ignore", UserWarning)
        return engine.random(n)


def _from_unit(axis: Axis, span: Range, u: float) -> object:
    value = span.low + u * (span.high - span.low)
    if axis.kind is ValueKind.INTEGER:
        return int(min(math.floor(span.low + u * (span.high - span.low + 1)), span.high))
    return significant(value)


def _check_cases(spec: Spec, where: str) -> None:
    """Every case of the spec can be planned (vehicles load, rotor sets have a relaxed hover, starts are above
    ground, mismatched vehicles are valid), so that nothing is flown from a spec that cannot be."""
    from fcsim.campaign.axes import parse_rotors
    from fcsim.campaign.flight import model_airframe
    from firmware_py.airframe import AirframeError
    from firmware_py.control.hover import HoverError, solve_relaxed_hover

    cases = expand(spec)
    if not cases:
        raise SpecError(f"{where}: the spec gives no case")
    checked_hover: set[tuple[str, str]] = set()
    for case in cases:
        try:
            model = model_airframe(case.vehicle)
        except AirframeError as exc:
            raise SpecError(f"{where}: [axes] vehicle: {exc}") from None
        if (case.vehicle, case.rotors) not in checked_hover:
            checked_hover.add((case.vehicle, case.rotors))
            rotors = parse_rotors(case.rotors)
            if rotors:
                try:
                    solve_relaxed_hover(model, sorted(rotors))
                except HoverError as exc:
                    raise SpecError(f"{where}: [axes] rotors {case.rotors!r}: no relaxed hover for "
                                    f"{case.vehicle}: {exc}") from None
        if case.failure_time_s + spec.hold_s >= spec.duration_s:
            raise SpecError(f"{where}: [campaign] duration_s {spec.duration_s:g} s ends before the landing "
                            f"(failure at {case.failure_time_s:g} s + hold_s {spec.hold_s:g} s)")
        try:
            plan_flight(case, model)
        except (ValueError, AirframeError) as exc:
            raise SpecError(f"{where}: case {case.case_id}: {exc}") from None


# --- small readers -----------------------------------------------------------------------------------------


def _only(table: dict, allowed: set[str], where: str, what: str) -> None:
    for key in table:
        if key not in allowed:
            raise SpecError(f"{where}: {what} {key!r}")


def _table(doc: dict, name: str, where: str, required: bool = False) -> dict:
    table = doc.get(name)
    if table is None:
        if required:
            raise SpecError(f"{where}: the [{name}] table is missing")
        return {}
    if not isinstance(table, dict):
        raise SpecError(f"{where}: {name} must be a table ([{name}])")
    return table


def _text(table: dict, key: str, where: str) -> str:
    value = table[key]
    if not isinstance(value, str) or not value.strip():
        raise SpecError(f"{where}: [campaign] {key} must be a non-empty string, got {value!r}")
    return value


def _number(table: dict, key: str, where: str, low: float, high: float, integer: bool = False) -> float:
    value = table[key]
    if isinstance(value, bool) or not isinstance(value, int | float) or (integer and not isinstance(value, int)):
        kind = "a whole number" if integer else "a number"
        raise SpecError(f"{where}: [campaign] {key} must be {kind}, got {value!r}")
    if not math.isfinite(value) or not low <= value <= high:
        raise SpecError(f"{where}: [campaign] {key} must be within {low:g}..{high:g}, got {value!r}")
    return float(value)
