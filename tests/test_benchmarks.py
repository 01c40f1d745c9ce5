"""benchmarks/lockstep_breakdown.py: its stage matching on a synthetic timeline, and the transport hooks it wraps."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

from firmware_py import transport

_PATH = Path(__file__).resolve().parent.parent / "benchmarks" / "lockstep_breakdown.py"
_spec = importlib.util.spec_from_file_location("lockstep_breakdown", _PATH)
breakdown = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(breakdown)

# One tick on a known timeline (us after the tick starts): the physics puts sensors at 0 (the put returns at 65);
# the flight controller's loop has the frame at 75 and puts actuators at 175 (returns at 240); the physics loop has
# the answer at 250 and puts the next sensors at 310. The loops' CPU clocks advance only while they compute.
TICK_US = 310.0
STAMPS = {
    "physics": {"put_sensors": 0.0, "sent_sensors": 65.0, "taken_actuators": 250.0},
    "fc": {"taken_sensors": 75.0, "put_actuators": 175.0, "sent_actuators": 240.0},
}
# CPU time (us) at 200 us a tick: the physics takes answer k at 0 and puts sensors k + 1 60 us later (-140 + 200).
CPU = {"physics": {"taken_actuators": 0.0, "put_sensors": -140.0}, "fc": {"taken_sensors": 0.0, "put_actuators": 100.0}}


def _timeline(ticks: int) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    start = np.arange(ticks) * TICK_US
    jitter = np.random.default_rng(1).uniform(0.0, 5.0, ticks)  # the hand-over to a loop varies a little
    out = {}
    for role, stamps in STAMPS.items():
        arrays = {}
        for name, at in stamps.items():
            late = jitter if name.startswith("taken") else 0.0
            arrays[name] = ((start + at + late) * 1e3).astype(np.int64)  # ns, as perf_counter_ns
        for name, at in CPU[role].items():
            arrays["cpu_" + name] = ((np.arange(ticks) * 200.0 + at) * 1e3).astype(np.int64)
        out[role] = arrays
    return out["physics"], out["fc"]


def test_stages_are_matched_tick_by_tick():
    physics, fc = _timeline(400)
    stages = {name: float(np.median(d)) for name, d in breakdown.stages(physics, fc).items()}
    assert stages["physics put of sensors (returns)"] == pytest.approx(65.0)
    assert stages["FC put of actuators (returns)"] == pytest.approx(65.0)
    assert stages["  the same, CPU time of the FC loop's thread"] == pytest.approx(100.0)
    assert stages["  the same, CPU time of the physics loop's thread"] == pytest.approx(60.0)
    assert stages["whole tick (put of sensors k -> k+1)"] == pytest.approx(TICK_US)
    # The hand-over jitter (0-5 us) moves time between the hops and the loops, never out of the tick.
    assert 75.0 < stages["sensors: physics put -> FC loop has the frame"] < 80.0
    assert 95.0 < stages["FC loop: frame taken -> put of actuators"] < 100.0
    assert 75.0 < stages["actuators: FC put -> physics loop has the answer"] < 80.0
    assert 55.0 < stages["physics loop: answer taken -> put of sensors k+1"] < 60.0


def test_the_transport_still_has_what_the_breakdown_wraps():
    for name in ("__init__", "get"):
        assert callable(getattr(transport.FrameInbox, name))
    assert callable(transport.publisher)
    for name in ("T.FrameInbox.__init__", "T.FrameInbox.get", "T.publisher"):
        assert name in breakdown.SITECUSTOMIZE
