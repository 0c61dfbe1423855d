"""Datum and local ENU frame (metres) <-> WGS84 degrees.

The local frame is the azimuthal equidistant projection of the WGS84 ellipsoid centred on
the datum (PROJ ``aeqd`` through pyproj): east_m, north_m.  Distances and bearings from the
datum are geodesic ones (to the nanometre), a small area looks as it does on a tangent plane,
and it is a proper 2-D map, so ENU -> WGS84 -> ENU is exact.  Between two points far from the
datum the scale grows as 1 + (s/R)^2/6 across the radius (1e-5 at 50 km): centimetres between
two ships a kilometre apart.  The flat-earth radii of curvature used before were 109 m out in
range at 50 km and 437 m at 100 km (tests/unit/geo/test_geo.py measures both against a geodesic).

Grid north is true north only along the datum's meridian: :meth:`Datum.true_to_grid_rad`
turns a course or bearing over true north at a position into the grid angle, so a target's
velocity points the right way far from the datum (0.7 degrees at 50 km east at 56 N).

Headings everywhere in this project are radians from north, clockwise
(nautical convention): east = sin(heading), north = cos(heading).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

# metres of latitude used for the finite difference that finds true north in the grid
_NORTH_STEP_DEG = 1e-4
# PROJ's aeqd snaps points within 1e-10 rad (0.6 mm) of the centre onto it; closer than this
# the frame is the tangent plane to 1e-7 m, so there the radii of curvature are used instead
_NEAR_CENTRE_M = 1.0
_WGS84_A_M = 6378137.0
_WGS84_E2 = (1.0 / 298.257223563) * (2.0 - 1.0 / 298.257223563)


@lru_cache(maxsize=16)
def _radii_m(lat_deg: float) -> tuple[float, float]:
    """(metres per radian of latitude, metres per radian of longitude) at the datum."""
    s2 = math.sin(math.radians(lat_deg)) ** 2
    return (_WGS84_A_M * (1.0 - _WGS84_E2) / (1.0 - _WGS84_E2 * s2) ** 1.5,
            _WGS84_A_M / math.sqrt(1.0 - _WGS84_E2 * s2) * math.cos(math.radians(lat_deg)))


@lru_cache(maxsize=16)
def _transformers(lat_deg: float, lon_deg: float):
    """(forward, inverse) pyproj transformers of one datum.  Built once per datum and kept
    here, not on the (frozen, picklable) Datum; pyproj's Transformer is thread-safe."""
    from pyproj import CRS, Transformer
    crs = CRS.from_proj4(f"+proj=aeqd +lat_0={lat_deg!r} +lon_0={lon_deg!r} +x_0=0 +y_0=0 "
                         "+ellps=WGS84 +units=m +no_defs")
    return (Transformer.from_crs("EPSG:4326", crs, always_xy=True),
            Transformer.from_crs(crs, "EPSG:4326", always_xy=True))


@dataclass(frozen=True)
class Datum:
    """Origin of the local ENU frame."""

    lat_deg: float
    lon_deg: float

    def __post_init__(self) -> None:
        if not (math.isfinite(self.lat_deg) and -89.0 <= self.lat_deg <= 89.0):
            raise ValueError(f"datum latitude {self.lat_deg!r} outside [-89, 89] degrees")
        if not (math.isfinite(self.lon_deg) and -180.0 <= self.lon_deg <= 180.0):
            raise ValueError(f"datum longitude {self.lon_deg!r} outside [-180, 180] degrees")

    def to_enu(self, lat_deg, lon_deg):
        """WGS84 degrees -> (east_m, north_m).  Accepts scalars or arrays."""
        fwd = _transformers(float(self.lat_deg), float(self.lon_deg))[0]
        m_lat, m_lon = _radii_m(float(self.lat_deg))
        if np.ndim(lat_deg) == 0 and np.ndim(lon_deg) == 0:
            dn = math.radians(float(lat_deg) - self.lat_deg) * m_lat
            de = math.radians((float(lon_deg) - self.lon_deg + 180.0) % 360.0 - 180.0) * m_lon
            if de * de + dn * dn < _NEAR_CENTRE_M ** 2:
                return de, dn
            e, n = fwd.transform(float(lon_deg), float(lat_deg))
            return float(e), float(n)
        lat, lon = np.broadcast_arrays(np.asarray(lat_deg, dtype=float), np.asarray(lon_deg, dtype=float))
        e, n = fwd.transform(lon, lat)
        e, n = np.array(e, dtype=float), np.array(n, dtype=float)
        dn = np.radians(lat - self.lat_deg) * m_lat
        de = np.radians((lon - self.lon_deg + 180.0) % 360.0 - 180.0) * m_lon
        near = de * de + dn * dn < _NEAR_CENTRE_M ** 2
        e[near], n[near] = de[near], dn[near]
        return e, n

    def to_wgs84(self, east_m, north_m):
        """(east_m, north_m) -> WGS84 (lat_deg, lon_deg).  Accepts scalars or arrays."""
        inv = _transformers(float(self.lat_deg), float(self.lon_deg))[1]
        m_lat, m_lon = _radii_m(float(self.lat_deg))
        if np.ndim(east_m) == 0 and np.ndim(north_m) == 0:
            e, n = float(east_m), float(north_m)
            if e * e + n * n < _NEAR_CENTRE_M ** 2:
                lat, lon = self.lat_deg + math.degrees(n / m_lat), self.lon_deg + math.degrees(e / m_lon)
            else:
                lon, lat = inv.transform(e, n)
            return float(lat), (float(lon) + 180.0) % 360.0 - 180.0
        e, n = np.broadcast_arrays(np.asarray(east_m, dtype=float), np.asarray(north_m, dtype=float))
        lon, lat = inv.transform(e, n)
        lat, lon = np.array(lat, dtype=float), np.array(lon, dtype=float)
        near = e * e + n * n < _NEAR_CENTRE_M ** 2
        lat[near] = self.lat_deg + np.degrees(n[near] / m_lat)
        lon[near] = self.lon_deg + np.degrees(e[near] / m_lon)
        return lat, (lon + 180.0) % 360.0 - 180.0

    def true_to_grid_rad(self, lat_deg, lon_deg, angle_rad):
        """A course/bearing over true north at (lat, lon) -> the same direction in the local
        grid (radians from the grid's north, clockwise).  Scalars or arrays."""
        fwd = _transformers(float(self.lat_deg), float(self.lon_deg))[0]
        lat = np.asarray(lat_deg, dtype=float)
        lon = np.asarray(lon_deg, dtype=float)
        step = np.where(lat > 89.0, -_NORTH_STEP_DEG, _NORTH_STEP_DEG)
        e0, n0 = fwd.transform(lon, lat)
        e1, n1 = fwd.transform(lon, lat + step)
        north_grid = np.arctan2((np.asarray(e1) - e0) * np.sign(step), (np.asarray(n1) - n0) * np.sign(step))
        out = np.mod(np.asarray(angle_rad, dtype=float) + north_grid, 2.0 * np.pi)
        return float(out) if np.ndim(out) == 0 else out


