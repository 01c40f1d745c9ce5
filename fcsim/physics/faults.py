"""Per-rotor motor faults in the physics: what each faulty motor makes of the flight controller's thrust command.

A fault is data (firmware_py.motor_faults.RotorFault: a kind and its parameter). OFF and PARTIAL act on the
propeller (the simulator's effectiveness lambda scales thrust and reaction torque); the others act on the motor,
between the command and the rotor's thrust state, once per command period (the 2 ms the command is held):

  STUCK         the motor is commanded, from the fault on, the thrust state it had then (it holds its speed)
  SLOW          the rotor's first-order lag runs with time constant sigma * value (exact, like the healthy lag)
  DELAYED       the motor gets the command of round(value / period) periods ago (at least one period)
  INTERMITTENT  cut-outs (command 0: the motor unpowered, spinning down along its lag) of exponential length,
                mean value, between runs of exponential length, mean INTERMITTENT_RUN_MEAN_S; the first cut-out
                starts with the fault; lengths are whole periods, at least one
  GARBAGE       a command drawn uniformly within [thrust_min, thrust_max] every period, whatever was asked

Random draws (intermittent, garbage) come from a stream of their own, seeded from the simulator's seed and the
rotor, so a run without such faults draws exactly the numbers it drew before they existed, and a run with them is
the same on every machine. Units: N, s.
"""

from __future__ import annotations

from collections import deque

import numpy as np

from firmware_py.airframe import Airframe
from firmware_py.motor_faults import INTERMITTENT_RUN_MEAN_S, MotorFailure, RotorFault

_PROPELLER_KINDS = (MotorFailure.OK, MotorFailure.OFF, MotorFailure.PARTIAL)


class _MotorStage:
    """One faulty motor's state between command periods."""

    def __init__(self, fault: RotorFault, thrust_state_n: float, last_cmd_n: float, rng: np.random.Generator,
                 period_s: float) -> None:
        self.fault = fault
        self.rng = rng
        self.held = thrust_state_n  # STUCK
        kind = fault.kind
        periods = max(1, int(round(fault.value / period_s))) if kind is MotorFailure.DELAYED else 0
        self.queue: deque[float] = deque([last_cmd_n] * periods)  # DELAYED: the commands on their way
        self.cut = True  # INTERMITTENT: cut out now, for `left` more periods
        self.left = self._periods(fault.value, period_s) if kind is MotorFailure.INTERMITTENT else 0

    def _periods(self, mean_s: float, period_s: float) -> int:
        return max(1, int(round(self.rng.exponential(mean_s) / period_s)))

    def command(self, cmd_n: float, lo: float, hi: float, period_s: float) -> float:
        """What the motor is driven with this period for the command cmd_n (N)."""
        kind = self.fault.kind
        if kind is MotorFailure.STUCK:
            return self.held
        if kind is MotorFailure.DELAYED:
            self.queue.append(cmd_n)
            return self.queue.popleft()
        if kind is MotorFailure.GARBAGE:
            return float(self.rng.uniform(lo, hi))
        if kind is MotorFailure.INTERMITTENT:
            out = 0.0 if self.cut else cmd_n
            self.left -= 1
            if self.left <= 0:
                self.cut = not self.cut
                self.left = self._periods(self.fault.value if self.cut else INTERMITTENT_RUN_MEAN_S, period_s)
            return out
        return cmd_n


class MotorFaults:
    """The faults of a vehicle's four rotors (none at first) and the command stage they make."""

    def __init__(self, airframe: Airframe, seed: int) -> None:
        self.airframe = airframe
        self.seed = seed
        self.faults: list[RotorFault] = [RotorFault(MotorFailure.OK)] * 4
        self.lag_scale = np.ones(4)  # per rotor: motor time constant / the airframe's
        self._stages: dict[int, _MotorStage] = {}  # rotor index -> stage, for the motor faults only
        self._injected = [0, 0, 0, 0]  # motor faults injected per rotor so far (each gets a stream of its own)
        self._out = np.zeros(4)

    @property
    def active(self) -> bool:
        """Whether any motor fault changes commands (propeller faults act through lambda alone)."""
        return bool(self._stages)

    def set(self, rotor: int, fault: RotorFault, thrust_state_n: float, last_cmd_n: float, period_s: float) -> None:
        """Give rotor 1..4 this fault from now on (OK clears it); thrust_state_n and last_cmd_n: the rotor's thrust
        state and the command it was holding (N), which STUCK and DELAYED start from."""
        i = rotor - 1
        self.faults[i] = fault
        self._stages.pop(i, None)
        self.lag_scale[i] = fault.value if fault.kind is MotorFailure.SLOW else 1.0
        if fault.kind in _PROPELLER_KINDS or fault.kind is MotorFailure.SLOW:
            return
        self._injected[i] += 1
        rng = np.random.default_rng([self.seed, 0x0F_A17, rotor, self._injected[i]])
        self._stages[i] = _MotorStage(fault, thrust_state_n, last_cmd_n, rng, period_s)

    def shape(self, cmd_n: np.ndarray, period_s: float) -> np.ndarray:
        """The commands the motors get this period (N) for the flight controller's commands cmd_n."""
        out = self._out
        out[:] = cmd_n
        a = self.airframe
        for i, stage in self._stages.items():
            out[i] = stage.command(float(cmd_n[i]), a.thrust_min_n, a.thrust_max_n, period_s)
        return out
