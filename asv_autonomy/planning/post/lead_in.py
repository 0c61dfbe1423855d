"""The lead-in: the tree plans positions only, a boat cannot jump to a new heading.  A path that
turns away from the own ship's course at the start gets a first stretch along it - under way the
arc the boat turns on at its speed (planning.turning.turning_arc, the model the commander's join
check shares), else (or where the arc is not valid) a short straight leg, for a stopped boat as
long as it needs to gain rudder authority - and that course as the smoothing's start tangent.
Under way, corners near the start still tighter than the turning circle are joined on it further
out; a stopped boat's lead point is kept from the plan it follows while it is on its way to it
(decision 217).  Every candidate is kept only if valid under the planner's own checks.
"""

from __future__ import annotations

import math

import numpy as np

from asv_autonomy.geo import heading_from_vector, wrap_angle_rad
from asv_autonomy.planning.core.path import evaluate_path
from asv_autonomy.planning.core.problem import start_course, under_way
from asv_autonomy.planning.rules.start_turn_lag import path_lag
from asv_autonomy.planning.rules.turning_circle import START_CORNER_CHECK_RADII, start_corner_too_sharp
from asv_autonomy.planning.turning import (ARC_STEP_M, LEAD_IN_MIN_TURN_RAD, LEAD_IN_S, STANDSTILL_LEAD_M, arc_aims_at,
                                           turn_radius_m, turning_arc)

# How many vertices beyond the start the turning circle may aim at to join a path.
JOIN_MAX_VERTICES = 8


def with_heading_lead_in(prep, snapshot, path: np.ndarray):
    """(path, start direction): ``path`` with a first stretch along the own ship's current
    course when the path turns away from it at the start - under way, the arc the boat turns on
    (:func:`turning_arc`), else (or if the arc is not valid) a short straight leg - and that
    course as the smoothing's start tangent, so the curve leaves the start the way the boat
    actually does (the tree plans positions only).  Under way, a path whose corners near the
    start are still tighter than the boat's turning circle is joined on that circle further out
    (:func:`_join_on_turning_circle`).  Kept only if the new legs are valid under the planner's
    own checks; otherwise (path, None)."""
    own = snapshot.ownship
    v = float(own.speed_mps)
    if not math.isfinite(v) or len(path) < 2:
        return path, None
    moving = under_way(own)
    course = start_course(own)
    if course is None:
        return path, None
    d = path[1] - path[0]
    if math.hypot(*d) < 1e-6:
        return path, None
    u = np.array([math.sin(course), math.cos(course)])
    turn = abs(float(wrap_angle_rad(heading_from_vector(d[0], d[1]) - course)))
    r_min = float(snapshot.limits.min_turn_radius_m)
    radius = turn_radius_m(v, snapshot.limits.max_lateral_accel_mps2, r_min)
    # the band near the start whose corners must fit the circle (also with the circle released
    # in the tree's checks: the lead-in is still joined on it where that is valid)
    near = START_CORNER_CHECK_RADII * r_min
    cfg = prep.cfg

    def sailable(cand: np.ndarray) -> np.ndarray:       # (cfg as it is when called)
        return _sailable_start(prep, cfg, cand, path, course, v, radius, r_min, near) if moving else cand

    if turn < LEAD_IN_MIN_TURN_RAD:
        # leaves along the course - but a corner just ahead can still be a turn on the spot
        return sailable(path), u
    if len(cfg.start_lag_s):
        # the lead-in starts along the heading, but the boat is as late as the turn the tree
        # scheduled for the path's first leg: judge the candidates on that schedule
        lag = float(path_lag(cfg, np.ascontiguousarray(path, dtype=np.float64)))
        cfg = cfg._replace(start_lag_s=np.array([lag, lag]))
    if moving:
        # The boat comes round on an arc, not on the spot (v^2 / a: 10 m at 2 m/s): a plan drawn
        # as a sharp corner would be judged where the boat does not go.  The arc first.
        arc = turning_arc(path[0], course, path[1], lead_m=v * LEAD_IN_S, radius_m=radius)
        cand = np.ascontiguousarray(np.vstack([path[:1], arc, path[1:]]))
        valid, _, _, _ = evaluate_path(prep.rd, cfg, cand)
        if valid and arc_aims_at(arc, path[1], radius):
            return sailable(cand), u
        if valid:
            # An arc that never heads at a first vertex inside its circle loops round it (a
            # detour of the circle's width): joined on the circle further along first, the loop
            # after (sailable(cand) would only try this same join again).
            joined = _join_on_turning_circle(prep, cfg, path, course, v, radius, r_min, near)
            return (joined if joined is not None else cand), u
        leads = (v * LEAD_IN_S, 0.5 * v * LEAD_IN_S)
    else:
        full = STANDSTILL_LEAD_M * min(1.0, turn / (0.5 * math.pi))
        leads = (full, 0.5 * full)
        anchored = _followed_standstill_lead_m(snapshot, path[0], u)
        if anchored is not None:
            # the boat is still on its way to the lead point of the plan it follows: keep that
            # point rather than draw it again ahead of the crawling boat, where it is never reached
            leads = (anchored,) + leads
    for lead_m in leads:
        lead = path[0] + lead_m * u
        cand = np.ascontiguousarray(np.vstack([path[:1], lead[None, :], path[1:]]))
        valid, _, _, _ = evaluate_path(prep.rd, cfg, cand)
        if valid:
            return sailable(cand), u
    if moving:
        joined = _join_on_turning_circle(prep, cfg, path, course, v, radius, r_min, near)
        if joined is not None:
            return joined, u
    return path, None


