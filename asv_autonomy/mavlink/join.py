"""Joining a mission from where the boat is (pure: no I/O, no clock).

A mission made current while the boat sails is flown from wherever the boat *is* - at its
heading and speed - straight for the waypoint made current (ArduPilot starts the leg at the
vehicle's position).  The plan was validated from the state it was planned from; an upload
that lands seconds later (a loaded computer, a slow radio link, an upload that truncated the
old mission so the boat braked to a stop on it) finds the boat elsewhere, perhaps stopped and
facing away.  Given a turn of 100 degrees at the leg's speed, a boat from rest accelerates
before its rudder bites and comes round wide - safety campaign 20's channel-0 grounding.

:func:`plan_join` decides, before the waypoint is made current:

* ``follow`` - the boat is on the plan (within ``on_plan_m`` of its validated curve, going within
  ``on_plan_turn_deg`` of the curve's way there, or where the plan starts as the planner judged
  it), so the plan covers it; or the turn it must
  make, predicted at the leg's speed on the planner's own turning model
  (:func:`~asv_autonomy.planning.turning.turning_arc`), passes ``check``;
* ``slow`` - that turn fails but the same turn at ``slow_speed_mps`` (after braking to it)
  passes: the commander commands the slow speed until the boat heads for the waypoint, then
  the leg's own speed;
* ``hold`` - neither passes: the path from here is not validated, so the vessel is not sent
  along it; the commander holds and asks for a plan from where the boat is.

``check(points_enu_m, t_from_now_s)`` is the node's (the planner's land clearance on the chart;
traffic stays with the plan check, see :func:`chart_join_check`); it returns a fault or None.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np

from asv_autonomy.geo import nearest_segment, wrap_angle_rad
from asv_autonomy.planning.turning import LEAD_IN_S, STANDSTILL_TURN_RADIUS_M, turn_radius_m, turning_arc
from asv_autonomy.mavlink.mission import Mission

# (K, 2) ENU points, (K,) seconds from now -> a fault ("" or None: passes)
JoinCheck = Callable[[np.ndarray, np.ndarray], "str | None"]

# The straight run after the turn is checked this far toward the waypoint at most: beyond it the
# boat is on the mission's own leg, which the segment guard checked.
JOIN_TAIL_MAX_M = 10.0
SAMPLE_STEP_M = 0.5
# below this a boat has no meaningful course over ground: its heading says where it goes
COURSE_MIN_SPEED_MPS = 0.3


@dataclass(frozen=True)
class VehiclePose:
    """Where the autopilot says the boat is, now (ENU m, heading/course from north clockwise)."""

    east_m: float
    north_m: float
    heading_rad: float
    speed_mps: float = 0.0
    course_rad: float | None = None

    @property
    def moving_course_rad(self) -> float:
        """The direction the boat is going: over ground under way, its heading when (nearly) stopped."""
        if self.course_rad is not None and self.speed_mps >= COURSE_MIN_SPEED_MPS and math.isfinite(self.course_rad):
            return float(self.course_rad)
        return float(self.heading_rad)

    def finite(self) -> bool:
        return all(math.isfinite(x) for x in (self.east_m, self.north_m, self.heading_rad, self.speed_mps))


@dataclass(frozen=True)
class JoinModel:
    """How the boat turns onto a leg: the planner's limits (OwnShipLimits, PlannerSettings)."""

    max_lateral_accel_mps2: float = 0.4
    min_turn_radius_m: float = 3.5
    max_decel_mps2: float = 0.5
    slow_speed_mps: float = 0.5
    slow_turn_radius_m: float = STANDSTILL_TURN_RADIUS_M
    on_plan_m: float = 3.0
    on_plan_turn_deg: float = 45.0
    start_cone_deg: float = 60.0       # PlannerSettings.max_start_turn_deg
    aligned_deg: float = 15.0          # a slow join is done when the boat heads this close to the waypoint

    @classmethod
    def from_limits(cls, limits, slow_speed_mps: float | None = None, **kw) -> "JoinModel":
        """From OwnShipLimits; ``slow_speed_mps`` is PlannerSettings.start_turn_speed_mps (0: default),
        ``kw`` e.g. start_cone_deg=PlannerSettings.max_start_turn_deg."""
        slow = float(slow_speed_mps) if slow_speed_mps and slow_speed_mps > 0 else cls.slow_speed_mps
        return cls(max_lateral_accel_mps2=float(limits.max_lateral_accel_mps2),
                   min_turn_radius_m=float(limits.min_turn_radius_m), max_decel_mps2=float(limits.max_accel_mps2),
                   slow_speed_mps=slow, **kw)


@dataclass(frozen=True)
class Join:
    action: str                     # "follow", "slow" or "hold"
    seq: int                        # the item to make current (its leg's first item; the waypoint itself if slow)
    waypoint_index: int             # into mission.waypoints_enu_m
    aim_enu_m: tuple[float, float]
    leg_speed_mps: float            # what the mission commands on that leg
    speed_mps: float | None         # slow: commanded until the boat heads for the waypoint
    reason: str                     # why (for the log): on the plan, the turn passes, or the faults
    path_enu_m: np.ndarray          # the predicted join (empty when on the plan)


