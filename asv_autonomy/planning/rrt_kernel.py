"""Compiled inner loops of RA-RRT* (numba).

The heavy kernels release the GIL (nogil=True) so the node keeps ingesting while it plans.

The Python side (:mod:`asv_autonomy.planning.rrt_star`) owns the problem, the
sampler settings, the objective weights and the termination condition; this
module grows the tree a chunk of iterations at a time over plain arrays, so the
clock is read only by the caller between chunks (the core reads no clock).

Objective per edge (u -> v), the paper's J = alpha*D + (1-alpha)*beta*B:
    cost(u, v) = alpha * |v - u| + (1 - alpha) * beta * integral_u^v h(x, t(x)) ds
with t(x) = t0 + (distance-to-come of u + s) / cruise_speed + lag (arrival-time-indexed risk;
lag: the time the boat needs to come round onto its branch's first leg, Cfg.start_lag_s)
and h evaluated with the own velocity along the edge.  Risk is integrated with the
midpoint rule at ``risk_step_m``; hard validity is checked every ``edge_step_m``.

Because risk depends on arrival time, a rewire that changes a node's
distance-to-come changes the risk of every edge below it: ``propagate``
recomputes them (and marks edges that became invalid with infinite cost), so the
invariant cost(child) == cost(parent) + edge_cost(parent, child) always holds.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

from asv_autonomy.risk.kernels import (clearance_at, heading_bin, min_target_distance, point_hazard, point_probs,
                            point_probs_binned, swept_distance_sq)

INF = np.inf


class Cfg(NamedTuple):
    alpha: float
    beta: float
    step_m: float
    goal_bias: float
    gamma_m: float
    max_radius_m: float
    edge_step_m: float
    risk_step_m: float
    hard_risk_limit: float      # <= 0: none
    land_clearance_m: float     # required clearance incl. lookup margin
    speed_mps: float            # own speed used in the risk evidence (DCPA along the edge)
    t0_s: float                 # schedule: arrival at distance-to-come d is t0_s + d / schedule_speed_mps
    east_min_m: float
    east_max_m: float
    north_min_m: float
    north_max_m: float
    goal_east_m: float
    goal_north_m: float
    goal_radius_m: float
    start_east_m: float
    start_north_m: float
    start_clearance_m: float    # clearance at the start (escape ramp), 1e9 when the start is clear
    target_sep0_m: np.ndarray   # (T,) separation from the start at t0 if under the escape rule, else ESCAPE_NONE_M (1e18)
    time_dependent: bool        # targets present: edge risk depends on arrival time
    time_margin_s: float        # target domains are swept over +-this around the predicted time
    schedule_speed_mps: float   # mean speed of the schedule (cruise, or fitted to a timed trajectory)
    sw_east_min_m: float        # sampling-weight raster origin / resolution
    sw_north_min_m: float
    sw_resolution_m: float
    target_margin_m: float = 0.0    # planning only: target domains grown by this (0 in exact checks)
    # planning only: (T, 3) rays [unit east, unit north, length] in each target's frame that no
    # edge may cross (planning.passing: keep the side the followed plan passes on); (0, 3): none
    side_rays: np.ndarray = np.zeros((0, 3))
    # planning only: an edge leaving the start must head within acos(start_cone_cos) of the unit
    # vector start_dir (the own ship's course when under way); start_cone_cos < -1: no limit
    start_dir_east: float = 0.0
    start_dir_north: float = 0.0
    start_cone_cos: float = -2.0
    # planning only: (T,) growth (m per s of prediction) of each target's domain, capped at
    # target_growth_cap_m - a manoeuvring target's course is uncertain (see make_cfg)
    target_growth_mps: np.ndarray = np.zeros(0)
    target_growth_cap_m: float = 0.0
    # planning only: (K,) extra time (s) the boat needs, beyond a straight start, to come round
    # onto a first leg that leaves the start k * 180 / (K - 1) degrees off start_dir (a stopped
    # boat turning 170 degrees runs ~9 s behind the cruise schedule); every node's arrival time
    # carries the lag of its branch's first leg (Tree.lag).  (0,): no lag
    start_lag_s: np.ndarray = np.zeros(0)
    # planning only: a corner of a branch within corner_near_m (distance to come) of the start
    # must be one a boat whose tightest circle is corner_radius_m can round (corner_fits): a
    # short first edge and then a reversal is a turn on the spot.  0: no limit (standstill)
    corner_radius_m: float = 0.0
    corner_near_m: float = 0.0
    # target domains carry the planning margins (target_margin_m, growth, time sweep) only up to
    # this long (s) after t0_s, the exact domain beyond (the followed path's check,
    # PlannerSettings.keep_target_horizon_s); 1e18: the whole prediction
    target_horizon_s: float = 1e18
    # planning only: under the escape rule (target_sep0_m), the separation from an escaping
    # target must also, from escape_ramp_after_s after t0_s on, be no less than the start's at
    # t0_s and grow from it to the domain (+ margin) at escape_ramp_mps - beating holding is
    # not enough where holding is itself a collision (a target whose track crosses the start;
    # safety campaign 42, multi-20@0.2).  escape_ramp_mps <= 0: no ramp (beating holding suffices)
    escape_ramp_after_s: float = 0.0
    escape_ramp_mps: float = 0.0
    escape_ramp_tau_s: float = 0.0     # ... the ramp's domain swept over +-this (the start-up lag)


def _declared(annotation) -> str:
    name = getattr(annotation, "__forward_arg__", annotation)      # ForwardRef under __future__.annotations
    return name if isinstance(name, str) else name.__name__


_CASTS = {"float": float, "bool": bool, "np.ndarray": lambda v: np.ascontiguousarray(v, dtype=np.float64)}
_CFG_CASTS = tuple(_CASTS[_declared(a)] for a in Cfg.__annotations__.values())   # KeyError: a new kind of field


def typed_cfg(cfg: Cfg) -> Cfg:
    """``cfg`` with every field of its declared type: floats as float, flags as bool, arrays as
    C-contiguous float64.  numba compiles a kernel once per typing of its arguments, so one int
    where a float is declared (integer chart bounds, a setting written ``1`` in a TOML file) had
    every kernel that takes a Cfg compiled again - seconds to minutes inside a planning call
    with a deadline.  The values are unchanged."""
    return Cfg(*(cast(v) for cast, v in zip(_CFG_CASTS, cfg)))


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


# ----------------------------------------------------------------------------- random numbers
@njit(cache=True)
def rand01(state):
    """xorshift64* -> uniform [0, 1).  Explicit state: same seed, same tree."""
    x = state[0]
    x ^= x >> np.uint64(12)
    x ^= x << np.uint64(25)
    x ^= x >> np.uint64(27)
    state[0] = x
    r = x * np.uint64(2685821657736338717)
    return float(r >> np.uint64(11)) * (1.0 / 9007199254740992.0)


@njit(cache=True)
def randn(state):
    u1 = rand01(state)
    u2 = rand01(state)
    if u1 < 1e-300:
        u1 = 1e-300
    return math.sqrt(-2.0 * math.log(u1)) * math.cos(2.0 * math.pi * u2)


# ----------------------------------------------------------------------------- edges
ESCAPE_SLOPE = 0.5   # required clearance grows this many metres per metre away from a start inside it
ESCAPE_SLOPE_TARGET = 0.25   # a way out of a target's domain beats holding by this many metres per metre sailed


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
def targets_clear(rd, cfg, e, n, t):
    """Clear of every target's domain swept over [t - tau, t + tau].

    A start that is already inside a target's domain (the target closed in faster than we
    could replan) is allowed out.  The fallback is to stop (HOLD), so a way out must do
    better than holding: for that target the separation at each predicted time must exceed
    the separation a boat stopped at the start would have then, by ESCAPE_SLOPE_TARGET per
    metre sailed, up to the full domain - and, with Cfg.escape_ramp_mps, at least a requirement
    that ramps back up to the full domain after the escape window.  (No sweep for it: a swept
    track through the start would make every direction, even toward the target, look the same.)"""
    # beyond the horizon (Cfg.target_horizon_s) only the exact domain: no margin, growth or sweep
    far = t - cfg.t0_s > cfg.target_horizon_s
    tau = 0.0 if far else cfg.time_margin_s
    margin = 0.0 if far else cfg.target_margin_m
    for j in range(rd.targets.shape[0]):
        ve = rd.targets[j, 2]
        vn = rd.targets[j, 3]
        dt = t - rd.targets[j, 4]
        req = rd.targets[j, 5] + margin
        sep0 = cfg.target_sep0_m[j]
        if sep0 < req:
            tx = rd.targets[j, 0] + ve * dt
            ty = rd.targets[j, 1] + vn * dt
            dx = tx - e
            dy = ty - n
            hold = math.hypot(tx - cfg.start_east_m, ty - cfg.start_north_m)
            r2 = hold + ESCAPE_SLOPE_TARGET * math.hypot(e - cfg.start_east_m, n - cfg.start_north_m)
            full = req
            if r2 < req:
                req = r2
            # Tolerance: at the start itself sep == hold, and hypot(x, y)**2 may round above x*x + y*y,
            # which would reject every edge (the root) and leave no way out at all.
            if dx * dx + dy * dy < req * req - 1e-6:
                return False
            late = t - cfg.t0_s - cfg.escape_ramp_after_s
            if cfg.escape_ramp_mps > 0.0 and late >= 0.0:
                # ... and, after the escape window, no closer than the start is now, opening up to
                # the domain at escape_ramp_mps - swept, as the timed boat runs behind the cruise
                # schedule while it gathers speed
                d0 = cfg.t0_s - rd.targets[j, 4]
                now = math.hypot(rd.targets[j, 0] + ve * d0 - cfg.start_east_m, rd.targets[j, 1] + vn * d0 - cfg.start_north_m)
                ramp = now + cfg.escape_ramp_mps * late
                if ramp > full:
                    ramp = full
                if swept_distance_sq(rd, j, e, n, t, cfg.escape_ramp_tau_s) < ramp * ramp:
                    return False
            continue
        if cfg.target_growth_mps.shape[0] > j and dt > 0.0 and not far:
            req += min(cfg.target_growth_mps[j] * dt, cfg.target_growth_cap_m)
        if swept_distance_sq(rd, j, e, n, t, tau) < req * req:
            return False
    return True


@njit(cache=True)
def start_clear_while_turning(rd, cfg, t):
    """Is the start clear at time t for a boat still coming round on it (start-turn lag)?  As
    targets_clear, except for a target under the escape rule whose domain (+ the planning
    margin) does not hold the start yet at t0 - only its swept track does: "no worse than
    holding" holds trivially at the start, so it would let a branch wait there while the
    target runs over it; the start must stay outside that domain while the boat waits.  Its
    position is known - the boat is there - so the domain is not swept.  (A start already
    inside the domain at t0 keeps the escape rule: waiting to turn away beats holding.)"""
    for j in range(rd.targets.shape[0]):
        req = rd.targets[j, 5] + cfg.target_margin_m
        if cfg.target_sep0_m[j] < req:
            d0 = cfg.t0_s - rd.targets[j, 4]
            e0 = rd.targets[j, 0] + rd.targets[j, 2] * d0 - cfg.start_east_m
            n0 = rd.targets[j, 1] + rd.targets[j, 3] * d0 - cfg.start_north_m
            if e0 * e0 + n0 * n0 < req * req:
                continue
            dt = t - rd.targets[j, 4]
            dx = rd.targets[j, 0] + rd.targets[j, 2] * dt - cfg.start_east_m
            dy = rd.targets[j, 1] + rd.targets[j, 3] * dt - cfg.start_north_m
            if dx * dx + dy * dy < req * req:
                return False
    # the targets not under the escape rule, as everywhere
    return targets_clear(rd, cfg, cfg.start_east_m, cfg.start_north_m, t)


@njit(cache=True)
def crosses_side_ray(rd, cfg, e0, n0, e1, n1, t0, t1):
    """Does the edge, seen from a target (own position minus the target's predicted position:
    a straight segment, both move uniformly), cross that target's side ray?"""
    for j in range(cfg.side_rays.shape[0]):
        length = cfg.side_rays[j, 2]
        if length <= 0.0:
            continue
        ue = cfg.side_rays[j, 0]
        un = cfg.side_rays[j, 1]
        ve = rd.targets[j, 2]
        vn = rd.targets[j, 3]
        ts = rd.targets[j, 4]
        x0 = e0 - (rd.targets[j, 0] + ve * (t0 - ts))
        y0 = n0 - (rd.targets[j, 1] + vn * (t0 - ts))
        dx = e1 - (rd.targets[j, 0] + ve * (t1 - ts)) - x0
        dy = n1 - (rd.targets[j, 1] + vn * (t1 - ts)) - y0
        den = dx * un - dy * ue
        if abs(den) < 1e-12:
            continue
        s = -(x0 * un - y0 * ue) / den
        if s < 0.0 or s > 1.0:
            continue
        lam = (x0 + s * dx) * ue + (y0 + s * dy) * un
        if 0.0 <= lam <= length:
            return True
    return False


