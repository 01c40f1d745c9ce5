"""Scoring (fcsim.metrics) against synthetic flight logs with known answers."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fcsim import metrics, paper_reference
from fcsim.flightlog import COLUMNS, INDEX, FlightLog
from firmware_py.airframe import GRAVITY

LOG_RATE_HZ = 500
WN, ZETA = 2.0, 0.8
STEP_ENERGY_M2 = 2.0**2 + 1.5**2  # the paper's two steps: 6.25 m^2


def paper_reference_signal(t: np.ndarray) -> np.ndarray:
    """(n, 3) the paper's references: hover at (0, 0, 2), x to 2 m at 8 s, z to 0.5 m at 16 s."""
    ref = np.zeros((t.size, 3))
    ref[:, 0] = np.where(t >= 8.0 - 1e-9, 2.0, 0.0)
    ref[:, 2] = np.where(t >= 16.0 - 1e-9, 0.5, 2.0)
    return ref


def make_log(t: np.ndarray, pos: np.ndarray, ref: np.ndarray, cmd: np.ndarray | None = None) -> FlightLog:
    log = FlightLog()
    for k in range(t.size):
        row = np.zeros(len(COLUMNS))
        row[INDEX["t"]] = t[k]
        row[[INDEX[c] for c in ("x", "y", "z")]] = pos[k]
        row[[INDEX[c] for c in ("x_ref", "y_ref", "z_ref")]] = ref[k]
        row[INDEX["qw"]] = 1.0
        row[[INDEX[f"lam{i}"] for i in range(1, 5)]] = 1.0
        if cmd is not None:
            row[[INDEX[f"cmd{i}"] for i in range(1, 5)]] = cmd[k]
        log.append(row)
    return log


def log_times(t_end: float = 25.0, rate: float = LOG_RATE_HZ) -> np.ndarray:
    return np.arange(int(round(t_end * rate)) + 1) / rate


def second_order_via_lsim(t: np.ndarray, ref: np.ndarray) -> np.ndarray:
    """An independent prototype: scipy's state-space simulation, reference held between samples (ZOH)."""
    from scipy import signal  # here, not at collection: scipy.signal costs every xdist worker about a second

    system = signal.lti([WN**2], [1.0, 2 * ZETA * WN, WN**2])
    out = np.empty_like(ref)
    for axis in range(3):
        u = ref[:, axis] - ref[0, axis]
        _, y, _ = signal.lsim(system, u, t, interp=False)
        out[:, axis] = y + ref[0, axis]
    return out


def sampled_cost(wn: float, zeta: float) -> float:
    """MSE3 (m^2) of a perfect prototype response to the paper's steps, sampled at 100 Hz on 0..25 s."""
    dt = 0.01
    integral = STEP_ENERGY_M2 * metrics.prototype_step_cost(wn, zeta)
    return (integral / dt + STEP_ENERGY_M2 / 2) / 2501


@pytest.fixture(scope="module")
def perfect_log() -> FlightLog:
    t = log_times()
    ref = paper_reference_signal(t)
    return make_log(t, second_order_via_lsim(t, ref), ref)


# --- the prototype cost ------------------------------------------------------------------------------


@pytest.mark.parametrize("zeta", [0.3, 0.7, 0.8, 1.0, 1.6])
@pytest.mark.parametrize("wn", [1.0, 2.0, 3.0])
def test_prototype_step_cost_matches_numerical_integral(wn: float, zeta: float) -> None:
    from scipy import integrate

    ise, _ = integrate.quad(lambda tau: (1.0 - metrics.second_order_step(tau, wn, zeta)) ** 2, 0, 200,
                            limit=500)
    assert metrics.prototype_step_cost(wn, zeta) == pytest.approx(ise, rel=1e-7)


@pytest.mark.parametrize("zeta", [0.5, 0.8, 1.0, 2.0])
def test_second_order_step_matches_scipy(zeta: float) -> None:
    from scipy import signal

    tau = np.linspace(0, 10, 2001)
    _, expected = signal.step(signal.lti([WN**2], [1.0, 2 * zeta * WN, WN**2]), T=tau)
    np.testing.assert_allclose(metrics.second_order_step(tau, WN, zeta), expected, atol=1e-9)
    assert np.all(metrics.second_order_step(-tau[1:], WN, zeta) == 0.0)


def test_prototype_cost_of_the_papers_steps() -> None:
    """Design notes once quoted 0.264 / 0.132 / 0.093 m^2 at w_n = 1 / 2 / 3 rad/s for zeta = 0.8.
    The formula gives 0.278 / 0.139 / 0.093 at zeta = 0.8; the first two quoted figures are zeta = 0.7's."""
    def mse(wn: float, zeta: float) -> float:
        return STEP_ENERGY_M2 * metrics.prototype_step_cost(wn, zeta) / 25.0

    assert round(mse(3.0, 0.8), 3) == 0.093
    assert round(mse(1.0, 0.8), 3) == 0.278
    assert round(mse(2.0, 0.8), 3) == 0.139
    assert round(mse(1.0, 0.7), 3) == 0.264
    assert round(mse(2.0, 0.7), 3) == 0.132


