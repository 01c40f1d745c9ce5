"""Physical constants shared by the simulator and the flight controller (SI units). One source for each."""

GRAVITY = 9.81  # m/s^2: the simulated world's gravity, and the flight controller's (world z up: -GRAVITY e3)
