"""Run outputs (fcsim.report): figures, CSV logs that read back, the scores JSON; the progress bar; and the
`fcsim scenario` / `fcsim paper` commands end to end on real flights."""

from __future__ import annotations

import contextlib
import io
import json
from dataclasses import dataclass
from enum import Enum
from pathlib import Path

import numpy as np
import pytest

from fcsim import report
from fcsim.flightlog import COLUMNS, INDEX, FlightLog
from fcsim.progress import ProgressBar, format_duration

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


class Outcome(Enum):
    COMPLETED = "the scenario ran to its end"


@dataclass
class FakeRun:
    scenario: str
    vehicle: str
    controller: str
    log: FlightLog
    seed: int = 0
    outcome: Outcome = Outcome.COMPLETED
    wall_time_s: float = 1.5


def synthetic_log(lag_s: float, rate_hz: float = 500.0, t_end: float = 25.0) -> FlightLog:
    """A Case-I-like flight: rotor 4 lost at 1 s (config 1 from then on), the paper's steps followed with a
    first-order lag, spinning at 18.8 rad/s, awkward numbers in every column."""
    rng = np.random.default_rng(7)
    log = FlightLog(metadata={"scenario": "paper-case1", "note": "synthetic"})
    x = np.array([0.0, 0.0, 2.0])
    c = np.exp(-1.0 / (rate_hz * lag_s))
    for k in range(int(round(t_end * rate_hz)) + 1):
        t = k / rate_hz
        ref = np.array([2.0 if t >= 8.0 else 0.0, 0.0, 0.5 if t >= 16.0 else 2.0])
        x = c * x + (1 - c) * ref
        row = np.zeros(len(COLUMNS))
        row[INDEX["t"]] = t
        row[1:4] = x + 1e-3 * rng.standard_normal(3)
        row[4:7] = ref
        row[7:10] = rng.standard_normal(3) * 0.1
        row[10:14] = [1.0, 0.0, 0.0, 0.0]
        failed = t >= 1.0
        row[14:17] = [0.01 * rng.standard_normal(), 5.36 if failed else 0.0, 18.8 if failed else 0.0]
        thrust = np.array([2.04, 1.02, 2.04, 0.0]) if failed else np.full(4, 1.22625)
        row[17:21] = thrust * (1 + 1e-3 * rng.standard_normal(4))
        row[21:25] = thrust
        row[25:29] = [1, 1, 1, 0] if failed else [1, 1, 1, 1]
        row[29:32] = [1e-3 * rng.standard_normal(), 0.2744 + 1e-3 * rng.standard_normal(), 0.9616]
        row[32:35] = [0.0, 0.2744, 0.9616] if failed else [0.0, 0.0, 1.0]
        row[35] = 1 if failed else 0
        log.append(row)
    log.add_event(1.0, "failure injected: rotor(s) 4")
    log.add_event(1.0, "configuration: rotor 4 lost")
    return log


@pytest.fixture(scope="module")
def runs() -> list[FakeRun]:
    return [
        FakeRun("paper-case1", "mueller2014", "lqi", synthetic_log(0.5)),
        FakeRun("paper-case1", "mueller2014", "mpc", synthetic_log(0.8)),
    ]


def assert_png(path: Path) -> None:
    assert path.exists() and path.stat().st_size > 5000, path
    assert path.read_bytes()[:8] == PNG_SIGNATURE


def test_write_run_outputs(tmp_path: Path, runs: list[FakeRun]) -> None:
    written = report.write_run_outputs(runs, tmp_path)
    names = {p.name for p in written}
    assert {"paper-case1_lqi.csv", "paper-case1_mpc.csv", "paper-case1_lqi.json", "paper-case1_mpc.json",
            "paper-case1_position_error.png", "paper-case1_rotor_thrusts.png",
            "paper-case1_reduced_attitude.png", "paper-case1_trajectory_3d.png",
            "paper-case1_scores.json"} <= names
    for path in written:
        assert path.exists() and path.stat().st_size > 0
        if path.suffix == ".png":
            assert_png(path)

    scores = json.loads((tmp_path / "paper-case1_scores.json").read_text())
    assert scores["scenario"] == "paper-case1" and scores["vehicle"] == "mueller2014"
    assert [r["controller"] for r in scores["runs"]] == ["lqi", "mpc"]
    lqi, mpc = (r["scores"] for r in scores["runs"])
    assert 0 < lqi["mse3"] < mpc["mse3"]  # the slower response scores worse
    assert lqi["samples"] == 2501 and lqi["complete"] is True
    assert scores["runs"][0]["outcome"] == "COMPLETED"
    assert scores["runs"][0]["rotor_limits_ok"] is True


def test_csv_reads_back_identically(tmp_path: Path, runs: list[FakeRun]) -> None:
    report.write_run_outputs(runs, tmp_path, plots=False)
    assert not list(tmp_path.glob("*.png"))
    back = FlightLog.read_csv(tmp_path / "paper-case1_lqi.csv")
    original = runs[0].log
    assert len(back) == len(original)
    rounded = np.vectorize(lambda v: float(f"{v:.9g}"))(original.data)
    np.testing.assert_array_equal(back.data, rounded)  # exactly the CSV's 9 significant digits
    np.testing.assert_allclose(back.data, original.data, rtol=1e-8, atol=0)
    assert back.metadata == original.metadata
    assert [(e.time_s, e.text) for e in back.events] == [(e.time_s, e.text) for e in original.events]


