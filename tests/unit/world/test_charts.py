"""Charts from real files: a NOAA ENC cell with its updates, Natural Earth land polygons.

The fixtures and the facts asserted here (read from the cell with GDAL and shapely) are
described in tests/fixtures/charts/README.md.
"""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from asv_autonomy.world.charts import spec as chart_spec
from asv_autonomy.world.charts.spec import ChartError, ChartSpec, SourceSpec, area_around
from repo_paths import FIXTURES

FIX = FIXTURES / "charts"
CELL = FIX / "US4MD81M.zip"
NE_LAND = FIX / "ne_10m_land_chesapeake.geojson"

needs_charts = pytest.mark.skipif(not chart_spec.charts_available(),
                                  reason="the charts extra is not installed (pip install 'asv-autonomy[charts]')")

# Facts of the cell (tests/fixtures/charts/README.md), (lat, lon).
LAND_PTS = [(38.72, -76.55), (38.75, -76.57)]
DEPTHS = [((38.76, -76.45), 10.9), ((38.70, -76.40), 5.4), ((38.70, -76.52), 0.0)]
OBSTRUCTION = (38.7032611, -76.3724139)       # VALSOU 1.9 m in a 3.6 m area
DANGEROUS_WRECK = (38.786615, -76.5087756)    # CATWRK 2, depth unknown
UPDATE3_WRECK = (38.8209314, -76.4231774)     # added by US4MD81M.003, VALSOU 11.9 m


def test_missing_extra_is_a_clear_error(monkeypatch):
    real = chart_spec.importlib.util.find_spec
    monkeypatch.setattr(chart_spec.importlib.util, "find_spec", lambda m: None if m == "rasterio" else real(m))
    assert not chart_spec.charts_available()
    with pytest.raises(ChartError, match=r"rasterio.*asv-autonomy\[charts\]"):
        chart_spec.require_chart_libs()


def test_area_around_start_and_goal_fits_the_cell_budget():
    spec = ChartSpec((SourceSpec("x.000"),))
    harbour = area_around([(38.70, -76.50), (38.71, -76.49)], spec)
    coastal = area_around([(38.65, -76.50), (38.80, -76.35)], spec)
    for a in (harbour, coastal):
        ny, nx = a.shape
        assert ny * nx <= spec.max_cells
        # start and goal inside, with the margin on every side
        for lat, lon in ((38.70, -76.50), (38.71, -76.49)) if a is harbour else ((38.65, -76.50), (38.80, -76.35)):
            e, n = a.datum.to_enu(lat, lon)
            assert a.bounds.east_min_m + 299 < e < a.bounds.east_max_m - 299
            assert a.bounds.north_min_m + 299 < n < a.bounds.north_max_m - 299
    assert harbour.resolution_m < coastal.resolution_m
    with pytest.raises(ChartError, match="million cells"):
        area_around([(38.65, -76.50), (38.80, -76.35)], ChartSpec((SourceSpec("x.000"),), resolution_m=0.5))


@pytest.fixture(scope="module")
def bay(tmp_path_factory):
    """The ENC on a 20 m grid over lat 38.69..38.80, lon -76.72..-76.36 (west of the cell's coverage too)."""
    from asv_autonomy.geo import Datum
    from asv_autonomy.world.charts.raster import build_chart_area, chart_bounds_enu
    from asv_autonomy.world.charts.spec import ChartArea

    if not chart_spec.charts_available():
        pytest.skip("the charts extra is not installed (pip install 'asv-autonomy[charts]')")
    d = Datum(38.745, -76.46)
    area = ChartArea(d, chart_bounds_enu(d, 38.69, -76.72, 38.80, -76.36), 20.0)
    cache = tmp_path_factory.mktemp("chart-cache")
    enc = build_chart_area(ChartSpec((SourceSpec(str(CELL)),), cache_dir=str(cache)), area, 0.5)
    return area, enc, cache


def _at(build, lat, lon):
    e, n = build.area.datum.to_enu(lat, lon)
    ch = build.chart
    return bool(ch.is_land(e, n)), float(ch.depth_at(e, n)), float(ch.clearance_at(e, n)), build.source_at(e, n)


