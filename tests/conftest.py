"""The `fcsim_sitl` fixture (one fcsim instance on free ports per test) comes from fcsim.testing."""

pytest_plugins = ["fcsim.testing"]
