"""A simulated vehicle that differs from the one its flight controller believes in: the plant-only airframe fields
(cg_offset_m, thrust_scale) against mechanics, starting a flight in any state, scenarios and airframes as files a
physics process reads, the LQI design without python-control against python-control, and `fcsim sitl --plant`."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from fcsim.physics import dynamics as dyn
from fcsim.physics.simulator import Simulator
from fcsim.runner import run_scenario
from fcsim.scenarios import SCENARIOS, Failure, Hold, Mission, Scenario, Velocity, scenario_from_json, scenario_to_json
from fcsim.testing import process_starter
from firmware_py.airframe import GRAVITY, AirframeError, airframe_toml, load_airframe

ROOT = Path(__file__).resolve().parents[1]
NO_WIND = np.zeros(3)


def level_at_rest(airframe, thrust: float) -> tuple[Simulator, np.ndarray]:
    sim = Simulator(airframe)
    sim.place_in_flight((0.0, 0.0, 5.0))
    sim.state[13:17] = thrust
    return sim, dyn.derivative(sim.state, sim.state[13:17].copy(), sim.effectiveness, sim.params, NO_WIND)


def test_thrust_scale_scales_thrust_and_reaction_torque() -> None:
    base = load_airframe("mueller2014")
    scaled = base.with_changes(thrust_scale=0.8)
    _, d1 = level_at_rest(base, 1.5)
    sim, d2 = level_at_rest(scaled, 1.5)
    assert d1[5] + GRAVITY == pytest.approx(4 * 1.5 / base.mass_kg, rel=1e-12)
    assert d2[5] + GRAVITY == pytest.approx(0.8 * 4 * 1.5 / base.mass_kg, rel=1e-12)
    sim.state[13:17] = (2.0, 1.0, 2.0, 1.0)  # a net reaction torque about z
    yaw = dyn.derivative(sim.state, sim.state[13:17].copy(), sim.effectiveness, sim.params, NO_WIND)[12]
    expected = base.torque_coefficient_m * 0.8 * (2.0 - 1.0 + 2.0 - 1.0) / base.inertia_kg_m2[2, 2]
    assert yaw == pytest.approx(expected, rel=1e-12)
    assert sim.rotor_thrust_n() == pytest.approx([1.6, 0.8, 1.6, 0.8])


@pytest.mark.parametrize(("offset", "axis", "sign"), [((0.01, 0.0, 0.0), 1, 1.0), ((0.0, 0.01, 0.0), 0, -1.0)])
def test_a_centre_of_mass_off_the_rotors_centre_pitches_and_rolls(offset, axis, sign) -> None:
    """Equal thrusts, the centre of mass ahead of the rotors' centre: the thrust acts behind it and pitches the nose
    down (tau_y = +c_x sum F, body FLU); the centre of mass to the left: rolls right (tau_x = -c_y sum F)."""
    airframe = load_airframe("mueller2014").with_changes(cg_offset_m=list(offset))
    _, d = level_at_rest(airframe, 1.2)
    torque = sign * 0.01 * 4 * 1.2
    assert d[10 + axis] == pytest.approx(torque / airframe.inertia_kg_m2[axis, axis], rel=1e-12)
    assert d[10 + 1 - axis] == pytest.approx(0.0, abs=1e-15)


def test_plant_fields_are_checked() -> None:
    base = load_airframe("mueller2014")
    with pytest.raises(AirframeError, match="cg_offset_m is more than a quarter of the arm"):
        base.with_changes(cg_offset_m=[0.05, 0.0, 0.0])
    with pytest.raises(AirframeError, match="thrust_scale must be a number within 0.1..10"):
        base.with_changes(thrust_scale=0.0)
    with pytest.raises(AirframeError, match="cg_offset_m must be 3 finite numbers"):
        base.with_changes(cg_offset_m=[0.0, math.nan, 0.0])


def test_airframes_round_trip_through_toml(tmp_path: Path) -> None:
    for airframe in (load_airframe("paper_table2"),
                     load_airframe("mueller2014").with_changes(mass_kg=0.55, cg_offset_m=[0.004, -0.002, 0.01],
                                                               thrust_scale=0.93, description='say "hi"\n')):
        path = tmp_path / "plant.toml"
        path.write_text(airframe_toml(airframe))
        back = load_airframe(path)
        for name in airframe.__dataclass_fields__:
            assert np.array_equal(getattr(back, name), getattr(airframe, name)), name


def test_scenarios_round_trip_through_json() -> None:
    custom = Scenario("x", "y", 9.0, (Failure(1.0, (2, 4), False), Hold(1.0), Velocity(0.0, (1.0, -2.0, 0.5)),
                                      Mission(2.0, ((1.0, 0.0, 2.0), (1.0, 1.0, 2.0)), 1.5)),
                      start_velocity=(1.0, 0.0, 0.0), start_attitude=(0.0, 1.0, 0.0, 0.0), start_rate=(0.1, 0.2, 0.3))
    for scenario in (*SCENARIOS.values(), custom):
        assert scenario_from_json(scenario_to_json(scenario)) == scenario
    with pytest.raises(ValueError, match="not a scenario file"):
        scenario_from_json('{"name": "x"}')


def test_a_flight_starts_in_the_state_it_is_given() -> None:
    q = (math.cos(0.2), math.sin(0.2), 0.0, 0.0)  # 23 deg about x
    scenario = Scenario("start", "moving, tilted, rotating", 0.004, (), start_position=(1.0, 2.0, 3.0),
                        start_velocity=(2.0, -1.0, 0.5), start_attitude=q, start_rate=(0.5, -0.3, 1.0))
    first = run_scenario(scenario).log
    row = {name: first[name][0] for name in ("x", "y", "z", "vx", "vy", "vz", "qw", "qx", "p", "q", "r")}
    assert row == pytest.approx({"x": 1.0, "y": 2.0, "z": 3.0, "vx": 2.0, "vy": -1.0, "vz": 0.5, "qw": q[0],
                                 "qx": q[1], "p": 0.5, "q": -0.3, "r": 1.0})
    with pytest.raises(ValueError, match="unit quaternion"):
        Simulator(load_airframe("mueller2014")).place_in_flight((0, 0, 1), attitude=(1.0, 1.0, 0.0, 0.0))


def test_the_lqi_design_equals_python_control() -> None:
    """firmware_py.control.lqi solves the Riccati equation with scipy as python-control's dlqr does (without
    slycot): the gains and the cost-to-go are the same to the bit, and so is the zero-order-hold model."""
    control = pytest.importorskip("control")
    from scipy.signal import cont2discrete

    from firmware_py.control.lqi import design_lqi, discretise

    rng = np.random.default_rng(11)
    for n, m in ((4, 2), (7, 1), (9, 2)):
        A, B = rng.standard_normal((n, n)), rng.standard_normal((n, m))
        Ad, Bd = discretise(A, B, 0.002)
        ref = cont2discrete((A, B, np.eye(n), np.zeros((n, m))), 0.002, method="zoh")
        assert np.array_equal(Ad, ref[0]) and np.array_equal(Bd, ref[1])
        Q, R = np.diag(rng.uniform(1, 100, n)), np.eye(m)
        K, P = design_lqi(Ad, Bd, Q, R)
        K_ref, P_ref, _ = control.dlqr(Ad, Bd, Q, R)
        assert np.array_equal(K, K_ref) and np.array_equal(P, P_ref)


def test_fcsim_sitl_flies_the_plant_it_is_given(tmp_path: Path) -> None:
    """`fcsim sitl --plant FILE` flies a heavier vehicle than the flight controller's: the thrust the physics
    produced is what 0.6 kg needs (m (g + a_z), a_z the mean vertical acceleration), 20 % above the model's 0.5 kg."""
    from fcsim.flightlog import FlightLog
    from fcsim.sitl.launcher import run_in_processes
    from fcsim.testing import free_instance

    heavy = load_airframe("mueller2014").with_changes(mass_kg=0.6)
    result = run_in_processes("hover-loss-4", instance=free_instance(), plant=heavy, start=process_starter())
    log: FlightLog = result.log
    before = np.nonzero((log["t"] >= 0.5) & (log["t"] <= 0.998))[0]  # before the failure at 1 s
    thrust = float(log.columns("F1", "F2", "F3", "F4")[before].sum(axis=1).mean())
    climb = (log["vz"][before[-1] + 1] - log["vz"][before[0]]) / (log["t"][before[-1] + 1] - log["t"][before[0]])
    assert thrust == pytest.approx(0.6 * (GRAVITY + climb), rel=0.01)
    assert thrust / (0.5 * GRAVITY) > 1.15
    plant = tmp_path / "heavy.toml"
    plant.write_text(airframe_toml(heavy))
    bad = subprocess.run([sys.executable, "-m", "fcsim.cli", "sitl", "--plant", str(tmp_path / "none.toml")],
                         capture_output=True, text=True, timeout=60, cwd=ROOT)
    assert bad.returncode == 2 and bad.stderr.strip().startswith("fcsim sitl: error: airframe file not found")