@needs_charts
def test_gdal_wheel_reads_s57_and_applies_updates():
    import pyogrio

    assert "S57" in pyogrio.list_drivers()
    path = f"/vsizip/{CELL.resolve()}/ENC_ROOT/US4MD81M/US4MD81M.000"
    assert pyogrio.read_info(path, layer="WRECKS", UPDATES="IGNORE")["features"] == 110
    assert pyogrio.read_info(path, layer="WRECKS", UPDATES="APPLY")["features"] == 111

    from asv_autonomy.world.charts.sources import expand_source, read_source

    (entry,) = expand_source(SourceSpec(str(CELL)))
    lat, lon = UPDATE3_WRECK
    cell = read_source(entry, 10.0, bbox=(lon - 0.01, lat - 0.01, lon + 0.01, lat + 0.01))
    assert "ENC 1:80000" in cell.description and "edition 31 update 3" in cell.description
    near = [h for h in cell.hazards if h.what == "WRECKS" and h.geometry.distance(
        __import__("shapely").Point(lon, lat)) < 1e-6]
    assert len(near) == 1 and near[0].depth_m == pytest.approx(11.9)


@needs_charts
def test_known_land_and_depths_from_the_enc(bay):
    _, enc, _ = bay
    for lat, lon in LAND_PTS:
        land, depth, clear, src = _at(enc, lat, lon)
        assert land and clear == 0.0 and src.endswith("US4MD81M.000")
    for (lat, lon), drval1 in DEPTHS:
        land, depth, clear, _ = _at(enc, lat, lon)
        assert not land and depth == pytest.approx(drval1)
        assert (clear > 0.0) == (drval1 >= 0.5)
    assert "edition 31 update 3" in enc.chart.sources[0]


@needs_charts
def test_hazards_are_shallow_or_not_navigable(bay):
    _, enc, _ = bay
    land, depth, clear, _ = _at(enc, *OBSTRUCTION)
    assert not land and depth == pytest.approx(1.9)        # VALSOU lowers the 3.6 m area
    e, n = enc.area.datum.to_enu(*OBSTRUCTION)
    ring = np.linspace(0, 2 * np.pi, 16, endpoint=False)
    around = enc.chart.depth_at(e + 80.0 * np.sin(ring), n + 80.0 * np.cos(ring))
    assert around.max() == pytest.approx(3.6)              # the area's DRVAL1, a little way off
    land, depth, clear, _ = _at(enc, *DANGEROUS_WRECK)
    assert not land and clear == 0.0                       # unknown depth, dangerous: not navigable


@needs_charts
def test_outside_the_cell_is_not_navigable_and_merge_prefers_the_larger_scale(bay):
    from asv_autonomy.world.charts.raster import build_chart_area

    area, enc, cache = bay
    land, depth, clear, src = _at(enc, 38.75, -76.70)      # west of the cell's coverage
    assert src is None and not land and clear == 0.0
    both = build_chart_area(ChartSpec((SourceSpec(str(NE_LAND)), SourceSpec(str(CELL))), cache_dir=str(cache)),
                            area, 0.5)
    ne = build_chart_area(ChartSpec((SourceSpec(str(NE_LAND)),), cache_dir=str(cache)), area, 0.5)
    land, _, _, src = _at(both, 38.75, -76.70)
    assert land and src == NE_LAND.name                    # the coarse land fills where the cell has no data
    in_cell = both.winner == both.labels.index("US4MD81M.zip:US4MD81M.000")
    assert in_cell.any() and (both.winner == both.labels.index(NE_LAND.name)).any()
    # Where the cell has data its land and depths win, whatever the 1:10m polygons say.
    assert np.array_equal(both.chart.land[in_cell], enc.chart.land[in_cell])
    assert np.array_equal(both.chart.depth_m[in_cell], enc.chart.depth_m[in_cell])
    disagree = in_cell & ne.chart.land & ~enc.chart.land
    assert disagree.sum() > 100                            # the coarse coastline is wrong there ...
    assert not both.chart.land[disagree].any()             # ... and is not used


