"""What chart files to load and which area to rasterise (pure; no GDAL here)."""

from __future__ import annotations

import importlib.util
import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from asv_autonomy.geo import Datum
from asv_autonomy.world.chart import Bounds

EXTRA_HINT = "pip install 'asv-autonomy[charts]'"
CHART_LIBS = ("pyogrio", "shapely", "pyproj", "rasterio")

# Grid resolutions tried, finest first, until the area fits in ChartSpec.max_cells.
RESOLUTION_LADDER_M = (0.5, 1.0, 2.0, 2.5, 5.0, 10.0, 20.0, 25.0, 50.0, 100.0)
# The planner's rasters cost ~45 bytes a cell (land, depth, shore, clearance, 18 int8 risk
# states); 4 million cells is ~180 MB: 2 x 2 km at 1 m, 20 x 20 km at 10 m.
DEFAULT_MAX_CELLS = 4_000_000
HARD_MAX_CELLS = 16_000_000     # the same ceiling a TOML scene has


class ChartError(ValueError):
    """A chart file is missing, unreadable, does not cover the area, or the extra is absent.
    The message names the file and the problem."""


def charts_available() -> bool:
    return all(importlib.util.find_spec(m) is not None for m in CHART_LIBS)


def require_chart_libs() -> None:
    missing = [m for m in CHART_LIBS if importlib.util.find_spec(m) is None]
    if missing:
        raise ChartError(f"reading chart files needs {', '.join(missing)}: install the charts extra: {EXTRA_HINT}")


@dataclass(frozen=True)
class SourceSpec:
    """One chart file: an S-57 cell (``.000``, its updates ``.001``... beside it), a NOAA-style
    ``.zip`` of cells, or a GeoJSON / GeoPackage / shapefile of land and depth polygons.
    ``scale`` (1:N) ranks the source against others where they overlap, the largest scale
    (smallest N) winning; an ENC cell's own compilation scale is used when it is None, a
    vector file without one ranks below every ENC cell."""

    path: str
    scale: int | None = None


@dataclass(frozen=True)
class ChartSpec:
    sources: tuple[SourceSpec, ...]
    resolution_m: float | None = None      # None: the finest of RESOLUTION_LADDER_M within max_cells
    margin_m: float | None = None          # around start and goal; None: max(300 m, 0.3 x their distance)
    max_cells: int = DEFAULT_MAX_CELLS
    default_depth_m: float = 10.0          # water in a vector source without depth areas
    tide_m: float = 0.0                    # height of tide above chart datum (0: charted depths as they are)
    hazard_radius_m: float | None = None   # point hazards; None: 0.2 mm at the cell's scale, >= 5 m
    cache_dir: str | None = None
    use_cache: bool = True

    def with_overrides(self, **kw) -> ChartSpec:
        return replace(self, **{k: v for k, v in kw.items() if v is not None})


