"""The layering contracts (pyproject.toml, [tool.importlinter]) hold, and each fails when a forbidden import is added:
checked with import-linter on a copy of the packages, so the tree itself is never touched."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
LINT = Path(sys.executable).parent / "lint-imports"
PACKAGES = ("firmware_py", "fcsim", "gcs_scripts")


def lint(tree: Path) -> subprocess.CompletedProcess:
    return subprocess.run([str(LINT), "--no-cache"], cwd=tree, capture_output=True, text=True, timeout=300,
                          env={**os.environ, "PYTHONPATH": str(tree)})


@pytest.fixture(scope="module")
def tree(tmp_path_factory) -> Path:
    """A copy of the three packages and the contracts."""
    copy = tmp_path_factory.mktemp("layering")
    for package in PACKAGES:
        shutil.copytree(ROOT / package, copy / package, ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copy(ROOT / "pyproject.toml", copy / "pyproject.toml")
    return copy


def test_the_contracts_hold(tree: Path) -> None:
    result = lint(tree)
    assert result.returncode == 0, result.stdout + result.stderr
    assert "3 kept, 0 broken" in result.stdout


@pytest.mark.parametrize(("module", "line", "contract"), [
    ("firmware_py/probe.py", "import fcsim.metrics", "firmware_py never imports fcsim"),
    ("firmware_py/control/probe.py", "from firmware_py.supervisor import Supervisor", "firmware_py.control imports"),
    ("firmware_py/control/probe.py", "import firmware_py.mavlink.telemetry", "firmware_py.control imports"),
    ("gcs_scripts/probe.py", "from firmware_py.flight_controller import FlightController", "gcs_scripts uses only"),
])
def test_a_forbidden_import_breaks_its_contract(tree: Path, module: str, line: str, contract: str) -> None:
    probe = tree / module
    probe.write_text(line + "\n")
    try:
        result = lint(tree)
    finally:
        probe.unlink()
    assert result.returncode != 0
    broken = result.stdout.split("Broken contracts", 1)[-1]
    assert contract in broken, result.stdout


def test_the_physics_process_loads_no_flight_controller() -> None:
    """The physics process builds its world from fcsim.runner and fcsim.scenarios without the flight controller,
    and so without scipy.optimize: 0.5 s less of every SITL instance's start (benchmarks/RESULTS.md). Checked at
    run time (the runner still imports the flight controller inside run_scenario, which a static contract counts)."""
    probe = ("import sys, fcsim.sitl.physics_process; "
             "print(sorted(m for m in ('firmware_py.flight_controller', 'scipy.optimize') if m in sys.modules))")
    loaded = subprocess.run([sys.executable, "-c", probe], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert loaded.returncode == 0, loaded.stderr
    assert loaded.stdout.strip() == "[]"
