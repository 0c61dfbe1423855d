"""A polyline under the problem: its validity and its cost, walked once per edge with arrival
times from its own arc length (the start-turn lag of its first leg included)."""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from asv_autonomy.planning.core.objective import combine, edge_risk
from asv_autonomy.planning.core.validity import edge_valid
from asv_autonomy.planning.rules.start_turn_lag import path_lag
from asv_autonomy.planning.rules.turning_circle import path_corner_ok

INF = np.inf


@njit(cache=True)
def walk(rd, cfg, path, s, d_s, j_s, out_d, out_j, stop_at_invalid):
    """Walk path[s:] given distance d_s and cost j_s at vertex s (the prefix, and its arrival
    times, unchanged): (valid, J, D, B) with J the sum of the edges' costs from j_s, D and B the
    totals from d_s and 0; out_d / out_j filled for vertices >= s.  With ``stop_at_invalid`` the
    walk ends at the first invalid edge (J then INF)."""
    d = d_s
    j = j_s
    risk = 0.0
    valid = True
    out_d[s] = d
    out_j[s] = j
    lag = path_lag(cfg, path)   # depends on path[1] only: a move of it re-evaluates from s = 0
    for i in range(s, path.shape[0] - 1):
        e0 = path[i, 0]
        n0 = path[i, 1]
        e1 = path[i + 1, 0]
        n1 = path[i + 1, 1]
        t0 = cfg.t0_s + d / cfg.schedule_speed_mps + lag
        if valid and not (path_corner_ok(cfg, path, i, d) and edge_valid(rd, cfg, e0, n0, e1, n1, t0)):
            valid = False
            if stop_at_invalid:
                return False, INF, d, risk
        length = math.hypot(e1 - e0, n1 - n0)
        r = edge_risk(rd, cfg, e0, n0, e1, n1, t0)
        risk += r
        j += combine(cfg, length, r)
        d += length
        out_d[i + 1] = d
        out_j[i + 1] = j
    return valid, j, d, risk


@njit(cache=True, nogil=True)
def evaluate_path(rd, cfg, path):
    """(valid, J, D, B) of a polyline (J = combine(D, B) of the totals)."""
    m = path.shape[0]
    scratch = np.empty(max(m, 1))
    valid, _, dist, risk = walk(rd, cfg, path, np.int64(0), 0.0, 0.0, scratch, scratch, False)
    return valid, combine(cfg, dist, risk), dist, risk
