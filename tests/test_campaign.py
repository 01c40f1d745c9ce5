"""Campaign specs, cases, rows and the store, in-process: every bad spec gets its one-line error (status 2, nothing
written), cases are stable values, a case flies the same whatever its worker flew before, and the store survives a
torn journal without duplicating a row."""

from __future__ import annotations

import dataclasses
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import REPO

from fcsim.campaign import expand, fly_case, parse_spec, read_rows
from fcsim.campaign.axes import AXES
from fcsim.campaign.flight import fly
from fcsim.campaign.flights import BASE_FLIGHTS, plan_flight
from fcsim.campaign.spec import SpecError
from fcsim.campaign.store import RESULTS, ResultStore, columns
from fcsim.scenarios import SCENARIOS
from firmware_py.airframe import load_airframe

GOOD = """
[campaign]
name = "t"
scenario = "hover"
duration_s = 12.0
seed = 3
hold_s = 5.0

[axes]
rotors = ["4", "none"]
height_m = [1.5, 2.0]
"""


def spec_text(**replace: str) -> str:
    """GOOD with lines replaced: key -> new line ('' drops it)."""
    lines = []
    for line in GOOD.strip().splitlines():
        key = line.split("=")[0].strip()
        lines.append(replace.pop(key) if key in replace else line)
    return "\n".join(lines + list(replace.values())) + "\n"


BAD_SPECS = [
    (spec_text(name='name = "t"\ncolour = "red"'), "[campaign]: unknown key 'colour'"),
    (spec_text(rotors='rotors = ["4"]\nwind_speed = [1.0]'), "[axes] wind_speed: unknown axis"),
    (spec_text(rotors="rotors = []"), "[axes] rotors: the list is empty"),
    (spec_text(height_m="height_m = {min = 3.0, max = 2.0}", seed="seed = 3\nsamples = 4"),
     "[axes] height_m: min 3 is greater than max 2"),
    (spec_text(rotors='rotors = ["4"]\nvehicle = ["no_such_quad"]'), "[axes] vehicle: unknown vehicle 'no_such_quad'"),
    (spec_text(scenario='scenario = "hoover"'), "[campaign] scenario 'hoover' is not a base flight"),
    (spec_text(rotors='rotors = ["1,2"]'), "rotors '1,2': no relaxed hover exists without them"),
    (spec_text(rotors='rotors = ["4,4"]'), "[axes] rotors: expected 'none' or distinct rotor numbers"),
    (spec_text(height_m="height_m = {min = 1.0, max = 3.0}"), "[axes] height_m: a {min, max} range is sampled"),
    (spec_text(duration_s=""), "[campaign] duration_s is missing"),
    (spec_text(duration_s="duration_s = 5.0"), "[campaign] duration_s 5 s ends before the landing"),
    (spec_text(rotors='rotors = ["4"]\nspeed_m_s = [-1.0]'), "[axes] speed_m_s: -1.0 is outside 0..20 m/s"),
    (spec_text(scenario='scenario = "takeoff"', rotors='rotors = ["4"]\nspeed_m_s = [1.0]'),
     "[axes] speed_m_s: the base flight 'takeoff' does not take it"),
    ("[campaign\nname = 1", "not valid TOML"),
]


@pytest.mark.parametrize(("text", "message"), BAD_SPECS, ids=[m for _, m in BAD_SPECS])
def test_a_bad_spec_is_one_line_naming_the_key(text: str, message: str) -> None:
    with pytest.raises(SpecError) as caught:
        parse_spec(text, "bad.toml")
    assert message in str(caught.value)
    assert str(caught.value).startswith("bad.toml: ") and "\n" not in str(caught.value)


