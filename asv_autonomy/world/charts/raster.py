"""Rasterise chart features around a datum into a :class:`Chart`, with a disk cache.

Sources are layered by scale: the largest scale (smallest 1:N) claims the cells its
coverage holds, the next fills the cells still unclaimed, and so on - an ECDIS shows the
best-scale cell where cells overlap, and so does this.  Within one source:

* land (LNDARE, shoreline constructions, structures; a vector file's land polygons) and
  coastline lines are land; point and line land is burnt into the cells it touches,
* depth = the depth area's DRVAL1 (its shoalest depth), lowered by shoaler soundings and
  contours in the cell, and by hazards (VALSOU) within their radius; a hazard of unknown
  depth that is dangerous, or that dries, makes its cells not navigable (depth NaN -> 0),
* unsurveyed areas, cells in the coverage with no depth area, and cells no source covers have
  no depth: not navigable.  Charted depth + ``tide_m`` is the depth the planner uses.

rasterio (GDAL's rasteriser) burns the polygons by cell centre, lines and points into every
cell they touch.
"""

from __future__ import annotations

import hashlib
import json
import logging
import math
import os
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from asv_autonomy.geo import Datum
from asv_autonomy.world.chart import Bounds, Chart, DepthArea, Polygon, chart_from_rasters
from asv_autonomy.world.charts.spec import ChartArea, ChartError, ChartSpec, require_chart_libs
from asv_autonomy.world.charts.sources import SourceFeatures, expand_source, read_source

log = logging.getLogger(__name__)

CACHE_VERSION = 3
MAX_DRAWN_POLYGONS = 400        # land / shallow outlines kept for drawing (monitor, figures, GeoJSON)


def default_cache_dir() -> Path:
    env = os.environ.get("ASV_AUTONOMY_CACHE")
    return Path(env) / "charts" if env else Path.home() / ".cache" / "asv-autonomy" / "charts"


@dataclass(frozen=True, eq=False)
class ChartBuild:
    """A rasterised chart and what a message about a point in it needs."""

    chart: Chart
    area: ChartArea
    winner: np.ndarray              # int16 per cell: index into ``labels`` of the source that won it, -1 none
    labels: tuple[str, ...]
    coverage_text: tuple[str, ...]  # per source: "lat a..b, lon c..d"
    cached: bool
    load_s: float
    scales: tuple[int, ...] = ()    # per source: ENC compilation scale, 0 for a vector file without one

    def notes(self) -> list[str]:
        """What a mariner should know about this chart: which file speaks for how much of the
        area, and where the grid is finer than a cell's accuracy (ECDIS's overscale)."""
        n = self.winner.size
        out = []
        for k, label in enumerate(self.labels):
            share = float(np.count_nonzero(self.winner == k)) / n
            if share > 0:
                out.append(f"{label}: {100 * share:.0f} % of the area")
        none = float(np.count_nonzero(self.winner < 0)) / n
        if none > 0:
            out.append(f"no chart: {100 * none:.0f} % of the area (not navigable)")
        for label, scale in zip(self.labels, self.scales):
            acc = 0.0002 * scale
            if scale and acc > 2.0 * self.area.resolution_m and np.any(self.winner == self.labels.index(label)):
                out.append(f"{label} is 1:{scale}: its positions are good to ~{acc:.0f} m, the {self.area.resolution_m:g} m "
                           f"grid does not make them better (overscale)")
        return out

    def source_at(self, east_m: float, north_m: float) -> str | None:
        row, col, inside = self.chart.index(east_m, north_m)
        if not bool(inside):
            return None
        k = int(self.winner[int(row), int(col)])
        return self.labels[k] if k >= 0 else None


# --------------------------------------------------------------------------- geometry helpers
def _enu_transformer(datum: Datum):
    def fn(xy):
        e, n = datum.to_enu(xy[:, 1], xy[:, 0])
        return np.column_stack([np.atleast_1d(e), np.atleast_1d(n)])
    return fn


def _burn(shapes, shape, transform, *, fill=0, dtype="uint8", all_touched=False, out=None):
    from rasterio import features

    shapes = [(g, v) for g, v in shapes if g is not None and not g.is_empty]
    if out is None:
        out = np.full(shape, fill, dtype=dtype)
    if shapes:
        features.rasterize(shapes, out=out, transform=transform, all_touched=all_touched)
    return out


def _mask(geoms, shape, transform, all_touched=False):
    return _burn([(g, 1) for g in geoms], shape, transform, all_touched=all_touched).astype(bool)


