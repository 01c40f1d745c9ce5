"""The SITL processes load (on a cold cache: compile) every numba function before their first frame: a compile in
flight stalls a lockstep loop for seconds, and its peer then reports it lost (a fresh Docker image's vehicles did,
at the effectiveness estimator's first window). Checked in a fresh interpreter: after the flight controller's
prepare() and the physics process's warm-up, flights through every failure kind, both controllers, gusts, a
take-off, landings and touchdowns add no compiled signature to any numba function of firmware_py or fcsim."""

from __future__ import annotations

import json
import subprocess
import sys

from conftest import REPO

PROBE = r"""
import json, sys
from dataclasses import replace
from numba.core.registry import CPUDispatcher
from fcsim.runner import run_scenario
from fcsim.scenarios import SCENARIOS, Failure, Hold, Scenario
from fcsim.physics.environment import Wind
from fcsim.sitl.physics_process import warm_up
from firmware_py.airframe import load_airframe
from firmware_py.flight_controller import ControllerSettings, FlightController
from firmware_py.motor_faults import MotorFailure

def compiled():
    found = {}
    for name, module in list(sys.modules.items()):
        if module is not None and name.startswith(("firmware_py", "fcsim")):
            for obj in list(vars(module).values()):
                if isinstance(obj, CPUDispatcher):
                    found[f"{obj.py_func.__module__}.{obj.py_func.__qualname__}"] = len(obj.signatures)
    return found

airframe = load_airframe("mueller2014")
for controller in ("lqi", "mpc"):
    FlightController(airframe, replace(ControllerSettings(), reduced_attitude=controller)).prepare()
warm_up(airframe)
before = compiled()
detected = [Failure(0.5, (4,), False), Failure(0.5, (2, 4), False),
            Failure(0.5, (2,), False, MotorFailure.PARTIAL, 0.5), Failure(0.5, (1,), False, MotorFailure.PARTIAL, 0.3)]
for failure in detected:
    for controller in ("lqi", "mpc"):
        run_scenario(Scenario("warm", "", 2.0, (failure, Hold(0.5))), controller=controller, seed=1)
for kind in (MotorFailure.STUCK, MotorFailure.GARBAGE, MotorFailure.SLOW, MotorFailure.DELAYED,
             MotorFailure.INTERMITTENT):
    run_scenario(Scenario("warm", "", 2.0, (Failure(0.5, (3,), False, kind), Hold(0.5))), seed=1)
run_scenario(Scenario("gusty", "", 1.0, (Hold(0.5),), wind=Wind((2.0, 0.0, 0.0), 1.0)), seed=1)
run_scenario(SCENARIOS["takeoff-land"])
run_scenario(SCENARIOS["land-case1"])
after = compiled()
print(json.dumps({name: [before.get(name, 0), n] for name, n in after.items() if n != before.get(name, 0)}))
"""


def test_a_flight_compiles_nothing_the_warm_ups_did_not() -> None:
    result = subprocess.run([sys.executable, "-c", PROBE], cwd=REPO, capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, result.stderr
    new = json.loads(result.stdout.strip().splitlines()[-1])
    assert new == {}, f"compiled in flight (signatures before -> after the flights): {new}"