def test_the_command_line_gives_status_2_and_writes_nothing(tmp_path: Path) -> None:
    cases = [(BAD_SPECS[0][0], BAD_SPECS[0][1]), (BAD_SPECS[6][0], BAD_SPECS[6][1]), (None, "cannot read the spec")]
    for i, (text, message) in enumerate(cases):
        spec = tmp_path / f"bad{i}.toml"
        if text is not None:
            spec.write_text(text)
        out = tmp_path / f"out{i}"
        proc = subprocess.run([sys.executable, "-m", "fcsim.cli", "campaign", str(spec), "--out", str(out)],
                              capture_output=True, text=True, timeout=60, cwd=REPO)
        assert proc.returncode == 2, proc.stderr
        lines = proc.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("fcsim campaign: error: ") and message in lines[0], lines
        assert not out.exists()


def test_grid_and_samples_expand_reproducibly() -> None:
    grid = expand(parse_spec(GOOD))
    assert [(c.rotors, c.height_m) for c in grid] == [("4", 1.5), ("4", 2.0), ("none", 1.5), ("none", 2.0)]
    assert all(c.seed == 3 and c.failure_time_s == 1.0 and c.speed_m_s == 0.0 for c in grid)
    sampled = parse_spec(spec_text(height_m="height_m = {min = 1.0, max = 3.0}", seed="seed = 3\nsamples = 16"))
    first, again = expand(sampled), expand(sampled)
    assert first == again and len({c.case_id for c in first}) == 16
    heights = [c.height_m for c in first]
    assert min(heights) >= 1.0 and max(heights) <= 3.0 and len(set(heights)) == 16
    # A scrambled Sobol sequence fills the range evenly: every quarter of it gets 4 of the 16 samples.
    assert np.histogram(heights, bins=4, range=(1.0, 3.0))[0].tolist() == [4, 4, 4, 4]
    other_seed = expand(dataclasses.replace(sampled, seed=4))
    assert [c.height_m for c in other_seed] != heights


def test_case_ids_are_stable_and_change_with_every_parameter() -> None:
    case = expand(parse_spec(GOOD))[0]
    code = ("from fcsim.campaign import expand, parse_spec; import sys; "
            "print(expand(parse_spec(sys.stdin.read()))[0].case_id)")
    elsewhere = subprocess.run([sys.executable, "-c", code], input=GOOD, capture_output=True, text=True,
                               timeout=60, cwd=REPO, check=True).stdout.strip()
    assert elsewhere == case.case_id and case.case_id.startswith("hover-")
    changes = {"scenario": "cruise", "duration_s": 13.0, "hold_s": 6.0, "seed": 4}
    for axis in AXES:
        value = getattr(case, axis.name)
        changes.setdefault(axis.name, value + 1 if isinstance(value, float) else f"{value}-other")
    ids = {dataclasses.replace(case, **{k: v}).case_id for k, v in changes.items()}
    assert len(ids) == len(changes) and case.case_id not in ids


def test_every_base_flight_plans_and_named_scenarios_are_base_flights() -> None:
    assert set(SCENARIOS) <= set(BASE_FLIGHTS)
    model = load_airframe("mueller2014")
    for name in BASE_FLIGHTS:
        case = expand(parse_spec(spec_text(scenario=f'scenario = "{name}"', height_m="")))[0]
        plan = plan_flight(case, model)
        assert plan.scenario.end_when_disarmed and plan.land_time_s == case.failure_time_s + case.hold_s


@pytest.fixture(scope="module")
def mismatched_cases():
    """Three short cases: rotor 4 lost in cruise, MPC, with mass and motor-lag mismatch; nominal; and an upset."""
    text = spec_text(rotors='rotors = ["4"]', height_m="height_m = [2.0]", scenario='scenario = "cruise"',
                     duration_s="duration_s = 14.0")
    base = expand(parse_spec(text))[0]
    return [dataclasses.replace(base, controller="mpc", mass_scale=1.1, motor_lag_scale=1.5, cg_offset_m=0.005),
            dataclasses.replace(base, rotors="none", speed_m_s=2.0),
            dataclasses.replace(base, speed_m_s=0.0, initial_tilt_deg=30.0, initial_rate_rad_s=2.0, failure_time_s=0.0)]