def parse_chart_spec(tbl: dict[str, Any], where: str, base_dir: Path | None = None) -> ChartSpec:
    """``{sources = [...], resolution_m, margin_m, default_depth_m, tide_m, hazard_radius_m, cache_dir}``
    from a scenario's or the node config's ``[chart]`` table; paths relative to ``base_dir``."""
    allowed = {"sources", "resolution_m", "margin_m", "max_cells", "default_depth_m", "tide_m", "hazard_radius_m",
               "cache_dir", "cache"}
    extra = sorted(set(tbl) - allowed)
    if extra:
        raise ChartError(f"{where}.{extra[0]}: unknown field (allowed: {', '.join(sorted(allowed))})")
    raw = tbl.get("sources")
    if isinstance(raw, str):
        raw = [raw]
    if not isinstance(raw, list) or not raw:
        raise ChartError(f"{where}.sources: expected a list of chart files (S-57 .000 / .zip, .geojson, .gpkg, .shp)")
    sources = []
    for i, s in enumerate(raw):
        if isinstance(s, str):
            s = {"path": s}
        if not isinstance(s, dict) or not isinstance(s.get("path"), str) or not s["path"].strip():
            raise ChartError(f"{where}.sources[{i}]: expected a path or {{path = '...', scale = N}}, got {s!r}")
        if set(s) - {"path", "scale"}:
            raise ChartError(f"{where}.sources[{i}]: unknown field (allowed: path, scale)")
        scale = s.get("scale")
        if scale is not None and (isinstance(scale, bool) or not isinstance(scale, int) or scale < 1):
            raise ChartError(f"{where}.sources[{i}].scale: expected an integer N of 1:N, got {scale!r}")
        p = Path(s["path"]).expanduser()
        if base_dir is not None and not p.is_absolute():
            p = base_dir / p
        sources.append(SourceSpec(str(p), scale))

    def num(key, lo, lo_open=False, default=None):
        if key not in tbl:
            return default
        v = tbl[key]
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(float(v)) \
                or float(v) < lo or (lo_open and float(v) <= lo):
            raise ChartError(f"{where}.{key}: expected a number {'>' if lo_open else '>='} {lo:g}, got {v!r}")
        return float(v)

    d = ChartSpec(tuple(sources))
    cache = tbl.get("cache", True)
    if not isinstance(cache, bool):
        raise ChartError(f"{where}.cache: expected true or false, got {cache!r}")
    cache_dir = tbl.get("cache_dir")
    if cache_dir is not None and (not isinstance(cache_dir, str) or not cache_dir.strip()):
        raise ChartError(f"{where}.cache_dir: expected a directory path, got {cache_dir!r}")
    max_cells = num("max_cells", 1000, default=d.max_cells)
    return ChartSpec(
        tuple(sources),
        resolution_m=num("resolution_m", 0.1, default=None),
        margin_m=num("margin_m", 0.0, default=None),
        max_cells=int(min(max_cells, HARD_MAX_CELLS)),
        default_depth_m=num("default_depth_m", 0.0, default=d.default_depth_m),
        tide_m=num("tide_m", -20.0, default=0.0),
        hazard_radius_m=num("hazard_radius_m", 0.0, lo_open=True, default=None),
        cache_dir=cache_dir,
        use_cache=cache,
    )


@dataclass(frozen=True)
class ChartArea:
    """The local grid a chart is rasterised on: datum, ENU bounds, resolution."""

    datum: Datum
    bounds: Bounds
    resolution_m: float
    how: str = field(default="", compare=False)   # one line: why these bounds and this resolution

    @property
    def shape(self) -> tuple[int, int]:
        return (max(2, int(math.ceil(self.bounds.height_m / self.resolution_m))),
                max(2, int(math.ceil(self.bounds.width_m / self.resolution_m))))


def area_around(points_ll: list[tuple[float, float]], spec: ChartSpec, datum: Datum | None = None,
                bounds: Bounds | None = None) -> ChartArea:
    """The grid around start and goal (``(lat_deg, lon_deg)``, at least one point).

    Datum: their midpoint (so the tangent-plane error is smallest where the boat sails).
    Bounds: their bounding box plus a margin on every side - ``spec.margin_m`` or
    max(300 m, 0.3 x the start-goal distance), room to go round a headland or an island.
    Resolution: ``spec.resolution_m`` or the finest step of RESOLUTION_LADDER_M that keeps the
    grid within ``spec.max_cells``."""
    lat = [p[0] for p in points_ll]
    lon = [p[1] for p in points_ll]
    if datum is None:
        datum = Datum(0.5 * (min(lat) + max(lat)), 0.5 * (min(lon) + max(lon)))
    e, n = datum.to_enu(lat, lon)
    dist = float(math.hypot(float(max(e) - min(e)), float(max(n) - min(n))))
    margin = spec.margin_m if spec.margin_m is not None else max(300.0, 0.3 * dist)
    if bounds is None:
        bounds = Bounds(float(min(e)) - margin, float(max(e)) + margin, float(min(n)) - margin, float(max(n)) + margin)
        how = f"start/goal box + {margin:.0f} m margin"
    else:
        how = "bounds given"
    cells = bounds.width_m * bounds.height_m
    if spec.resolution_m is not None:
        res = float(spec.resolution_m)
        if cells / res ** 2 > HARD_MAX_CELLS:
            raise ChartError(f"chart resolution {res:g} m gives {cells / res ** 2 / 1e6:.0f} million cells over "
                             f"{bounds.width_m / 1000:.1f} x {bounds.height_m / 1000:.1f} km (at most "
                             f"{HARD_MAX_CELLS / 1e6:.0f} million): use a coarser resolution or a smaller margin")
        how += f", resolution {res:g} m given"
    else:
        res = next((r for r in RESOLUTION_LADDER_M if cells / r ** 2 <= spec.max_cells), RESOLUTION_LADDER_M[-1])
        how += f", resolution {res:g} m (finest within {spec.max_cells / 1e6:g} million cells)"
    return ChartArea(datum, bounds, res, how)