def _hazard_radius_m(src: SourceFeatures, spec: ChartSpec, resolution_m: float) -> float:
    if spec.hazard_radius_m is not None:
        return float(spec.hazard_radius_m)
    # 0.2 mm at the compilation scale: the plotting accuracy of a charted position.
    scale = src.scale if src.kind == "enc" else 25_000
    return max(5.0, 0.0002 * scale, 0.5 * resolution_m)


def _source_rasters(src: SourceFeatures, area: ChartArea, spec: ChartSpec):
    """(coverage, land, depth) of one source on the area's grid; depth NaN = not navigable / no data."""
    import shapely
    from affine import Affine

    ny, nx = area.shape
    b, res = area.bounds, area.resolution_m
    # Row 0 is the southern edge: a south-up geotransform.
    tf = Affine(res, 0.0, b.east_min_m, 0.0, res, b.north_min_m)
    to_enu = _enu_transformer(area.datum)
    frame = shapely.box(b.east_min_m - 2 * res, b.north_min_m - 2 * res, b.east_max_m + 2 * res, b.north_max_m + 2 * res)

    def local(g):
        return shapely.intersection(shapely.transform(g, to_enu), frame)

    if src.coverage is None:
        cov = np.ones((ny, nx), dtype=bool)
    else:
        cov = _mask([local(src.coverage)], (ny, nx), tf)
    if not cov.any():
        return cov, None, None

    land_geoms = [local(g) for g in src.land]
    land = _mask([g for g in land_geoms if g.geom_type.endswith("Polygon")], (ny, nx), tf)
    land |= _mask([g for g in land_geoms if not g.geom_type.endswith("Polygon")]
                  + [local(g) for g in src.coastline], (ny, nx), tf, all_touched=True)

    depth = np.full((ny, nx), np.nan)
    if src.default_depth_m is not None:
        depth[:] = float(src.default_depth_m)
    areas = [(local(g), d) for g, d in src.depth_areas]
    if areas:
        # NaN depths (unsurveyed) are burnt as a sentinel, then turned back into NaN.
        vals = np.array([d for _, d in areas], dtype=float)
        sentinel = -9999.0
        burnt = _burn([(g, sentinel if math.isnan(d) else d) for (g, _), d in zip(areas, vals)], (ny, nx), tf,
                      fill=np.nan, dtype="float64")
        hit = ~np.isnan(burnt)
        depth[hit] = burnt[hit]
        depth[depth == sentinel] = np.nan

    # Spot depths, contours and hazards only ever make water shallower: burn them deepest first
    # so that, where several fall in a cell, the shoalest is written last, then take the minimum.
    shoal = []
    if len(src.soundings):
        for lon, lat, d in src.soundings:
            shoal.append((shapely.Point(*to_enu(np.array([[lon, lat]]))[0]), float(d)))
    shoal += [(local(g), float(d)) for g, d in src.contours]
    radius = _hazard_radius_m(src, spec, res)
    blocked_geoms = []
    for hz in src.hazards:
        g = local(hz.geometry)
        if g.is_empty:
            continue
        if not g.geom_type.endswith("Polygon"):
            g = shapely.buffer(g, radius)
        if math.isnan(hz.depth_m):
            blocked_geoms.append(g)
        else:
            shoal.append((g, float(hz.depth_m)))
    if shoal:
        shoal.sort(key=lambda s: -s[1])
        low = _burn(shoal, (ny, nx), tf, fill=np.inf, dtype="float64", all_touched=True)
        # Only where there is water already: a sounding on a cell with no depth area makes no water.
        depth = np.where(np.isfinite(low) & (low < depth), low, depth)
    if blocked_geoms:
        depth[_mask(blocked_geoms, (ny, nx), tf, all_touched=True)] = np.nan
    return cov, land, depth


def _outlines(mask: np.ndarray, area: ChartArea, limit: int) -> list[tuple[float, list]]:
    """(area m^2, exterior ring in ENU) of the mask's polygons, largest first, simplified to a cell."""
    import shapely
    from affine import Affine
    from rasterio import features

    if not mask.any():
        return []
    b, res = area.bounds, area.resolution_m
    tf = Affine(res, 0.0, b.east_min_m, 0.0, res, b.north_min_m)
    out = []
    for geom, _ in features.shapes(mask.astype(np.uint8), mask=mask, transform=tf, connectivity=8):
        poly = shapely.geometry.shape(geom).simplify(res, preserve_topology=False)
        if poly.is_empty or poly.area < 4 * res * res:
            continue
        for p in getattr(poly, "geoms", [poly]):
            ring = [(round(float(x), 2), round(float(y), 2)) for x, y in p.exterior.coords[:-1]]
            if len(ring) >= 3:
                out.append((p.area, ring))
    out.sort(key=lambda a: -a[0])
    return out[:limit]


