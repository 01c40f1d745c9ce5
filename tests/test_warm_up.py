"""The SITL processes load (on a cold cache: compile) every numba function before their first frame: a compile in
flight stalls a lockstep loop for seconds, and its peer then reports it lost (a fresh Docker image's vehicles did,
at the effectiveness estimator's first window). Checked in a fresh interpreter: after the flight controller's
prepare() and the physics process's warm-up, flights through every failure kind, both controllers, gusts, a
take-off, landings and touchdowns add no compiled signature to any numba function of firmware_py or fcsim. It runs
with numba's JIT (FCSIM_AOT=0): where the ahead-of-time build is present nothing compiles at all, but a Docker
image or a Dask worker without it compiles as here."""

from __future__ import annotations

import json
import os
import subprocess
import sys

from conftest import FLIGHTS_OF_EVERY_KIND, REPO

PROBE = FLIGHTS_OF_EVERY_KIND + r"""
from numba.core.registry import CPUDispatcher
from fcsim.sitl.physics_process import warm_up
from firmware_py.airframe import load_airframe
from firmware_py.flight_controller import ControllerSettings, FlightController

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
fly_every_kind()
after = compiled()
print(json.dumps({name: [before.get(name, 0), n] for name, n in after.items() if n != before.get(name, 0)}))
"""


def test_a_flight_compiles_nothing_the_warm_ups_did_not() -> None:
    result = subprocess.run([sys.executable, "-c", PROBE], cwd=REPO, capture_output=True, text=True, timeout=600,
                            env={**os.environ, "FCSIM_AOT": "0"})
    assert result.returncode == 0, result.stderr
    new = json.loads(result.stdout.strip().splitlines()[-1])
    assert new == {}, f"compiled in flight (signatures before -> after the flights): {new}"
