"""MAVLink 2 interface of the flight controller (PX4 flavour): parameters, commands, telemetry."""
