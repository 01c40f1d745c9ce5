"""Bifilar-pendulum inertia (docs/model.md, the paper's errata: Eq 33 corrected) and the `fcsim bifilar` command.

The formula is checked against the pendulum's mechanics, not against itself: a rigid body hung level from
two inextensible wires is simulated through its exact (finite-angle) Lagrangian, and the period it swings
with is fed back into bifilar_inertia, which must return the inertia the simulation was given.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from fcsim import bifilar
from fcsim.bifilar import (
    bifilar_inertia,
    bifilar_period,
    mean_period,
    paper_printed_inertia,
    period_from_count,
)
from fcsim.cli import main

G = 9.81


def simulated_period(
    inertia: float, mass: float, separation: float, length: float, amplitude: float
) -> float:
    """Period (s) of a bifilar pendulum from its exact constrained mechanics.

    Wires of length L hang from (+-b, 0, 0) to the body points (+-b cos th, +-b sin th, z), b = d/2. Each
    wire's horizontal span is 2 b sin(th/2), so the body sits at z(th) = -sqrt(L^2 - 2 b^2 (1 - cos th)):
    twisting lifts it. With the Lagrangian  1/2 (I + m z'^2) th'^2 - m g z  the motion is
        (I + m z'^2) th'' + m z' z'' th'^2 + m g z' = 0.
    """
    b = separation / 2.0

    def geometry(th: float) -> tuple[float, float, float]:
        h = math.sqrt(length**2 - 2.0 * b * b * (1.0 - math.cos(th)))
        z1 = b * b * math.sin(th) / h
        z2 = b * b * math.cos(th) / h + b**4 * math.sin(th) ** 2 / h**3
        return -h, z1, z2

    def rhs(_t: float, y: np.ndarray) -> list[float]:
        th, w = y
        _, z1, z2 = geometry(th)
        return [w, -(mass * z1 * z2 * w * w + mass * G * z1) / (inertia + mass * z1 * z1)]

    def energy(th: float, w: float) -> float:
        z, z1, _ = geometry(th)
        return 0.5 * (inertia + mass * z1 * z1) * w * w + mass * G * z

    def upward_zero(_t: float, y: np.ndarray) -> float:
        return y[0]

    upward_zero.direction = 1.0
    t_guess = 4.0 * math.pi * math.sqrt(inertia * length / (mass * G)) / separation  # only sets the horizon
    from scipy.integrate import solve_ivp  # here, not at collection (half a second per xdist worker)

    sol = solve_ivp(rhs, (0.0, 6.5 * t_guess), [amplitude, 0.0], events=upward_zero, rtol=1e-11, atol=1e-14,
                    dense_output=True)
    assert sol.success
    # The equations of motion must conserve the Lagrangian's energy, or they were derived wrongly.
    e0 = energy(amplitude, 0.0)
    for t in np.linspace(0.0, sol.t[-1], 50):
        th, w = sol.sol(t)
        assert energy(th, w) == pytest.approx(e0, rel=1e-9, abs=1e-12)
    crossings = sol.t_events[0]
    assert len(crossings) >= 5
    return float(np.mean(np.diff(crossings)))


@pytest.mark.parametrize(
    ("inertia", "mass", "separation", "length"),
    [
        (0.0094, 1.0543, 0.30, 1.0),  # the paper's measured roll/pitch inertia
        (0.0175, 1.0543, 0.45, 1.5),  # the paper's measured yaw inertia
        (0.0032, 0.5, 0.20, 0.6),  # Mueller & D'Andrea vehicle
    ],
)
def test_formula_matches_simulated_pendulum(
    inertia: float, mass: float, separation: float, length: float
) -> None:
    period = simulated_period(inertia, mass, separation, length, amplitude=0.005)
    assert bifilar_inertia(mass, separation, length, period) == pytest.approx(inertia, rel=1e-4)
    # The paper's printed form, with d the wire separation, is 4x too large.
    assert paper_printed_inertia(mass, separation, length, period) == pytest.approx(4 * inertia, rel=1e-4)
    assert bifilar_period(inertia, mass, separation, length) == pytest.approx(period, rel=5e-5)


def test_printed_form_holds_with_axis_to_wire_distance() -> None:
    """The paper's form is right when its d is the half-separation (axis-to-wire distance)."""
    inertia, mass, separation, length = 0.0094, 1.0543, 0.3, 1.0
    period = simulated_period(inertia, mass, separation, length, amplitude=0.005)
    assert paper_printed_inertia(mass, separation / 2, length, period) == pytest.approx(inertia, rel=1e-4)


def test_large_amplitude_lengthens_period() -> None:
    """Sanity of the simulation: the small-angle formula is the zero-amplitude limit."""
    args = (0.0094, 1.0543, 0.3, 1.0)
    small = simulated_period(*args, amplitude=0.005)
    large = simulated_period(*args, amplitude=0.6)
    assert large > small * 1.01
    assert small == pytest.approx(bifilar_period(*args), rel=1e-5)


def test_scaling() -> None:
    base = bifilar_inertia(1.0, 0.3, 1.0, 1.2)
    assert bifilar_inertia(2.0, 0.3, 1.0, 1.2) == pytest.approx(2 * base)
    assert bifilar_inertia(1.0, 0.6, 1.0, 1.2) == pytest.approx(4 * base)
    assert bifilar_inertia(1.0, 0.3, 2.0, 1.2) == pytest.approx(base / 2)
    assert bifilar_inertia(1.0, 0.3, 1.0, 2.4) == pytest.approx(4 * base)
    assert bifilar_inertia(1.0, 0.3, 1.0, 1.2, g=9.81 * 2) == pytest.approx(2 * base)


def test_period_helpers() -> None:
    assert period_from_count(20, 25.0) == pytest.approx(1.25)
    assert period_from_count(10.5, 21.0) == pytest.approx(2.0)
    assert mean_period([1.2, 1.3, 1.25]) == pytest.approx(1.25)
    assert mean_period(x for x in [2.0]) == 2.0
    assert mean_period([np.float64(1.0), 3]) == pytest.approx(2.0)


def test_paper_figures_recorded() -> None:
    assert bifilar.PAPER_MEASURED_KG_M2 == {"roll_pitch": 0.0094, "yaw": 0.0175}
    assert bifilar.PAPER_CAD_KG_M2 == {"roll_pitch": 0.0085, "yaw": 0.0151}


@pytest.mark.parametrize("bad", [0.0, -1.0, math.nan, math.inf, -math.inf, "1.0", None, True])
@pytest.mark.parametrize("position", range(4))
def test_inertia_rejects_invalid(bad: object, position: int) -> None:
    names = ["mass_kg", "wire_separation_m", "wire_length_m", "period_s"]
    args: list[object] = [1.0, 0.3, 1.0, 1.2]
    args[position] = bad
    with pytest.raises(ValueError, match=names[position]):
        bifilar_inertia(*args)  # type: ignore[arg-type]


def test_helpers_reject_invalid() -> None:
    with pytest.raises(ValueError, match="g must be positive"):
        bifilar_inertia(1.0, 0.3, 1.0, 1.2, g=0.0)
    with pytest.raises(ValueError, match="oscillations"):
        period_from_count(0, 10.0)
    with pytest.raises(ValueError, match="duration_s"):
        period_from_count(10, -1.0)
    with pytest.raises(ValueError, match="duration_s"):
        period_from_count(10, math.nan)
    with pytest.raises(ValueError, match="at least one"):
        mean_period([])
    with pytest.raises(ValueError, match="period #2"):
        mean_period([1.0, -1.0])


# --- the command line ------------------------------------------------------------------------------------


def test_cli_period(capsys: pytest.CaptureFixture[str]) -> None:
    rc = main(["bifilar", "--mass", "1.0543", "--separation", "0.3", "--length", "1.0",
               "--period", "1.2", "1.3"])
    assert rc == 0
    out = capsys.readouterr().out
    expected = bifilar_inertia(1.0543, 0.3, 1.0, 1.25)
    assert f"{expected:.6g}" in out
    assert f"{4 * expected:.6g}" in out
    assert "paper" in out and "kg m^2" in out


def test_cli_count_json(capsys: pytest.CaptureFixture[str]) -> None:
    rc = main(["bifilar", "--mass", "1", "--separation", "0.3", "--length", "1", "--count", "20",
               "--duration", "25", "--json"])
    assert rc == 0
    data = json.loads(capsys.readouterr().out)
    assert data["period_s"] == pytest.approx(1.25)
    assert data["inertia_kg_m2"] == pytest.approx(bifilar_inertia(1.0, 0.3, 1.0, 1.25))
    assert data["paper_printed_form_kg_m2"] == pytest.approx(4 * data["inertia_kg_m2"])


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--mass", "-1", "--separation", "0.3", "--length", "1", "--period", "1"], "--mass"),
        (["--mass", "1", "--separation", "nan", "--length", "1", "--period", "1"], "--separation"),
        (["--mass", "1", "--separation", "0.3", "--length", "0", "--period", "1"], "--length"),
        (["--mass", "1", "--separation", "0.3", "--length", "1", "--period", "1", "inf"], "--period"),
        (["--mass", "1", "--separation", "0.3", "--length", "1", "--count", "0", "--duration", "3"],
         "--count"),
        (["--mass", "1", "--separation", "0.3", "--length", "1", "--count", "5", "--duration", "-3"],
         "--duration"),
        (["--mass", "1", "--separation", "0.3", "--length", "1", "--count", "5"], "needs --duration"),
        (["--mass", "1", "--separation", "0.3", "--length", "1", "--period", "1", "--duration", "3"],
         "goes with --count"),
        (["--mass", "1", "--separation", "0.3", "--length", "1", "--period", "1", "--gravity", "-9.8"],
         "--gravity"),
    ],
)
def test_cli_invalid_values(argv: list[str], message: str, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["bifilar", *argv]) == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    assert "fcsim bifilar: error:" in captured.err and message in captured.err


@pytest.mark.parametrize(
    "argv",
    [
        ["--mass", "1", "--separation", "0.3", "--length", "1"],  # no timing
        ["--mass", "1", "--separation", "0.3", "--length", "1", "--period", "1", "--count", "3"],
        ["--mass", "abc", "--separation", "0.3", "--length", "1", "--period", "1"],
        ["--separation", "0.3", "--length", "1", "--period", "1"],
    ],
)
def test_cli_usage_errors(argv: list[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["bifilar", *argv])
    assert exc.value.code == 2
