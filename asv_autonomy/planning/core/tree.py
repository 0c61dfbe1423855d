"""The tree of RA-RRT*: sample, steer, validate, choose the parent, rewire - in compiled chunks
(the clock is read only by the caller between chunks: the core reads no clock).

Objective per edge (u -> v), the paper's J = alpha*D + (1-alpha)*beta*B (core.objective):
    cost(u, v) = alpha * |v - u| + (1 - alpha) * beta * integral_u^v h(x, t(x)) ds
with t(x) = t0 + (distance-to-come of u + s) / schedule speed + lag (arrival-time-indexed risk;
lag: the time the boat needs to come round onto its branch's first leg, rules.start_turn_lag)
and h evaluated with the own velocity along the edge.  Risk is integrated with the midpoint
rule at ``risk_step_m``; hard validity is checked every ``edge_step_m`` (core.validity).

Because risk depends on arrival time, a rewire that changes a node's distance-to-come changes the
risk of every edge below it: ``propagate`` recomputes them (and marks edges that became invalid
with infinite cost), so the invariant cost(child) == cost(parent) + edge_cost(parent, child)
always holds.  The heavy kernels release the GIL (nogil=True) so the node keeps ingesting while
it plans.  The three modes keep their meaning: alpha = 1 is classical RRT* on length (the sampler
is then uniform), alpha = 0 minimises integrated risk only, anything between trades.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Callable, NamedTuple

import numpy as np
from numba import njit

from asv_autonomy.planning.core.objective import combine, edge_risk
from asv_autonomy.planning.core.sampler import sample as _sample
from asv_autonomy.planning.core.validity import edge_valid
from asv_autonomy.planning.rules.start_turn_lag import start_lag
from asv_autonomy.planning.rules.turning_circle import corner_ok, rewire_corners_ok as _rewire_corners_ok

INF = np.inf


class Tree(NamedTuple):
    xy: np.ndarray          # (Nmax, 2)
    parent: np.ndarray      # (Nmax,) int64, -1 for the root
    cost: np.ndarray        # (Nmax,) J to come
    dist: np.ndarray        # (Nmax,) D to come (arrival time = t0 + dist / speed + lag)
    lag: np.ndarray         # (Nmax,) start-turn lag (s) of the node's branch (Cfg.start_lag_s)
    edge_len: np.ndarray    # (Nmax,) length of the edge from the parent
    edge_risk: np.ndarray   # (Nmax,) B of the edge from the parent
    first_child: np.ndarray
    next_sibling: np.ndarray
    is_goal: np.ndarray     # (Nmax,) bool
    count: np.ndarray       # (1,) int64
    rng: np.ndarray         # (1,) uint64 xorshift64* state
    stats: np.ndarray       # (6,) int64: iterations, sample rejects, invalid edges, rewires, added, propagated
    stack: np.ndarray       # (Nmax,) int64 scratch
    near: np.ndarray        # (Nmax,) int64 scratch


def new_tree(capacity: int, seed: int) -> Tree:
    cap = int(capacity)
    state = np.array([(int(seed) * 0x9E3779B97F4A7C15 + 0x2545F4914F6CDD1D) % (1 << 64) or 1], dtype=np.uint64)
    return Tree(
        xy=np.zeros((cap, 2)), parent=np.full(cap, -1, np.int64), cost=np.full(cap, INF), dist=np.zeros(cap),
        lag=np.zeros(cap),
        edge_len=np.zeros(cap), edge_risk=np.zeros(cap),
        first_child=np.full(cap, -1, np.int64), next_sibling=np.full(cap, -1, np.int64),
        is_goal=np.zeros(cap, np.bool_), count=np.zeros(1, np.int64), rng=state,
        stats=np.zeros(6, np.int64), stack=np.zeros(cap, np.int64), near=np.zeros(cap, np.int64))


@njit(cache=True, inline="always")
def node_time(cfg, tree, u):
    """Scheduled arrival time at tree node u."""
    return cfg.t0_s + tree.dist[u] / cfg.schedule_speed_mps + tree.lag[u]


@njit(cache=True, inline="always")
def depart_time(cfg, tree, u, e1, n1):
    """When the boat leaves node u toward (e1, n1): at the root, after coming round onto it."""
    if u == 0:
        return cfg.t0_s + start_lag(cfg, e1, n1)
    return node_time(cfg, tree, u)


@njit(cache=True)
def _link(tree, parent, child):
    tree.parent[child] = parent
    tree.next_sibling[child] = tree.first_child[parent]
    tree.first_child[parent] = child


@njit(cache=True)
def _unlink(tree, child):
    p = tree.parent[child]
    if p < 0:
        return
    c = tree.first_child[p]
    if c == child:
        tree.first_child[p] = tree.next_sibling[child]
    else:
        while c >= 0:
            nxt = tree.next_sibling[c]
            if nxt == child:
                tree.next_sibling[c] = tree.next_sibling[child]
                break
            c = nxt
    tree.next_sibling[child] = -1
    tree.parent[child] = -1


@njit(cache=True)
def propagate(rd, cfg, tree, root):
    """Recompute distance and cost of root's subtree after root changed parent."""
    top = 0
    c = tree.first_child[root]
    while c >= 0:
        tree.stack[top] = c
        top += 1
        c = tree.next_sibling[c]
    while top > 0:
        top -= 1
        v = tree.stack[top]
        u = tree.parent[v]
        tree.dist[v] = tree.dist[u] + tree.edge_len[v]
        tree.lag[v] = tree.lag[u]    # u is never the root here: root's children do not move
        if tree.cost[u] == INF:
            tree.cost[v] = INF
        elif cfg.time_dependent:
            t_u = node_time(cfg, tree, u)
            e0 = tree.xy[u, 0]
            n0 = tree.xy[u, 1]
            e1 = tree.xy[v, 0]
            n1 = tree.xy[v, 1]
            if edge_valid(rd, cfg, e0, n0, e1, n1, t_u):
                tree.edge_risk[v] = edge_risk(rd, cfg, e0, n0, e1, n1, t_u)
                tree.cost[v] = tree.cost[u] + combine(cfg, tree.edge_len[v], tree.edge_risk[v])
            else:
                tree.cost[v] = INF
        else:
            tree.cost[v] = tree.cost[u] + combine(cfg, tree.edge_len[v], tree.edge_risk[v])
        tree.stats[5] += 1
        c = tree.first_child[v]
        while c >= 0:
            tree.stack[top] = c
            top += 1
            c = tree.next_sibling[c]


