"""fcsim: a fault-tolerant quadrotor SITL (simulator, launcher, scenarios, campaigns); the flight controller is
firmware_py."""


def __getattr__(name: str):
    if name == "__version__":  # read from the installed metadata on first use (importlib.metadata is slow)
        from importlib.metadata import PackageNotFoundError, version

        try:
            value = version("fcsim")
        except PackageNotFoundError:
            value = "0+unknown"
        globals()["__version__"] = value
        return value
    raise AttributeError(f"module 'fcsim' has no attribute {name!r}")
