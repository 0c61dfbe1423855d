"""The planning problem: start, goal region, bounds, schedule start, own speed - from a snapshot."""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
from scipy import ndimage

from asv_autonomy.world.chart import Chart
from asv_autonomy.planning.types import PlanningError

# At or below this speed a boat is treated as stopped: it turns (slowly) on the spot.
STANDSTILL_SPEED_MPS = 0.3
# Required land clearance grows this many metres per metre away from a start inside it
# (core.validity.clearance_required).
ESCAPE_SLOPE = 0.5


def under_way(own) -> bool:
    v = float(own.speed_mps)
    return math.isfinite(v) and v > STANDSTILL_SPEED_MPS


def start_course(own) -> float | None:
    """Where the boat is going: under way its course over ground, stopped where it points;
    None if that is not finite."""
    c = own.heading_rad if (own.course_rad is None or not under_way(own)) else own.course_rad
    return float(c) if c is not None and math.isfinite(c) else None


def startup_lag_s(start_speed_mps: float, limits) -> float:
    """How far (s) a jerk-limited start from start_speed falls behind a constant-cruise schedule
    (or, braking from above cruise speed - a slower plan of the speed ladder - runs ahead of it)."""
    dv = abs(limits.cruise_speed_mps - max(start_speed_mps, 0.0))
    if dv <= 1e-9:
        return 0.0
    a_eff = dv / (dv / limits.max_accel_mps2 + limits.max_accel_mps2 / limits.max_jerk_mps3)
    return dv * dv / (2.0 * a_eff * limits.cruise_speed_mps)


def at_speed_fraction(snapshot, fraction: float):
    """The snapshot with the own ship's cruise speed scaled by ``fraction`` (the speed ladder)."""
    lim = snapshot.limits
    return replace(snapshot, limits=replace(lim, cruise_speed_mps=float(lim.cruise_speed_mps) * float(fraction)))


@dataclass(frozen=True)
class ProblemDefinition:
    start_enu_m: tuple[float, float]
    goal_enu_m: tuple[float, float]
    goal_radius_m: float
    east_min_m: float
    east_max_m: float
    north_min_m: float
    north_max_m: float
    t0_s: float
    speed_mps: float
    land_clearance_m: float
    # Clearance at the start.  A ship that is already closer to land than the requirement (it
    # drifted, or was manoeuvred there by hand) may leave: the requirement ramps up from this
    # value at ESCAPE_SLOPE metres per metre sailed (core.validity.clearance_required).
    start_clearance_m: float = float("inf")
    # The own ship's course over ground when it is under way (None at standstill): the start
    # cone's axis (rules.start_cone).
    start_course_rad: float | None = None
    # Per snapshot target: its speed if it is manoeuvring (it turned recently: the track store's
    # manoeuvre berth), else 0 (rules.manoeuvre_growth).
    manoeuvring_speeds_mps: tuple = ()
    # Where the boat is heading at the start at any speed (start_course; None if unknown) and the
    # extra time (s) it needs to come round onto a first leg 0, 180/(K-1), ... 180 degrees off it
    # (rules.start_turn_lag; empty: none).
    start_heading_rad: float | None = None
    start_turn_lags_s: tuple = ()
    # Under way, the tightest circle the boat sails (OwnShipLimits.min_turn_radius_m; 0 at
    # standstill): rules.turning_circle.
    start_turn_radius_m: float = 0.0

    @classmethod
    def from_snapshot(cls, snapshot, start_enu_m=None, start_turn_lags_s: tuple = ()) -> "ProblemDefinition":
        b = snapshot.chart.bounds
        s = (snapshot.ownship.east_m, snapshot.ownship.north_m) if start_enu_m is None else start_enu_m
        return cls((float(s[0]), float(s[1])), (snapshot.goal.east_m, snapshot.goal.north_m), snapshot.goal.radius_m,
                   b.east_min_m, b.east_max_m, b.north_min_m, b.north_max_m, float(snapshot.stamp_s),
                   float(snapshot.limits.cruise_speed_mps),
                   float(snapshot.limits.land_clearance_m + snapshot.chart.lookup_margin_m),
                   float(snapshot.chart.clearance_at(float(s[0]), float(s[1]))),
                   start_course(snapshot.ownship) if under_way(snapshot.ownship) else None,
                   tuple(float(t.speed_mps) if t.berth_extra_m > 0 and math.isfinite(t.speed_mps) else 0.0
                         for t in snapshot.targets),
                   start_course(snapshot.ownship), tuple(float(x) for x in start_turn_lags_s),
                   float(snapshot.limits.min_turn_radius_m) if under_way(snapshot.ownship) else 0.0)

    @classmethod
    def for_check(cls, snapshot, start_enu_m) -> "ProblemDefinition":
        """The problem an exact re-check of a plan starting at ``start_enu_m`` needs (no rule data)."""
        b = snapshot.chart.bounds
        return cls((start_enu_m[0], start_enu_m[1]), (snapshot.goal.east_m, snapshot.goal.north_m),
                   snapshot.goal.radius_m, b.east_min_m, b.east_max_m, b.north_min_m, b.north_max_m,
                   float(snapshot.stamp_s), float(snapshot.limits.cruise_speed_mps),
                   float(snapshot.limits.land_clearance_m + snapshot.chart.lookup_margin_m),
                   float(snapshot.chart.clearance_at(start_enu_m[0], start_enu_m[1])))


