"""The exact checks every plan passes, planned or followed: the timed samples against land (the
exact clearance, without the planning margin), the targets' hard domains at their predicted
positions (a target under the escape rule only asks a way out to beat holding), the hard risk
limit and the chart's bounds - and the margin a timed trajectory keeps round the targets, which
the strategy's choice among candidates and the smoothing's acceptance use
(docs/decisions/216-target-margins.md)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from asv_autonomy.risk.model import RiskModel
from asv_autonomy.world.snapshot import WorldSnapshot
from asv_autonomy.planning.core.objective import path_profile
from asv_autonomy.planning.core.problem import at_speed_fraction, startup_lag_s
from asv_autonomy.planning.core.validity import exact_clearance_required
from asv_autonomy.planning.rules.escape import escape_mask
from asv_autonomy.planning.settings import PlannerSettings
from asv_autonomy.planning.setup import exact_problem
from asv_autonomy.planning.types import Plan, Trajectory

# The tree keeps planner.target_margin_m round each target on its constant-cruise schedule, the
# exact check of the timed curve only the domain itself: smoothing, the slow-downs in corners and
# a followed path re-joined from where the boat is can spend the margin unnoticed.  A smoothed
# curve, a schedule pass or the followed path must not lose more than this of the margin a timed
# alternative keeps (decision 216).
SEPARATION_TOLERANCE_M = 0.1


def profile_curve(prep, east, north, t_s, heading_rad, speed_mps=None):
    """(p_collision, p_grounding, distance to nearest target, land clearance) per sample."""
    e = np.ascontiguousarray(east, dtype=np.float64)
    n = np.ascontiguousarray(north, dtype=np.float64)
    t = np.ascontiguousarray(t_s, dtype=np.float64)
    v = prep.cfg.speed_mps if speed_mps is None else speed_mps
    # Risk is evaluated at cruise speed along the heading: it describes the intent, and
    # a slow-down near a curve must not make a crossing look safer than it is.
    ve = np.ascontiguousarray(v * np.sin(heading_rad), dtype=np.float64)
    vn = np.ascontiguousarray(v * np.cos(heading_rad), dtype=np.float64)
    out = [np.empty(e.shape[0]) for _ in range(4)]
    path_profile(prep.rd, prep.cfg, e, n, t, ve, vn, *out)
    return tuple(out)


def enters_target_domain(targets: np.ndarray, e, n, t, start_enu_m=None, escaping=None) -> bool:
    """Does any timed sample fall inside any target's hard domain (hull + own safety radius)
    at that sample's time?  Each target against its own radius, exactly (no planning margin).
    A target marked in ``escaping`` (under the escape rule for ``start_enu_m``, see
    rules.escape.escape_mask) only requires the separation to be no worse than holding at the
    start (the exact twin of rules.escape.escaping_clear, without its margin)."""
    return target_domain_entry(targets, e, n, t, start_enu_m, escaping) is not None


def target_domain_entry(targets: np.ndarray, e, n, t, start_enu_m=None, escaping=None) -> tuple[int, int] | None:
    """(target index, first sample inside its domain) for the first target whose domain the
    timed samples enter (as :func:`enters_target_domain`), or None."""
    tg = np.asarray(targets, dtype=np.float64).reshape(-1, 6)
    escape = None if escaping is None or start_enu_m is None else np.asarray(escaping, dtype=bool)
    k_all = len(tg) if escape is None else min(len(tg), len(escape))
    t = np.asarray(t, dtype=np.float64)[None, :]
    e = np.asarray(e, dtype=np.float64)[None, :]
    n = np.asarray(n, dtype=np.float64)[None, :]
    # the targets a block at a time, as one array each (the same arithmetic as target by target)
    for k0 in range(0, k_all, _TARGET_BLOCK):
        b = tg[k0:min(k_all, k0 + _TARGET_BLOCK)]
        tx = b[:, 0:1] + b[:, 2:3] * (t - b[:, 4:5])
        ty = b[:, 1:2] + b[:, 3:4] * (t - b[:, 4:5])
        req = b[:, 5:6]
        if escape is not None and np.any(escape[k0:k0 + len(b)]):
            esc = escape[k0:k0 + len(b), None]
            req = np.where(esc, np.minimum(req, np.hypot(tx - start_enu_m[0], ty - start_enu_m[1])), req)
        inside = (tx - e) ** 2 + (ty - n) ** 2 < req ** 2 - 1e-9
        rows = np.flatnonzero(inside.any(axis=1))
        if len(rows):
            j = int(rows[0])
            return k0 + j, int(np.argmax(inside[j]))
    return None


_TARGET_BLOCK = 64      # targets per array in target_domain_entry: bounded memory with a thousand


def curve_fault(prep, snapshot, e, n, t, heading, settings: PlannerSettings) -> str:
    """Why a timed curve fails the exact check (the first fault, where and when), or ""."""
    pc, pg, dtarget, clear = profile_curve(prep, e, n, t, heading)
    need = exact_clearance_required(prep.problem.land_clearance_m, prep.problem.start_enu_m,
                                    prep.problem.start_clearance_m, e, n, snapshot.chart.resolution_m)
    bad = clear < need                 # exact requirement, without the planning margin
    if np.any(bad):
        i = int(np.argmax(bad))
        return f"land clearance {float(clear[i]):.1f} m < {float(np.broadcast_to(need, bad.shape)[i]):.1f} m " \
               f"at ({float(e[i]):.1f}, {float(n[i]):.1f}) m"
    hit = target_domain_entry(prep.rd.targets, e, n, t, prep.problem.start_enu_m, prep.escaping)
    if hit is not None:
        j, i = hit
        name = snapshot.targets[j].track_id if j < len(snapshot.targets) else f"#{j}"
        return f"enters {name}'s domain {float(t[i] - t[0]):.1f} s in, at ({float(e[i]):.1f}, {float(n[i]):.1f}) m"
    if settings.hard_risk_limit is not None:
        h = prep.objective.hazard(pc, pg)
        if np.any(h > settings.hard_risk_limit):
            i = int(np.argmax(h > settings.hard_risk_limit))
            return f"hazard {float(h[i]):.2f} over the hard limit at ({float(e[i]):.1f}, {float(n[i]):.1f}) m"
    b = prep.problem
    out = (e < b.east_min_m) | (e > b.east_max_m) | (n < b.north_min_m) | (n > b.north_max_m)
    if np.any(out):
        i = int(np.argmax(out))
        return f"leaves the chart at ({float(e[i]):.1f}, {float(n[i]):.1f}) m"
    return ""


def domain_margins_m(east_m, north_m, t_s, targets: np.ndarray) -> np.ndarray:
    """(T,) closest approach of the timed track to each target's constant-velocity prediction,
    minus its domain radius (``targets``: risk.layers.traffic_arrays rows)."""
    tg = np.asarray(targets, dtype=np.float64).reshape(-1, 6)
    if len(tg) == 0 or len(t_s) == 0:
        return np.full(len(tg), math.inf)
    dt = np.asarray(t_s, dtype=float)[None, :] - tg[:, 4:5]
    de = tg[:, 0:1] + tg[:, 2:3] * dt - np.asarray(east_m, dtype=float)[None, :]
    dn = tg[:, 1:2] + tg[:, 3:4] * dt - np.asarray(north_m, dtype=float)[None, :]
    return np.min(np.hypot(de, dn), axis=1) - tg[:, 5]


def timed_target_margin_m(prep, traj: Trajectory, horizon_s: float) -> float:
    """The least margin (m) by which the timed samples within ``horizon_s`` of the trajectory's
    start stay outside the exact domain (hull + own safety radius) of every target, at its
    predicted position; inf with none.  A target under the escape rule counts too: the exact
    check only asks a way out to beat holding, and where holding is itself a collision (its
    track crosses the start) the candidate that keeps more of the domain is the one to take."""
    tg = prep.rd.targets
    if len(tg) == 0 or len(traj.t_s) == 0:
        return math.inf
    soon = traj.t_s <= traj.t_s[0] + float(horizon_s)
    if not np.any(soon):
        return math.inf
    return float(np.min(domain_margins_m(traj.east_m[soon], traj.north_m[soon], traj.t_s[soon], tg)))


def keeps_separation(margin_m: float, other_margin_m: float, settings: PlannerSettings) -> bool:
    """Does a timed candidate keep, round the targets, the planning margin - or, where the
    alternative it replaces keeps less than that, as much as the alternative does (to within
    SEPARATION_TOLERANCE_M)?"""
    return margin_m >= min(other_margin_m, float(settings.target_margin_m)) - SEPARATION_TOLERANCE_M


@dataclass(frozen=True)
class PlanCheck:
    valid: bool
    reason: str
    hazard_max: float
    min_target_distance_m: float
    # a valid plan whose trajectory enters a target's domain beyond the target horizon: follow
    # it, but replan now ("target_domain_later"; "" otherwise)
    later: str = ""


def check_plan(plan_: Plan, snapshot: WorldSnapshot, risk: RiskModel, settings: PlannerSettings, *,
               from_time_s: float | None = None, target_horizon_s: float | None = None) -> PlanCheck:
    """Re-validate what is left of a plan against a newer snapshot.

    Checks the remaining timed samples (t >= from_time_s, default the snapshot stamp)
    for land clearance, target safety domains at their predicted positions at those
    times, and the hard risk limit.  ``reason`` is "" when valid.

    With ``target_horizon_s``, a target's domain makes the plan invalid only where it is
    entered within that horizon: a conflict predicted further ahead (a constant-velocity
    prediction a minute out, which the next track update moves by metres) is reported in
    ``later`` and the plan stays valid - the caller replans now, and the plan becomes invalid
    in earnest when the conflict comes within the horizon.  Land is checked to the end.
    """
    traj = plan_.trajectory
    t_from = snapshot.stamp_s if from_time_s is None else from_time_s
    fraction = plan_.speed_fraction
    if fraction != 1.0:   # risk of a slow plan is evaluated at its own speed, as it was planned
        snapshot = at_speed_fraction(snapshot, fraction)
    keep = traj.t_s >= t_from
    if not np.any(keep):
        return PlanCheck(False, "plan_expired", 0.0, float("inf"))
    land_req = snapshot.limits.land_clearance_m + snapshot.chart.lookup_margin_m
    # the escape window the planner used for this plan's start (rules.escape.escape_window_for;
    # plans made before it was recorded: time margin + start-up lag)
    window = (plan_.extra or {}).get("escape_window_s")
    if window is None:
        window = settings.time_margin_s + startup_lag_s(float(traj.speed_mps[0]), snapshot.limits)
    window = float(window)
    prep = exact_problem(snapshot, settings, risk, (traj.east_m[0], traj.north_m[0]), window)
    problem, rd = prep.problem, prep.rd
    e, n, t, hd = traj.east_m[keep], traj.north_m[keep], traj.t_s[keep], traj.heading_rad[keep]
    pc, pg, dtarget, clear = profile_curve(prep, e, n, t, hd)
    h = prep.objective.hazard(pc, pg)
    hmax = float(np.max(h))
    dmin = float(np.min(dtarget)) if snapshot.targets else float("inf")
    if np.any(clear < exact_clearance_required(land_req, problem.start_enu_m, problem.start_clearance_m, e, n,
                                               snapshot.chart.resolution_m)):
        return PlanCheck(False, "land_clearance", hmax, dmin)
    # escape rule for the plan's own start at its own start time, as the planner applied it
    escaping = escape_mask(rd.targets, problem.start_enu_m, float(plan_.trajectory.t_s[0]), window,
                           settings.target_margin_m)
    later = ""
    soon = t <= t_from + (math.inf if target_horizon_s is None else float(target_horizon_s))
    if enters_target_domain(rd.targets, e[soon], n[soon], t[soon], problem.start_enu_m, escaping):
        return PlanCheck(False, "target_domain", hmax, dmin)
    if not np.all(soon) and enters_target_domain(rd.targets, e[~soon], n[~soon], t[~soon],
                                                 problem.start_enu_m, escaping):
        later = "target_domain_later"
    if settings.hard_risk_limit is not None and hmax > settings.hard_risk_limit:
        return PlanCheck(False, "hard_risk_limit", hmax, dmin)
    return PlanCheck(True, "", hmax, dmin, later)
