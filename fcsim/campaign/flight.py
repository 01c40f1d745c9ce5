"""Flying one campaign case: case -> row. A pure function of the case, in-process (default) or through the two
SITL processes in lockstep (`processes=True`), whichever process and backend runs it.

A worker keeps what does not change from case to case: the airframes it loaded and, per vehicle and controller,
the library of reduced-attitude controllers (designing one takes 0.1-0.5 s, more than flying a case). Controllers
are handed out reset, so a case flies bit-identically whatever the worker flew before (a test checks it).
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, replace

from fcsim.campaign.axes import parse_rotors
from fcsim.campaign.cases import Case
from fcsim.campaign.flights import plan_flight
from fcsim.campaign.scoring import score_case
from fcsim.runner import CONTROL_PERIOD_S, RunResult, run_scenario
from firmware_py.airframe import Airframe, load_airframe
from firmware_py.control.reduced_attitude import ControllerLibrary
from firmware_py.flight_controller import ControllerSettings

ERROR = "ERROR"  # the outcome of a case that could not be flown (its reason in the row's `error`)

_airframes: dict[str, Airframe] = {}
_libraries: dict[tuple[str, str], ControllerLibrary] = {}


def model_airframe(vehicle: str) -> Airframe:
    """The airframe a vehicle name or path names, loaded once per process."""
    airframe = _airframes.get(vehicle)
    if airframe is None:
        airframe = _airframes[vehicle] = load_airframe(vehicle)
    return airframe


def controller_library(vehicle: str, controller: str) -> ControllerLibrary:
    """The reduced-attitude controllers of a vehicle and controller kind, shared by this process's cases."""
    library = _libraries.get((vehicle, controller))
    if library is None:
        settings = ControllerSettings(reduced_attitude=controller)
        library = ControllerLibrary(model_airframe(vehicle), settings, CONTROL_PERIOD_S)
        _libraries[(vehicle, controller)] = library
    return library


def warm_up(cases: list[Case]) -> None:
    """Load and design, in this process, what flying these cases in-process needs: their airframes, every
    reduced-attitude controller of their vehicles, controllers and lost rotors, and the compiled per-tick code (a
    short flight). A local pool calls it before forking its workers, which then start with all of it instead of
    each designing the same controllers (0.1-0.5 s each)."""
    for vehicle, controller, rotors in sorted({(c.vehicle, c.controller, c.rotors) for c in cases}):
        failed = parse_rotors(rotors)
        if failed:
            controller_library(vehicle, controller).get(failed)
    if cases:
        short = replace(cases[0], duration_s=0.1, hold_s=0.05, failure_time_s=0.0, initial_tilt_deg=0.0,
                        initial_rate_rad_s=0.0)
        fly_case(short)


def fly(case: Case, processes: bool = False, instance: int | None = None) -> tuple[RunResult, dict]:
    """Fly a case; returns the run and its scores as a dict (fcsim.campaign.scoring.CaseScores fields)."""
    model = model_airframe(case.vehicle)
    plan = plan_flight(case, model)
    if processes:
        from fcsim.sitl.launcher import run_in_processes

        result = run_in_processes(plan.scenario, controller=case.controller, vehicle=case.vehicle, seed=case.seed,
                                  instance=instance or 0, plant=plan.plant if plan.plant is not model else None)
    else:
        result = run_scenario(plan.scenario, controller=case.controller, vehicle=plan.plant, seed=case.seed,
                              model_airframe=model, library=controller_library(case.vehicle, case.controller))
    return result, asdict(score_case(plan, result))


def fly_case(case: Case, processes: bool = False, instance: int | None = None) -> dict:
    """The results row of a case: case_id, its parameters (duration, hold, every axis), its scores, wall_s, the
    version; a case that cannot be flown gets
    outcome ERROR and the reason in `error` (never an exception)."""
    from fcsim import __version__

    started = time.perf_counter()
    row: dict = {"case_id": case.case_id, **case.as_dict()}  # Case.from_dict(row) is the case again
    try:
        _, scores = fly(case, processes, instance)
        row.update(scores, error="")
    except Exception as exc:  # a case's failure is its row, not the campaign's end
        row.update(error_scores(f"{type(exc).__name__}: {exc}"))
    row["wall_s"] = time.perf_counter() - started
    row["fcsim_version"] = __version__
    return row


def error_scores(reason: str) -> dict:
    """The score columns of a case that could not be flown."""
    nan = math.nan
    return {"survived": False, "outcome": ERROR, "max_deviation_m": nan, "hold_error_m": nan,
            "altitude_loss_m": nan, "settle_time_s": nan, "touchdown_speed_m_s": nan, "detect_latency_s": nan,
            "false_alarms": 0, "false_reports": 0, "saturation_s": nan, "flips": 0, "max_tilt_deg": nan,
            "flight_time_s": nan, "four_rotors": False, "heading_change_deg": nan, "report_latency_s": nan,
            "effectiveness_error": nan, "error": reason}
