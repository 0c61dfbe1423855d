"""Nautical chart rasterised onto the planning area.

A :class:`Chart` is built once per scenario from land polygons and depth areas
(ENU metres) and holds read-only rasters on a regular grid:

* ``land``            - True where the cell centre is inside a land polygon.
* ``depth_m``         - charted depth; 0 on land.
* ``shore_distance_m``- Euclidean distance to the nearest land cell (0 on land).
* ``clearance_m``     - distance to the nearest *non-navigable* cell (land, or
  depth below the own ship's draught).  This is what hard validity checks use.

Queries use nearest-cell lookup; the resolution (default 0.5 m) bounds the
error, and hard checks add half a cell diagonal of margin for that reason.
Points outside the bounds are treated as non-navigable.

Hand-drawn TOML scenes come through :func:`build_chart`; electronic navigational
charts and coastline files (``world/charts``) rasterise land and depth themselves and
come through :func:`chart_from_rasters`, so both feed the same structure.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage


@dataclass(frozen=True)
class Bounds:
    east_min_m: float
    east_max_m: float
    north_min_m: float
    north_max_m: float

    def contains(self, east_m, north_m):
        e = np.asarray(east_m)
        n = np.asarray(north_m)
        return (e >= self.east_min_m) & (e <= self.east_max_m) & (n >= self.north_min_m) & (n <= self.north_max_m)

    @property
    def width_m(self) -> float:
        return self.east_max_m - self.east_min_m

    @property
    def height_m(self) -> float:
        return self.north_max_m - self.north_min_m


@dataclass(frozen=True)
class Polygon:
    name: str
    vertices_enu_m: tuple[tuple[float, float], ...]


@dataclass(frozen=True)
class DepthArea:
    name: str
    depth_m: float
    vertices_enu_m: tuple[tuple[float, float], ...]


def _readonly(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class Chart:
    bounds: Bounds
    resolution_m: float
    land_polygons: tuple[Polygon, ...]
    depth_areas: tuple[DepthArea, ...]
    default_depth_m: float
    draught_m: float
    land: np.ndarray
    depth_m: np.ndarray
    shore_distance_m: np.ndarray
    clearance_m: np.ndarray
    # Where the rasters came from (chart files, their editions); empty for a hand-drawn scene.
    # A chart with sources has its depth in the raster only: depth_areas are then just the
    # outlines of the non-navigable water, for drawing.
    sources: tuple[str, ...] = ()

    @property
    def shape(self) -> tuple[int, int]:
        return self.land.shape

    def cell_centres(self) -> tuple[np.ndarray, np.ndarray]:
        """(east_m[nx], north_m[ny]) of the cell centres."""
        ny, nx = self.shape
        east = self.bounds.east_min_m + (np.arange(nx) + 0.5) * self.resolution_m
        north = self.bounds.north_min_m + (np.arange(ny) + 0.5) * self.resolution_m
        return east, north

    def index(self, east_m, north_m):
        """(row, col) of the nearest cell, clipped to the grid, plus an in-bounds mask."""
        e = np.asarray(east_m, dtype=float)
        n = np.asarray(north_m, dtype=float)
        ny, nx = self.shape
        col = np.floor((e - self.bounds.east_min_m) / self.resolution_m).astype(np.int64)
        row = np.floor((n - self.bounds.north_min_m) / self.resolution_m).astype(np.int64)
        inside = (col >= 0) & (col < nx) & (row >= 0) & (row < ny) & np.isfinite(e) & np.isfinite(n)
        return np.clip(row, 0, ny - 1), np.clip(col, 0, nx - 1), inside

    def sample(self, raster: np.ndarray, east_m, north_m, outside=np.nan):
        row, col, inside = self.index(east_m, north_m)
        return np.where(inside, raster[row, col], outside)

    def is_land(self, east_m, north_m):
        return self.sample(self.land, east_m, north_m, outside=True).astype(bool)

    def clearance_at(self, east_m, north_m):
        """Distance to non-navigable water (metres); 0 outside the bounds."""
        return self.sample(self.clearance_m, east_m, north_m, outside=0.0)

    def depth_at(self, east_m, north_m):
        return self.sample(self.depth_m, east_m, north_m, outside=0.0)

    def shore_distance_at(self, east_m, north_m):
        return self.sample(self.shore_distance_m, east_m, north_m, outside=0.0)

    @property
    def lookup_margin_m(self) -> float:
        """Worst-case error of a nearest-cell lookup (half the cell diagonal)."""
        return 0.5 * np.sqrt(2.0) * self.resolution_m


def _rasterise(polygon: tuple[tuple[float, float], ...], east: np.ndarray, north: np.ndarray) -> np.ndarray:
    """True at the grid points (rows ``north``, columns ``east``) inside the closed polygon.

    The even-odd crossings test along +east with the comparisons of matplotlib's
    ``Path.contains_points`` (Haines' crossings-multiply test), so a point on an edge or a vertex
    falls the same way it did when the product rasterised with matplotlib - which is a plotting
    library the product no longer needs.  Only the rows the polygon spans can be inside (a row
    outside them straddles no edge), so only those are tested."""
    inside = np.zeros((north.size, east.size), dtype=bool)
    v = np.asarray(polygon, dtype=float)
    if len(v) < 3:
        return inside
    rows = np.nonzero((north > v[:, 1].min()) & (north <= v[:, 1].max()))[0]
    if rows.size == 0:
        return inside
    tx = east[None, :]
    ty = north[rows][:, None]
    odd = np.zeros((rows.size, east.size), dtype=bool)
    for (x0, y0), (x1, y1) in zip(v, np.roll(v, -1, axis=0)):
        above0 = y0 >= ty
        above1 = y1 >= ty
        crosses = ((y1 - ty) * (x0 - x1) >= (x1 - tx) * (y0 - y1)) == above1
        odd ^= (above0 != above1) & crosses
    inside[rows] = odd
    return inside


def build_chart(
    bounds: Bounds,
    land_polygons: tuple[Polygon, ...] = (),
    depth_areas: tuple[DepthArea, ...] = (),
    *,
    default_depth_m: float = 20.0,
    draught_m: float = 0.5,
    resolution_m: float = 0.5,
) -> Chart:
    """Rasterise the chart.  Pure and deterministic; ~20 ms for a 160 m square at 0.5 m."""
    if resolution_m <= 0:
        raise ValueError("chart resolution_m must be > 0")
    nx = max(2, int(np.ceil(bounds.width_m / resolution_m)))
    ny = max(2, int(np.ceil(bounds.height_m / resolution_m)))
    east = bounds.east_min_m + (np.arange(nx) + 0.5) * resolution_m
    north = bounds.north_min_m + (np.arange(ny) + 0.5) * resolution_m

    land = np.zeros((ny, nx), dtype=bool)
    for poly in land_polygons:
        land |= _rasterise(poly.vertices_enu_m, east, north)

    depth = np.full((ny, nx), float(default_depth_m))
    # Later areas override earlier ones, so a chart can nest a deep basin in a shoal.
    for area in depth_areas:
        depth[_rasterise(area.vertices_enu_m, east, north)] = float(area.depth_m)
    depth[land] = 0.0

    return chart_from_rasters(bounds, resolution_m, land, depth, draught_m=draught_m,
                              land_polygons=tuple(land_polygons), depth_areas=tuple(depth_areas),
                              default_depth_m=default_depth_m)


def chart_from_rasters(
    bounds: Bounds,
    resolution_m: float,
    land: np.ndarray,
    depth_m: np.ndarray,
    *,
    draught_m: float,
    land_polygons: tuple[Polygon, ...] = (),
    depth_areas: tuple[DepthArea, ...] = (),
    default_depth_m: float = 0.0,
    sources: tuple[str, ...] = (),
) -> Chart:
    """A chart from a land mask and a depth raster on the grid of ``bounds`` / ``resolution_m``
    (row 0 = southernmost).  Derives shore distance and clearance the same way for every chart."""
    land = np.array(land, dtype=bool)
    depth = np.array(depth_m, dtype=float)
    if land.shape != depth.shape or land.ndim != 2:
        raise ValueError(f"land {land.shape} and depth {depth.shape} rasters must be the same 2-D shape")
    depth[land] = 0.0
    ny, nx = land.shape
    if land.any():
        shore = ndimage.distance_transform_edt(~land) * resolution_m
    else:
        shore = np.full((ny, nx), np.hypot(bounds.width_m, bounds.height_m))
    blocked = land | ~(depth >= draught_m)      # NaN depth (no data) is blocked too
    # The bounds are a wall too: pad with a ring of blocked cells before the transform.
    padded = np.pad(blocked, 1, constant_values=True)
    clearance = ndimage.distance_transform_edt(~padded)[1:-1, 1:-1] * resolution_m
    # Distance from a cell centre to the edge of the blocked cell, not to its centre.
    clearance = np.maximum(clearance - 0.5 * resolution_m, 0.0)
    clearance[blocked] = 0.0
    depth = np.nan_to_num(depth, nan=0.0)

    return Chart(
        bounds=bounds,
        resolution_m=float(resolution_m),
        land_polygons=tuple(land_polygons),
        depth_areas=tuple(depth_areas),
        default_depth_m=float(default_depth_m),
        draught_m=float(draught_m),
        land=_readonly(land),
        depth_m=_readonly(depth),
        shore_distance_m=_readonly(shore.astype(float)),
        clearance_m=_readonly(clearance.astype(float)),
        sources=tuple(sources),
    )
