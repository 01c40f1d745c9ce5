"""The paper's and the hover-loss scenarios fly the same trajectories, to the bit, as when their hashes were stored
(tests/trajectories.json): a refactor that claims no change in flight behaviour is checked here. BLAS kernels are
pinned (firmware_py/numerics.py), so the hashes hold on every x86-64 machine with AVX2.

A deliberate change of behaviour stores new hashes, reviewed in the diff like any other result:

    FCSIM_STORE_TRAJECTORIES=1 .venv/bin/python -m pytest tests/test_trajectories.py
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

import pytest

STORED = Path(__file__).with_name("trajectories.json")
FLIGHTS = [("paper-case1", "lqi"), ("paper-case1", "mpc"), ("paper-case2", "lqi"), ("paper-case2", "mpc"),
           *((f"hover-loss-{r}", "lqi") for r in ("1", "2", "3", "4", "1-3", "2-4")), ("hover-loss-4", "mpc")]


def digest(run) -> str:
    """SHA-256 of the flight log's rows (every column, every tick, as float64 bytes)."""
    return hashlib.sha256(run.log.data.tobytes()).hexdigest()


@pytest.fixture(scope="module")
def stored() -> dict[str, str]:
    return json.loads(STORED.read_text()) if STORED.exists() else {}


@pytest.mark.parametrize(("scenario", "controller"), FLIGHTS, ids=[f"{s}/{c}" for s, c in FLIGHTS])
def test_the_trajectory_is_the_stored_one(flights, stored: dict[str, str], scenario: str, controller: str) -> None:
    name = f"{scenario}/{controller}"
    flown = digest(flights(scenario, controller))
    if os.environ.get("FCSIM_STORE_TRAJECTORIES") == "1":
        stored[name] = flown
        STORED.write_text(json.dumps(dict(sorted(stored.items())), indent=1) + "\n")
        return
    assert name in stored, f"no stored hash for {name}: store them with FCSIM_STORE_TRAJECTORIES=1"
    assert flown == stored[name], f"{name} flies another trajectory than the stored one"
