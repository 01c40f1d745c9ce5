"""From each rotor's estimated effectiveness to what the flight controller does with it: the configuration choice.

The estimator (firmware_py.effectiveness) gives lambda_hat_i and its standard deviation sigma_i. Decisions use the
relative effectiveness lambda_rel_i = lambda_hat_i / kappa, kappa the median of lambda_hat over the rotors still
flying: a mass or thrust-coefficient error moves all four estimates together (the position loop's integrator flies
it out), a damaged rotor moves alone.

Four-rotor control with yaw is feasible while every rotor can give its share of the hover thrust within its limits
with HEADROOM left for control: for the "+" layout a level, yaw-balanced hover needs the same thrust W/4 from every
rotor, so rotor i is commanded W / (4 lambda_i), and the least effectiveness that keeps it within
HEADROOM * thrust_max is

    lambda_min = W / (4 HEADROOM thrust_max)          (mueller2014: 4.905 / (4 0.8 3.8) = 0.40)

Each rotor is HEALTHY, DEGRADED or LOST:
  HEALTHY -> DEGRADED  lambda_rel + 3 sigma < DEGRADED_BELOW for REPORT_CONFIRM_S: reported (an event), and from
                       then on the mixer allocates with lambda_rel (yaw kept)
  -> LOST              lambda_rel + 2 sigma < lambda_min for LOST_CONFIRM_S: four-rotor control is no longer
                       feasible; the rotor is treated as lost (relaxed hover on the others, the rotor stopped)
A DEGRADED rotor stays so (a rotor that recovered is allocated with lambda_rel near 1 anyway); LOST is the
supervisor's, cleared only on the ground. Healthy rotors are allocated with exactly 1, so a flight without faults
flies exactly as it did before there was an estimator.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import Enum

import numpy as np

from firmware_py.airframe import ROTOR_COUNT, Airframe
from firmware_py.jit import njit

HEADROOM = 0.8  # fraction of thrust_max a rotor's hover share may take, the rest is for control
DEGRADED_BELOW = 0.95  # lambda_rel confidently below this: a partial loss, reported and re-allocated
REPORT_CONFIRM_S = 0.04
LOST_CONFIRM_S = 0.06
DEGRADED_SIGMAS = 3.0
LOST_SIGMAS = 2.0


class RotorStatus(Enum):
    HEALTHY = "healthy"
    DEGRADED = "degraded: re-allocated with its estimated effectiveness"
    LOST = "lost: four-rotor control is not feasible with it"


def four_rotor_threshold(airframe: Airframe, headroom: float = HEADROOM) -> float:
    """lambda_min: the least effectiveness of one rotor with which a level, yaw-balanced hover on four rotors keeps
    that rotor's command within headroom * thrust_max."""
    return airframe.weight_n / (ROTOR_COUNT * headroom * airframe.thrust_max_n)


def relative_effectiveness(lam_hat: np.ndarray, alive: np.ndarray) -> np.ndarray:
    """lambda_hat over the median of the rotors still flying (lost rotors: 0), capped at 1 (a new array)."""
    out = np.empty(ROTOR_COUNT)
    _relative_effectiveness(lam_hat, alive, out)
    return out


@njit(cache=True, aot="f8[::1], b1[::1], f8[::1]")
def _relative_effectiveness(lam_hat, alive, out):
    """relative_effectiveness into `out` (4,), compiled (the numpy calls cost more than the arithmetic)."""
    flying = lam_hat[alive]
    kappa = np.median(flying) if flying.size else 1.0
    for i in range(4):
        rel = (lam_hat[i] / kappa if kappa > 0.0 else 0.0) if alive[i] else 0.0
        out[i] = 1.0 if rel > 1.0 else rel  # as np.minimum(rel, 1.0): NaN stays NaN


@dataclass
class RotorHealth:
    """Each rotor's status and the effectiveness the mixer allocates with. `assess` once per judged tick."""

    lambda_min: float  # four_rotor_threshold of the airframe
    dt: float  # time between two assessments (the estimator's updates), s
    status: list[RotorStatus] = field(default_factory=lambda: [RotorStatus.HEALTHY] * ROTOR_COUNT)
    allocation: np.ndarray = field(default_factory=lambda: np.ones(ROTOR_COUNT))  # lambda the mixer uses
    _below_s: np.ndarray = field(default_factory=lambda: np.zeros((2, ROTOR_COUNT)))  # evidence: degraded, lost

    def reset(self) -> None:
        self.status = [RotorStatus.HEALTHY] * ROTOR_COUNT
        self.allocation[:] = 1.0
        self._below_s[:] = 0.0

    def assess(self, lam_hat: np.ndarray, std: np.ndarray, alive: np.ndarray) -> tuple[frozenset[int], frozenset[int]]:
        """Update from this tick's estimates (rotors not alive are the supervisor's lost ones). Returns (rotors
        newly degraded, rotors newly lost), 1-based."""
        rel = relative_effectiveness(lam_hat, alive)
        degraded, lost = set(), set()
        for i in range(ROTOR_COUNT):
            if not alive[i]:
                self.status[i] = RotorStatus.LOST
                self.allocation[i] = 0.0
                continue
            evidence = self._below_s[:, i]
            evidence[0] = evidence[0] + self.dt if rel[i] + DEGRADED_SIGMAS * std[i] < DEGRADED_BELOW else 0.0
            evidence[1] = evidence[1] + self.dt if rel[i] + LOST_SIGMAS * std[i] < self.lambda_min else 0.0
            if evidence[1] >= LOST_CONFIRM_S - 1e-9:
                self.status[i] = RotorStatus.LOST
                lost.add(i + 1)
            elif self.status[i] is RotorStatus.HEALTHY and evidence[0] >= REPORT_CONFIRM_S - 1e-9:
                self.status[i] = RotorStatus.DEGRADED
                degraded.add(i + 1)
            if self.status[i] is RotorStatus.DEGRADED:
                self.allocation[i] = max(rel[i], self.lambda_min)
        return frozenset(degraded), frozenset(lost)