def wrap_angle_rad(angle):
    """Wrap to (-pi, pi]."""
    return (np.asarray(angle) + np.pi) % (2.0 * np.pi) - np.pi


def heading_from_vector(d_east, d_north):
    """Heading in radians from north, clockwise, in [0, 2pi)."""
    return np.mod(np.arctan2(d_east, d_north), 2.0 * np.pi)


def course_over_ground_vector(speed_mps, course_rad):
    """(v_east, v_north) for a speed along a course (radians from north, clockwise)."""
    return speed_mps * np.sin(course_rad), speed_mps * np.cos(course_rad)


# --------------------------------------------------------------------------- polylines (ENU metres)
def cumulative_length_m(points: np.ndarray) -> np.ndarray:
    """Arc length at each vertex of a polyline (N, 2), starting at 0."""
    d = np.hypot(*np.diff(points, axis=0).T) if len(points) > 1 else np.zeros(0)
    return np.concatenate([[0.0], np.cumsum(d)])


def point_segment_distance(pts: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance of each point in ``pts`` (N, 2) to the segment a-b."""
    ab = b - a
    L2 = float(ab @ ab)
    if L2 <= 1e-18:
        return np.hypot(*(pts - a).T)
    t = np.clip(((pts - a) @ ab) / L2, 0.0, 1.0)
    proj = a + t[:, None] * ab
    return np.hypot(*(pts - proj).T)


def polyline_distance(pts: np.ndarray, poly: np.ndarray) -> np.ndarray:
    """Distance of each point to the nearest segment of ``poly`` (K, 2)."""
    pts = np.asarray(pts, dtype=float).reshape(-1, 2)
    if len(poly) == 1:
        return np.hypot(*(pts - poly[0]).T)
    return np.min([point_segment_distance(pts, poly[i], poly[i + 1]) for i in range(len(poly) - 1)], axis=0)


def nearest_segment(poly: np.ndarray, east_m: float, north_m: float, segments=None) -> tuple[int, float, float] | None:
    """(segment index i of poly[i] -> poly[i+1], fraction along it, distance) of the point's
    orthogonal projection onto the nearest segment - the first of those within 1 nm of the
    nearest; among the segments indexed by ``segments`` only, if given.  None without segments."""
    poly = np.asarray(poly, dtype=float)
    idx = np.arange(len(poly) - 1) if segments is None else np.fromiter(segments, dtype=np.int64)
    if len(idx) == 0:
        return None
    p = np.array([east_m, north_m], dtype=float)
    a, ab = poly[idx], poly[idx + 1] - poly[idx]
    l2 = np.einsum("ij,ij->i", ab, ab)
    t = np.where(l2 <= 1e-18, 0.0, np.clip(np.einsum("ij,ij->i", p - a, ab) / np.maximum(l2, 1e-18), 0.0, 1.0))
    d = np.hypot(*(a + t[:, None] * ab - p).T)
    k = int(np.flatnonzero(d <= d.min() + 1e-9)[0])
    return int(idx[k]), float(t[k]), float(d[k])


def project_arc_length(poly: np.ndarray, east_m: float, north_m: float, segments=None) -> float:
    """Arc length along ``poly`` of the point's orthogonal projection (:func:`nearest_segment`)."""
    poly = np.asarray(poly, dtype=float)
    near = nearest_segment(poly, east_m, north_m, segments)
    if near is None:
        return 0.0
    i, t, _ = near
    ab = poly[i + 1] - poly[i]
    return float(cumulative_length_m(poly)[i] + t * math.sqrt(float(ab @ ab)))
