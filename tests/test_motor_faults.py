"""Motor failure types in the physics (fcsim.physics.faults), as data (firmware_py.motor_faults) and on the wire:
each kind against its definition, reproducible from the seed, and a run without faults unchanged."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fcsim.physics.environment import TYPICAL_NOISE
from fcsim.physics.simulator import Simulator
from firmware_py import wire
from firmware_py.airframe import load_airframe
from firmware_py.motor_faults import INTERMITTENT_RUN_MEAN_S, MotorFailure, RotorFault, parse_failure

AIRFRAME = load_airframe("mueller2014")
PERIOD = 0.002
HOVER = AIRFRAME.weight_n / 4


def hovering(seed: int = 0) -> Simulator:
    sim = Simulator(AIRFRAME, seed=seed, noise=TYPICAL_NOISE)
    sim.place_in_hover((0.0, 0.0, 2.0))
    sim.advance(np.full(4, HOVER), PERIOD)
    return sim


def run(sim: Simulator, commands: list[np.ndarray]) -> np.ndarray:
    """The rotor thrust states (N) after each command period."""
    out = []
    for cmd in commands:
        sim.advance(cmd, PERIOD)
        out.append(sim.state[13:17].copy())
    return np.array(out)


def test_faults_are_data_with_defaults_ranges_and_px4_codes() -> None:
    assert [int(k) for k in MotorFailure] == list(range(8)) and parse_failure("WRONG") is MotorFailure.PARTIAL
    assert RotorFault(MotorFailure.PARTIAL).value == 0.5 and RotorFault(MotorFailure.SLOW).value == 4.0
    assert RotorFault(MotorFailure.DELAYED).describe() == "delayed (delay 50 ms)"
    assert RotorFault(MotorFailure.OFF).effectiveness == 0.0 and RotorFault(MotorFailure.STUCK).effectiveness == 1.0
    with pytest.raises(ValueError, match="partial effectiveness must be within 0..1, got 1.5"):
        RotorFault(MotorFailure.PARTIAL, 1.5)
    with pytest.raises(ValueError, match="unknown motor failure type 'broken'"):
        parse_failure("broken")


def test_stuck_holds_slow_lags_delayed_shifts() -> None:
    step = [np.array([HOVER, HOVER, HOVER, 3.0])] * 100
    healthy = run(hovering(), step)
    stuck = hovering()
    stuck.set_fault(4, RotorFault(MotorFailure.STUCK))
    assert np.allclose(run(stuck, step)[:, 3], HOVER)
    slow = hovering()
    slow.set_fault(4, RotorFault(MotorFailure.SLOW, 4.0))
    lagged = run(slow, step)[:, 3]
    tau = AIRFRAME.motor_time_constant_s * 4
    assert lagged[-1] == pytest.approx(3.0 - (3.0 - HOVER) * math.exp(-100 * PERIOD / tau), rel=1e-9)
    delayed = hovering()
    delayed.set_fault(4, RotorFault(MotorFailure.DELAYED, 0.05))
    late = run(delayed, step)[:, 3]
    assert np.allclose(late[:25], HOVER) and np.allclose(late[25:], healthy[:75, 3], rtol=0, atol=1e-12)


def test_garbage_stays_within_limits_and_intermittent_cuts_out_reproducibly() -> None:
    hold = [np.full(4, HOVER)] * 5000  # 10 s
    garbage = hovering()
    garbage.set_fault(2, RotorFault(MotorFailure.GARBAGE))
    thrust = run(garbage, hold)[:, 1]
    assert AIRFRAME.thrust_min_n <= thrust.min() and thrust.max() <= AIRFRAME.thrust_max_n
    assert thrust.std() > 0.1

    def cut_pattern(seed: int) -> np.ndarray:
        sim = hovering(seed)
        sim.set_fault(3, RotorFault(MotorFailure.INTERMITTENT, 0.1))
        return run(sim, hold)[:, 2] < 0.5 * HOVER

    cut = cut_pattern(7)
    assert np.array_equal(cut, cut_pattern(7)) and not np.array_equal(cut, cut_pattern(8))
    share = cut.mean()  # ~ 0.1 / (0.1 + 0.5) of the time, the lag blurs the edges
    assert 0.5 * 0.1 / (0.1 + INTERMITTENT_RUN_MEAN_S) < share < 2.0 * 0.1 / (0.1 + INTERMITTENT_RUN_MEAN_S)


def test_faults_draw_from_their_own_stream_and_ok_heals() -> None:
    plain, faulty = hovering(3), hovering(3)
    faulty.set_fault(1, RotorFault(MotorFailure.GARBAGE))
    for _ in range(50):
        plain.advance(np.full(4, HOVER), PERIOD)
        faulty.advance(np.full(4, HOVER), PERIOD)
        # The sensor noise is the same numbers: the faults' draws never come from the simulator's streams.
        a, b = plain.sensor_readings(), faulty.sensor_readings()
        noise_a, noise_b = a[13:16] - plain.truth_readings()[13:16], b[13:16] - faulty.truth_readings()[13:16]
        assert np.allclose(noise_a, noise_b, rtol=0.0, atol=1e-9) and np.any(noise_a != 0.0)
    faulty.set_fault(1, RotorFault(MotorFailure.OK))
    assert not faulty.motor_faults.active and faulty.effectiveness[0] == 1.0


def test_fault_frames_carry_the_type_and_its_parameter() -> None:
    for cmd in (wire.FaultCommand(4, RotorFault(MotorFailure.PARTIAL, 0.3), False),
                wire.FaultCommand(1, RotorFault(MotorFailure.INTERMITTENT, 0.2)),
                wire.FaultCommand(2, RotorFault(MotorFailure.OK))):
        assert wire.decode_fault(wire.encode_fault(cmd, seq=5)) == cmd
    with pytest.raises(wire.WireError, match="FAULT: failure type 9 is not one of 0..7"):
        wire.decode_fault(wire.encode_fault_fields(2, 9, 0.0, True))
    with pytest.raises(wire.WireError, match="FAULT: slow time-constant factor must be within"):
        wire.decode_fault(wire.encode_fault_fields(2, 5, 0.5, True))
