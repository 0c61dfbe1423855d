"""The escape rule: a start whose target's swept domain already holds it (the target closed in
faster than the boat could replan) may leave - a way out must only beat holding there, by
ESCAPE_SLOPE_TARGET per metre sailed, up to the full domain (docs/decisions/213-escape-rule.md).
Without it every edge from the start fails and 'no_solution' leaves the boat stopped in the
target's way.  The window over which a target's track puts it under the rule is the planning
sweep (time margin + start-up lag) and, for a stopped boat, the longest start-turn lag; the exact
checks of the result use the same window and margin, or they would refuse the planner's way out.

The escape ramp (``planner.escape_ramp_mps``): where holding is itself a collision (the target's
track crosses the start) a way out that only beats holding may still run into the domain; a
second search also asks it, after the window, to be no closer to an escaping target than the
start is now and to open up to the domain (+ margin) at this rate.  The strategy takes its path
if, timed, it keeps clearly more of the margin (one rule for choosing among candidates).

Never relaxed; no fallback name (a way out of a target's domain is still a path to the goal).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from asv_autonomy.risk.kernels import swept_distance_sq_of
from asv_autonomy.planning.rules.base import Rule

# Cfg.target_sep0_m for a target not under the escape rule
ESCAPE_NONE_M = 1e18
# A way out of a target's domain beats holding by this many metres per metre sailed.
ESCAPE_SLOPE_TARGET = 0.25
# The escape ramp's domain is swept over the start-up lag and this much more (s): the timed boat
# runs behind the cruise schedule the tree plans on while it gathers speed.
ESCAPE_RAMP_TAU_S = 1.0
ESCAPE_RAMP_SEED = 7919     # the escape ramp's search draws its own samples (not the main try's)

RULE = Rule("escape", settings=("escape_ramp_mps",),
            cfg_fields=(
                # (T,) separation from the start at t0 if under the escape rule, else ESCAPE_NONE_M
                ("target_sep0_m", "array", np.zeros(0)),
                # the ramp: from escape_ramp_after_s after t0 on, no closer than the start now, opening
                # at escape_ramp_mps (<= 0: no ramp), its domain swept over +-escape_ramp_tau_s
                ("escape_ramp_after_s", "float", 0.0), ("escape_ramp_mps", "float", 0.0),
                ("escape_ramp_tau_s", "float", 0.0)),
            record="213-escape-rule")


def start_separations_m(targets: np.ndarray, start_enu_m, t0_s: float, tau_s: float = 0.0) -> np.ndarray:
    """Distance from the start to each target's track swept over [t0 - tau, t0 + tau]."""
    if len(targets) == 0:
        return np.zeros(0)
    e, n = start_enu_m
    dt = t0_s - targets[:, 4]
    ax = targets[:, 0] + targets[:, 2] * (dt - tau_s) - e
    ay = targets[:, 1] + targets[:, 3] * (dt - tau_s) - n
    sx, sy = 2.0 * tau_s * targets[:, 2], 2.0 * tau_s * targets[:, 3]
    l2 = sx * sx + sy * sy
    f = np.clip(np.where(l2 > 1e-12, -(ax * sx + ay * sy) / np.where(l2 > 1e-12, l2, 1.0), 0.0), 0.0, 1.0)
    return np.hypot(ax + f * sx, ay + f * sy)


def escape_window_for(problem, settings, lag_s: float) -> float:
    """The window (s) over which a target's track near the start puts it under the escape rule:
    the planning sweep (time margin + start-up lag) and, for a stopped boat among traffic, the
    longest start-turn lag - it may sit at the start that long while it comes round, and every
    branch must find the start clear meanwhile."""
    turn = max(problem.start_turn_lags_s) if problem.start_turn_lags_s else 0.0
    return float(settings.time_margin_s + lag_s + turn)


def escape_mask(targets: np.ndarray, start_enu_m, t0_s: float, window_s: float, margin_m: float = 0.0) -> np.ndarray:
    """Targets under the escape rule: their track swept over [t0 - w, t0 + w] comes within
    their domain radius (+ the planning margin) of the start.  The planner and the exact checks
    of its result must use the same window and margin, or the exact check rejects the planner's
    way out."""
    tg = np.asarray(targets, dtype=np.float64).reshape(-1, 6)
    if len(tg) == 0:
        return np.zeros(0, dtype=bool)
    return start_separations_m(tg, start_enu_m, t0_s, window_s) < tg[:, 5] + margin_m


def configure(problem, settings, targets: np.ndarray, window_s: float) -> dict:
    """Cfg.target_sep0_m - in planning and in exact checks alike (both with the planning margin:
    the trigger must be the planner's own)."""
    if not len(targets):
        return {"target_sep0_m": np.zeros(0)}
    sep0 = start_separations_m(targets, problem.start_enu_m, problem.t0_s, window_s)
    escaping = escape_mask(targets, problem.start_enu_m, problem.t0_s, window_s, float(settings.target_margin_m))
    return {"target_sep0_m": np.where(escaping, sep0, ESCAPE_NONE_M)}


def escaping(cfg) -> np.ndarray:
    """Targets under the escape rule in ``cfg``."""
    return cfg.target_sep0_m < ESCAPE_NONE_M


def ramp(settings, window_s: float, lag_s: float) -> dict:
    """Cfg fields of the escape ramp's search."""
    return {"escape_ramp_after_s": float(window_s), "escape_ramp_mps": float(settings.escape_ramp_mps),
            "escape_ramp_tau_s": float(lag_s) + ESCAPE_RAMP_TAU_S}


@njit(cache=True)
def escaping_clear(tg, j, e, n, t, req, start_e, start_n):
    """Target j (row j of the target rows ``tg``) under the escape rule: is (e, n) at t clear of
    it?  The separation must exceed the separation a boat stopped at the start would have then,
    by ESCAPE_SLOPE_TARGET per metre sailed, up to ``req`` (the domain + margin).  (No sweep: a
    swept track through the start would make every direction, even toward the target, look the
    same.)"""
    dt = t - tg[j, 4]
    tx = tg[j, 0] + tg[j, 2] * dt
    ty = tg[j, 1] + tg[j, 3] * dt
    dx = tx - e
    dy = ty - n
    hold = math.hypot(tx - start_e, ty - start_n)
    r2 = hold + ESCAPE_SLOPE_TARGET * math.hypot(e - start_e, n - start_n)
    if r2 < req:
        req = r2
    # Tolerance: at the start itself sep == hold, and hypot(x, y)**2 may round above x*x + y*y,
    # which would reject every edge (the root) and leave no way out at all.
    return not dx * dx + dy * dy < req * req - 1e-6


@njit(cache=True)
def ramp_clear(tg, j, e, n, t, req, start_e, start_n, t0_s, ramp_after_s, ramp_mps, ramp_tau_s):
    """... and, with the escape ramp (Cfg.escape_ramp_*), from ramp_after_s after t0 on no closer
    than the start is now, opening up to ``req`` at ramp_mps - swept over +-ramp_tau_s, as the
    timed boat runs behind the cruise schedule while it gathers speed."""
    late = t - t0_s - ramp_after_s
    if late < 0.0:
        return True
    d0 = t0_s - tg[j, 4]
    now = math.hypot(tg[j, 0] + tg[j, 2] * d0 - start_e, tg[j, 1] + tg[j, 3] * d0 - start_n)
    ramp_m = now + ramp_mps * late
    if ramp_m > req:
        ramp_m = req
    return not swept_distance_sq_of(tg, j, e, n, t, ramp_tau_s) < ramp_m * ramp_m