# --------------------------------------------------------------------------- entry point
def _cache_key(entries, spec: ChartSpec, area: ChartArea) -> str:
    """Of the files' content, the grid and the settings that change the rasters (not the draught:
    clearance is derived on load, so boats of any draught share an entry)."""
    doc = {"v": CACHE_VERSION, "sources": [[e[3], e[2].scale] for e in entries],
           "datum": [area.datum.lat_deg, area.datum.lon_deg],
           "bounds": [area.bounds.east_min_m, area.bounds.east_max_m, area.bounds.north_min_m, area.bounds.north_max_m],
           "res": area.resolution_m, "default_depth": spec.default_depth_m, "tide": spec.tide_m,
           "hazard_r": spec.hazard_radius_m}
    return hashlib.sha256(json.dumps(doc, sort_keys=True).encode()).hexdigest()[:32]


def _wgs84_bbox(area: ChartArea) -> tuple[float, float, float, float]:
    b = area.bounds
    lat, lon = area.datum.to_wgs84(np.array([b.east_min_m, b.east_max_m, b.east_min_m, b.east_max_m]),
                                   np.array([b.north_min_m, b.north_min_m, b.north_max_m, b.north_max_m]))
    return (float(np.min(lon)), float(np.min(lat)), float(np.max(lon)), float(np.max(lat)))


def build_chart_area(spec: ChartSpec, area: ChartArea, draught_m: float) -> ChartBuild:
    """Load the spec's sources and rasterise them on ``area`` (from the cache when the files,
    the area and the settings are the same)."""
    require_chart_libs()
    t0 = time.perf_counter()
    entries = [e for s in spec.sources for e in expand_source(s)]
    key = _cache_key(entries, spec, area)
    cache_file = Path(spec.cache_dir) / f"{key}.npz" if spec.cache_dir else default_cache_dir() / f"{key}.npz"
    if spec.use_cache and cache_file.exists():
        try:
            return _from_cache(cache_file, area, draught_m, t0)
        except (OSError, ValueError, KeyError) as exc:
            log.warning("chart cache %s unreadable (%s): rebuilding", cache_file, exc)

    bbox = _wgs84_bbox(area)
    sources = [read_source(e, spec.default_depth_m, bbox=bbox) for e in entries]
    # Largest scale first; an ENC before a vector file of the same scale; then as given.
    order = sorted(range(len(sources)), key=lambda i: (sources[i].scale, sources[i].kind != "enc", i))
    ny, nx = area.shape
    land = np.zeros((ny, nx), dtype=bool)
    depth = np.full((ny, nx), np.nan)
    winner = np.full((ny, nx), -1, dtype=np.int16)
    claimed = np.zeros((ny, nx), dtype=bool)
    for i in order:
        cov, l, d = _source_rasters(sources[i], area, spec)
        if l is None:
            continue
        take = cov & ~claimed
        land[take] = l[take]
        depth[take] = d[take]
        winner[take] = i
        claimed |= cov
    water = ~land & np.isfinite(depth)
    depth[water] += spec.tide_m
    labels = tuple(s.label for s in sources)
    cov_text = tuple(_coverage_text(s) for s in sources)
    descriptions = tuple(s.description for s in sources)
    scales = tuple(s.scale if s.kind == "enc" or s.scale < 10_000_000 else 0 for s in sources)
    land_out = _outlines(land, area, MAX_DRAWN_POLYGONS)
    if spec.use_cache:
        try:
            cache_file.parent.mkdir(parents=True, exist_ok=True)
            tmp = cache_file.with_suffix(".tmp.npz")
            np.savez_compressed(tmp, land=land, depth=depth.astype(np.float32), winner=winner,
                                meta=np.array(json.dumps({"labels": labels, "coverage": cov_text,
                                                          "descriptions": descriptions, "land": land_out,
                                                          "scales": scales})))
            os.replace(tmp, cache_file)
        except OSError as exc:
            log.warning("chart cache %s not written: %s", cache_file, exc)
    chart = _chart(area, land, depth, winner, draught_m, land_out, descriptions)
    return ChartBuild(chart, area, winner, labels, cov_text, False, time.perf_counter() - t0, scales)


