"""The slow start: a curve whose first metres head more than START_TURN_OFF_RAD off the boat's
course (no valid lead-in was found) starts with a turn the boat cannot make at speed; it is timed
- and the mission commands it (``Plan.extra["start_turn"]``) - at ``planner.start_turn_speed_mps``
over its first ``planner.start_turn_leg_m``: turn first, then go.  The plan is validated on the
slow start it is sent with (docs/decisions/218-slow-start.md).  ``start_turn_speed_mps = 0``
turns it off.
"""

from __future__ import annotations

import math

import numpy as np

from asv_autonomy.geo import heading_from_vector, wrap_angle_rad
from asv_autonomy.planning.rules.base import Rule

RULE = Rule("slow_start", settings=("start_turn_speed_mps", "start_turn_leg_m"), record="218-slow-start")

# Same angle as the mission's max_leg_turn_deg default.
START_TURN_OFF_RAD = math.radians(30.0)


def slow_start(curve, course_rad: float | None, settings) -> tuple[float, float] | None:
    """(length_m, speed_mps) of the slow start ``curve`` needs, or None: when the chord over its
    first start_turn_leg_m (at most half the curve) heads more than 30 degrees off ``course_rad``."""
    v = float(settings.start_turn_speed_mps)
    if course_rad is None or not math.isfinite(course_rad) or v <= 0.0 or curve.length_m <= 1e-6:
        return None
    leg = min(float(settings.start_turn_leg_m), 0.5 * float(curve.length_m))
    pts, s = curve.points_enu_m, curve.arc_length_m
    e = float(np.interp(leg, s, pts[:, 0])) - float(pts[0, 0])
    n = float(np.interp(leg, s, pts[:, 1])) - float(pts[0, 1])
    if math.hypot(e, n) < 1e-6:
        return None
    if abs(float(wrap_angle_rad(heading_from_vector(e, n) - course_rad))) <= START_TURN_OFF_RAD:
        return None
    return leg, v


def start_turn_record(curve, course_rad: float | None, settings) -> dict | None:
    """Plan.extra["start_turn"]: the slow start the trajectory was timed with, for the mission."""
    slow = slow_start(curve, course_rad, settings)
    return None if slow is None else {"leg_m": float(slow[0]), "speed_mps": float(slow[1])}