def test_a_case_flies_the_same_whatever_its_worker_flew_before(mismatched_cases) -> None:
    first = [fly_case(c) for c in mismatched_cases]
    again = [fly_case(c) for c in reversed(mismatched_cases)][::-1]
    for a, b in zip(first, again, strict=True):
        a.pop("wall_s"), b.pop("wall_s")
        assert json.dumps(a, sort_keys=True) == json.dumps(b, sort_keys=True)
    cruise, nominal, upset = first
    assert cruise["outcome"] == "LANDED" and cruise["survived"], cruise
    assert 0.0 < cruise["detect_latency_s"] < 0.1 and cruise["false_alarms"] == 0
    assert nominal["survived"] and math.isnan(nominal["detect_latency_s"]) and nominal["false_alarms"] == 0
    assert nominal["hold_error_m"] < 0.2 and nominal["max_deviation_m"] < cruise["max_deviation_m"]
    assert upset["failure_time_s"] == 0.0 and upset["max_tilt_deg"] >= 30.0 - 1e-6, upset
    assert set(first[0]) | {"wall_s"} == {name for name, _ in columns()}


def test_the_flown_vehicle_is_the_mismatched_one(mismatched_cases) -> None:
    """10 % more mass than the flight controller believes: before the failure it must command about 10 % more
    thrust to fly the same cruise."""
    heavy, _ = fly(mismatched_cases[0])
    nominal, _ = fly(dataclasses.replace(mismatched_cases[0], mass_scale=1.0, motor_lag_scale=1.0, cg_offset_m=0.0))

    def thrust_before_failure(log) -> float:
        rows = (log["t"] > 0.7) & (log["t"] < 1.0)
        return float(log.columns("cmd1", "cmd2", "cmd3", "cmd4")[rows].sum(axis=1).mean())

    assert thrust_before_failure(heavy.log) / thrust_before_failure(nominal.log) == pytest.approx(1.1, abs=0.03)


def _row(i: int) -> dict:
    return {"case_id": f"c{i}", "duration_s": 10.0, "hold_s": 4.0,
            **{a.name: a.default if a.default is not None else 0 for a in AXES},
            "scenario": "hover", "rotors": "4", "failure_time_s": 1.0, "speed_m_s": 0.0, "climb_m_s": 0.0, "seed": i,
            "survived": bool(i % 2), "outcome": "LANDED", "max_deviation_m": 0.1 * i, "hold_error_m": math.nan,
            "false_alarms": 0, "flips": 0, "error": "", "wall_s": 0.2, "fcsim_version": "x"}


def test_the_store_keeps_every_row_once_through_kills(tmp_path: Path) -> None:
    store = ResultStore(tmp_path)
    store.open()
    for i in range(3):
        store.add(_row(i))
    store.fold()
    store.add(_row(3))
    store.add(_row(3))  # stored already: not again
    store.close()
    with (tmp_path / "results.journal").open("ab") as fh:
        fh.write(b'{"case_id": "c4", "surv')  # a kill in the middle of a write
    rows = read_rows(tmp_path)
    assert sorted(r["case_id"] for r in rows) == ["c0", "c1", "c2", "c3"]
    # A kill between folding and emptying the journal leaves rows in both: still one each.
    again = ResultStore(tmp_path)
    again.open()
    journal = (tmp_path / "results.journal").read_bytes()
    again.fold(order=["c3", "c2", "c1", "c0"])
    again.close()
    (tmp_path / "results.journal").write_bytes(journal)
    import pyarrow.parquet as pq

    table = pq.read_table(tmp_path / RESULTS)
    assert table.column("case_id").to_pylist() == ["c3", "c2", "c1", "c0"]
    assert table.schema.names == [name for name, _ in columns()]
    assert sorted(r["case_id"] for r in read_rows(tmp_path)) == ["c0", "c1", "c2", "c3"]
    assert math.isnan(table.column("hold_error_m").to_pylist()[0])


