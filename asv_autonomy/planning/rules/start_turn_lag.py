"""The start-turn lag: among traffic a stopped boat's branches are scheduled as late as the boat
will be after coming round onto their first leg (docs/decisions/210-start-turn-lag.md).  A
stopped boat turning 170 degrees runs ~9 s behind a cruise schedule - more than the time margin
sweeps.  While it comes round it is at the start, so the start must stay clear meanwhile.

Only at standstill (under way the start cone keeps the first leg within 60 degrees and the
lead-in arc is sailed at speed - a lag there would let the tree "wait" for a target to pass),
only on the cruise schedule (a schedule fitted to a timed trajectory has the turn in it), never
in exact checks.  ``planner.start_turn_lag = false`` turns it off.
"""

from __future__ import annotations

import functools
import math

import numpy as np
from numba import njit

from asv_autonomy.planning.core.domains import targets_clear
from asv_autonomy.planning.core.problem import start_course, under_way
from asv_autonomy.planning.rules.base import Rule
from asv_autonomy.planning.turning import STANDSTILL_LEAD_M, STANDSTILL_TURN_RADIUS_M

RULE = Rule("start_turn_lag", settings=("start_turn_lag",),
            # (K,) extra time (s) the boat needs, beyond a straight start, to come round onto a first
            # leg k * 180 / (K - 1) degrees off Cfg.start_dir; every node carries its branch's (Tree.lag)
            cfg_fields=(("start_lag_s", "array", np.zeros(0)),), record="210-start-turn-lag")


def lags_for(snapshot, settings) -> tuple:
    """The problem's start-turn lags (ProblemDefinition.start_turn_lags_s): a stopped boat among
    traffic that knows where it points; () otherwise."""
    if (settings.start_turn_lag and snapshot.targets and not under_way(snapshot.ownship)
            and start_course(snapshot.ownship) is not None):
        return start_turn_lags_s(snapshot.limits)
    return ()


def configure(problem, exact: bool, among_traffic: bool) -> dict:
    """Cfg fields on the cruise schedule (setup.on_fitted_schedule drops them on a fitted one)."""
    if exact or not among_traffic or problem.start_heading_rad is None or len(problem.start_turn_lags_s) < 2:
        return {}
    return {"start_lag_s": np.ascontiguousarray(problem.start_turn_lags_s, dtype=np.float64)}


def active(cfg) -> bool:
    return len(cfg.start_lag_s) > 0


def off() -> dict:
    """Cfg fields on a schedule fitted to a timed trajectory: the turn is in it already."""
    return {"start_lag_s": np.zeros(0)}


START_LAG_STEP_DEG = 15.0
START_LAG_TAIL_M = 40.0


def start_turn_lags_s(limits) -> tuple:
    """Extra time (s) a stopped boat needs, beyond a straight start, to reach a point 40 m out
    along a first leg 0, 15, ... 180 degrees off its heading: it sails the standstill lead-in
    (post.lead_in: a run along the heading, then a tight arc) under the same jerk-limited
    timing as a plan.  The tree plans positions on a constant-cruise schedule; this is how late
    each branch really is."""
    return _start_turn_lags(limits)


@functools.lru_cache(maxsize=64)
def _start_turn_lags(limits) -> tuple:
    from asv_autonomy.planning.post.smoothing import SmoothedPath
    from asv_autonomy.planning.post.timing import time_parameterise

    def late_s(theta: float) -> float:
        lead, radius = STANDSTILL_LEAD_M * min(1.0, theta / (0.5 * math.pi)), STANDSTILL_TURN_RADIUS_M
        step = 0.25
        s_lead = np.linspace(0.0, lead, max(2, int(math.ceil(lead / step)) + 1))
        a = np.linspace(0.0, theta, max(2, int(math.ceil(radius * theta / step)) + 1))[1:]
        s_tail = np.linspace(0.0, START_LAG_TAIL_M, int(START_LAG_TAIL_M / step) + 1)[1:]
        arc_end = np.array([radius * (1.0 - math.cos(theta)), lead + radius * math.sin(theta)])
        pts = np.vstack([np.c_[np.zeros_like(s_lead), s_lead],
                         np.c_[radius * (1.0 - np.cos(a)), lead + radius * np.sin(a)],
                         arc_end + np.outer(s_tail, [math.sin(theta), math.cos(theta)])])
        heading = np.r_[np.zeros_like(s_lead), a, np.full(len(s_tail), theta)]
        kappa = np.r_[np.zeros_like(s_lead), np.full(len(a), 1.0 / radius if theta > 0 else 0.0), np.zeros(len(s_tail))]
        s = np.r_[0.0, np.cumsum(np.hypot(*np.diff(pts, axis=0).T))]
        traj = time_parameterise(SmoothedPath(pts, s, heading, kappa, "polyline", float(s[-1])), limits,
                                 start_speed_mps=0.0, end_speed_mps=float(limits.cruise_speed_mps), dt_s=0.5)
        return float(traj.t_s[-1]) - float(np.hypot(*pts[-1])) / float(limits.cruise_speed_mps)

    angles = np.radians(np.arange(0.0, 180.0 + 1e-9, START_LAG_STEP_DEG))
    late = np.array([late_s(float(th)) for th in angles])
    # coming further round never takes less time (the lead-in's length steps at 90 degrees)
    return tuple(float(x) for x in np.maximum.accumulate(np.maximum(late - late[0], 0.0)))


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
def path_lag(cfg, path):
    """Start-turn lag of a path that begins at the start (0 for one that does not)."""
    if path.shape[0] < 2 or path[0, 0] != cfg.start_east_m or path[0, 1] != cfg.start_north_m:
        return 0.0
    return start_lag(cfg, path[1, 0], path[1, 1])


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
def clear_while_coming_round(rd, cfg, t0):
    """An edge leaving the start at t0, after its start-turn lag: the boat comes round at the start
    from the schedule's start until then, so the start must be clear meanwhile (every
    max(time margin, 0.5 s))."""
    if t0 > cfg.t0_s:
        k = 0.0
        dt = max(cfg.time_margin_s, 0.5)
        while k * dt < t0 - cfg.t0_s:
            if not start_clear_while_turning(rd, cfg, cfg.t0_s + k * dt):
                return False
            k += 1.0
    return True
