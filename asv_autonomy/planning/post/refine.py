"""Refinement of a path on the same objective (OMPL PathSimplifier-like): random shortcuts, then
subdivision and random vertex moves with a shrinking step.  Only moves that keep the path valid
and lower J are accepted, so the result is never worse than the input.  A change at vertex v
leaves the path before v (and its arrival times) untouched, so only the suffix is walked again
(core.path.walk)."""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from asv_autonomy.planning.core.path import evaluate_path, walk
from asv_autonomy.planning.core.rng import rand01, randn

INF = np.inf


@njit(cache=True, inline="always")
def _eval_from(rd, cfg, path, s, d_s, j_s, out_d, out_j):
    """J of path[s:] from vertex s on (out_d / out_j filled), INF where it is invalid."""
    return walk(rd, cfg, path, s, d_s, j_s, out_d, out_j, True)[1]


@njit(cache=True)
def _shortcut_pass(rd, cfg, cur, pd, pj, j_cur, n_try, rng, allow_equal):
    for _ in range(n_try):
        m = cur.shape[0]
        if m <= 2:
            break
        a = int(rand01(rng) * (m - 2))
        b = a + 2 + int(rand01(rng) * (m - a - 2))
        if b >= m:
            b = m - 1
        cand = np.empty((m - (b - a - 1), 2))
        cand[: a + 1] = cur[: a + 1]
        cand[a + 1:] = cur[b:]
        cd = np.empty(cand.shape[0])
        cj = np.empty(cand.shape[0])
        cd[: a + 1] = pd[: a + 1]
        cj[: a + 1] = pj[: a + 1]
        jc = _eval_from(rd, cfg, cand, a, pd[a], pj[a], cd, cj)
        if jc < j_cur - 1e-12 or (allow_equal and jc <= j_cur + 1e-12):
            cur = cand
            pd = cd
            pj = cj
            j_cur = jc
    return cur, pd, pj, j_cur


@njit(cache=True, nogil=True)
def refine_path(rd, cfg, path, n_iter, rng):
    """(path, J): ``path`` refined over ``n_iter`` moves (the module docstring); J INF if the
    input is invalid (returned as it was)."""
    cur = path.copy()
    m = cur.shape[0]
    pd = np.empty(m)
    pj = np.empty(m)
    j_cur = _eval_from(rd, cfg, cur, np.int64(0), 0.0, 0.0, pd, pj)   # int64, not Literal[int](0): one compiled variant
    if j_cur == INF:
        return cur, j_cur
    n_short = n_iter // 3
    cur, pd, pj, j_cur = _shortcut_pass(rd, cfg, cur, pd, pj, j_cur, n_short, rng, False)
    # subdivide long edges so vertex moves can bend the path smoothly around risk
    total = 0
    for i in range(cur.shape[0] - 1):
        total += 1 + int(math.hypot(cur[i + 1, 0] - cur[i, 0], cur[i + 1, 1] - cur[i, 1]) / cfg.step_m)
    dense = np.empty((total + 1, 2))
    q = 0
    for i in range(cur.shape[0] - 1):
        k = 1 + int(math.hypot(cur[i + 1, 0] - cur[i, 0], cur[i + 1, 1] - cur[i, 1]) / cfg.step_m)
        for s in range(k):
            f = s / k
            dense[q, 0] = cur[i, 0] + f * (cur[i + 1, 0] - cur[i, 0])
            dense[q, 1] = cur[i, 1] + f * (cur[i + 1, 1] - cur[i, 1])
            q += 1
    dense[q] = cur[cur.shape[0] - 1]
    dd = np.empty(dense.shape[0])
    dj = np.empty(dense.shape[0])
    jd = _eval_from(rd, cfg, dense, np.int64(0), 0.0, 0.0, dd, dj)
    if jd <= j_cur + 1e-9:
        cur = dense
        pd = dd
        pj = dj
        j_cur = jd
    n_move = n_iter - n_short
    sigma0 = 0.5 * cfg.step_m
    td = np.empty(cur.shape[0])
    tj = np.empty(cur.shape[0])
    for it in range(n_move):
        m = cur.shape[0]
        if m <= 2:
            break
        sigma = sigma0 * (1.0 - it / n_move) + 0.05
        v = 1 + int(rand01(rng) * (m - 2))
        oe = cur[v, 0]
        on = cur[v, 1]
        cur[v, 0] = oe + sigma * randn(rng)
        cur[v, 1] = on + sigma * randn(rng)
        jc = _eval_from(rd, cfg, cur, v - 1, pd[v - 1], pj[v - 1], td, tj)
        if jc < j_cur - 1e-12:
            j_cur = jc
            pd[v - 1:] = td[v - 1:]
            pj[v - 1:] = tj[v - 1:]
        else:
            cur[v, 0] = oe
            cur[v, 1] = on
    # final shortcut pass removes vertices the moves made redundant
    cur, pd, pj, j_cur = _shortcut_pass(rd, cfg, cur, pd, pj, j_cur, n_short, rng, True)
    return cur, j_cur


def refined(prep, raw_path: np.ndarray, settings, rng) -> tuple[np.ndarray, float]:
    """(path, J) of a search's path refined under ``prep``; the raw path and inf where refining fails."""
    path, j = refine_path(prep.rd, prep.cfg, np.ascontiguousarray(raw_path), int(settings.refine_iterations), rng)
    return (path, float(j)) if math.isfinite(j) else (raw_path, j)


def ending_at_goal(prep, path: np.ndarray) -> np.ndarray:
    """``path`` on to the goal itself where it stops short of it (the tree's cheapest goal node
    lies on the near edge of the goal circle) and that last leg is valid: a mission that ends on
    the circle's edge stops the boat its acceptance radius short of it, outside the circle, and
    every new plan - the followed path, kept - ends at the same point (decision 217)."""
    goal = np.asarray(prep.problem.goal_enu_m, dtype=np.float64)
    p = np.asarray(path, dtype=np.float64).reshape(-1, 2)
    if len(p) < 2 or float(np.hypot(*(p[-1] - goal))) < 1e-6:
        return path
    # its last vertex moved onto the goal (no sliver of a last leg), else the goal added
    for cand in (np.vstack([p[:-1], goal]), np.vstack([p, goal])):
        cand = np.ascontiguousarray(cand)
        if evaluate_path(prep.rd, prep.cfg, cand)[0]:
            return cand
    return path


def fitted_schedule(traj) -> tuple[float, float]:
    """(t0_s, mean speed) of the least-squares line t = t0 + s / v through a timed trajectory."""
    s, t = traj.arc_length_m, traj.t_s
    if len(s) < 3 or s[-1] - s[0] < 1.0:
        return float(t[0]), 1.0
    slope, intercept = np.polyfit(s, t, 1)
    return float(intercept), float(1.0 / max(slope, 1e-6))