@njit(cache=True, inline="always")
def start_lag(cfg, e1, n1):
    """Start-turn lag (s) of a first leg from the start toward (e1, n1): Cfg.start_lag_s
    interpolated at the leg's angle off the start direction."""
    k = cfg.start_lag_s.shape[0]
    if k == 0:
        return 0.0
    de = e1 - cfg.start_east_m
    dn = n1 - cfg.start_north_m
    length = math.hypot(de, dn)
    if length < 1e-9:
        return 0.0
    c = (de * cfg.start_dir_east + dn * cfg.start_dir_north) / length
    c = min(max(c, -1.0), 1.0)
    x = math.acos(c) / math.pi * (k - 1)
    i = int(x)
    if i >= k - 1:
        return cfg.start_lag_s[k - 1]
    f = x - i
    return cfg.start_lag_s[i] * (1.0 - f) + cfg.start_lag_s[i + 1] * f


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


@njit(cache=True, inline="always")
def path_lag(cfg, path):
    """Start-turn lag of a path that begins at the start (0 for one that does not)."""
    if path.shape[0] < 2 or path[0, 0] != cfg.start_east_m or path[0, 1] != cfg.start_north_m:
        return 0.0
    return start_lag(cfg, path[1, 0], path[1, 1])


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
def edge_valid(rd, cfg, e0, n0, e1, n1, t0):
    """Hard validity: inside bounds, clear of land/shallows, clear of target domains at the
    predicted time, (optionally) below the hard risk limit, not across a side ray, and (leaving
    the start) within the start cone."""
    length = math.hypot(e1 - e0, n1 - n0)
    at_start = e0 == cfg.start_east_m and n0 == cfg.start_north_m
    if (cfg.start_cone_cos >= -1.0 and at_start and length > 1e-9
            and (e1 - e0) * cfg.start_dir_east + (n1 - n0) * cfg.start_dir_north < cfg.start_cone_cos * length):
        return False    # leaves the start further off the course than a boat under way can turn
    if t0 > cfg.t0_s and at_start:
        # leaving the start after a start-turn lag: the boat comes round near the start meanwhile
        k = 0.0
        dt = max(cfg.time_margin_s, 0.5)
        while k * dt < t0 - cfg.t0_s:
            if not start_clear_while_turning(rd, cfg, cfg.t0_s + k * dt):
                return False
            k += 1.0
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