def test_prototype_rejects_bad_parameters() -> None:
    with pytest.raises(ValueError):
        metrics.prototype_step_cost(0.0, 0.8)
    with pytest.raises(ValueError):
        metrics.prototype_step_cost(2.0, -0.1)


# --- sampling ------------------------------------------------------------------------------------------


def test_sample_times_are_exactly_2501_on_0_to_25() -> None:
    times = metrics.sample_times(0.0, 25.0, 100.0)
    assert times.size == 2501
    assert times[0] == 0.0 and times[-1] == 25.0
    np.testing.assert_allclose(np.diff(times), 0.01, rtol=0, atol=1e-12)


def test_resample_picks_the_rows_at_the_100_hz_instants(perfect_log: FlightLog) -> None:
    times = metrics.sample_times(0.0, 25.0, 100.0)
    rows = metrics.resample(perfect_log, times)
    assert rows.shape == (2501, len(COLUMNS))
    np.testing.assert_array_equal(rows[:, 1:], perfect_log.data[::5, 1:])  # every 5th 500 Hz row, exactly
    assert metrics.score(perfect_log).samples == 2501


def test_resample_interpolates_state_and_holds_references() -> None:
    t = np.arange(0, 2001) / 333.0  # 333 Hz: most 100 Hz instants fall between rows
    ref = np.zeros((t.size, 3))
    ref[t >= 1.011, 0] = 1.0  # first set at the row 337/333 = 1.01201 s; the row before is 1.00901 s
    pos = np.column_stack([2.0 * t, -t, 0.5 + 0 * t])
    tt = metrics.sample_times(0.0, 6.0, 100.0)
    rows = metrics.resample(make_log(t, pos, ref), tt)
    np.testing.assert_allclose(rows[:, INDEX["x"]], 2.0 * tt, atol=1e-12)
    np.testing.assert_allclose(rows[:, INDEX["y"]], -tt, atol=1e-12)
    np.testing.assert_array_equal(rows[:, INDEX["t"]], tt)
    x_ref = rows[:, INDEX["x_ref"]]
    assert set(np.unique(x_ref)) == {0.0, 1.0}  # held, never interpolated
    assert x_ref[tt <= 1.01].max() == 0.0 and x_ref[tt >= 1.02].min() == 1.0


def test_log_ending_one_tick_early_still_scores_every_sample() -> None:
    t = log_times()[:-1]  # last row at 24.998 s
    ref = paper_reference_signal(t)
    s = metrics.score(make_log(t, ref + [0.1, 0, 0], ref))
    assert s.samples == 2501 and s.complete
    assert s.mse3 == pytest.approx(0.01, rel=1e-12)


def test_short_log_scores_what_it_has_and_says_so() -> None:
    t = log_times(10.0)
    ref = paper_reference_signal(t)
    s = metrics.score(make_log(t, ref, ref))
    assert not s.complete and s.samples == 1001
    assert s.mse3 == 0.0


def test_log_outside_the_window_is_an_error() -> None:
    t = 30.0 + log_times(1.0)
    ref = paper_reference_signal(t)
    with pytest.raises(ValueError):
        metrics.score(make_log(t, ref, ref))


# --- scores ------------------------------------------------------------------------------------------


def test_perfect_second_order_response(perfect_log: FlightLog) -> None:
    s = metrics.score(perfect_log, natural_frequency_rad_s=WN, damping=ZETA)
    analytic = STEP_ENERGY_M2 * metrics.prototype_step_cost(WN, ZETA) / 25.0  # 0.139 m^2
    assert s.mse3 == pytest.approx(analytic, rel=0.01)
    # Exactly: 2501 samples 0.01 s apart sum the integral as a left Riemann sum, which adds half a sample of
    # each step's initial squared error (Euler-Maclaurin); the mean then divides by 2501 samples.
    assert s.mse3 == pytest.approx(sampled_cost(WN, ZETA), rel=1e-5)
    assert s.mse3 == pytest.approx(s.mse_x + s.mse_y + s.mse_z, rel=1e-12)
    assert s.mse_y == 0.0
    assert s.mse_x / s.mse_z == pytest.approx(4.0 / 2.25, rel=2e-3)  # each step costs its size squared
    assert s.rmse3 == pytest.approx(math.sqrt(s.mse3))
    assert s.mse3_vs_prototype < 1e-14
    assert s.mse3_prototype == pytest.approx(s.mse3, rel=1e-9)
    assert s.max_position_error_m == pytest.approx(2.0)  # the instant of the x step