@njit(cache=True)
def init_root(tree, e, n):
    tree.xy[0, 0] = e
    tree.xy[0, 1] = n
    tree.parent[0] = -1
    tree.cost[0] = 0.0
    tree.dist[0] = 0.0
    tree.lag[0] = 0.0
    tree.count[0] = 1


@njit(cache=True, nogil=True)
def grow(rd, cfg, sw, tree, n_iter):
    """Run up to n_iter RA-RRT* iterations (sample, steer, validate, choose parent, rewire)."""
    cap = tree.xy.shape[0]
    for _ in range(n_iter):
        n_nodes = tree.count[0]
        if n_nodes >= cap:
            return
        tree.stats[0] += 1
        er, nr, ok = _sample(rd, cfg, sw, tree)
        if not ok:
            continue
        # nearest (finite-cost nodes only: an invalidated branch does not grow)
        i_near = -1
        best = INF
        for i in range(n_nodes):
            if tree.cost[i] == INF:
                continue
            d2 = (tree.xy[i, 0] - er) ** 2 + (tree.xy[i, 1] - nr) ** 2
            if d2 < best:
                best = d2
                i_near = i
        if i_near < 0:
            return
        d = math.sqrt(best)
        if d < 1e-6:
            continue
        en = er
        nn = nr
        if d > cfg.step_m:
            en = tree.xy[i_near, 0] + (er - tree.xy[i_near, 0]) * cfg.step_m / d
            nn = tree.xy[i_near, 1] + (nr - tree.xy[i_near, 1]) * cfg.step_m / d
        t_near = depart_time(cfg, tree, i_near, en, nn)
        if not corner_ok(cfg, tree, i_near, en, nn) or not edge_valid(rd, cfg, tree.xy[i_near, 0], tree.xy[i_near, 1],
                                                                      en, nn, t_near):
            tree.stats[2] += 1
            continue
        # neighbourhood: RRT* radius shrinking with the tree, never below one step
        nf = float(n_nodes + 1)
        radius = cfg.gamma_m * math.sqrt(math.log(nf) / nf)
        if radius > cfg.max_radius_m:
            radius = cfg.max_radius_m
        if radius < cfg.step_m:
            radius = cfg.step_m
        r2 = radius * radius
        k = 0
        for i in range(n_nodes):
            if tree.cost[i] == INF:
                continue
            d2 = (tree.xy[i, 0] - en) ** 2 + (tree.xy[i, 1] - nn) ** 2
            if d2 <= r2:
                tree.near[k] = i
                k += 1
        # choose parent: the near node that minimises cost-to-come through it.  Candidates are
        # visited in order of the lower bound cost + alpha*length (risk >= 0), so the expensive
        # risk integral is computed only while a candidate can still win.
        len_near = math.hypot(en - tree.xy[i_near, 0], nn - tree.xy[i_near, 1])
        risk_near = edge_risk(rd, cfg, tree.xy[i_near, 0], tree.xy[i_near, 1], en, nn, t_near)
        parent = i_near
        best_cost = tree.cost[i_near] + combine(cfg, len_near, risk_near)
        best_len = len_near
        best_risk = risk_near
        bounds = np.empty(k)
        for q in range(k):
            i = tree.near[q]
            bounds[q] = tree.cost[i] + cfg.alpha * math.hypot(en - tree.xy[i, 0], nn - tree.xy[i, 1])
        order = np.argsort(bounds)
        for qq in range(k):
            q = order[qq]
            if bounds[q] >= best_cost:
                break
            i = tree.near[q]
            if i == i_near:
                continue
            li = math.hypot(en - tree.xy[i, 0], nn - tree.xy[i, 1])
            t_i = depart_time(cfg, tree, i, en, nn)
            ri = edge_risk(rd, cfg, tree.xy[i, 0], tree.xy[i, 1], en, nn, t_i)
            ci = tree.cost[i] + combine(cfg, li, ri)
            if ci < best_cost and corner_ok(cfg, tree, i, en, nn) and edge_valid(rd, cfg, tree.xy[i, 0], tree.xy[i, 1],
                                                                                 en, nn, t_i):
                parent = i
                best_cost = ci
                best_len = li
                best_risk = ri
        v = n_nodes
        tree.xy[v, 0] = en
        tree.xy[v, 1] = nn
        tree.first_child[v] = -1
        tree.next_sibling[v] = -1
        _link(tree, parent, v)
        tree.edge_len[v] = best_len
        tree.edge_risk[v] = best_risk
        tree.dist[v] = tree.dist[parent] + best_len
        tree.lag[v] = start_lag(cfg, en, nn) if parent == 0 else tree.lag[parent]
        tree.cost[v] = best_cost
        tree.is_goal[v] = math.hypot(en - cfg.goal_east_m, nn - cfg.goal_north_m) <= cfg.goal_radius_m
        tree.count[0] = n_nodes + 1
        tree.stats[4] += 1
        # rewire: route neighbours through the new node where that is cheaper
        t_v = node_time(cfg, tree, v)
        for q in range(k):
            i = tree.near[q]
            if i == parent or i == 0:
                continue
            li = math.hypot(en - tree.xy[i, 0], nn - tree.xy[i, 1])
            if best_cost + cfg.alpha * li >= tree.cost[i] - 1e-9:
                continue
            ri = edge_risk(rd, cfg, en, nn, tree.xy[i, 0], tree.xy[i, 1], t_v)
            ci = best_cost + combine(cfg, li, ri)
            if ci < tree.cost[i] - 1e-9 and _rewire_corners_ok(cfg, tree, v, i, li) and edge_valid(
                    rd, cfg, en, nn, tree.xy[i, 0], tree.xy[i, 1], t_v):
                _unlink(tree, i)
                _link(tree, v, i)
                tree.edge_len[i] = li
                tree.edge_risk[i] = ri
                tree.dist[i] = tree.dist[v] + li
                tree.lag[i] = tree.lag[v]
                tree.cost[i] = ci
                tree.stats[3] += 1
                propagate(rd, cfg, tree, i)