@njit(cache=True)
def edge_risk(rd, cfg, e0, n0, e1, n1, t0):
    """B of one edge: midpoint-rule integral of h over arc length (metres)."""
    length = math.hypot(e1 - e0, n1 - n0)
    if length <= 1e-12:
        return 0.0
    m = int(math.ceil(length / cfg.risk_step_m))
    ds = length / m
    ve = cfg.speed_mps * (e1 - e0) / length
    vn = cfg.speed_mps * (n1 - n0) / length
    kb = heading_bin(ve, vn, rd.grounding_state.shape[0])
    w0 = rd.weights[0]
    w1 = rd.weights[1]
    total = 0.0
    for k in range(m):
        f = (k + 0.5) / m
        pc, pg = point_probs_binned(rd, e0 + f * (e1 - e0), n0 + f * (n1 - n0), t0 + f * length / cfg.schedule_speed_mps, ve, vn, kb)
        total += (w0 * pc + w1 * pg) * ds
    return total


@njit(cache=True, inline="always")
def combine(cfg, length, risk):
    return cfg.alpha * length + (1.0 - cfg.alpha) * cfg.beta * risk


# ----------------------------------------------------------------------------- tree bookkeeping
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


@njit(cache=True)
def _sample(rd, cfg, sw, tree):
    if rand01(tree.rng) < cfg.goal_bias:
        return cfg.goal_east_m, cfg.goal_north_m, True
    ny = sw.shape[0]
    nx = sw.shape[1]
    for _ in range(64):
        e = cfg.east_min_m + rand01(tree.rng) * (cfg.east_max_m - cfg.east_min_m)
        n = cfg.north_min_m + rand01(tree.rng) * (cfg.north_max_m - cfg.north_min_m)
        if clearance_at(rd, e, n) < cfg.land_clearance_m:
            tree.stats[1] += 1
            continue
        c = int((e - cfg.sw_east_min_m) / cfg.sw_resolution_m)
        r = int((n - cfg.sw_north_min_m) / cfg.sw_resolution_m)
        c = min(max(c, 0), nx - 1)
        r = min(max(r, 0), ny - 1)
        if rand01(tree.rng) < sw[r, c]:
            return e, n, True
        tree.stats[1] += 1
    return 0.0, 0.0, False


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
def _rewire_corners_ok(cfg, tree, v, i, li):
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