@needs_charts
def test_vector_file_in_another_crs_is_reprojected(bay, tmp_path):
    import pyogrio
    import shapely
    from pyproj import Transformer
    from pyogrio.raw import read, write

    from asv_autonomy.world.charts.raster import build_chart_area

    area, _, cache = bay
    meta, _, geom, fields = read(str(NE_LAND))
    tr = Transformer.from_crs(4326, 32618, always_xy=True)
    utm = [shapely.transform(shapely.from_wkb(g), lambda xy: np.column_stack(tr.transform(xy[:, 0], xy[:, 1])))
           for g in geom]
    out = tmp_path / "land_utm18n.gpkg"
    write(str(out), geometry=np.array(shapely.to_wkb(utm)), field_data=list(fields), fields=list(meta["fields"]),
          crs="EPSG:32618", geometry_type="MultiPolygon", driver="GPKG", promote_to_multi=True)
    assert "32618" in pyogrio.read_info(str(out))["crs"]
    a = build_chart_area(ChartSpec((SourceSpec(str(NE_LAND)),), use_cache=False), area, 0.5).chart.land
    b = build_chart_area(ChartSpec((SourceSpec(str(out)),), use_cache=False), area, 0.5).chart.land
    assert a.any() and not a.all()
    assert np.mean(a == b) > 0.999                         # the same land, to a cell at the edges


@needs_charts
def test_cache_is_keyed_by_content(tmp_path):
    from asv_autonomy.world.charts.raster import build_chart_area

    src = tmp_path / "land.geojson"
    shutil.copy(NE_LAND, src)
    spec = ChartSpec((SourceSpec(str(src)),), resolution_m=50.0, cache_dir=str(tmp_path / "cache"))
    area = area_around([(38.70, -76.50), (38.76, -76.45)], spec)
    first = build_chart_area(spec, area, 0.5)
    again = build_chart_area(spec, area, 0.5)
    assert not first.cached and again.cached
    assert np.array_equal(first.chart.land, again.chart.land) and np.array_equal(first.chart.clearance_m,
                                                                                  again.chart.clearance_m)
    doc = json.loads(src.read_text())
    lat, lon = 38.745, -76.43                                # open water: an invented island there
    doc["features"].append({"type": "Feature", "properties": {}, "geometry": {"type": "Polygon", "coordinates": [[
        [lon - 0.01, lat - 0.01], [lon + 0.01, lat - 0.01], [lon + 0.01, lat + 0.01], [lon - 0.01, lat + 0.01],
        [lon - 0.01, lat - 0.01]]]}})
    src.write_text(json.dumps(doc))
    changed = build_chart_area(spec, area, 0.5)
    assert not changed.cached
    e, n = area.datum.to_enu(lat, lon)
    assert bool(changed.chart.is_land(e, n)) and not bool(first.chart.is_land(e, n))


@needs_charts
def test_bad_charts_get_messages_naming_the_file(bay, tmp_path):
    from asv_autonomy.scenario import scenario_on_charts
    from asv_autonomy.world.snapshot import OwnShipLimits

    area, _, cache = bay
    spec = ChartSpec((SourceSpec(str(CELL)),), resolution_m=area.resolution_m, cache_dir=str(cache))
    go = (38.76, -76.45)

    def on_bay(start, goal, **kw):              # the fixture's grid: rasterised once, from the cache after
        return scenario_on_charts(spec, start, goal, datum=area.datum, bounds=area.bounds, **kw)

    with pytest.raises(ChartError, match="nope.000: no such chart file"):
        scenario_on_charts(ChartSpec((SourceSpec(str(tmp_path / "nope.000")),)), (38.70, -76.50), go)
    bad = tmp_path / "US5XX01M.000"
    bad.write_bytes(b"\x00not an ISO 8211 file" * 100)
    with pytest.raises(ChartError, match="US5XX01M.000"):
        scenario_on_charts(ChartSpec((SourceSpec(str(bad)),)), (38.70, -76.50), go)
    with pytest.raises(ChartError, match=r"start .* not covered .*US4MD81M.000 covers lat"):
        on_bay((38.75, -76.70), go)
    with pytest.raises(ChartError, match=r"start .* on land in US4MD81M.zip:US4MD81M.000"):
        on_bay(LAND_PTS[0], go)
    with pytest.raises(ChartError, match=r"goal .* 5.4 m deep .* shallower than the draught 6 m"):
        on_bay((38.76, -76.45), (38.70, -76.40), limits=OwnShipLimits(draught_m=6.0))
    import shapely
    from pyogrio.raw import write

    square = np.array(shapely.to_wkb([shapely.box(100.0, 100.0, 400.0, 300.0)]))
    local = tmp_path / "harbour_grid.gpkg"        # an engineering CRS: no way to WGS84
    write(str(local), geometry=square, field_data=[], fields=[], crs='LOCAL_CS["harbour grid",UNIT["metre",1]]',
          geometry_type="Polygon", driver="GPKG")
    with pytest.raises(ChartError, match=r"harbour_grid.gpkg.*unsupported coordinate reference system"):
        scenario_on_charts(ChartSpec((SourceSpec(str(local)),), use_cache=False), (38.70, -76.50), go)
    bare = tmp_path / "no_prj.shp"                 # metres, and no .prj to say which
    write(str(bare), geometry=np.array(shapely.to_wkb([shapely.box(360000.0, 4280000.0, 361000.0, 4281000.0)])),
          field_data=[], fields=[], geometry_type="Polygon", driver="ESRI Shapefile", crs="EPSG:32618")
    bare.with_suffix(".prj").unlink(missing_ok=True)
    with pytest.raises(ChartError, match=r"no_prj.shp.*no coordinate reference system"):
        scenario_on_charts(ChartSpec((SourceSpec(str(bare)),), use_cache=False), (38.70, -76.50), go)


