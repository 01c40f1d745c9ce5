"""Use it or stop it: below lambda_min a damaged rotor can still be flown on four rotors (yaw given up by the mixer)
or treated as lost (relaxed hover on the other three, the rotor stopped). This flies both, in-process, and prints
the figures the README's table gives.

    .venv/bin/python benchmarks/use_or_stop.py [--json]

Cases: rotor 1 or 4 at effectiveness 0.35, 0.3, 0.25, 0.2, from hover at 2 m and from cruise at 5 m/s (a Hold at
the failure, t = 1 s), mueller2014, LQI, TYPICAL_NOISE, seed 17. "stop": the flight controller as shipped
(lost below lambda_min = 0.40); "use": ControllerSettings(lost_below=0.05), so the estimator never declares the
rotor lost (the detector's fast test for a lost propeller, missing thrust above 80 %, still can). Figures per case:
survived (no crash, within 0.5 m of the hold point 3-5 s after the failure), that distance (m), the largest
distance after the failure (m), the largest tilt (deg), the mean |yaw rate| over 3-5 s (rad/s), the configuration
at the end.
"""

from __future__ import annotations

import argparse
import json
import math
from dataclasses import dataclass

import numpy as np

from fcsim.runner import RunOutcome, run_scenario
from fcsim.scenarios import Failure, Hold, Scenario, Velocity
from firmware_py.flight_controller import ControllerSettings
from firmware_py.motor_faults import MotorFailure
from firmware_py.supervisor import Configuration

FAILURE_S = 1.0
LAMBDAS = (0.35, 0.3, 0.25, 0.2)
POLICIES = {"stop": ControllerSettings(), "use": ControllerSettings(lost_below=0.05)}


@dataclass(frozen=True)
class Figures:
    survived: bool
    hold_error_m: float
    max_deviation_m: float
    max_tilt_deg: float
    yaw_rate_rad_s: float
    configuration: str


def fly(policy: str, rotor: int, lam: float, speed_m_s: float) -> Figures:
    actions = [Failure(FAILURE_S, (rotor,), False, MotorFailure.PARTIAL, lam), Hold(FAILURE_S)]
    if speed_m_s:
        actions.insert(0, Velocity(0.0, (speed_m_s, 0.0, 0.0)))
    scenario = Scenario("use-or-stop", "a partial loss below lambda_min", FAILURE_S + 5.0, tuple(actions),
                        start_position=(-speed_m_s * FAILURE_S, 0.0, 2.0), start_velocity=(speed_m_s, 0.0, 0.0))
    result = run_scenario(scenario, seed=17, settings=POLICIES[policy])
    log = result.log
    t = log["t"]
    position = log.columns("x", "y", "z")
    hold = position[np.searchsorted(t, FAILURE_S - 1e-9)]
    distance = np.linalg.norm(position - hold, axis=1)
    after, tail = t >= FAILURE_S, t >= FAILURE_S + 3.0
    qx, qy = log["qx"], log["qy"]
    tilt = np.degrees(np.arccos(np.clip(1 - 2 * (qx**2 + qy**2), -1, 1)))
    crashed = result.outcome is not RunOutcome.COMPLETED
    hold_error = math.inf if crashed else float(distance[tail].max())
    return Figures(not crashed and hold_error < 0.5, hold_error, float(distance[after].max()),
                   float(tilt[after].max()), float(np.abs(log["r"][tail]).mean()),
                   Configuration(int(log["config"][-1])).name)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--json", action="store_true", help="one JSON object instead of the table")
    args = parser.parse_args()
    rows = []
    for speed in (0.0, 5.0):
        for rotor in (1, 4):
            for lam in LAMBDAS:
                for policy in POLICIES:
                    rows.append({"speed_m_s": speed, "rotor": rotor, "lambda": lam, "policy": policy,
                                 **fly(policy, rotor, lam, speed).__dict__})
    if args.json:
        print(json.dumps(rows, indent=1))
        return
    print(f"{'speed':>5} {'rotor':>5} {'lambda':>6} {'policy':>6} {'survived':>8} {'hold m':>7} {'max m':>6} "
          f"{'tilt':>6} {'|r|':>6}  configuration")
    for r in rows:
        print(f"{r['speed_m_s']:5.1f} {r['rotor']:5d} {r['lambda']:6.2f} {r['policy']:>6} {r['survived']!s:>8} "
              f"{r['hold_error_m']:7.3f} {r['max_deviation_m']:6.2f} {r['max_tilt_deg']:6.1f} "
              f"{r['yaw_rate_rad_s']:6.2f}  {r['configuration']}")


if __name__ == "__main__":
    main()
