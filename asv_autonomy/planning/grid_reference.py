"""Dense-grid Dijkstra on the planner's own objective: the near-optimal yardstick J*.

The navigable water is covered by a grid (default 1 m) with 16-connected moves
(knight moves included, so headings are resolved to ~26.6 deg instead of 45 deg).
Each directed move u -> v costs exactly what an RA-RRT* edge costs:
alpha*length + (1-alpha)*beta*B(u->v), with the same hard validity checks and the
same planning margins.  Risk is time-dependent; a static graph needs a time per
node, so arrival time at u is estimated from the length-only geodesic distance
to u (a first Dijkstra pass).  The resulting path is then scored with the exact
path evaluator (arrival times from its own arc length), refined with the same
local optimiser as RA-RRT*'s output, and the better of the two is J*.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

from asv_autonomy.planning.core.objective import combine, edge_risk
from asv_autonomy.planning.core.path import evaluate_path
from asv_autonomy.planning.core.validity import edge_valid
from asv_autonomy.planning.post.refine import refine_path
from asv_autonomy.planning.setup import prepare_problem
from asv_autonomy.planning.settings import PlannerSettings
from asv_autonomy.planning.types import PlanningError

MOVES = np.array([(1, 0), (-1, 0), (0, 1), (0, -1), (1, 1), (1, -1), (-1, 1), (-1, -1),
                  (1, 2), (2, 1), (-1, 2), (-2, 1), (1, -2), (2, -1), (-1, -2), (-2, -1)], dtype=np.int64)


@njit(cache=True, nogil=True)
def _grid_edges(rd, cfg, free, e0, n0, g, t_node, use_risk, rows, cols, w):
    ny, nx = free.shape
    m = 0
    for r in range(ny):
        for c in range(nx):
            if not free[r, c]:
                continue
            u = r * nx + c
            eu = e0 + c * g
            nu = n0 + r * g
            tu = t_node[u]
            if use_risk and not math.isfinite(tu):
                continue
            for k in range(MOVES.shape[0]):
                rr = r + MOVES[k, 1]
                cc = c + MOVES[k, 0]
                if rr < 0 or rr >= ny or cc < 0 or cc >= nx or not free[rr, cc]:
                    continue
                ev = e0 + cc * g
                nv = n0 + rr * g
                length = math.hypot(ev - eu, nv - nu)
                if use_risk:
                    if not edge_valid(rd, cfg, eu, nu, ev, nv, tu):
                        continue
                    cost = combine(cfg, length, edge_risk(rd, cfg, eu, nu, ev, nv, tu))
                else:
                    cost = length
                rows[m] = u
                cols[m] = rr * nx + cc
                w[m] = cost + 1e-12   # csgraph drops explicit zeros
                m += 1
    return m


@dataclass(frozen=True, eq=False)
class ReferenceSolution:
    path_enu_m: np.ndarray          # best of grid path and refined grid path
    cost: float                     # J* (exact evaluator)
    grid_path_enu_m: np.ndarray
    grid_cost: float
    length_m: float
    risk_integral: float
    nodes: int
    edges: int


def solve_reference(snapshot, settings: PlannerSettings, risk, *, grid_m: float = 1.0,
                    refine_iterations: int = 4000, seed: int = 12345) -> ReferenceSolution:
    # The grid's node times come from geodesic distance; a stopped boat's per-branch start-turn
    # lag (PlannerSettings.start_turn_lag) has no place in them, so J* is on the lag-free schedule:
    # compare it with plans made with start_turn_lag off (bench paper / bench planner do).
    prep = prepare_problem(snapshot, settings.with_(start_turn_lag=False), risk)
    cfg, rd, prob = prep.cfg, prep.rd, prep.problem
    b = snapshot.chart.bounds
    e0 = b.east_min_m + 0.5 * grid_m
    n0 = b.north_min_m + 0.5 * grid_m
    nx = int((b.east_max_m - e0) // grid_m) + 1
    ny = int((b.north_max_m - n0) // grid_m) + 1
    ee, nn = np.meshgrid(e0 + np.arange(nx) * grid_m, n0 + np.arange(ny) * grid_m)
    free = np.ascontiguousarray(snapshot.chart.clearance_at(ee, nn) >= cfg.land_clearance_m)
    n_nodes = nx * ny
    cap = int(free.sum()) * MOVES.shape[0]
    rows = np.empty(cap, np.int64)
    cols = np.empty(cap, np.int64)
    w = np.empty(cap)

    def nearest_free(e, n):
        d2 = np.where(free, (ee - e) ** 2 + (nn - n) ** 2, np.inf)
        i = int(np.argmin(d2))
        return i, float(np.sqrt(d2.flat[i]))

    s_node, s_gap = nearest_free(*prob.start_enu_m)
    if not math.isfinite(s_gap):
        raise PlanningError("start_invalid", "no navigable grid node near the start")
    # pass 1: geodesic length -> arrival-time proxy
    m = _grid_edges(rd, cfg, free, e0, n0, grid_m, np.zeros(n_nodes), False, rows, cols, w)
    graph = csr_matrix((w[:m], (rows[:m], cols[:m])), shape=(n_nodes, n_nodes))
    geo = dijkstra(graph, indices=s_node)
    t_node = np.ascontiguousarray(cfg.t0_s + (geo + s_gap) / cfg.schedule_speed_mps)
    # pass 2: the planner's objective
    m = _grid_edges(rd, cfg, free, e0, n0, grid_m, t_node, True, rows, cols, w)
    graph = csr_matrix((w[:m], (rows[:m], cols[:m])), shape=(n_nodes, n_nodes))
    dist, pred = dijkstra(graph, indices=s_node, return_predecessors=True)
    gx, gy = prob.goal_enu_m
    in_goal = ((ee - gx) ** 2 + (nn - gy) ** 2 <= prob.goal_radius_m ** 2).ravel() & np.isfinite(dist)
    if not in_goal.any():
        raise PlanningError("no_solution", "grid reference found no path into the goal region")
    g_node = int(np.flatnonzero(in_goal)[np.argmin(dist[in_goal])])
    idx = [g_node]
    while idx[-1] != s_node:
        idx.append(int(pred[idx[-1]]))
        if idx[-1] < 0:
            raise PlanningError("no_solution", "grid reference predecessor chain broken")
    idx.reverse()
    pts = np.column_stack([ee.ravel()[idx], nn.ravel()[idx]])
    pts = np.vstack([prob.start_enu_m, pts, prob.goal_enu_m])
    # drop collinear grid vertices so the optimiser has fewer, meaningful vertices
    keep = [0]
    for i in range(1, len(pts) - 1):
        d1 = pts[i] - pts[keep[-1]]
        d2 = pts[i + 1] - pts[i]
        if abs(d1[0] * d2[1] - d1[1] * d2[0]) > 1e-9 or np.dot(d1, d2) <= 0:
            keep.append(i)
    keep.append(len(pts) - 1)
    pts = np.ascontiguousarray(pts[keep])
    valid, j_grid, _, _ = evaluate_path(rd, cfg, pts)
    if not valid:
        # the start/goal hops off the grid can clip a margin; fall back to the grid-only part
        j_grid = math.inf
    rng = np.array([np.uint64(seed)], dtype=np.uint64)
    refined, j_ref = refine_path(rd, cfg, pts, int(refine_iterations), rng) if valid else (pts, math.inf)
    best, j_best = (refined, j_ref) if j_ref <= j_grid else (pts, j_grid)
    if not math.isfinite(j_best):
        raise PlanningError("no_solution", "grid reference path is not valid under the exact evaluator")
    _, _, d_best, b_best = evaluate_path(rd, cfg, best)
    return ReferenceSolution(best, float(j_best), pts, float(j_grid), float(d_best), float(b_best), int(free.sum()), int(m))
