"""Where a boat is on a timed plan: how late (or early) it is on the schedule.

Light (numpy + geometry only): the node's plan check and the MAVLink commander's schedule
keeping both use it, and the commander must not import the planner.
"""

from __future__ import annotations

import math

import numpy as np

from asv_autonomy.geo import cumulative_length_m, project_arc_length
from asv_autonomy.planning.types import Trajectory

# How far either side of "now" on a plan's schedule the boat's position is looked for: a path
# that comes back near itself must not match the other pass.
SCHEDULE_SEARCH_S = 30.0


def schedule_lag_s(traj: Trajectory, east_m: float, north_m: float, at_s: float,
                   search_s: float = SCHEDULE_SEARCH_S) -> float:
    """How late (s; negative: early) a boat at (east_m, north_m) at time ``at_s`` is on the
    timed trajectory: ``at_s`` minus the time the trajectory passes the boat's projection on it
    (where the trajectory stands still there, a boat inside that wait is on time).  0 if no
    sample lies within ``search_s`` of ``at_s``."""
    return schedule_position(traj, east_m, north_m, at_s, search_s)[1]


def schedule_position(traj: Trajectory, east_m: float, north_m: float, at_s: float,
                      search_s: float = SCHEDULE_SEARCH_S) -> tuple[float | None, float]:
    """(arc length along ``traj`` of the boat's projection, or None; lag as :func:`schedule_lag_s`)."""
    t = np.asarray(traj.t_s, dtype=float)
    if len(t) < 2 or not (math.isfinite(east_m) and math.isfinite(north_m) and math.isfinite(at_s)):
        return None, 0.0
    near = np.flatnonzero(np.abs(t - at_s) <= search_s)
    segs = [int(i) for i in near if i + 1 < len(t)]
    if not segs:
        return None, 0.0
    poly = np.column_stack([traj.east_m, traj.north_m]).astype(float)
    cum = cumulative_length_m(poly)
    s_boat = project_arc_length(poly, east_m, north_m, segments=range(segs[0], segs[-1] + 1))

    def passes_at(side: str) -> float:      # first ("left") / last ("right") time at s_boat
        j = int(np.clip(np.searchsorted(cum, s_boat, side=side), 1, len(t) - 1))
        ds = cum[j] - cum[j - 1]
        fj = 0.0 if ds <= 1e-9 else float(np.clip((s_boat - cum[j - 1]) / ds, 0.0, 1.0))
        return float(t[j - 1] + fj * (t[j] - t[j - 1]))

    return s_boat, float(at_s - np.clip(at_s, passes_at("left"), passes_at("right")))


def top_speed_ahead_mps(traj: Trajectory, arc_m: float, ahead_m: float) -> float:
    """The highest speed the timed trajectory sails over its next ``ahead_m`` from ``arc_m``."""
    poly = np.column_stack([traj.east_m, traj.north_m]).astype(float)
    cum = cumulative_length_m(poly)
    v = np.asarray(traj.speed_mps, dtype=float)
    sel = (cum >= arc_m - 1e-6) & (cum <= arc_m + ahead_m)
    if not np.any(sel):
        return float(np.interp(arc_m, cum, v))
    return float(np.max(v[sel]))