def test_prototype_response_is_not_the_flight_when_it_is_slower(perfect_log: FlightLog) -> None:
    s = metrics.score(perfect_log, natural_frequency_rad_s=1.0)
    assert s.mse3_vs_prototype > 0.01
    assert s.mse3_prototype == pytest.approx(sampled_cost(1.0, ZETA), rel=1e-4)


def test_constant_offset_of_10_cm() -> None:
    t = log_times()
    ref = paper_reference_signal(t)
    s = metrics.score(make_log(t, ref + [0.06, 0.0, -0.08], ref))
    assert s.mse3 == pytest.approx(0.01, rel=1e-12)
    assert s.rmse3 == pytest.approx(0.1, rel=1e-12)
    assert s.mse_x == pytest.approx(0.0036) and s.mse_z == pytest.approx(0.0064)
    assert s.max_position_error_m == pytest.approx(0.1)


def test_scores_as_dict_has_the_keys_and_no_nan() -> None:
    t = log_times(2.0)
    ref = paper_reference_signal(t)
    d = metrics.score(make_log(t, ref, ref), t_end=2.0).as_dict()
    for key in ("mse3", "mse_x", "mse_y", "mse_z", "rmse3", "mse3_vs_prototype", "max_position_error_m",
                "thrust_running_min_n", "thrust_running_max_n"):
        assert key in d
    assert d["thrust_running_min_n"] is None  # no rotor ever commanded


# --- rotor checks ---------------------------------------------------------------------------------------


def test_rotor_limits_ignore_stopped_rotors_and_catch_excursions() -> None:
    t = log_times(5.0)
    ref = paper_reference_signal(t)
    cmd = np.full((t.size, 4), 1.2)
    cmd[t >= 1.0, 3] = 0.0  # rotor 4 stopped after the failure
    cmd[t >= 2.0, 1] = 0.6
    s = metrics.score(make_log(t, ref, ref, cmd), t_end=5.0)
    assert s.thrust_running_min_n == pytest.approx(0.6)
    assert s.thrust_running_max_n == pytest.approx(1.2)
    assert s.rotor_limits_ok(0.2, 3.8)
    assert not s.rotor_limits_ok(0.7, 3.8)
    assert not s.rotor_limits_ok(0.2, 1.0)

    cmd[t >= 3.0, 0] = 3.9
    cmd[t <= 0.0, 2] = 5.0  # at t = 0: not "after t = 0", ignored
    s = metrics.score(make_log(t, ref, ref, cmd), t_end=5.0)
    assert s.thrust_running_max_n == pytest.approx(3.9)
    assert not s.rotor_limits_ok(0.2, 3.8)


# --- hold error ------------------------------------------------------------------------------------------


def test_hold_error_is_the_largest_distance_in_the_window() -> None:
    t = log_times(20.0)
    pos = np.tile([0.0, 0.0, 2.0], (t.size, 1))
    pos[(t > 2.0) & (t < 3.0), 0] = 0.9  # an excursion before the window
    pos[np.isclose(t, 10.0), :] = [0.3, 0.0, 2.4]  # 0.5 m away inside it
    log = make_log(t, pos, pos)
    assert metrics.hold_error(log, (0, 0, 2), 6.0, 20.0) == pytest.approx(0.5)
    assert metrics.hold_error(log, (0, 0, 2), 0.0, 20.0) == pytest.approx(0.9)
    assert metrics.hold_error(log, (0, 0, 2), 11.0, 20.0) == 0.0
    with pytest.raises(ValueError):
        metrics.hold_error(log, (0, 0, 2), 30.0, 40.0)


# --- the paper's figures -----------------------------------------------------------------------------------


def test_paper_reference_figures_are_consistent() -> None:
    for eq in paper_reference.EQUILIBRIA.values():
        assert np.linalg.norm(eq.axis) == pytest.approx(1.0, abs=1e-4)
        w = np.array(eq.omega_rad_s)
        assert np.allclose(np.array(eq.axis), w / np.linalg.norm(w), atol=2e-3)  # n parallel to omega
        for rotor in eq.failed:
            assert eq.thrust_n[rotor - 1] == 0.0
    assert paper_reference.MSE["paper-case1"] == {"lqi": 0.1385, "mpc": 0.5266}
    assert paper_reference.MSE["paper-case2"] == {"lqi": 0.2978, "mpc": 0.3462}
    # weight on the running rotors: 0.5 kg * 9.81 m/s^2 = 4.905 N (Case I carries it along n)
    case2 = paper_reference.EQUILIBRIA["paper-case2"]
    assert sum(case2.thrust_exact_n) == pytest.approx(0.5 * GRAVITY, abs=1e-3)
