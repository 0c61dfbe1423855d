"""Datum and local ENU frame (metres) <-> WGS84 degrees.

The local frame is a tangent plane at the datum: east_m, north_m.  We use the
WGS84 radii of curvature at the datum latitude (meridional M and prime-vertical
N).  Over the few kilometres an ASV plans in, this is within centimetres of a
full ECEF->ENU conversion, is exactly invertible, and vectorises trivially.

Headings everywhere in this project are radians from north, clockwise
(nautical convention): east = sin(heading), north = cos(heading).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

WGS84_A_M = 6378137.0
WGS84_F = 1.0 / 298.257223563
WGS84_E2 = WGS84_F * (2.0 - WGS84_F)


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

    @property
    def _radii_m(self) -> tuple[float, float]:
        phi = math.radians(self.lat_deg)
        s2 = math.sin(phi) ** 2
        meridional = WGS84_A_M * (1.0 - WGS84_E2) / (1.0 - WGS84_E2 * s2) ** 1.5
        prime_vertical = WGS84_A_M / math.sqrt(1.0 - WGS84_E2 * s2)
        return meridional, prime_vertical * math.cos(phi)

    def to_enu(self, lat_deg, lon_deg):
        """WGS84 degrees -> (east_m, north_m).  Accepts scalars or arrays."""
        m, n_cos = self._radii_m
        dlon = (np.asarray(lon_deg, dtype=float) - self.lon_deg + 180.0) % 360.0 - 180.0
        east = np.radians(dlon) * n_cos
        north = np.radians(np.asarray(lat_deg, dtype=float) - self.lat_deg) * m
        if np.ndim(east) == 0:
            return float(east), float(north)
        return east, north

    def to_wgs84(self, east_m, north_m):
        """(east_m, north_m) -> WGS84 (lat_deg, lon_deg).  Accepts scalars or arrays."""
        m, n_cos = self._radii_m
        lat = self.lat_deg + np.degrees(np.asarray(north_m, dtype=float) / m)
        lon = self.lon_deg + np.degrees(np.asarray(east_m, dtype=float) / n_cos)
        lon = (lon + 180.0) % 360.0 - 180.0
        if np.ndim(lat) == 0:
            return float(lat), float(lon)
        return lat, lon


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
