"""Hard validity of an edge: inside the bounds, clear of land and shallows, clear of the target
domains at the predicted time (core.domains), below the optional hard risk limit - and the rules
that act in the inner loop: no side ray crossed (rules.passing_sides), leaving the start within
the start cone (rules.start_cone) and with the start clear while the boat comes round
(rules.start_turn_lag).  numba composes these statically: a rule contributes a check and its Cfg
fields, never a Python object in the loop.

Also the Python-side :class:`ValidityChecker`, the exact twin of the land requirement, and the
exact checks of a timed curve every plan passes.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from asv_autonomy.risk.kernels import clearance_at, point_hazard
from asv_autonomy.planning.core.domains import targets_clear
from asv_autonomy.planning.core.problem import ESCAPE_SLOPE
from asv_autonomy.planning.rules.passing_sides import crosses_side_ray
from asv_autonomy.planning.rules.start_cone import outside_cone
from asv_autonomy.planning.rules.start_turn_lag import clear_while_coming_round


@njit(cache=True, inline="always")
def clearance_required(rd, cfg, e, n):
    """Land clearance required at (e, n): the configured value, except near a start that is
    already inside it, where it ramps up from the start's own clearance (so a ship that
    drifted close to a quay can still be planned out, but only away from the quay)."""
    req = cfg.land_clearance_m
    if cfg.start_clearance_m < req:
        # the raster is read nearest-cell: within one cell diagonal the clearance cannot be seen to grow
        d = math.hypot(e - cfg.start_east_m, n - cfg.start_north_m) - 1.4143 * rd.resolution_m
        r2 = cfg.start_clearance_m + ESCAPE_SLOPE * (d if d > 0.0 else 0.0)
        if r2 < req:
            req = r2
    return req


@njit(cache=True)
def edge_valid(rd, cfg, e0, n0, e1, n1, t0):
    """Hard validity of the edge from (e0, n0), left at t0 (see the module docstring)."""
    length = math.hypot(e1 - e0, n1 - n0)
    if e0 == cfg.start_east_m and n0 == cfg.start_north_m:
        if outside_cone(cfg, e0, n0, e1, n1, length):
            return False    # leaves the start further off the course than a boat under way can turn
        if not clear_while_coming_round(rd, cfg, t0):
            return False
    return straight_valid(rd, cfg, e0, n0, e1, n1, t0)


@njit(cache=True)
def straight_valid(rd, cfg, e0, n0, e1, n1, t0):
    """edge_valid's checks along the straight segment itself (bounds, land, targets at the
    predicted time, hard risk limit, side rays)."""
    length = math.hypot(e1 - e0, n1 - n0)
    if cfg.side_rays.shape[0] > 0 and crosses_side_ray(rd, cfg, e0, n0, e1, n1, t0,
                                                       t0 + length / cfg.schedule_speed_mps):
        return False
    m = int(math.ceil(length / cfg.edge_step_m))
    if m < 1:
        m = 1
    ve = 0.0
    vn = 0.0
    if length > 1e-12:
        ve = cfg.speed_mps * (e1 - e0) / length
        vn = cfg.speed_mps * (n1 - n0) / length
    for k in range(m + 1):
        f = k / m
        e = e0 + f * (e1 - e0)
        n = n0 + f * (n1 - n0)
        if e < cfg.east_min_m or e > cfg.east_max_m or n < cfg.north_min_m or n > cfg.north_max_m:
            return False
        if clearance_at(rd, e, n) < clearance_required(rd, cfg, e, n):
            return False
        t = t0 + f * length / cfg.schedule_speed_mps
        if not targets_clear(rd, cfg, e, n, t):
            return False
        if cfg.hard_risk_limit > 0.0 and point_hazard(rd, e, n, t, ve, vn) > cfg.hard_risk_limit:
            return False
    return True


def exact_clearance_required(land_req_m, start_enu_m, start_clearance_m, e, n, resolution_m):
    """Vectorised twin of clearance_required without the planning margin."""
    if not start_clearance_m < land_req_m:
        return land_req_m
    d = np.hypot(np.asarray(e) - start_enu_m[0], np.asarray(n) - start_enu_m[1]) - 1.4143 * resolution_m
    ramp = start_clearance_m + ESCAPE_SLOPE * np.maximum(d, 0.0)
    return np.minimum(land_req_m, ramp)


class ValidityChecker:
    def __init__(self, rd, cfg):
        self.rd, self.cfg = rd, cfg

    def edge_valid(self, p0, p1, t0_s: float) -> bool:
        return bool(edge_valid(self.rd, self.cfg, float(p0[0]), float(p0[1]), float(p1[0]), float(p1[1]), float(t0_s)))