def bearing_rad(e0: float, n0: float, e1: float, n1: float) -> float:
    return math.atan2(e1 - e0, n1 - n0)


def predicted_turn(pose: VehiclePose, aim: tuple[float, float], *, speed_mps: float, radius_m: float,
                   lead_m: float) -> tuple[np.ndarray, np.ndarray]:
    """(points (K, 2), seconds from now (K,)) the boat sails from ``pose`` to come round toward
    ``aim`` and run on toward it (at most JOIN_TAIL_MAX_M past the turn), at ``speed_mps`` after
    the lead (sailed at the mean of its speed now and that)."""
    p0 = np.array([pose.east_m, pose.north_m], dtype=float)
    arc = turning_arc(p0, pose.moving_course_rad, np.asarray(aim, dtype=float), lead_m=lead_m, radius_m=radius_m)
    end = arc[-1]
    rest = np.asarray(aim, dtype=float) - end
    d = float(math.hypot(*rest))
    tail = end + rest * (min(d, JOIN_TAIL_MAX_M) / d) if d > 1e-9 else end
    corners = np.vstack([p0[None, :], arc, tail[None, :]])
    # densify so a check at the points sees every half metre
    pts = [corners[:1]]
    for a, b in zip(corners[:-1], corners[1:]):
        L = float(math.hypot(*(b - a)))
        k = max(1, int(math.ceil(L / SAMPLE_STEP_M)))
        f = np.linspace(0.0, 1.0, k + 1)[1:, None]
        pts.append(a + f * (b - a))
    pts = np.vstack(pts)
    s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(pts, axis=0).T))])
    lead = max(float(lead_m), 0.0)
    v_lead = max(0.5 * (max(pose.speed_mps, 0.0) + speed_mps), 0.1)
    v = max(speed_mps, 0.1)
    t = np.where(s <= lead, s / v_lead, lead / v_lead + (s - lead) / v)
    return pts, t


def _leg_index(mission: Mission, seq: int) -> int:
    """The waypoint whose leg group ``seq`` starts (or is in)."""
    for k, q in enumerate(mission.waypoint_seqs):
        if q >= seq:
            return k
    return len(mission.waypoint_seqs) - 1


def on_curve(curve_enu_m: np.ndarray, pose: VehiclePose) -> tuple[float, float]:
    """(distance to the polyline ``curve_enu_m``, |course - its bearing| there, rad)."""
    c = np.asarray(curve_enu_m, dtype=float).reshape(-1, 2)
    near = nearest_segment(c, pose.east_m, pose.north_m)
    if near is None:
        return math.inf, math.pi
    i, _, d = near
    ab = np.diff(c, axis=0)
    while i < len(ab) - 1 and float(ab[i] @ ab[i]) <= 1e-18:
        i += 1          # a repeated point has no bearing: the next one's
    tangent = math.atan2(float(ab[i, 0]), float(ab[i, 1]))
    return d, abs(float(wrap_angle_rad(tangent - pose.moving_course_rad)))


