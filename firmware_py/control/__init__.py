"""Control laws of the flight controller: hover solver, linear models, LQI, MPC, loops."""
