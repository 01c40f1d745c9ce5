"""World <-> global WGS84 <-> NED conversions at the MAVLink edge (firmware_py.mavlink.geo)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from firmware_py.mavlink.geo import (
    DEFAULT_HOME,
    WGS84_A_M,
    WGS84_F,
    Home,
    global_from_world,
    ned_from_world,
    world_from_global,
    world_from_ned,
)

E2 = WGS84_F * (2.0 - WGS84_F)
HOMES = [DEFAULT_HOME, Home(-33.8688, 151.2093, 58.0), Home(64.1466, -21.9426, 0.0), Home(0.0, 179.9999, 10.0)]


def meridian_radius_m(lat_rad: float) -> float:
    return WGS84_A_M * (1.0 - E2) / (1.0 - E2 * math.sin(lat_rad) ** 2) ** 1.5


def prime_vertical_radius_m(lat_rad: float) -> float:
    return WGS84_A_M / math.sqrt(1.0 - E2 * math.sin(lat_rad) ** 2)


def test_default_home_is_px4_sitl_home() -> None:
    assert (DEFAULT_HOME.lat_deg, DEFAULT_HOME.lon_deg, DEFAULT_HOME.alt_m_amsl) == (47.397742, 8.545594, 488.0)


@pytest.mark.parametrize("home", HOMES)
@pytest.mark.parametrize("xyz", [(500.0, 0.0, 0.0), (0.0, -500.0, 20.0), (-353.6, 353.6, -3.0), (300.0, 400.0, 120.0)])
def test_round_trip_within_1_mm_at_500_m(home: Home, xyz: tuple[float, float, float]) -> None:
    lat, lon, alt_amsl = global_from_world(home, np.array(xyz))
    np.testing.assert_allclose(world_from_global(home, lat, lon, alt_amsl, relative=False), xyz, atol=1e-3)
    np.testing.assert_allclose(world_from_global(home, lat, lon, xyz[2], relative=True), xyz, atol=1e-3)
    assert alt_amsl == pytest.approx(home.alt_m_amsl + xyz[2])


def test_home_is_the_origin() -> None:
    h = DEFAULT_HOME
    np.testing.assert_allclose(world_from_global(h, h.lat_deg, h.lon_deg, h.alt_m_amsl, relative=False), 0.0, atol=1e-9)
    lat, lon, alt = global_from_world(h, np.zeros(3))
    assert (lat, lon, alt) == pytest.approx((h.lat_deg, h.lon_deg, h.alt_m_amsl), abs=1e-12)


def test_relative_and_absolute_altitude() -> None:
    h = DEFAULT_HOME
    assert world_from_global(h, h.lat_deg, h.lon_deg, 10.0, relative=True)[2] == pytest.approx(10.0)
    assert world_from_global(h, h.lat_deg, h.lon_deg, 498.0, relative=False)[2] == pytest.approx(10.0)


def test_north_offset_of_1e_5_deg_is_1_11_m_along_x() -> None:
    h = DEFAULT_HOME
    xyz = world_from_global(h, h.lat_deg + 1e-5, h.lon_deg, 0.0, relative=True)
    assert xyz[0] == pytest.approx(1.11, abs=0.005)
    assert xyz[0] == pytest.approx(meridian_radius_m(math.radians(h.lat_deg)) * math.radians(1e-5), rel=1e-6)
    assert abs(xyz[1]) < 1e-6


def test_east_offset_is_negative_y_with_prime_vertical_radius() -> None:
    h = DEFAULT_HOME
    lat = math.radians(h.lat_deg)
    xyz = world_from_global(h, h.lat_deg, h.lon_deg + 1e-5, 0.0, relative=True)
    assert xyz[1] == pytest.approx(-prime_vertical_radius_m(lat) * math.cos(lat) * math.radians(1e-5), rel=1e-6)
    assert xyz[1] < 0.0  # east is -y (world y points west)


@pytest.mark.parametrize("home", HOMES[:3])
def test_1_km_north_matches_the_meridian_arc_within_1_cm(home: Home) -> None:
    lat0 = math.radians(home.lat_deg)
    lat1, _, _ = global_from_world(home, np.array([1000.0, 0.0, 0.0]))
    from scipy.integrate import quad  # here, not at collection (half a second per xdist worker)

    arc, _ = quad(meridian_radius_m, lat0, math.radians(lat1))
    assert arc == pytest.approx(1000.0, abs=0.01)


def test_longitude_wraps_at_the_antimeridian() -> None:
    home = HOMES[3]
    _, lon, _ = global_from_world(home, np.array([0.0, -100.0, 0.0]))  # 100 m east of 179.9999 E
    assert -180.0 <= lon < -179.999


def test_ned_signs() -> None:
    np.testing.assert_array_equal(ned_from_world(np.array([1.0, 2.0, 3.0])), [1.0, -2.0, -3.0])
    np.testing.assert_array_equal(world_from_ned(np.array([1.0, 2.0, 3.0])), [1.0, -2.0, -3.0])
    up_1m_west_2m = np.array([0.0, 2.0, 1.0])
    np.testing.assert_array_equal(ned_from_world(up_1m_west_2m), [0.0, -2.0, -1.0])  # east -2, down -1


def test_ned_conversions_are_inverse_and_vectorised() -> None:
    v = np.random.default_rng(1).normal(size=(5, 3))
    np.testing.assert_array_equal(world_from_ned(ned_from_world(v)), v)


@pytest.mark.parametrize("bad", [(math.nan, 8.0, 400.0), (91.0, 8.0, 400.0), (47.0, 200.0, 0.0)])
def test_bad_home_is_refused(bad: tuple[float, float, float]) -> None:
    with pytest.raises(ValueError):
        Home(*bad)