# A stopped boat's lead point is kept from the followed plan while the boat is on its way to it:
# within this of the line along its heading through the point, and no further past it.
STANDSTILL_LEAD_XTRACK_M = 1.0
# ... keeping at least this much of the lead (the first corner must fit: turning_arc's half step).
STANDSTILL_MIN_LEAD_M = 0.5 * ARC_STEP_M


def standstill_lead_point(snapshot, path: np.ndarray) -> tuple[float, float] | None:
    """The lead point of ``path`` as with_heading_lead_in draws it for a stopped boat (its first
    vertex after the start, along the heading, at most STANDSTILL_LEAD_M out), or None.  A plan
    records it (Plan.extra "standstill_lead_enu_m") so the next plan can keep it."""
    own = snapshot.ownship
    course = start_course(own)
    p = np.asarray(path, dtype=np.float64).reshape(-1, 2)
    if under_way(own) or course is None or len(p) < 3:
        return None
    d = p[1] - p[0]
    along = float(d[0] * math.sin(course) + d[1] * math.cos(course))
    cross = float(d[0] * math.cos(course) - d[1] * math.sin(course))
    if not 1e-6 < along <= STANDSTILL_LEAD_M + 1e-6 or abs(cross) > 1e-6:
        return None
    return float(p[1, 0]), float(p[1, 1])


def _followed_standstill_lead_m(snapshot, p0: np.ndarray, u: np.ndarray) -> float | None:
    """How far ahead of a stopped boat at ``p0`` heading ``u`` the lead point of the plan it
    follows (snapshot.reference_lead_enu_m) still is, when the boat is on its way to it; else None."""
    lead = snapshot.reference_lead_enu_m
    if lead is None:
        return None
    rel = np.asarray(lead, dtype=np.float64).reshape(2) - np.asarray(p0, dtype=np.float64)
    if not np.all(np.isfinite(rel)):
        return None
    along = float(rel @ u)
    if abs(float(rel[0] * u[1] - rel[1] * u[0])) > STANDSTILL_LEAD_XTRACK_M or not -STANDSTILL_LEAD_XTRACK_M <= along <= STANDSTILL_LEAD_M:
        return None     # not on the way to it (the boat has come round, or drifted off)
    return max(along, STANDSTILL_MIN_LEAD_M)


def _sailable_start(prep, cfg, cand: np.ndarray, path: np.ndarray, course: float, v: float,
                    radius: float, r_min: float, near_m: float) -> np.ndarray:
    """``cand`` (``path`` with its lead-in), or - when its first corners are tighter than the
    boat's turning circle (the tree plans positions only: a short first leg and then a reversal
    is a pirouette the boat cannot make, decision 211) - ``path`` joined on that circle further
    out, if valid."""
    if not start_corner_too_sharp(cand, r_min, near_m):
        return cand
    joined = _join_on_turning_circle(prep, cfg, path, course, v, radius, r_min, near_m)
    return cand if joined is None else joined


def _join_on_turning_circle(prep, cfg, path: np.ndarray, course: float, v: float, radius: float,
                            r_min: float, near_m: float) -> np.ndarray | None:
    """The boat's turning arc from the start toward the first vertex of ``path`` it can aim at
    and then follow with no corner too sharp near the start (:func:`start_corner_too_sharp`),
    joined to the rest of ``path``; valid under the planner's checks, or None."""
    for k in range(1, min(len(path), 1 + JOIN_MAX_VERTICES)):
        arc = turning_arc(path[0], course, path[k], lead_m=v * LEAD_IN_S, radius_m=radius)
        if not arc_aims_at(arc, path[k], radius):
            continue            # loops round a vertex inside the circle: aim further along
        cand = np.ascontiguousarray(np.vstack([path[:1], arc, path[k:]]))
        if start_corner_too_sharp(cand, r_min, near_m):
            continue
        valid, _, _, _ = evaluate_path(prep.rd, cfg, cand)
        if valid:
            return cand
    return None


