"""The vehicle simulator: rigid body, rotors, ground, wind, sensors, failures (pure functions + RK4)."""
