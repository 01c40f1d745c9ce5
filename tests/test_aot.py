"""The ahead-of-time build of the per-tick functions (fcsim.aot, firmware_py/jit.py): flights of every kind call it
only with the argument types it was built for and never import numba; it flies to the bit as numba's JIT does; a
build whose sources changed is not run; a compiled function without a built form still runs, through numba.

The flights run in interpreters of their own (the mode is a process's). Without the build (`make` makes it; it
needs a C compiler) the tests that need it skip, saying so; the declaration syntax is checked either way."""

from __future__ import annotations

import importlib.util
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import FLIGHTS_OF_EVERY_KIND, REPO, SMOKE_SPEC

from firmware_py.jit import AOT_MODULE, MODE_ENV, ArgType, parse_arguments

BUILT = importlib.util.find_spec(AOT_MODULE)
needs_build = pytest.mark.skipif(BUILT is None, reason=f"{AOT_MODULE} is not built (make builds it: a C compiler)")

EVERY_KIND_CHECKED = FLIGHTS_OF_EVERY_KIND + f"""
import numpy as np
from fcsim.campaign import load_spec
from fcsim.campaign.flight import fly_case
from fcsim.campaign.spec import expand
from fcsim.sitl.physics_process import warm_up
from firmware_py import jit
from firmware_py.airframe import load_airframe
from firmware_py.flight_controller import ControllerSettings, FlightController
from firmware_py.commander import AttitudeTarget
from firmware_py.script import CommandScript
from fcsim.runner import ScenarioWorld
from fcsim.scenarios import controller_commands

airframe = load_airframe("mueller2014")
for controller in ("lqi", "mpc"):
    FlightController(airframe, replace(ControllerSettings(), reduced_attitude=controller)).prepare()
warm_up(airframe)
fly_every_kind()
run_scenario("paper-case1", settings=replace(ControllerSettings(), detect_failures=False))  # no detector
attitude = Scenario("attitude", "", 1.0, ())  # hover, then an offboard attitude target
world = ScenarioWorld(attitude, airframe, seed=0, controller="lqi")
fc, script = FlightController(airframe), CommandScript(controller_commands(attitude))
for k in range(500):
    world.before_tick(k * 0.002)
    script.apply_due(fc, k * 0.002)
    if k == 10:
        fc.offboard_attitude(AttitudeTarget((np.cos(0.02), 0.0, np.sin(0.02), 0.0), airframe.weight_n))
    if world.after_tick(k * 0.002, fc.step(world.sim.sensor_frame(k)), last=k == 499):
        break
cases = expand(load_spec({str(SMOKE_SPEC)!r}))
rows = [fly_case(case) for case in cases[::6]]  # upsets, wind, gusts and model mismatch among them
print(json.dumps({{"mode": jit.mode().value, "numba": "numba" in sys.modules, "switched_by": jit.switched_by(),
                  "cases": len(rows),
                  "errors": [row["outcome"] for row in rows if row["outcome"] == "ERROR"]}}))
"""

SAME_FLIGHTS = """
import hashlib, json
from fcsim.runner import run_scenario
from fcsim.scenarios import Failure, Hold, Scenario
from fcsim.physics.environment import Wind
from firmware_py import jit
digest = hashlib.sha256()
for rotors, controller in (((4,), "lqi"), ((2, 4), "mpc"), ((), "lqi")):
    failures = (Failure(0.5, rotors, False),) if rotors else ()
    run = run_scenario(Scenario("same", "", 2.0, failures + (Hold(0.5),), wind=Wind((1.0, 0.5, 0.0), 0.8)),
                       controller=controller, seed=3)
    digest.update(run.log.data.tobytes())
print(json.dumps({"mode": jit.mode().value, "digest": digest.hexdigest(), "outcome": str(run.outcome)}))
"""


def _python(code: str, **env: str) -> dict:
    result = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, timeout=600,
                            env={**os.environ, **env})
    assert result.returncode == 0, result.stderr[-3000:]
    return {**json.loads(result.stdout.strip().splitlines()[-1]), "stderr": result.stderr}


def test_declarations_read_as_numba_would_and_bad_ones_are_refused() -> None:
    assert parse_arguments("f8[::1], f8[:, ::1], i8, b1[::1], f8[:, :, ::1], f8") == (
        ArgType("float64", 1), ArgType("float64", 2), ArgType("int64", 0), ArgType("bool", 1),
        ArgType("float64", 3), ArgType("float64", 0))
    for bad in ("", "f4", "f8[:]", "f8[::1, :]", "f8[::1] f8", "f8,,i8", "float64"):
        with pytest.raises(ValueError, match="aot="):
            parse_arguments(bad)