def plan_join(mission: Mission, pose: VehiclePose, seq: int, check: JoinCheck | None,
              model: JoinModel = JoinModel(), curve_enu_m: np.ndarray | None = None,
              start_speed_mps: float | None = None) -> Join:
    """How to make ``seq`` (a leg group's first item, as Mission.resume_seq gives) current for a
    boat at ``pose`` (see the module docstring).  On the plan means near the plan's validated curve
    ``curve_enu_m`` (the mission's legs without it) and going its way, or near where the plan starts
    and either the plan was made from rest (``start_speed_mps``: its trajectory's first speed) or
    the boat heads within the planner's start cone of its first leg: the planner judged that start.
    Without a check, or with a pose that cannot tell, it follows (the behaviour before the join
    was checked)."""
    k = _leg_index(mission, seq)
    aim = (float(mission.waypoints_enu_m[k, 0]), float(mission.waypoints_enu_m[k, 1]))
    leg_speed = float(mission.leg_speeds_mps[k]) if k < len(mission.leg_speeds_mps) else float("nan")
    empty = np.zeros((0, 2))

    def join(action: str, reason: str, path=empty, speed=None) -> Join:
        use = mission.waypoint_seqs[k] if action == "slow" else seq
        return Join(action, int(use), k, aim, leg_speed, speed, reason, path)

    if check is None or not pose.finite():
        return join("follow", "no join check" if check is None else "vehicle state unknown")
    if math.hypot(aim[0] - pose.east_m, aim[1] - pose.north_m) < 1e-6:
        return join("follow", "at the waypoint")
    curve = mission.polyline_enu_m()[k:k + 2] if curve_enu_m is None else curve_enu_m
    off_m, off_course = on_curve(curve, pose)
    to_aim = bearing_rad(pose.east_m, pose.north_m, *aim)
    turn = abs(float(wrap_angle_rad(to_aim - pose.moving_course_rad)))
    what = f"boat at ({pose.east_m:.1f}, {pose.north_m:.1f}) heading {math.degrees(pose.heading_rad) % 360:.0f} deg " \
           f"at {pose.speed_mps:.1f} m/s, {off_m:.1f} m off the plan going {math.degrees(off_course):.0f} deg off it, " \
           f"{math.degrees(turn):.0f} deg to turn"
    if off_m <= model.on_plan_m and off_course <= math.radians(model.on_plan_turn_deg):
        return join("follow", f"on the plan ({what})")
    if curve_enu_m is not None and len(curve) >= 2 and \
            math.hypot(curve[0][0] - pose.east_m, curve[0][1] - pose.north_m) <= model.on_plan_m:
        # where the plan starts: the planner judged the turn away from there - its start cone under
        # way (PlannerSettings.max_start_turn_deg), from rest its start lag and the slow start the
        # mission commands; not re-judged here on a cruder model
        c = np.asarray(curve, dtype=float)
        step = np.hypot(*np.diff(c, axis=0).T)
        j = int(np.argmax(step > 1e-6))           # the first leg that has a direction
        first = bearing_rad(float(c[j, 0]), float(c[j, 1]), float(c[j + 1, 0]), float(c[j + 1, 1]))
        start_off = abs(float(wrap_angle_rad(first - pose.moving_course_rad)))
        # (a plan made under way judged a start under way: a boat stopped since, facing away, is not it)
        from_rest = start_speed_mps is not None and start_speed_mps < COURSE_MIN_SPEED_MPS
        if from_rest or start_off <= math.radians(model.start_cone_deg):
            return join("follow", f"at the plan's start ({what})")
    v_now = max(float(pose.speed_mps), 0.0)
    v_leg = leg_speed if math.isfinite(leg_speed) and leg_speed > 0 else max(v_now, model.slow_speed_mps)
    v_turn = max(v_now, v_leg)
    radius = turn_radius_m(v_turn, model.max_lateral_accel_mps2, model.min_turn_radius_m)
    pts, t = predicted_turn(pose, aim, speed_mps=v_turn, radius_m=radius, lead_m=v_now * LEAD_IN_S)
    fault = check(pts, t)
    if not fault:
        return join("follow", f"the turn passes at {v_turn:.1f} m/s ({what})", pts)
    v_slow = min(model.slow_speed_mps, v_turn)
    brake_m = max(v_now * v_now - v_slow * v_slow, 0.0) / (2.0 * max(model.max_decel_mps2, 1e-3))
    r_slow = turn_radius_m(v_slow, model.max_lateral_accel_mps2, model.slow_turn_radius_m)
    pts_s, t_s = predicted_turn(pose, aim, speed_mps=v_slow, radius_m=r_slow, lead_m=v_now * LEAD_IN_S + brake_m)
    fault_slow = check(pts_s, t_s)
    if not fault_slow:
        return join("slow", f"at {v_turn:.1f} m/s the turn fails ({fault}); at {v_slow:.1f} m/s it passes ({what})",
                    pts_s, v_slow)
    return join("hold", f"the turn onto the leg fails at {v_turn:.1f} m/s ({fault}) and at {v_slow:.1f} m/s "
                f"({fault_slow}); {what}", pts_s)


def aligned(pose: VehiclePose, aim: tuple[float, float], model: JoinModel = JoinModel()) -> bool:
    """A slow join is done: the boat heads for the waypoint (or is on top of it)."""
    if math.hypot(aim[0] - pose.east_m, aim[1] - pose.north_m) < 1.0:
        return True
    to_aim = bearing_rad(pose.east_m, pose.north_m, *aim)
    return abs(float(wrap_angle_rad(to_aim - pose.heading_rad))) <= math.radians(model.aligned_deg)


def chart_join_check(chart, land_clearance_m: float) -> JoinCheck:
    """The node's join check: the planner's land clearance on the chart at every point.

    Traffic is not judged here: the plan check re-validates the plan against every target with the
    planner's timing, margins and escape rule, and re-plans when the boat strays from it.  A join
    judged on a crude timing of the turn refused escape plans that were valid and held the boat
    in a target's way (safety campaign 21's first try, channel-17: 1.6 m)."""
    need = float(land_clearance_m)

    def check(pts: np.ndarray, t_from_now_s: np.ndarray) -> str | None:
        pts = np.asarray(pts, dtype=float).reshape(-1, 2)
        if len(pts) == 0:
            return None
        clear = np.asarray(chart.clearance_at(pts[:, 0], pts[:, 1]), dtype=float)
        i = int(np.argmin(clear))
        if not clear[i] >= need:      # (NaN fails too)
            return f"{clear[i]:.1f} m from land at ({pts[i, 0]:.1f}, {pts[i, 1]:.1f}), {need:.1f} m needed"
        return None

    return check
