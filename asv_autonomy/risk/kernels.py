"""Compiled (numba) evaluation of the risk field: the planner's hot path.

All functions take a :class:`RiskData` bundle of plain arrays (built by
:mod:`asv_autonomy.risk.model`) so they can be called from other compiled
code (the RA-RRT* kernel, the grid reference) without Python in between.

Per query point: evidence states from the static rasters (nearest cell) and
from the traffic (CPA against every target predicted to the query time with
constant velocity), one flat index into the compiled BBN table, two
probabilities out.  No allocation, no Python objects.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

TWO_PI = 2.0 * math.pi


class RiskData(NamedTuple):
    shore_state: np.ndarray      # (ny, nx) int8
    depth_state: np.ndarray      # (ny, nx) int8
    grounding_state: np.ndarray  # (K, ny, nx) int8
    clearance_m: np.ndarray      # (ny, nx) float64: distance to non-navigable water
    east_min_m: float
    north_min_m: float
    resolution_m: float
    table: np.ndarray            # (P, 2) float64 flat compiled BBN: P(collision), P(grounding)
    strides: np.ndarray          # (5,) int64: shore, depth, dcpa, collision course, grounding course
    weights: np.ndarray          # (2,) float64: 1,1 for hazard; C_i for the consequence-weighted cost
    dcpa_thresholds_m: np.ndarray  # ascending
    cc_domain_m: float
    tcpa_horizon_s: float
    cc_yes: int
    gc_yes: int
    targets: np.ndarray          # (T, 6): east, north, v_east, v_north, stamp, hard radius
    cruise_speed_mps: float


@njit(cache=True, inline="always")
def cell_of(rd, e, n):
    ny = rd.shore_state.shape[0]
    nx = rd.shore_state.shape[1]
    c = int(math.floor((e - rd.east_min_m) / rd.resolution_m))
    r = int(math.floor((n - rd.north_min_m) / rd.resolution_m))
    inside = (c >= 0) and (c < nx) and (r >= 0) and (r < ny)
    if c < 0:
        c = 0
    elif c >= nx:
        c = nx - 1
    if r < 0:
        r = 0
    elif r >= ny:
        r = ny - 1
    return r, c, inside


@njit(cache=True, inline="always")
def heading_bin(ve, vn, n_bins):
    psi = math.atan2(ve, vn)
    if psi < 0.0:
        psi += TWO_PI
    k = int(math.floor(psi / (TWO_PI / n_bins) + 0.5))
    return k % n_bins


@njit(cache=True)
def traffic_evidence(rd, e, n, t, ve, vn):
    """(dcpa state, collision-course state) at a point for the own velocity (ve, vn)."""
    dmin = 1e18
    on_course = False
    for j in range(rd.targets.shape[0]):
        dt = t - rd.targets[j, 4]
        rx = rd.targets[j, 0] + rd.targets[j, 2] * dt - e
        ry = rd.targets[j, 1] + rd.targets[j, 3] * dt - n
        vx = rd.targets[j, 2] - ve
        vy = rd.targets[j, 3] - vn
        v2 = vx * vx + vy * vy
        tc = 0.0
        if v2 > 1e-12:
            tc = -(rx * vx + ry * vy) / v2
            if tc < 0.0:
                tc = 0.0
        tcc = tc if tc < rd.tcpa_horizon_s else rd.tcpa_horizon_s
        d = math.hypot(rx + vx * tcc, ry + vy * tcc)
        if tc <= rd.tcpa_horizon_s and d < rd.cc_domain_m:
            on_course = True
        if d < dmin:
            dmin = d
    s = 0
    for k in range(rd.dcpa_thresholds_m.shape[0]):
        if dmin >= rd.dcpa_thresholds_m[k]:
            s = k + 1
    cc = rd.cc_yes if on_course else 1 - rd.cc_yes
    return s, cc


@njit(cache=True)
def point_probs(rd, e, n, t, ve, vn):
    """(P(collision), P(grounding)) at (e, n) at plan time t with own velocity (ve, vn)."""
    return point_probs_binned(rd, e, n, t, ve, vn, heading_bin(ve, vn, rd.grounding_state.shape[0]))


@njit(cache=True, inline="always")
def point_probs_binned(rd, e, n, t, ve, vn, kb):
    """point_probs with the heading bin precomputed (constant along an edge: saves an atan2 per sample)."""
    r, c, _ = cell_of(rd, e, n)
    sd, cc = traffic_evidence(rd, e, n, t, ve, vn)
    idx = (np.int64(rd.shore_state[r, c]) * rd.strides[0] + np.int64(rd.depth_state[r, c]) * rd.strides[1]
           + sd * rd.strides[2] + cc * rd.strides[3] + np.int64(rd.grounding_state[kb, r, c]) * rd.strides[4])
    return rd.table[idx, 0], rd.table[idx, 1]


@njit(cache=True)
def point_hazard(rd, e, n, t, ve, vn):
    pc, pg = point_probs(rd, e, n, t, ve, vn)
    return rd.weights[0] * pc + rd.weights[1] * pg


@njit(cache=True, nogil=True)
def evaluate_points(rd, east, north, t, ve, vn, out_pc, out_pg):
    for i in range(east.shape[0]):
        pc, pg = point_probs(rd, east[i], north[i], t[i], ve[i], vn[i])
        out_pc[i] = pc
        out_pg[i] = pg


@njit(cache=True, nogil=True)
def lookup_indices(rd, flat_idx, out_pc, out_pg):
    """Pure table lookup from precomputed flat evidence indices (the table's raw speed)."""
    for i in range(flat_idx.shape[0]):
        out_pc[i] = rd.table[flat_idx[i], 0]
        out_pg[i] = rd.table[flat_idx[i], 1]


@njit(cache=True)
def point_clear_of_targets(rd, e, n, t):
    """True if no target's hard domain (hull + own safety radius) contains (e, n) at time t."""
    for j in range(rd.targets.shape[0]):
        dt = t - rd.targets[j, 4]
        dx = rd.targets[j, 0] + rd.targets[j, 2] * dt - e
        dy = rd.targets[j, 1] + rd.targets[j, 3] * dt - n
        if dx * dx + dy * dy < rd.targets[j, 5] * rd.targets[j, 5]:
            return False
    return True


@njit(cache=True)
def swept_distance_sq(rd, j, e, n, t, tau):
    """Squared distance from (e, n) to target j's track swept over [t - tau, t + tau]."""
    return swept_distance_sq_of(rd.targets, j, e, n, t, tau)


@njit(cache=True)
def swept_distance_sq_of(targets, j, e, n, t, tau):
    """swept_distance_sq on the (T, 6) target rows themselves - for a compiled check that must not
    take the whole RiskData (a struct numba passes by value to a call it does not inline)."""
    ve = targets[j, 2]
    vn = targets[j, 3]
    dt = t - targets[j, 4]
    ax = targets[j, 0] + ve * (dt - tau) - e
    ay = targets[j, 1] + vn * (dt - tau) - n
    sx = 2.0 * tau * ve
    sy = 2.0 * tau * vn
    l2 = sx * sx + sy * sy
    f = 0.0
    if l2 > 1e-12:
        f = -(ax * sx + ay * sy) / l2
        if f < 0.0:
            f = 0.0
        elif f > 1.0:
            f = 1.0
    dx = ax + f * sx
    dy = ay + f * sy
    return dx * dx + dy * dy


@njit(cache=True)
def point_clear_of_targets_window(rd, e, n, t, tau):
    """Like point_clear_of_targets, but clear of each target's whole track over [t-tau, t+tau].

    The planner assumes cruise speed from the start; the timed trajectory accelerates,
    slows in turns and may lag or lead by a few seconds.  Planning against the swept
    domain keeps the timed trajectory valid without re-planning."""
    if tau <= 0.0:
        return point_clear_of_targets(rd, e, n, t)
    for j in range(rd.targets.shape[0]):
        if swept_distance_sq(rd, j, e, n, t, tau) < rd.targets[j, 5] * rd.targets[j, 5]:
            return False
    return True


@njit(cache=True)
def min_target_distance(rd, e, n, t):
    best = 1e18
    for j in range(rd.targets.shape[0]):
        dt = t - rd.targets[j, 4]
        d = math.hypot(rd.targets[j, 0] + rd.targets[j, 2] * dt - e, rd.targets[j, 1] + rd.targets[j, 3] * dt - n)
        if d < best:
            best = d
    return best


@njit(cache=True)
def clearance_at(rd, e, n):
    r, c, inside = cell_of(rd, e, n)
    if not inside:
        return 0.0
    return rd.clearance_m[r, c]