def test_several_vehicles_get_their_own_files(tmp_path: Path, runs: list[FakeRun]) -> None:
    other = FakeRun("paper-case1", "paper_table2", "lqi", runs[0].log)
    written = report.write_run_outputs([*runs, other], tmp_path, plots=False)
    names = {p.name for p in written}
    assert "paper-case1_mueller2014_lqi.csv" in names and "paper-case1_paper_table2_lqi.csv" in names
    assert "paper-case1_paper_table2_scores.json" in names


def test_reduced_attitude_with_and_without_the_equilibrium(tmp_path: Path, runs: list[FakeRun]) -> None:
    @dataclass
    class Hover:
        omega_rad_s: np.ndarray

    hover = Hover(np.array([0, 5.36, 18.8]))
    with_rates = report.plot_reduced_attitude(runs, tmp_path / "a.png", hover=hover)
    without = report.plot_reduced_attitude(runs, tmp_path / "b.png", hover=None)
    assert_png(with_rates)
    assert_png(without)
    with pytest.raises(ValueError):
        report.plot_reduced_attitude(runs, tmp_path / "c.png", hover=[None])


def test_each_figure_alone(tmp_path: Path, runs: list[FakeRun]) -> None:
    assert_png(report.plot_position_error(runs[:1], tmp_path / "p.png"))
    assert_png(report.plot_rotor_thrusts(runs, tmp_path / "r.png", limits=(0.2, 3.8)))
    assert_png(report.plot_trajectory_3d(runs, tmp_path / "t.png"))


def test_failed_rotors_from_the_log(runs: list[FakeRun]) -> None:
    assert report.failed_rotors(runs[0].log) == (4,)
    assert report.failed_rotors(FlightLog()) == ()


# --- progress bar ---------------------------------------------------------------------------------------


class FakeClock:
    def __init__(self) -> None:
        self.now = 100.0

    def __call__(self) -> float:
        return self.now