def test_the_argument_check_takes_what_the_build_reads_and_nothing_else() -> None:
    vector, matrix = ArgType("float64", 1), ArgType("float64", 2)
    assert vector.accepts(np.zeros(3)) and matrix.accepts(np.zeros((3, 3)))
    assert not vector.accepts(np.zeros(6)[::2])  # strided: the build would read the wrong elements
    assert not vector.accepts(np.zeros(3, dtype=np.int64)) and not vector.accepts([0.0, 0.0, 0.0])
    assert not matrix.accepts(np.zeros((3, 3)).T) and not matrix.accepts(np.zeros(3))
    number, count, flag = ArgType("float64", 0), ArgType("int64", 0), ArgType("bool", 0)
    assert number.accepts(1.5) and number.accepts(2) and number.accepts(np.float64(1.0))
    assert not number.accepts(True) and not number.accepts(np.zeros(1))
    assert count.accepts(3) and count.accepts(np.int64(3)) and not count.accepts(3.0)
    assert flag.accepts(False) and flag.accepts(np.bool_(True)) and not flag.accepts(1)


@needs_build
def test_flights_of_every_kind_call_the_build_only_as_declared_and_never_import_numba() -> None:
    """Every failure kind, both controllers, gusts, take-off and landing, the SITL warm-ups, campaign cases, a
    flight without the failure detector and one on an offboard attitude target, with every call into the build
    checked against its declaration (FCSIM_AOT=check)."""
    out = _python(EVERY_KIND_CHECKED, **{MODE_ENV: "check"})
    assert out["mode"] == "check", out["stderr"][-2000:]
    assert out["switched_by"] is None and not out["numba"], f"numba was imported for {out['switched_by']}"
    assert out["cases"] == 8 and out["errors"] == []


@needs_build
def test_the_build_flies_to_the_bit_as_numbas_jit_does() -> None:
    built = _python(SAME_FLIGHTS)
    jitted = _python(SAME_FLIGHTS, **{MODE_ENV: "0"})
    assert (built["mode"], jitted["mode"]) == ("aot", "jit")
    assert built["digest"] == jitted["digest"]


@needs_build
def test_a_build_whose_sources_changed_is_not_run(tmp_path: Path) -> None:
    origin = Path(BUILT.origin)
    shutil.copyfile(origin, tmp_path / origin.name)
    manifest = json.loads(origin.with_name(f"{AOT_MODULE}.json").read_text())
    changed = "firmware_py/control/attitude.py"
    manifest["sources"][changed] = "0" * 64
    (tmp_path / f"{AOT_MODULE}.json").write_text(json.dumps(manifest))
    stale = _python(SAME_FLIGHTS, PYTHONPATH=str(tmp_path))  # found before the real one
    assert stale["mode"] == "jit"
    assert f"fcsim: {changed} changed since the ahead-of-time build: numba compiles instead" in stale["stderr"]
    assert stale["digest"] == _python(SAME_FLIGHTS)["digest"]


@needs_build
def test_a_compiled_function_without_a_build_runs_through_numba() -> None:
    code = SAME_FLIGHTS.replace("digest = hashlib.sha256()", """
import numpy as np
from firmware_py.control.attitude import limit_tilt  # compiled code calls it; no built form
n = limit_tilt(np.array([1.0, 0.0, 1.0]), 0.3)
assert abs(n[2] - np.cos(0.3)) < 1e-15 and jit.switched_by() == "firmware_py.control.attitude.limit_tilt"
digest = hashlib.sha256()""")
    switched = _python(code)
    assert switched["mode"] == "jit" and switched["outcome"] == "RunOutcome.COMPLETED"
    assert switched["digest"] == _python(SAME_FLIGHTS)["digest"]


@needs_build
def test_the_sitl_processes_fly_on_the_build_as_declared(monkeypatch: pytest.MonkeyPatch) -> None:
    """The physics, flight-controller and MAVLink processes with every call into the build checked: a take-off, a
    rotor failed over MAVLink and found by the detector, a landing; none falls back to numba."""
    from pymavlink.dialects.v20 import common as mavlink

    from fcsim.testing import start_sitl
    from gcs_scripts.client import connect

    monkeypatch.setenv(MODE_ENV, "check")
    with start_sitl(speed="2") as sitl, connect(sitl.pymavlink_url, sysid=sitl.sysid) as v:
        v.arm()
        v.takeoff(2.0)
        v.wait_height(2.0, 0.1, 30)
        v.command(mavlink.MAV_CMD_INJECT_FAILURE, 101, 1, 4)
        v.wait(lambda: any("rotor 4" in t and "lost" in t for _, _, t in v.statustexts), 5.0,
               "a STATUSTEXT naming rotor 4 lost")
        v.land()
        v.wait_disarmed(60)
        log = sitl.log_path.read_text()
    assert "ahead-of-time" not in log and "numba" not in log and "Traceback" not in log, log[-3000:]


@needs_build
def test_a_damaged_build_is_not_run(tmp_path: Path) -> None:
    origin = Path(BUILT.origin)
    (tmp_path / origin.name).write_bytes(b"\x7fELF and then nothing a loader can use")
    shutil.copyfile(origin.with_name(f"{AOT_MODULE}.json"), tmp_path / f"{AOT_MODULE}.json")
    damaged = _python(SAME_FLIGHTS, PYTHONPATH=str(tmp_path))
    assert damaged["mode"] == "jit" and "does not load" in damaged["stderr"], damaged["stderr"][-2000:]
    assert damaged["digest"] == _python(SAME_FLIGHTS)["digest"]