@njit(cache=True)
def best_goal_node(tree):
    best = -1
    bc = INF
    for i in range(tree.count[0]):
        if tree.is_goal[i] and tree.cost[i] < bc:
            bc = tree.cost[i]
            best = i
    return best, bc


# ----------------------------------------------------------------------------- whole paths
@njit(cache=True, nogil=True)
def evaluate_path(rd, cfg, path):
    """(valid, J, D, B) of a polyline with arrival times from its own arc length."""
    dist = 0.0
    risk = 0.0
    valid = True
    lag = path_lag(cfg, path)
    for i in range(path.shape[0] - 1):
        e0 = path[i, 0]
        n0 = path[i, 1]
        e1 = path[i + 1, 0]
        n1 = path[i + 1, 1]
        t0 = cfg.t0_s + dist / cfg.schedule_speed_mps + lag
        if valid and not (path_corner_ok(cfg, path, i, dist) and edge_valid(rd, cfg, e0, n0, e1, n1, t0)):
            valid = False
        risk += edge_risk(rd, cfg, e0, n0, e1, n1, t0)
        dist += math.hypot(e1 - e0, n1 - n0)
    return valid, combine(cfg, dist, risk), dist, risk


@njit(cache=True)
def _path_cost_if_valid(rd, cfg, path):
    valid, j, _, _ = evaluate_path(rd, cfg, path)
    return j if valid else INF