def navigable_components(chart: Chart, land_clearance_m: float) -> tuple[np.ndarray, int]:
    free = chart.clearance_m >= land_clearance_m
    labels, n = ndimage.label(free)
    return labels, n


def check_reachable(chart: Chart, problem: ProblemDefinition) -> None:
    """Fail fast, with a reason, when start and goal are in different bodies of water."""
    labels, _ = navigable_components(chart, problem.land_clearance_m)
    rs, cs, ins = chart.index(*problem.start_enu_m)
    rg, cg, ing = chart.index(*problem.goal_enu_m)
    if not bool(ins):
        raise PlanningError("start_out_of_bounds", f"start {problem.start_enu_m} is outside the chart bounds")
    if not bool(ing):
        raise PlanningError("goal_out_of_bounds", f"goal {problem.goal_enu_m} is outside the chart bounds")
    if bool(chart.land[rg, cg]):
        raise PlanningError("goal_on_land", f"goal {problem.goal_enu_m} is on land")
    ls, lg = labels[rs, cs], labels[rg, cg]
    if ls == 0:
        if not problem.start_clearance_m > 0.0:
            raise PlanningError("start_invalid", f"start {problem.start_enu_m} is on land or in water shallower "
                                "than the draught")
        # closer to land than required but afloat: join the body of water the escape ramp reaches
        reach_m = problem.land_clearance_m * (1.0 + 1.0 / ESCAPE_SLOPE)
        r = int(np.ceil(reach_m / chart.resolution_m))
        win = labels[max(rs - r, 0): rs + r + 1, max(cs - r, 0): cs + r + 1]
        if not np.any(win > 0):
            raise PlanningError("start_invalid", f"start {problem.start_enu_m} has {problem.start_clearance_m:.1f} m "
                                f"clearance and no water with {problem.land_clearance_m:.1f} m clearance within {reach_m:.0f} m")
        rr, cc = np.nonzero(win > 0)
        k = int(np.argmin((rr - min(rs, r)) ** 2 + (cc - min(cs, r)) ** 2))
        ls = win[rr[k], cc[k]]
    if lg == 0:
        # the goal point itself is too close to land, but the goal region may still be reachable
        r = max(1, int(problem.goal_radius_m / chart.resolution_m))
        win = labels[max(rg - r, 0): rg + r + 1, max(cg - r, 0): cg + r + 1]
        if not np.any(win == ls):
            raise PlanningError("goal_unreachable", f"goal {problem.goal_enu_m} has less than "
                                f"{problem.land_clearance_m:.1f} m clearance to land or shallow water")
        return
    if ls != lg:
        raise PlanningError("goal_unreachable", "no navigable water connects start and goal "
                            f"(clearance {problem.land_clearance_m:.1f} m)")