def test_a_scenario_axis_sweeps_flight_phases() -> None:
    """Several base flights in one campaign: a case keeps the defaults of the state axes its flight does not take."""
    text = spec_text(rotors='rotors = ["4"]\nscenario = ["cruise", "takeoff"]\nspeed_m_s = [1.0, 3.0]')
    cases = expand(parse_spec(text))
    # takeoff takes no speed: its two speeds are one case per height (the repeat is dropped)
    assert [(c.scenario, c.speed_m_s, c.height_m, c.failure_time_s) for c in cases] == [
        ("cruise", 1.0, 1.5, 1.0), ("cruise", 1.0, 2.0, 1.0), ("cruise", 3.0, 1.5, 1.0), ("cruise", 3.0, 2.0, 1.0),
        ("takeoff", 0.0, 1.5, 1.5), ("takeoff", 0.0, 2.0, 1.5)]
    with pytest.raises(SpecError, match="none of the base flights takes it"):
        parse_spec(spec_text(rotors='rotors = ["4"]\nscenario = ["takeoff", "landing"]\nclimb_m_s = [1.0]'))
    with pytest.raises(SpecError, match=r"\[axes\] scenario: 'hoover' is not a base flight"):
        parse_spec(spec_text(rotors='rotors = ["4"]\nscenario = ["hover", "hoover"]'))


def test_a_climb_from_low_fails_as_soon_as_it_can_have_climbed_there() -> None:
    """Climbing at 2 m/s to a failure at 0.5 m: it cannot have flown 1 s below 0.3 m, so it fails after 0.1 s."""
    case = expand(parse_spec(spec_text(height_m="height_m = [0.5]", rotors='rotors = ["4"]\nclimb_m_s = [2.0]')))[0]
    assert case.failure_time_s == 0.1
    plan = plan_flight(case, load_airframe("mueller2014"))
    assert plan.scenario.start_position[2] == pytest.approx(0.3)


def test_a_value_listed_twice_is_one_group_of_the_summary() -> None:
    """A choice listed twice (a weight when sampled, as envelope.toml does with scenario = cruise three times) is
    one group of the per-axis survival, holding all of its cases."""
    from fcsim.campaign.report import summarise

    spec = parse_spec(spec_text(seed="seed = 3\nsamples = 3", rotors='rotors = ["4", "4", "2,4"]'))
    rows = [{"case_id": f"c{i}", "rotors": rotors, "height_m": 1.5, "survived": i != 0, "outcome": "LANDED",
             "detect_latency_s": math.nan, "max_deviation_m": 0.1, "false_alarms": 0}
            for i, rotors in enumerate(["4", "4", "2,4"])]
    summary = summarise(spec, rows, wall_s=1.0, flown=3, backend="test")
    assert summary["per_axis"]["rotors"] == [
        {"value": "4", "cases": 2, "survived": 1, "survival_rate": 0.5},
        {"value": "2,4", "cases": 1, "survived": 1, "survival_rate": 1.0}]


def test_the_report_draws_cases_whose_values_coincide(tmp_path) -> None:
    """Two cases whose deviations differ in the last bits (two heights of a hover) and one latency: the histograms
    get one bin around them instead of numpy's "too many bins for data range" error, and every plot is written."""
    from fcsim.campaign.report import draw_report

    spec = parse_spec(spec_text(rotors='rotors = ["4"]'))
    rows = [{"case_id": f"c{i}", "rotors": "4", "height_m": h, "survived": True, "outcome": "LANDED",
             "detect_latency_s": 0.05 if i else math.nan, "max_deviation_m": 0.20207569042611362 - i * 6e-16,
             "false_alarms": 0} for i, h in enumerate([1.5, 2.0])]
    paths = draw_report(spec, rows, tmp_path)
    assert {p.name for p in paths} >= {"outcomes.png", "detect_latency.png", "deviation.png"}
    assert all(p.stat().st_size > 1000 for p in paths)
