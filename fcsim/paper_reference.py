"""The PLOS ONE 2023 paper's own figures, as data (docs/model.md#reference-equilibria, docs/scoring.md), to print
beside ours.

One table of equilibria: each as the paper prints it (rounded as the paper rounds them) and, to four decimals, as
correct physics gives it for the paper's vehicle, the Mueller & D'Andrea 2014 quadrocopter ("mueller2014", not
the paper's own Table 2 quad). Rotors are numbered 1..4.

The paper's "MSE" is quoted with the unit m and without a definition; a mean squared error is in m^2, and we
compare it with our MSE3 = mean |p_ref - p|^2 (100 Hz, 0..25 s), which reproduces its magnitude.
"""

from __future__ import annotations

from dataclasses import dataclass

CASES: tuple[str, ...] = ("paper-case1", "paper-case2")
CONTROLLERS: tuple[str, ...] = ("lqi", "mpc")
PAPER_VEHICLE = "mueller2014"


@dataclass(frozen=True)
class PaperEquilibrium:
    """A relaxed-hover equilibrium as the paper prints it, and as correct physics gives it (SI units, body axes)."""

    case: str  # scenario name, e.g. "paper-case1"
    title: str  # e.g. "Case I: rotor 4 lost"
    failed: tuple[int, ...]  # lost rotors, numbered 1..4
    rho: float | None  # F2 / F1 tuning ratio (Case I), None when not applicable
    thrust_n: tuple[float, float, float, float]  # F1..F4 as printed, N (0 for a lost rotor)
    omega_rad_s: tuple[float, float, float]  # body rates (p, q, r) as printed, rad/s
    axis: tuple[float, float, float]  # primary axis n-bar (the paper's eta) as printed, body axes, unit vector
    thrust_exact_n: tuple[float, float, float, float]  # F1..F4 of correct physics for mueller2014, N
    omega_exact_rad_s: tuple[float, float, float]  # body rates of correct physics for mueller2014, rad/s

    def as_dict(self) -> dict:
        return {
            "title": self.title,
            "failed": list(self.failed),
            "rho": self.rho,
            "thrust_n": list(self.thrust_n),
            "omega_rad_s": list(self.omega_rad_s),
            "axis": list(self.axis),
        }


EQUILIBRIA: dict[str, PaperEquilibrium] = {
    "paper-case1": PaperEquilibrium(
        case="paper-case1",
        title="Case I: rotor 4 lost",
        failed=(4,),
        rho=0.5,
        thrust_n=(2.04, 1.02, 2.04, 0.0),
        omega_rad_s=(0.0, 5.36, 18.8),
        axis=(0.0, 0.2744, 0.9616),
        thrust_exact_n=(2.0403, 1.0202, 2.0403, 0.0),
        omega_exact_rad_s=(0.0, 5.3664, 18.8079),
    ),
    "paper-case2": PaperEquilibrium(
        case="paper-case2",
        title="Case II: rotors 2 and 4 lost",
        failed=(2, 4),
        rho=None,
        thrust_n=(2.45, 0.0, 2.45, 0.0),
        omega_rad_s=(0.0, 0.0, 30.1435),
        axis=(0.0, 0.0, 1.0),
        thrust_exact_n=(2.4525, 0.0, 2.4525, 0.0),
        omega_exact_rad_s=(0.0, 0.0, 30.1435),
    ),
}

# The paper's "MSE" figures (quoted in m; an MSE is in m^2), by case and controller.
MSE: dict[str, dict[str, float]] = {
    "paper-case1": {"lqi": 0.1385, "mpc": 0.5266},
    "paper-case2": {"lqi": 0.2978, "mpc": 0.3462},
}

def as_dict() -> dict:
    """The paper's figures as plain JSON-ready data."""
    return {
        "vehicle": PAPER_VEHICLE,
        "equilibria": {case: eq.as_dict() for case, eq in EQUILIBRIA.items()},
        "mse": {case: dict(values) for case, values in MSE.items()},
        "mse_unit": "m^2 (printed as m in the paper)",
    }
