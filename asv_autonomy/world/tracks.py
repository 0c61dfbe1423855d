"""Target vessels as the planner sees them: constant-velocity prediction and CPA.

Pure functions and frozen data only.  The online track store (fusion of AIS and
radar, expiry) lives in :mod:`asv_autonomy.world.track_store` and produces these.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class TargetState:
    """A target ship in the local frame at time ``stamp_s`` (seconds, plan clock).

    ``course_rad`` is over ground, radians from north clockwise.  ``radius_m`` is
    the radius of a circle that covers the hull (half the length, if unknown).
    """

    track_id: str
    east_m: float
    north_m: float
    speed_mps: float
    course_rad: float
    stamp_s: float = 0.0
    length_m: float = 10.0
    beam_m: float = 3.0
    source: str = "sim"           # "ais", "radar", "fused", "sim", "scenario"
    mmsi: int | None = None
    # Optional future route (waypoints in ENU metres) for simulated traffic; the
    # planner still predicts with constant velocity, as it would for real traffic.
    route_enu_m: tuple[tuple[float, float], ...] = field(default=())
    # Extra berth (m) the own ship keeps from this target on top of its safety radius: set by
    # the track store for a target that has turned recently (its constant-velocity prediction
    # is the least trustworthy then, and it may keep turning).
    berth_extra_m: float = 0.0

    @property
    def radius_m(self) -> float:
        return 0.5 * math.hypot(self.length_m, self.beam_m)

    def domain_radius_m(self, safety_radius_m: float) -> float:
        """Centre distance the own ship must keep: hull radius + own safety radius + extra berth."""
        return self.radius_m + safety_radius_m + self.berth_extra_m

    @property
    def velocity_mps(self) -> tuple[float, float]:
        return self.speed_mps * math.sin(self.course_rad), self.speed_mps * math.cos(self.course_rad)

    def position_at(self, t_s):
        """Constant-velocity prediction; t_s may be an array (plan clock, seconds)."""
        ve, vn = self.velocity_mps
        dt = np.asarray(t_s, dtype=float) - self.stamp_s
        return self.east_m + ve * dt, self.north_m + vn * dt


def cpa(rel_east_m, rel_north_m, rel_ve_mps, rel_vn_mps):
    """Closest point of approach for relative position r = target - own and
    relative velocity v = v_target - v_own.  Vectorised.

    Returns (tcpa_s, dcpa_m).  tcpa is clipped at 0: an opening encounter has its
    closest point now.  With no relative motion the distance never changes.
    """
    rx = np.asarray(rel_east_m, dtype=float)
    ry = np.asarray(rel_north_m, dtype=float)
    vx = np.asarray(rel_ve_mps, dtype=float)
    vy = np.asarray(rel_vn_mps, dtype=float)
    v2 = vx * vx + vy * vy
    with np.errstate(invalid="ignore", divide="ignore"):
        tcpa = np.where(v2 > 1e-12, -(rx * vx + ry * vy) / np.where(v2 > 1e-12, v2, 1.0), 0.0)
    tcpa = np.maximum(tcpa, 0.0)
    dx = rx + vx * tcpa
    dy = ry + vy * tcpa
    return tcpa, np.hypot(dx, dy)


# --------------------------------------------------------------------------- relevance
@dataclass(frozen=True)
class RelevanceConfig:
    """Which of the tracks the store holds the planner and the risk map get.

    A target is relevant when it could come within ``reach_m`` of the own ship within
    ``horizon_s`` whatever either of them does (range now minus (target speed + own speed, at
    least the own ship's maximum) times the horizon, at most ``reach_m``) and, when the planning area is given (the chart's
    bounds: the planner never leaves them), it could come within ``reach_m`` of that area
    (distance to it minus its speed times the horizon).  Both bounds take range and closing
    speed at their worst, so no target that a constant-velocity CPA (or a turn) could bring
    close is left out.  Of the relevant ones at most ``max_targets`` are passed on, search-and-rescue
    devices (AIS-SART, MOB, EPIRB) first and always, then the smallest closest approach
    within the horizon under constant velocity, then the nearest.  ``enabled = False`` passes
    every live track (as before).
    """

    enabled: bool = True
    horizon_s: float = 180.0
    reach_m: float = 250.0
    max_targets: int = 50

    def __post_init__(self):
        for name in ("horizon_s", "reach_m"):
            v = getattr(self, name)
            if isinstance(v, bool) or not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"{name}: expected a number > 0, got {v!r}")
        if isinstance(self.max_targets, bool) or not (isinstance(self.max_targets, int) and self.max_targets >= 1):
            raise ValueError(f"max_targets: expected an integer >= 1, got {self.max_targets!r}")


def worst_case_gap_m(rel_east_m: float, rel_north_m: float, target_speed_mps: float, own_speed_mps: float,
                     horizon_s: float) -> float:
    """How close a target can get to the own ship within the horizon, both going flat out at
    each other at their present speeds (negative: they could meet).  Plain floats: it runs
    for every held track at every snapshot."""
    return math.hypot(rel_east_m, rel_north_m) - (target_speed_mps + own_speed_mps) * horizon_s


def distance_to_box_m(east_m: float, north_m: float, east_min_m: float, east_max_m: float, north_min_m: float,
                      north_max_m: float) -> float:
    """Distance from a point to an axis-aligned box (0 inside)."""
    de = max(east_min_m - east_m, 0.0, east_m - east_max_m)
    dn = max(north_min_m - north_m, 0.0, north_m - north_max_m)
    return math.hypot(de, dn)


def closest_within_s(rel_east_m: float, rel_north_m: float, rel_ve_mps: float, rel_vn_mps: float,
                     horizon_s: float) -> float:
    """Constant-velocity closest approach within [0, horizon_s] (m)."""
    v2 = rel_ve_mps * rel_ve_mps + rel_vn_mps * rel_vn_mps
    t = 0.0 if v2 <= 1e-12 else min(max(-(rel_east_m * rel_ve_mps + rel_north_m * rel_vn_mps) / v2, 0.0), horizon_s)
    return math.hypot(rel_east_m + rel_ve_mps * t, rel_north_m + rel_vn_mps * t)
