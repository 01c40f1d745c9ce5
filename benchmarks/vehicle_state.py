"""What a VehicleState costs to cross the relay: pickle.dumps in the flight-controller process, pickle.loads in the
MAVLink endpoint's (firmware_py/mavlink/relay.py), at 100 states per second of sim time.

    .venv/bin/python benchmarks/vehicle_state.py            # microseconds per state, median of --repeat rounds

The state is a realistic one: rotor 4 lost, every array filled, the physics' ground truth attached. A
measurement, not a test.
"""

from __future__ import annotations

import argparse
import pickle
import statistics
import sys
import time

import numpy as np

from firmware_py.commander import FlightMode, LandedState
from firmware_py.control.phase import Phase
from firmware_py.frames import ActuatorFrame, SensorFrame, TruthFrame
from firmware_py.mavlink.bridge import VehicleState
from firmware_py.mavlink.px4_modes import Px4Mode
from firmware_py.supervisor import Configuration


def sample_state() -> VehicleState:
    rng = np.random.default_rng(0)

    def arrays(*sizes: int) -> list[np.ndarray]:
        return [rng.normal(size=n) for n in sizes]

    sensor = SensorFrame(5000, 10.0, *arrays(3, 3, 4, 3, 3, 4))
    truth = TruthFrame(4999, 9.998, *arrays(3, 3, 4, 3, 3, 4))
    act = ActuatorFrame(5000, *arrays(4), True, True, FlightMode.HOLD.code, int(Configuration.ONE_ROTOR_LOST),
                        *arrays(3, 3, 4))
    return VehicleState(sensor, act, FlightMode.HOLD, LandedState.IN_AIR, Configuration.ONE_ROTOR_LOST, Phase.REDUCED,
                        frozenset({4}), *arrays(3), 0.1, *arrays(3), 0, True, "", 3.8, Px4Mode.LOITER, truth,
                        (1.0, 1.0, 1.0, 0.0), (0.01, 0.01, 0.01, 0.0))


def per_call_us(fn, calls: int) -> float:
    started = time.perf_counter()
    for _ in range(calls):
        fn()
    return 1e6 * (time.perf_counter() - started) / calls


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeat", type=int, default=5, help="timed rounds; the median is reported")
    parser.add_argument("--calls", type=int, default=3000, help="states pickled and unpickled per round")
    args = parser.parse_args(argv)
    state = sample_state()
    data = pickle.dumps(state, protocol=pickle.HIGHEST_PROTOCOL)
    dumps = statistics.median(per_call_us(lambda: pickle.dumps(state, protocol=pickle.HIGHEST_PROTOCOL), args.calls)
                              for _ in range(args.repeat))
    loads = statistics.median(per_call_us(lambda: pickle.loads(data), args.calls) for _ in range(args.repeat))
    print(f"VehicleState: dumps {dumps:.1f} us, loads {loads:.1f} us, {len(data)} bytes "
          f"(median of {args.repeat} x {args.calls})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