@njit(cache=True)
def best_goal_node(tree):
    best = -1
    bc = INF
    for i in range(tree.count[0]):
        if tree.is_goal[i] and tree.cost[i] < bc:
            bc = tree.cost[i]
            best = i
    return best, bc


class Termination:
    """OMPL-style termination condition with an injected clock.

    Stops once a solution exists and either budget is spent; without a solution it
    carries on up to the hard caps.
    """

    def __init__(self, iterations: int, time_s: float, max_iterations: int, max_time_s: float,
                 clock: Callable[[], float] = time.perf_counter):
        self.iterations, self.time_s = iterations, time_s
        self.max_iterations, self.max_time_s = max_iterations, max_time_s
        self.clock = clock
        self.t_start = clock()

    def elapsed_s(self) -> float:
        return self.clock() - self.t_start

    def __call__(self, iterations_done: int, has_solution: bool) -> bool:
        el = self.elapsed_s()
        if iterations_done >= self.max_iterations or el >= self.max_time_s:
            return True
        return has_solution and (iterations_done >= self.iterations or el >= self.time_s)

    @classmethod
    def from_settings(cls, s, clock=time.perf_counter) -> "Termination":
        return cls(s.iterations, s.time_budget_s, max(s.max_iterations, s.iterations),
                   max(s.max_time_s, s.time_budget_s), clock)