@needs_charts
def test_plan_between_real_points_stays_in_deep_enough_water(bay):
    """The whole pipeline on the ENC; the path checked against the cell's own polygons."""
    import shapely
    from pyogrio.raw import read

    from asv_autonomy.planning.pipeline import plan
    from asv_autonomy.planning.settings import PlannerSettings
    from asv_autonomy.risk.model import load_risk_model
    from asv_autonomy.scenario import scenario_on_charts
    from asv_autonomy.world.snapshot import OwnShipLimits

    area, _, cache = bay
    draught = 1.0
    sc = scenario_on_charts(ChartSpec((SourceSpec(str(CELL)),), resolution_m=area.resolution_m, cache_dir=str(cache)),
                            (38.70, -76.50), (38.76, -76.45), heading_deg=90.0, limits=OwnShipLimits(draught_m=draught),
                            datum=area.datum, bounds=area.bounds)
    p = plan(sc.snapshot(0.0), PlannerSettings.from_dict(sc.planner), load_risk_model(), seed=0)
    tr = p.trajectory
    assert np.hypot(tr.east_m[-1] - sc.goal.east_m, tr.north_m[-1] - sc.goal.north_m) <= sc.goal.radius_m + 1e-6
    clear = sc.chart.clearance_at(tr.east_m, tr.north_m)
    assert clear.min() >= sc.limits.land_clearance_m
    lat, lon = sc.datum.to_wgs84(tr.east_m, tr.north_m)
    cell = f"/vsizip/{CELL.resolve()}/ENC_ROOT/US4MD81M/US4MD81M.000"
    _, _, g, _ = read(cell, layer="LNDARE")
    land = shapely.union_all([x for x in shapely.from_wkb(g) if x.geom_type == "Polygon"])
    meta, _, g, f = read(cell, layer="DEPARE")
    shoal = shapely.union_all([x for x, d in zip(shapely.from_wkb(g), f[list(meta["fields"]).index("DRVAL1")])
                               if d < draught])
    pts = shapely.points(lon, lat)
    assert not shapely.intersects(pts, land).any()
    assert not shapely.intersects(pts, shoal).any()