@njit(cache=True)
def _eval_from(rd, cfg, path, s, d_s, j_s, out_d, out_j):
    """Cost of path[s:] given distance d_s and cost j_s at vertex s (the prefix is unchanged, and
    so are its arrival times).  Fills out_d/out_j for vertices >= s; returns INF if invalid."""
    d = d_s
    j = j_s
    out_d[s] = d
    out_j[s] = j
    lag = path_lag(cfg, path)   # depends on path[1] only: a move of it re-evaluates from s = 0
    for i in range(s, path.shape[0] - 1):
        e0 = path[i, 0]
        n0 = path[i, 1]
        e1 = path[i + 1, 0]
        n1 = path[i + 1, 1]
        t0 = cfg.t0_s + d / cfg.schedule_speed_mps + lag
        if not (path_corner_ok(cfg, path, i, d) and edge_valid(rd, cfg, e0, n0, e1, n1, t0)):
            return INF
        length = math.hypot(e1 - e0, n1 - n0)
        j += combine(cfg, length, edge_risk(rd, cfg, e0, n0, e1, n1, t0))
        d += length
        out_d[i + 1] = d
        out_j[i + 1] = j
    return j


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
    """Local post-optimisation on the same objective (OMPL PathSimplifier-like):
    random shortcuts, then subdivision and random vertex moves with a shrinking step.
    Only moves that keep the path valid and lower J are accepted, so the result is
    never worse than the input.  A change at vertex v leaves the path before v (and its
    arrival times) untouched, so only the suffix is re-evaluated."""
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


@njit(cache=True, nogil=True)
def path_profile(rd, cfg, e, n, t, heading_ve, heading_vn, out_pc, out_pg, out_dtarget, out_clear):
    """Per-sample probabilities, target distance and land clearance along a timed curve."""
    for i in range(e.shape[0]):
        pc, pg = point_probs(rd, e[i], n[i], t[i], heading_ve[i], heading_vn[i])
        out_pc[i] = pc
        out_pg[i] = pg
        out_dtarget[i] = min_target_distance(rd, e[i], n[i], t[i])
        out_clear[i] = clearance_at(rd, e[i], n[i])


_COMPILED = False


def ensure_compiled(rd, cfg, sw) -> None:
    """Trigger JIT compilation (or the on-disk cache load) before any time budget starts.

    Runs every kernel once on a throw-away tree for the given problem's types."""
    global _COMPILED
    if _COMPILED:
        return
    tree = new_tree(8, 1)
    init_root(tree, cfg.east_min_m + 0.5 * (cfg.east_max_m - cfg.east_min_m),
              cfg.north_min_m + 0.5 * (cfg.north_max_m - cfg.north_min_m))
    grow(rd, cfg, sw, tree, 4)
    best_goal_node(tree)
    p = np.ascontiguousarray(tree.xy[:2])
    refine_path(rd, cfg, p, 2, np.array([np.uint64(3)]))
    z = np.zeros(1)
    path_profile(rd, cfg, z, z, z, z, z, np.empty(1), np.empty(1), np.empty(1), np.empty(1))
    _COMPILED = True
