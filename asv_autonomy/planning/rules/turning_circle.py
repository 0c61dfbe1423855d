"""The turning circle near the start: under way, a corner of a branch within
START_CORNER_CHECK_RADII turning radii (along it) of the start must be one a boat whose tightest
circle is ``OwnShipLimits.min_turn_radius_m`` can round - in the tree, its refinement and the
path checks (docs/decisions/211-turning-circle.md).  A short first edge and then a reversal is a
turn on the spot.  Further out, the next replans redraw the corners as the boat comes closer.

None at standstill or in exact checks.  Relaxed when no path fits it (a tighter turn, timed slow
and joined on the circle where the lead-in can, beats no plan); the start cone stays.  A search
held to it gets the short cap (``planner.slow_max_time_s``).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from asv_autonomy.planning.rules.base import Rule

# A path's corners within this many turning radii (along it) of the start must fit the circle.
START_CORNER_CHECK_RADII = 4.0

RULE = Rule("turning_circle",
            # corners of a branch within corner_near_m (distance to come) of the start must fit a circle
            # of corner_radius_m (0: no limit)
            cfg_fields=(("corner_radius_m", "float", 0.0), ("corner_near_m", "float", 0.0)),
            fallback="turning_circle_released", relaxable=True, record="211-turning-circle")


def configure(problem, exact: bool) -> dict:
    if exact or not problem.start_turn_radius_m > 0.0:
        return {}
    return {"corner_radius_m": float(problem.start_turn_radius_m),
            "corner_near_m": START_CORNER_CHECK_RADII * float(problem.start_turn_radius_m)}


def active(cfg) -> bool:
    return cfg.corner_radius_m > 0.0


def may_relax(prep) -> bool:
    return active(prep.cfg)


def relaxed() -> dict:
    return {"corner_radius_m": 0.0}


RELEASES = ("turning_circle_released",)


# Slack on a corner's rounding room (corner_fits): a turning arc drawn in 1 m steps on the
# tightest circle needs just over half of each step (r tan(1 m / 2r)).
CORNER_ROOM_SLACK = 1.2


@njit(cache=True, inline="always")
def corner_fits(r, ea, na, eb, nb, ec, nc):
    """Can a boat whose tightest circle is r round the corner at b (from a, toward c)?  The
    rounding starts r tan(theta / 2) before b and ends as far after it: that must fit in half
    of each leg beside it (neighbouring corners share a leg).  A reversal never fits."""
    ae = eb - ea
    an = nb - na
    be = ec - eb
    bn = nc - nb
    la = math.hypot(ae, an)
    lb = math.hypot(be, bn)
    if la < 1e-9 or lb < 1e-9:
        return True
    theta = abs(math.atan2(ae * bn - an * be, ae * be + an * bn))
    if theta > math.pi - 1e-6:
        return False
    return r * math.tan(0.5 * theta) <= CORNER_ROOM_SLACK * 0.5 * min(la, lb)


@njit(cache=True, inline="always")
def corner_ok(cfg, tree, u, e1, n1):
    """Does leaving node u toward (e1, n1) make a corner at u the boat can round (Cfg.corner_radius_m)?"""
    if cfg.corner_radius_m <= 0.0 or u == 0 or tree.dist[u] > cfg.corner_near_m:
        return True
    p = tree.parent[u]
    if p < 0:
        return True
    return corner_fits(cfg.corner_radius_m, tree.xy[p, 0], tree.xy[p, 1], tree.xy[u, 0], tree.xy[u, 1], e1, n1)


@njit(cache=True, inline="always")
def path_corner_ok(cfg, path, i, d_i):
    """The corner at vertex i of a path from the start, d_i along it (Cfg.corner_radius_m)."""
    if (cfg.corner_radius_m <= 0.0 or i < 1 or i >= path.shape[0] - 1 or d_i > cfg.corner_near_m
            or path[0, 0] != cfg.start_east_m or path[0, 1] != cfg.start_north_m):
        return True
    return corner_fits(cfg.corner_radius_m, path[i - 1, 0], path[i - 1, 1], path[i, 0], path[i, 1],
                       path[i + 1, 0], path[i + 1, 1])


@njit(cache=True)
def rewire_corners_ok(cfg, tree, v, i, li):
    """Routing node i through v (edge length li) changes the corners at v and at i."""
    if cfg.corner_radius_m <= 0.0:
        return True
    if not corner_ok(cfg, tree, v, tree.xy[i, 0], tree.xy[i, 1]):
        return False
    if tree.dist[v] + li > cfg.corner_near_m:
        return True
    c = tree.first_child[i]
    while c >= 0:
        if not corner_fits(cfg.corner_radius_m, tree.xy[v, 0], tree.xy[v, 1], tree.xy[i, 0], tree.xy[i, 1],
                           tree.xy[c, 0], tree.xy[c, 1]):
            return False
        c = tree.next_sibling[c]
    return True


def start_corner_too_sharp(path: np.ndarray, radius_m: float, near_m: float) -> bool:
    """Is any corner of ``path`` within ``near_m`` (along it) of the start too sharp for a boat
    whose tightest circle is ``radius_m`` (corner_fits)?"""
    p = np.asarray(path, dtype=np.float64)
    s = 0.0
    for j in range(1, len(p) - 1):
        s += math.hypot(*(p[j] - p[j - 1]))
        if s > near_m:
            break
        if not corner_fits(radius_m, p[j - 1, 0], p[j - 1, 1], p[j, 0], p[j, 1], p[j + 1, 0], p[j + 1, 1]):
            return True
    return False