class Tty(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_progress_bar_is_silent_off_a_terminal_but_for_one_final_line() -> None:
    stream, clock = io.StringIO(), FakeClock()
    bar = ProgressBar("case1 LQI", stream=stream, clock=clock)
    for k in range(101):
        clock.now += 0.05
        bar(k / 100)
    assert stream.getvalue() == ""
    bar.close()
    bar.close()
    lines = stream.getvalue().splitlines()
    assert len(lines) == 1 and "case1 LQI" in lines[0] and "100.0%" in lines[0] and "done in 0:05" in lines[0]


def test_progress_bar_redraws_at_most_ten_times_a_second_on_a_terminal() -> None:
    stream, clock = Tty(), FakeClock()
    bar = ProgressBar("run", stream=stream, clock=clock)
    for k in range(1, 201):  # 200 calls over 2 s
        clock.now += 0.01
        bar(k / 400)
    draws = stream.getvalue().count("\r")
    assert 15 <= draws <= 21
    assert "ETA 0:02" in stream.getvalue().split("\r")[-1]  # half done after 2 s
    bar.close()
    assert stream.getvalue().endswith("\n")


def test_format_duration() -> None:
    assert format_duration(0) == "0:00"
    assert format_duration(61.4) == "1:01"
    assert format_duration(3725) == "1:02:05"


# --- the scenario and paper commands, on real in-process flights --------------------------------------------


def test_scenario_command_json(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    from fcsim.cli import main

    argv = ["scenario", "hover-loss-4", "--controller", "lqi", "--seed", "3", "--out", str(tmp_path), "--json"]
    assert main(argv) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["scenario"] == "hover-loss-4" and doc["vehicle"] == "mueller2014" and doc["seed"] == 3
    (run,) = doc["runs"]
    assert run["controller"] == "lqi" and run["outcome"] == "COMPLETED" and run["rotor_limits_ok"] is True
    assert run["outcome_text"] == "the scenario ran to its end" and run["wall_time_s"] > 0
    scores = run["scores"]
    assert doc["mse3"] == scores["mse3"] > 0  # single controller: scores at top level too
    assert scores["samples"] == 2001 and scores["complete"] is True  # 0..20 s at 100 Hz
    assert scores["max_position_error_m"] < 0.5  # holds its hover point through the loss of rotor 4
    for path in map(Path, doc["outputs"]):
        assert path.exists() and path.stat().st_size > 0, path
    assert_png(tmp_path / "hover-loss-4_position_error.png")

    back = FlightLog.read_csv(tmp_path / "hover-loss-4_lqi.csv")  # the real log, read back
    assert len(back) == 10001  # 0..20 s at 500 Hz
    assert back.metadata["seed"] == 3 and back.metadata["controller"] == "lqi"
    assert "failure injected: rotor(s) 4" in [e.text for e in back.events]
    assert np.all(back["lam4"][back["t"] > 1.0 + 1e-9] == 0.0)
    saved = json.loads((tmp_path / "hover-loss-4_scores.json").read_text())
    assert saved["runs"][0]["scores"]["mse3"] == scores["mse3"]


def test_scenario_command_table_and_errors(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    from fcsim.cli import main

    argv = ["scenario", "hover-loss-4", "--controller", "both", "--no-plots", "--out", str(tmp_path)]
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert "LQI" in out and "MPC" in out and "MSE3" in out and out.count("COMPLETED") == 2
    assert not list(tmp_path.glob("*.png"))
    for controller in ("lqi", "mpc"):
        assert FlightLog.read_csv(tmp_path / f"hover-loss-4_{controller}.csv").metadata["controller"] == controller
    assert main(["scenario", "no-such-case"]) == 2
    assert "paper-case1" in capsys.readouterr().err
    assert main(["scenario", "paper-case1", "--vehicle", "no-such-quad"]) == 2
    assert "mueller2014" in capsys.readouterr().err
    assert main(["scenario", "--list"]) == 0
    assert "paper-case2" in capsys.readouterr().out


@pytest.fixture(scope="module")
def paper_json(tmp_path_factory: pytest.TempPathFactory, flights) -> tuple[dict, Path]:
    """The whole `fcsim paper --json`, 2 cases x 2 controllers x 2 vehicles flown for real, once for the module:
    (the printed document, the output directory). Its eight flights are the run's shared ones (`flights`: the
    same fcsim.runner.run_scenario calls the command makes, flown once for this module and test_closed_loop.py);
    `fcsim scenario` tests the progress bar the command flies them with otherwise."""
    from fcsim.cli import main
    from fcsim.commands import paper

    def fly(case: str, controller: str, vehicle: str, seed: int, label: str | None = None):
        return flights(case, controller, vehicle, seed)

    out = tmp_path_factory.mktemp("paper")
    printed = io.StringIO()
    with pytest.MonkeyPatch.context() as patch, contextlib.redirect_stdout(printed):
        patch.setattr(paper, "fly", fly)
        assert main(["paper", "--json", "--out", str(out)]) == 0
    return json.loads(printed.getvalue()), out


def test_paper_command_json(paper_json: tuple[dict, Path]) -> None:
    doc, out = paper_json
    assert set(doc["scores"]) == {"mueller2014", "paper_table2"}
    for vehicle, cases in doc["scores"].items():
        assert set(cases) == {"paper-case1", "paper-case2"}
        for case, controllers in cases.items():
            assert set(controllers) == {"lqi", "mpc"}
            for entry in controllers.values():
                assert entry["outcome"] == "COMPLETED", (vehicle, case, entry["outcome"])
                assert entry["rotor_limits_ok"] is True, (vehicle, case)
                assert entry["samples"] == 2501 and entry["complete"] is True
                assert entry["rmse3"] == pytest.approx(entry["mse3"] ** 0.5)
                assert 0 < entry["mse3"] <= 0.35, (vehicle, case, entry["mse3"])
    ours = {case: {c: e["mse3"] for c, e in doc["scores"]["mueller2014"][case].items()}
            for case in ("paper-case1", "paper-case2")}
    best, other = sorted(ours["paper-case1"].values())
    assert best <= 0.1385 and other <= 0.18, ours
    assert max(ours["paper-case2"].values()) <= 0.20, ours

    assert doc["paper"]["mse"]["paper-case1"]["lqi"] == 0.1385
    eq1 = doc["equilibria"]["mueller2014"]["paper-case1"]
    assert eq1["thrust_n"] == pytest.approx([2.0403, 1.0202, 2.0403, 0.0], abs=1e-3)
    assert eq1["omega_rad_s"] == pytest.approx([0.0, 5.3664, 18.8079], abs=1e-3)
    eq2 = doc["equilibria"]["mueller2014"]["paper-case2"]
    assert eq2["thrust_n"] == pytest.approx([2.4525, 0.0, 2.4525, 0.0], abs=1e-3)
    assert eq2["omega_rad_s"][2] == pytest.approx(30.1435, abs=1e-3)
    assert "error" not in doc["equilibria"]["paper_table2"]["paper-case1"]

    saved = json.loads((out / "paper_table.json").read_text())
    assert saved == {key: value for key, value in doc.items() if key != "outputs"}
    for path in map(Path, doc["outputs"]):
        assert path.exists(), path
    assert_png(out / "paper-case2_paper_table2_position_error.png")


def test_paper_command_tables(paper_json: tuple[dict, Path]) -> None:
    """The tables `fcsim paper` prints without --json, from the same document, for one vehicle."""
    from fcsim.cli import main
    from fcsim.commands.paper import tables_text

    text = tables_text(paper_json[0], ["mueller2014"])
    assert "0.1385" in text and "0.5266" in text and "0.2978" in text and "0.3462" in text
    assert "2.04" in text and "30.1435" in text and "2.0403" in text
    assert text.count("COMPLETED") == 4 and "paper_table2" not in text
    assert main(["paper", "--vehicles", "mueller2014,bogus"]) == 2