@needs_charts
def test_scenario_file_and_cli_on_the_chart(tmp_path, capsys):
    toml = tmp_path / "bay.toml"
    shutil.copy(CELL, tmp_path / CELL.name)
    toml.write_text(f"""
[scenario]
name = "bay"
[chart]
sources = ["{CELL.name}"]
resolution_m = 25
cache_dir = "{tmp_path / 'cache'}"
[start]
lat_deg = 38.70
lon_deg = -76.50
[goal]
lat_deg = 38.76
lon_deg = -76.45
[ownship]
draught_m = 1.0
[[targets]]
id = "tug"
lat_deg = 38.73
lon_deg = -76.47
course_deg = 270
speed_mps = 2.0
""")
    from asv_autonomy.scenario import load_scenario

    sc = load_scenario(toml)
    assert sc.chart.resolution_m == 25 and sc.chart.sources and sc.targets[0].track_id == "tug"
    e, n = sc.datum.to_enu(38.73, -76.47)
    assert sc.targets[0].east_m == pytest.approx(e) and sc.targets[0].north_m == pytest.approx(n)
    from asv_autonomy_tools.cli import main

    out = tmp_path / "out"
    cli = ["plan", "--chart", str(tmp_path / CELL.name), "--goal", "38.76,-76.45", "--draught", "1", "--resolution",
           "25", "--chart-cache", str(tmp_path / "cache"), "--no-png", "--out", str(out)]
    assert main(cli + ["--start", "38.70,-76.50,90"]) == 0
    said = capsys.readouterr().out
    assert "from the cache" in said and "edition 31 update 3" in said      # the TOML scene's raster
    doc = json.loads((out / "plan.json").read_text())
    assert doc["waypoints"][0]["lat_deg"] == pytest.approx(38.70, abs=1e-4)
    gj = json.loads((out / "plan.geojson").read_text())
    assert any(f["properties"].get("kind") == "land" for f in gj["features"])
    assert main(cli + ["--start", "38.72,-76.55"]) == 2
    err = capsys.readouterr().err
    assert "on land in US4MD81M.zip:US4MD81M.000" in err and "Traceback" not in err
    assert main(["plan", "--chart", str(tmp_path / "gone.000"), "--start", "38.7,-76.5", "--goal", "38.76,-76.45"]) == 2
    assert "gone.000: no such chart file" in capsys.readouterr().err


@needs_charts
def test_node_config_chart_section(tmp_path, capsys, caplog):
    """`[chart]` in the node's config puts its scenario on chart files; `run --check-config` builds it."""
    from asv_autonomy_tools.cli import main
    from asv_autonomy.node.config import ConfigError, load_config
    from asv_autonomy.scenario import load_scenario

    shutil.copy(CELL, tmp_path / CELL.name)
    (tmp_path / "bay.toml").write_text("""
[datum]
lat_deg = 38.73
lon_deg = -76.475
[start]
east_m = -2170.0
north_m = -3330.0
[goal]
east_m = 2170.0
north_m = 3330.0
[ownship]
draught_m = 1.0
""")
    cfg_file = tmp_path / "node.toml"
    cfg_file.write_text(f"""
[node]
scenario = "{tmp_path / 'bay.toml'}"
[chart]
sources = ["{CELL.name}"]
resolution_m = 25
cache_dir = "{tmp_path / 'cache'}"
""")
    cfg = load_config(cfg_file)
    assert cfg.chart.sources[0].path == str(tmp_path / CELL.name) and cfg.chart.resolution_m == 25
    sc = load_scenario(cfg.scenario, cfg.chart)
    assert sc.chart.sources and sc.datum.lat_deg == 38.73 and sc.chart.resolution_m == 25
    assert main(["run", "--config", str(cfg_file), "--check-config"]) == 0
    assert "ok" in capsys.readouterr().out
    cfg_file.write_text(f'[node]\nscenario = "harbour"\n[chart]\nsources = ["{CELL.name}"]\nresolution_m = 25\n'
                        f'cache_dir = "{tmp_path / "cache"}"\n')
    assert main(["run", "--config", str(cfg_file), "--check-config"]) == 2    # Trondheim is not in the bay
    assert "harbour.toml: start 63.44" in caplog.text and "not covered by any chart" in caplog.text
    cfg_file.write_text('[chart]\nsources = []\n')
    with pytest.raises(ConfigError, match=r"chart.sources: expected a list of chart files"):
        load_config(cfg_file)


@needs_charts
def test_plot_draws_a_chart_file(tmp_path, capsys):
    from asv_autonomy_tools.cli import main

    prefix = tmp_path / "land"
    assert main(["plot", str(NE_LAND), "--resolution", "250", "--no-chart-cache", "--out", str(prefix)]) == 0
    assert prefix.with_suffix(".png").stat().st_size > 10_000 and prefix.with_suffix(".svg").exists()
    assert main(["plot", str(tmp_path / "missing.geojson"), "--out", str(prefix)]) == 2
    assert "missing.geojson: no such chart file" in capsys.readouterr().err
