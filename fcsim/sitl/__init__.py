"""The SITL service: physics process, launcher, and scenarios flown through processes."""
