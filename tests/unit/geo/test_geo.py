"""The local ENU frame against a geodesic reference (pyproj.Geod: Karney's geodesics on WGS84)."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pyproj import Geod

from asv_autonomy.geo import Datum

GEOD = Geod(ellps="WGS84")
DATUMS = [Datum(56.0, 10.5), Datum(63.44, 10.40), Datum(-33.9, 151.2), Datum(1.0, -179.9), Datum(75.0, 20.0)]


@pytest.mark.parametrize("datum", DATUMS, ids=lambda d: f"{d.lat_deg},{d.lon_deg}")
@pytest.mark.parametrize("range_km", [1, 10, 50, 100])
def test_range_and_bearing_from_the_datum_are_geodesic(datum, range_km):
    az = np.arange(0.0, 360.0, 7.5)
    lon, lat, _ = GEOD.fwd(np.full_like(az, datum.lon_deg), np.full_like(az, datum.lat_deg), az,
                           np.full_like(az, range_km * 1000.0))
    e, n = datum.to_enu(lat, lon)
    assert np.max(np.abs(np.hypot(e, n) - range_km * 1000.0)) <= 1e-3
    bearing = np.degrees(np.arctan2(e, n)) % 360.0
    assert np.max(np.abs((bearing - az + 180.0) % 360.0 - 180.0)) <= 1e-7


@pytest.mark.parametrize("datum", DATUMS[:3], ids=lambda d: f"{d.lat_deg},{d.lon_deg}")
def test_distances_between_targets_50_km_out_within_a_metre(datum):
    """Own ship and a target both ~50 km from the datum, 0.5-20 km apart: the ENU distance is
    the geodesic one to well under a metre (the issue's bar: 1 m at 50 km)."""
    rng = np.random.default_rng(3)
    az0 = rng.uniform(0, 360, 200)
    lon0, lat0, _ = GEOD.fwd(np.full(200, datum.lon_deg), np.full(200, datum.lat_deg), az0, np.full(200, 50e3))
    sep = rng.uniform(500, 20e3, 200)
    lon1, lat1, _ = GEOD.fwd(lon0, lat0, rng.uniform(0, 360, 200), sep)
    e0, n0 = datum.to_enu(lat0, lon0)
    e1, n1 = datum.to_enu(lat1, lon1)
    err = np.abs(np.hypot(e1 - e0, n1 - n0) - sep)
    assert err.max() <= 1.0
    assert err.max() / sep[err.argmax()] < 3e-5


def test_the_old_flat_earth_frame_would_fail_this_bar():
    """What the tests above guard against: the radii-of-curvature plane was 100+ m out at 50 km."""
    d = Datum(56.0, 10.5)
    lon, lat, _ = GEOD.fwd(d.lon_deg, d.lat_deg, 45.0, 50e3)
    phi = math.radians(d.lat_deg)
    a, f = 6378137.0, 1 / 298.257223563
    e2 = f * (2 - f)
    m = a * (1 - e2) / (1 - e2 * math.sin(phi) ** 2) ** 1.5
    nc = a / math.sqrt(1 - e2 * math.sin(phi) ** 2) * math.cos(phi)
    flat = math.hypot(math.radians(lon - d.lon_deg) * nc, math.radians(lat - d.lat_deg) * m)
    assert abs(flat - 50e3) > 10.0
    assert abs(math.hypot(*d.to_enu(lat, lon)) - 50e3) < 1e-3


@settings(max_examples=200, deadline=None)
@given(lat=st.floats(-80, 80), lon=st.floats(-180, 180), e=st.floats(-100e3, 100e3), n=st.floats(-100e3, 100e3))
def test_round_trip_to_100_km(lat, lon, e, n):
    d = Datum(lat, lon)
    la, lo = d.to_wgs84(e, n)
    assert -90 <= la <= 90 and -180 <= lo < 180
    e2, n2 = d.to_enu(la, lo)
    assert abs(e2 - e) < 1e-6 and abs(n2 - n) < 1e-6


def test_arrays_equal_scalars_and_keep_shape():
    d = DATUMS[0]
    e = np.array([[0.0, 0.3, 250.0], [-4e4, 9e4, 1e-5]])
    n = np.array([[0.0, -0.2, 10.0], [3e4, -2e4, 0.0]])
    la, lo = d.to_wgs84(e, n)
    assert la.shape == e.shape and lo.shape == e.shape
    for i in np.ndindex(e.shape):
        assert (la[i], lo[i]) == pytest.approx(d.to_wgs84(float(e[i]), float(n[i])), abs=1e-12)
    e2, n2 = d.to_enu(la, lo)
    np.testing.assert_allclose(e2, e, atol=1e-6)
    np.testing.assert_allclose(n2, n, atol=1e-6)


def test_antimeridian_datum():
    d = Datum(1.0, -179.9)
    e, n = d.to_enu(1.0, 179.95)          # 0.15 degrees west across the antimeridian
    assert e == pytest.approx(-0.15 * 111_300, rel=0.01) and abs(n) < 50


def test_true_north_in_the_grid():
    """A course over true north becomes the grid direction of travel: along a meridian 50 km
    east of the datum, 'north' in the grid leans west by the convergence of the meridians."""
    d = Datum(56.0, 10.5)
    lon, lat, _ = GEOD.fwd(d.lon_deg, d.lat_deg, 90.0, 50e3)
    e0, n0 = d.to_enu(lat, lon)
    e1, n1 = d.to_enu(lat + 0.01, lon)
    along = math.atan2(e1 - e0, n1 - n0) % (2 * math.pi)
    got = d.true_to_grid_rad(lat, lon, 0.0)
    assert abs(math.remainder(got - along, 2 * math.pi)) < 1e-5
    assert 0.5 < math.degrees(2 * math.pi - got) < 0.8                  # leans about 0.66 deg west
    assert d.true_to_grid_rad(d.lat_deg, d.lon_deg, 1.0) == pytest.approx(1.0, abs=1e-9)
    arr = d.true_to_grid_rad(np.array([lat, lat]), np.array([lon, lon]), np.array([0.0, math.pi]))
    assert arr[1] == pytest.approx((got + math.pi) % (2 * math.pi), abs=1e-9)
