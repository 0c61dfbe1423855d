"""How the own ship comes round onto a new course: the turning model shared by the planner's
lead-in (planning.post.lead_in) and the commander's join check
(mavlink.join), so a join is judged on the turn the plan would have drawn.  Pure numpy."""

from __future__ import annotations

import math

import numpy as np


# A boat under way answers a new course only after its helm and yaw lag: the path leaves the
# start along the current course for this long (at the current speed) before it turns.
LEAD_IN_S = 1.0
# A rudder-steered boat at (near) standstill cannot turn on the spot either: it has little rudder
# authority until it makes way, so it runs ahead along its heading while it comes round.  The
# path leaves a stopped boat along the heading for up to this far (a full 90-degree turn or
# more), so a plan that turns toward a target from a standstill is judged where the boat goes.
STANDSTILL_LEAD_M = 2.5


# The arc the standstill lag model (start_turn_lags_s) comes round on: from rest, at a crawl,
# a hull turns tighter than its low-speed circle (OwnShipLimits.min_turn_radius_m).
STANDSTILL_TURN_RADIUS_M = 2.0
ARC_STEP_M = 1.0
ARC_AIMED_RAD = math.radians(10.0)
# A path leaving the start less than this off the course needs no lead-in (post.lead_in).
LEAD_IN_MIN_TURN_RAD = math.radians(15.0)


def turn_radius_m(speed_mps: float, max_lateral_accel_mps2: float, min_turn_radius_m: float) -> float:
    """The circle a boat at ``speed_mps`` turns on: v^2 / a_lat, never tighter than its smallest."""
    v = float(speed_mps)
    return max(v * v / max(float(max_lateral_accel_mps2), 1e-3), float(min_turn_radius_m))


def quickest_turn_speed_mps(max_lateral_accel_mps2: float, min_turn_radius_m: float) -> float:
    """The speed at which the boat comes round quickest on its tightest circle: above it the
    lateral acceleration limit widens the circle (radius v^2 / a), below it the circle stays the
    hull's smallest and the turn only takes longer (rate v / r) - and a rudder loses authority."""
    return math.sqrt(max(float(max_lateral_accel_mps2), 0.0) * max(float(min_turn_radius_m), 0.0))


def braking_distance_m(v0_mps: float, v1_mps: float, decel_mps2: float, jerk_mps3: float) -> float:
    """How far a jerk-limited slow-down from ``v0_mps`` to ``v1_mps`` runs (the timing's ruckig
    profile: jerk up to ``decel_mps2``, hold, jerk back; a triangle when the change is small)."""
    dv = float(v0_mps) - float(v1_mps)
    if dv <= 0.0:
        return 0.0
    a, j = max(float(decel_mps2), 1e-3), max(float(jerk_mps3), 1e-3)
    t = dv / a + a / j if dv >= a * a / j else 2.0 * math.sqrt(dv / j)
    return 0.5 * (float(v0_mps) + float(v1_mps)) * t


def braking_turn(speed_mps: float, limits) -> tuple[float, float, float]:
    """(radius_m, lead_m, turn_speed_mps) of the tightest turn a boat at ``speed_mps`` makes onto a
    new course: straight on for its helm lag while it brakes to the quickest turning speed, then
    round on the circle it has there (OwnShipLimits: lateral and longitudinal acceleration, jerk,
    smallest circle)."""
    v = max(float(speed_mps), 0.0)
    a_lat, r_min = float(limits.max_lateral_accel_mps2), float(limits.min_turn_radius_m)
    v_turn = min(v, quickest_turn_speed_mps(a_lat, r_min))
    radius = turn_radius_m(v_turn, a_lat, r_min)
    brake = braking_distance_m(v, v_turn, float(limits.max_accel_mps2), float(limits.max_jerk_mps3))
    return radius, v * LEAD_IN_S + brake, v_turn


def turning_arc(p0: np.ndarray, course_rad: float, aim: np.ndarray, *, lead_m: float, radius_m: float) -> np.ndarray:
    """(K, 2) points a boat at ``p0`` on ``course_rad`` sails to come round toward ``aim``:
    ``lead_m`` straight on (helm lag), then an arc of ``radius_m`` turning the short way until it
    heads at ``aim`` (within 10 degrees), at most half a circle."""
    u = np.array([math.sin(course_rad), math.cos(course_rad)])
    aim = np.asarray(aim, dtype=np.float64)
    # at least half a step: the first corner onto the arc must fit the circle (rules.turning_circle.corner_fits)
    p = np.asarray(p0, dtype=np.float64) + max(lead_m, 0.5 * ARC_STEP_M) * u
    pts = [p.copy()]
    d = aim - p
    left = u[0] * d[1] - u[1] * d[0] > 0.0           # aim to port (counter-clockwise in ENU)
    dphi = (1.0 if left else -1.0) * ARC_STEP_M / radius_m
    c, s_ = math.cos(dphi), math.sin(dphi)
    ch, sh = math.cos(0.5 * dphi), math.sin(0.5 * dphi)     # each step is sailed along its mid-heading
    turned = 0.0
    while turned < math.pi:
        d = aim - p
        if math.hypot(*d) < 1e-6:
            break
        off = math.atan2(u[0] * d[1] - u[1] * d[0], float(u @ d))
        if abs(off) <= ARC_AIMED_RAD:
            break
        p = p + ARC_STEP_M * np.array([u[0] * ch - u[1] * sh, u[0] * sh + u[1] * ch])
        u = np.array([u[0] * c - u[1] * s_, u[0] * s_ + u[1] * c])
        turned += abs(dphi)
        pts.append(p.copy())
    return np.array(pts)


def arc_aims_at(arc: np.ndarray, aim: np.ndarray, radius_m: float) -> bool:
    """Did :func:`turning_arc` come round to head at ``aim``?  It stops after half a circle when
    the aim lies inside the circle, and the path then loops round the point: a detour of a
    circle's width to reach a vertex the rest of the path leaves again at once."""
    pts = np.asarray(arc, dtype=np.float64).reshape(-1, 2)
    if len(pts) < 2:
        return True                 # aimed at after the lead already
    d = np.asarray(aim, dtype=np.float64) - pts[-1]
    if math.hypot(*d) < 1e-6:
        return True
    c = pts[-1] - pts[-2]           # the last step's chord: half a step short of the heading
    off = abs(math.atan2(c[0] * d[1] - c[1] * d[0], float(c @ d)))
    return off <= ARC_AIMED_RAD + 0.5 * ARC_STEP_M / max(float(radius_m), 1e-6) + 1e-6

