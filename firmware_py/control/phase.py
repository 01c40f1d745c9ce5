"""The phase of flight after a rotor loss: the supervisor decides it, the reduced-attitude controller flies it.

Here, in the control package, so that the controllers need not import the supervisor (the layering contracts in
pyproject.toml keep firmware_py.control free of the supervisor and of MAVLink).
"""

from __future__ import annotations

from enum import Enum


class Phase(Enum):
    """Where the reduced-attitude controller is after a failure."""

    NOMINAL = "nominal"
    SPIN_UP = "spin-up on the opposing pair before reduced-attitude control takes over"
    REDUCED = "reduced-attitude control about the relaxed-hover equilibrium"