@dataclass(frozen=True, eq=False)
class PlannerResult:
    path_enu_m: np.ndarray | None     # (K, 2) raw tree path (start .. goal), None if unsolved
    cost: float
    iterations: int
    tree_size: int
    stats: dict
    tree_xy: np.ndarray
    tree_parent: np.ndarray
    tree_cost: np.ndarray
    tree_dist: np.ndarray
    tree_edge_len: np.ndarray
    tree_edge_risk: np.ndarray
    tree_lag: np.ndarray              # start-turn lag (s) of each node's branch (Tree.lag)

    @property
    def solved(self) -> bool:
        return self.path_enu_m is not None

    def edges(self) -> np.ndarray:
        """(E, 2, 2) tree edges for plots."""
        idx = np.nonzero(self.tree_parent[: self.tree_size] >= 0)[0]
        return np.stack([self.tree_xy[self.tree_parent[idx]], self.tree_xy[idx]], axis=1)


class RARRTStar:
    CHUNK = 64

    def __init__(self, problem, checker, objective, sampler, settings, seed: int):
        self.problem, self.checker, self.objective, self.sampler = problem, checker, objective, sampler
        self.settings, self.seed = settings, int(seed)
        self.cfg = checker.cfg
        capacity = min(max(settings.max_iterations, settings.iterations) + 2, 200_000)
        self.tree = new_tree(capacity, self.seed)
        init_root(self.tree, *problem.start_enu_m)

    def path_to(self, node: int) -> np.ndarray:
        """The tree path from the start to ``node``, finished at the goal point itself when the
        last short hop to it is valid."""
        tree, cfg = self.tree, self.cfg
        idx = []
        i = int(node)
        while i >= 0:
            idx.append(i)
            i = int(tree.parent[i])
        path = tree.xy[idx[::-1]].copy()
        goal = np.array(self.problem.goal_enu_m)
        t_last = float(node_time(cfg, tree, int(node)))
        if np.hypot(*(path[-1] - goal)) > 1e-6 and self.checker.edge_valid(path[-1], goal, t_last):
            path = np.vstack([path, goal])
        return path

    def solve(self, termination: Callable[[int, bool], bool]) -> PlannerResult:
        tree, rd, cfg = self.tree, self.checker.rd, self.cfg
        # A tree that has stopped growing without reaching the goal is boxed in (a start hemmed
        # in by traffic: every edge out of it meets a target's domain in time); the search then
        # ends after stall_iterations more, not at max_iterations - a failing try must not eat
        # the time the next one (slower, relaxed, or on a fresher snapshot) needs.
        stall = int(getattr(self.settings, "stall_iterations", 0) or 0)
        grown_n, grown_at = int(tree.count[0]), 0
        self.stalled = False
        while True:
            best, _ = best_goal_node(tree)
            it = int(tree.stats[0])
            if termination(it, best >= 0) or tree.count[0] >= tree.xy.shape[0]:
                break
            if tree.count[0] != grown_n:
                grown_n, grown_at = int(tree.count[0]), it
            elif stall and best < 0 and it - grown_at >= stall:
                self.stalled = True
                break
            grow(rd, cfg, self.sampler.weights, tree, self.CHUNK)
        best, cost = best_goal_node(tree)
        path = None
        if best >= 0 and math.isfinite(cost):
            path = self.path_to(best)
            cost = self.objective.path_cost(path)[0]
        n = int(tree.count[0])
        stats = dict(zip(("iterations", "sample_rejects", "invalid_edges", "rewires", "added", "propagated"),
                         (int(x) for x in tree.stats)))
        return PlannerResult(path, float(cost), int(tree.stats[0]), n, stats, tree.xy[:n].copy(),
                             tree.parent[:n].copy(), tree.cost[:n].copy(), tree.dist[:n].copy(),
                             tree.edge_len[:n].copy(), tree.edge_risk[:n].copy(), tree.lag[:n].copy())
