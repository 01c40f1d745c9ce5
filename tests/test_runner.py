"""The runner's per-tick bookkeeping against its plain-numpy meaning: the flight-log row and the state checks
behind the verdicts (fcsim.runner), and FlightLog.next_row."""

from __future__ import annotations

import math

import numpy as np

from fcsim.flightlog import COLUMNS, INDEX, FlightLog
from fcsim.physics import dynamics as dyn
from fcsim.physics.environment import TYPICAL_NOISE
from fcsim.physics.simulator import Simulator
from fcsim.runner import FLIGHT_AREA_M, fill_log_row, log_row_and_checks, state_checks
from firmware_py.airframe import load_airframe


def _plain_checks(s: np.ndarray) -> tuple[bool, bool]:
    """The checks as numpy states them: sum finite, position within the area."""
    with np.errstate(over="ignore"):
        return (not math.isfinite(float(s.sum())), bool(max(abs(s[0]), abs(s[1]), abs(s[2])) > FLIGHT_AREA_M))


def teststate_checks_agree_with_numpy_including_overflow() -> None:
    rng = np.random.default_rng(7)
    states = [rng.standard_normal(dyn.STATE_SIZE) * 10.0 ** rng.integers(-3, 3, dyn.STATE_SIZE)
              for _ in range(2000)]
    huge = np.zeros(dyn.STATE_SIZE)
    huge[[0, 1, 16]] = 1e308, 1e308, -1e308  # numpy's sum overflows
    finite = np.zeros(dyn.STATE_SIZE)
    finite[[0, 1, 8]] = 1e308, 1e308, -1e308  # numpy's pairwise sum does not (a running sum would)
    nan = np.zeros(dyn.STATE_SIZE)
    nan[12] = np.nan
    flipped = np.zeros(dyn.STATE_SIZE)
    flipped[7] = 1.0  # 180 deg about x
    for s in [*states, huge, finite, nan, flipped, -huge]:
        assert state_checks(s) == _plain_checks(s)


def test_fill_log_row_writes_the_named_columns_in_place() -> None:
    log = FlightLog()
    for _ in range(1025):  # past the first growth
        log.next_row()
    state = np.arange(dyn.STATE_SIZE, dtype=float)
    lam = np.array([1.0, 0.5, 0.0, 1.0])
    fill_log_row(log.next_row(), 1.5, state, np.array([7.0, 8.0, 9.0]), lam, 0.5, np.array([1.0, 2.0, 3.0, 4.0]),
                 np.array([0.1, 0.2, 0.3]), np.array([0.4, 0.5, 0.6]), 2, np.array([0.9, 0.8, 0.7, 0.6]))
    assert len(log) == 1026
    row = dict(zip(COLUMNS, log.data[-1], strict=True))
    assert row["t"] == 1.5 and (row["x"], row["z"], row["y_ref"]) == (0.0, 2.0, 8.0)
    assert (row["vx"], row["qw"], row["r"]) == (3.0, 6.0, 12.0)
    assert [row[f"F{i}"] for i in range(1, 5)] == [6.5, 3.5, 0.0, 8.0]  # state x lambda x thrust scale
    assert [row[f"cmd{i}"] for i in range(1, 5)] == [1.0, 2.0, 3.0, 4.0]
    assert [row[f"lam{i}"] for i in range(1, 5)] == lam.tolist()
    assert (row["n_z"], row["nbar_x"], row["config"]) == (0.3, 0.4, 2.0)
    assert [row[f"lamhat{i}"] for i in range(1, 5)] == [0.9, 0.8, 0.7, 0.6]
    assert not log.data[:-1, INDEX["t"]].any()


def test_sensor_frame_is_the_sensor_readings_laid_out_as_readings() -> None:
    """Simulator.sensor_frame writes dyn.READINGS' slices out: its fields are those of sensor_readings."""
    a, b = (Simulator(load_airframe("mueller2014"), seed=3, noise=TYPICAL_NOISE) for _ in range(2))
    frame = a.sensor_frame(0)
    readings = b.sensor_readings()
    fields = (frame.position_m, frame.velocity_m_s, frame.attitude, frame.angular_rate_rad_s,
              frame.specific_force_m_s2, frame.rotor_speed_rad_s)
    for got, part in zip(fields, dyn.READINGS, strict=True):
        np.testing.assert_array_equal(got, readings[part])
    assert frame.time_s == a.time_s


def test_log_row_and_checks_is_fill_log_row_then_state_checks() -> None:
    rng = np.random.default_rng(5)
    for bad in (None, math.inf, 60.0):
        state = rng.normal(size=dyn.STATE_SIZE)
        if bad is not None:
            state[1] = bad
        args = (1.5, state, np.array([7.0, 8.0, 9.0]), rng.random(4), 0.5, rng.random(4), rng.random(3),
                rng.random(3), 2, rng.random(4))
        one, two = FlightLog(), FlightLog()
        fill_log_row(one.next_row(), *args)
        assert log_row_and_checks(two.next_row(), *args) == state_checks(state)
        np.testing.assert_array_equal(one.data, two.data)


def test_reserve_keeps_the_rows_and_makes_room() -> None:
    log = FlightLog()
    for i in range(3):
        log.next_row()[:] = i
    log.reserve(5000)
    assert len(log) == 3 and log._data.shape[0] == 5000
    np.testing.assert_array_equal(log.data[:, 0], [0.0, 1.0, 2.0])
    log.reserve(10)  # never shrinks
    assert log._data.shape[0] == 5000