def _chart(area, land, depth, winner, draught_m, land_out, descriptions) -> Chart:
    shallow_out = _outlines(~land & ~(depth >= draught_m) & (winner >= 0), area, MAX_DRAWN_POLYGONS)
    return chart_from_rasters(
        area.bounds, area.resolution_m, land, depth, draught_m=draught_m,
        land_polygons=tuple(Polygon(f"land {k}", tuple(map(tuple, ring))) for k, (_, ring) in enumerate(land_out)),
        depth_areas=tuple(DepthArea(f"shallower than {draught_m:g} m {k}", 0.0, tuple(map(tuple, ring)))
                          for k, (_, ring) in enumerate(shallow_out)),
        default_depth_m=0.0, sources=tuple(descriptions))


def _from_cache(path: Path, area: ChartArea, draught_m: float, t0: float) -> ChartBuild:
    with np.load(path, allow_pickle=False) as z:
        land = z["land"]
        depth = z["depth"].astype(float)
        winner = z["winner"]
        meta = json.loads(str(z["meta"]))
    if land.shape != area.shape:
        raise ValueError(f"cached grid {land.shape} is not the area's {area.shape}")
    chart = _chart(area, land, depth, winner, draught_m, meta["land"], meta["descriptions"])
    return ChartBuild(chart, area, winner, tuple(meta["labels"]), tuple(meta["coverage"]), True,
                      time.perf_counter() - t0, tuple(meta.get("scales", ())))


def _coverage_text(src: SourceFeatures) -> str:
    if src.coverage is None:
        return "everywhere"
    x0, y0, x1, y1 = src.coverage.bounds
    return f"lat {y0:.4f}..{y1:.4f}, lon {x0:.4f}..{x1:.4f}"


def check_point(build: ChartBuild, what: str, lat_deg: float, lon_deg: float, draught_m: float) -> None:
    """A ChartError naming the file when ``what`` (start / goal) cannot be sailed from or to."""
    e, n = build.area.datum.to_enu(lat_deg, lon_deg)
    ch = build.chart
    where = f"{what} {lat_deg:.6f},{lon_deg:.6f}"
    if not bool(ch.bounds.contains(e, n)):
        raise ChartError(f"{where} is outside the chart area ({build.area.how})")
    src = build.source_at(e, n)
    if src is None:
        covers = "; ".join(f"{lab} covers {c}" for lab, c in zip(build.labels, build.coverage_text))
        raise ChartError(f"{where} is not covered by any chart given ({covers})")
    if bool(ch.is_land(e, n)):
        raise ChartError(f"{where} is on land in {src}")
    d = float(ch.depth_at(e, n))
    if float(ch.clearance_at(e, n)) <= 0.0:
        if d <= 0.0:
            raise ChartError(f"{where} is in water not navigable in {src}: charted depth 0 m or none (a depth "
                             f"area from 0 m, drying, a hazard, unsurveyed, or no depth area)")
        raise ChartError(f"{where} is in water {d:.1f} m deep in {src}, shallower than the draught {draught_m:g} m")


def chart_bounds_enu(datum: Datum, lat_min, lon_min, lat_max, lon_max) -> Bounds:
    e, n = datum.to_enu(np.array([lat_min, lat_max, lat_min, lat_max]), np.array([lon_min, lon_min, lon_max, lon_max]))
    return Bounds(float(np.min(e)), float(np.max(e)), float(np.min(n)), float(np.max(n)))


def whole_chart_area(spec: ChartSpec) -> ChartArea:
    """The grid over everything the sources cover (``asv-autonomy plot CELL.000``): the union of
    the cells' coverage, or a vector file's extent."""
    import shapely

    from asv_autonomy.world.charts.spec import area_around

    require_chart_libs()
    boxes = []
    for entry in (e for s in spec.sources for e in expand_source(s)):
        src = read_source(entry, spec.default_depth_m)
        if src.coverage is not None:
            boxes.append(src.coverage.bounds)
        else:
            geoms = src.land + src.coastline + [g for g, _ in src.depth_areas]
            if geoms:
                boxes.append(shapely.union_all(geoms).bounds)
    if not boxes:
        raise ChartError(f"{', '.join(s.path for s in spec.sources)}: nothing to draw")
    b = np.asarray(boxes)
    return area_around([(float(b[:, 1].min()), float(b[:, 0].min())), (float(b[:, 3].max()), float(b[:, 2].max()))],
                       spec.with_overrides(margin_m=spec.margin_m if spec.margin_m is not None else 0.0))
