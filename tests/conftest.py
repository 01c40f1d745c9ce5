"""The `fcsim_sitl` fixture (one fcsim instance on free ports per test) comes from fcsim.testing; `ground_sitl`
(one instance on the ground per test module) and `vehicle` (a pymavlink client of it) are shared here."""

import pytest

pytest_plugins = ["fcsim.testing"]


@pytest.fixture(scope="module")
def ground_sitl():
    """One instance on the ground for the tests that do not fly (module scope: started once)."""
    from fcsim.testing import start_sitl

    with start_sitl() as sitl:
        yield sitl


@pytest.fixture
def vehicle(ground_sitl):
    from gcs_scripts.client import connect

    with connect(ground_sitl.pymavlink_url, sysid=ground_sitl.sysid) as v:
        yield v
