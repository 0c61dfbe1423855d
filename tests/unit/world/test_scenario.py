"""Scenario files: shipped scenes load; every bad field gets one clear error naming it."""

import math
import tomllib
from importlib import resources

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from asv_autonomy.geo import Datum
from asv_autonomy.scenario import SHIPPED_SCENES, ScenarioError, load_scenario, parse_scenario


def _base() -> dict:
    return tomllib.loads(resources.files("asv_autonomy.scenarios").joinpath("harbour.toml").read_text())


@pytest.mark.parametrize("name", SHIPPED_SCENES)
def test_shipped_scenes_load_with_start_and_goal_navigable(name):
    sc = load_scenario(name)
    assert sc.chart.clearance_at(sc.start.east_m, sc.start.north_m) >= sc.limits.land_clearance_m
    assert sc.chart.clearance_at(sc.goal.east_m, sc.goal.north_m) >= sc.limits.land_clearance_m
    assert sc.chart.land.any()
    snap = sc.snapshot(10.0)
    assert len(snap.targets) == len(sc.targets) and all(t.stamp_s == 10.0 for t in snap.targets)


def test_harbour_matches_the_papers_experiment():
    sc = load_scenario("harbour")
    d = math.hypot(sc.goal.east_m - sc.start.east_m, sc.goal.north_m - sc.start.north_m)
    assert 95 <= d <= 105
    assert len(sc.targets) == 1 and sc.targets[0].speed_mps > 0
    assert any(a.depth_m < 2.0 for a in sc.chart.depth_areas)           # shallow water
    assert len(sc.chart.land_polygons) >= 2                             # islands
    # the target heads for the centre of the search space
    t = sc.targets[0]
    cx = (sc.chart.bounds.east_min_m + sc.chart.bounds.east_max_m) / 2
    cy = (sc.chart.bounds.north_min_m + sc.chart.bounds.north_max_m) / 2
    to_centre = math.atan2(cx - t.east_m, cy - t.north_m) % (2 * math.pi)
    assert abs((t.course_rad - to_centre + math.pi) % (2 * math.pi) - math.pi) < math.radians(5)


@pytest.mark.parametrize("mutate, field", [
    (lambda d: d["targets"][0].__setitem__("speed_mps", -3), "targets[0].speed_mps"),
    (lambda d: d["targets"][0].__setitem__("speed_mps", "fast"), "targets[0].speed_mps"),
    (lambda d: d["datum"].__setitem__("lat_deg", 95.0), "datum.lat_deg"),
    (lambda d: d["datum"].pop("lon_deg"), "datum.lon_deg"),
    (lambda d: d["bounds"].__setitem__("east_max_m", -10.0), "bounds.east_max_m"),
    (lambda d: d["goal"].__setitem__("east_m", 70.0) or d["goal"].__setitem__("north_m", 62.0), "goal.east_m"),
    (lambda d: d["goal"].__setitem__("east_m", 1000.0), "goal.east_m"),
    (lambda d: d["chart"]["land"][0].__setitem__("polygon", [[0, 0], [1, 1]]), "chart.land[0].polygon"),
    (lambda d: d["chart"]["land"][0].__setitem__("polygon", [[0, 0], [1, "x"], [2, 2]]), "chart.land[0].polygon[1]"),
    (lambda d: d["ownship"].__setitem__("cruise_speed_mps", 99.0), "ownship.cruise_speed_mps"),
    (lambda d: d["ownship"].__setitem__("warp_drive", True), "ownship.warp_drive"),
    (lambda d: d["targets"][0].__setitem__("mmsi", 12), "targets[0].mmsi"),
    (lambda d: d.__setitem__("bogus", {}), "bogus"),
    (lambda d: d["start"].__setitem__("north_m", float("nan")), "start.north_m"),
    (lambda d: d["chart"].__setitem__("resolution_m", 0.001), "chart.resolution_m"),
])
def test_bad_fields_are_named(mutate, field):
    data = _base()
    mutate(data)
    with pytest.raises(ScenarioError) as exc:
        parse_scenario(data, "harbour.toml")
    assert f": {field}:" in str(exc.value), str(exc.value)


def test_unreadable_files_give_one_error(tmp_path):
    with pytest.raises(ScenarioError, match="no such file"):
        load_scenario(tmp_path / "missing.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[datum\nlat_deg = 1")
    with pytest.raises(ScenarioError, match="not valid TOML"):
        load_scenario(bad)
    binary = tmp_path / "bin.toml"
    binary.write_bytes(b"\xff\xfe\x00garbage")
    with pytest.raises(ScenarioError):
        load_scenario(binary)


@settings(max_examples=200, deadline=None)
@given(lat=st.floats(-80, 80), lon=st.floats(-179, 179), e=st.floats(-5000, 5000), n=st.floats(-5000, 5000))
def test_datum_round_trip(lat, lon, e, n):
    d = Datum(lat, lon)
    la, lo = d.to_wgs84(e, n)
    e2, n2 = d.to_enu(la, lo)
    assert abs(e2 - e) < 1e-6 and abs(n2 - n) < 1e-6


def test_datum_scale_is_metres():
    d = Datum(63.44, 10.40)
    la, lo = d.to_wgs84(0.0, 1000.0)
    # one arc-minute of latitude is ~1852 m (nautical mile)
    assert abs((la - 63.44) * 60 * 1852 - 1000) < 10
    arr_lat, arr_lon = d.to_wgs84(np.array([0.0, 10.0]), np.array([0.0, 0.0]))
    assert arr_lat.shape == (2,) and arr_lon[1] > arr_lon[0]
