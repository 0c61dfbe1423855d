"""A path smoothed and timed as the boat sails it: the B-spline ladder (post.smoothing), each rung
timed with ruckig (post.timing) from the boat's speed - with the slow start it is sent with
(rules.slow_start) - and checked exactly (planning.checks).  Smoothing must not buy comfort with
risk: a spline is accepted only if its timed cost stays within SMOOTHING_COST_TOLERANCE of the
(timed) polyline it smooths, nor with separation: it keeps the margin round targets the timed
polyline keeps.  The boat's turning circle bounds the curvature: among valid rungs, one within it."""

from __future__ import annotations

import math

import numpy as np

from asv_autonomy.planning.checks import curve_fault, keeps_separation, profile_curve, timed_target_margin_m
from asv_autonomy.planning.core.problem import start_course
from asv_autonomy.planning.post.smoothing import polyline_path, smooth_path
from asv_autonomy.planning.post.timing import time_parameterise
from asv_autonomy.planning.rules.slow_start import slow_start
from asv_autonomy.planning.types import PlanningError

SMOOTHING_COST_TOLERANCE = 0.05


def smooth_and_time(prep, snapshot, settings, path: np.ndarray, start_direction=None):
    """(curve, trajectory, timed J) of ``path``: the smoothest valid rung (module docstring)."""
    limits = snapshot.limits
    start_speed = float(min(max(snapshot.ownship.speed_mps, 0.0), limits.max_speed_mps))
    t0 = float(snapshot.stamp_s)
    course = start_course(snapshot.ownship)

    faults: dict = {}
    horizon_s = float(settings.keep_target_horizon_s)

    def timed_cost(curve):
        """(valid, J, trajectory) of a candidate curve under its own ruckig timing."""
        traj = time_parameterise(curve, limits, t0_s=t0, start_speed_mps=start_speed, dt_s=settings.dt_s,
                                 slow_start=slow_start(curve, course, settings))
        fault = curve_fault(prep, snapshot, traj.east_m, traj.north_m, traj.t_s, traj.heading_rad, settings)
        if fault:
            faults[curve.method] = fault
            return False, math.inf, traj
        t_at_s = np.interp(curve.arc_length_m, traj.arc_length_m, traj.t_s)
        pc_, pg_, _, _ = profile_curve(prep, curve.points_enu_m[:, 0], curve.points_enu_m[:, 1], t_at_s, curve.heading_rad)
        j, _ = prep.objective.curve_cost(curve.length_m, curve.arc_length_m, prep.objective.hazard(pc_, pg_))
        return True, j, traj

    _, j_poly, traj_poly = timed_cost(polyline_path(path, settings.sample_step_m))
    m_poly = timed_target_margin_m(prep, traj_poly, horizon_s) if math.isfinite(j_poly) else -math.inf
    timed: dict = {}

    def is_valid(curve) -> bool:
        ok, j_c, traj = timed_cost(curve)
        if ok and curve.method != "polyline" and math.isfinite(j_poly):
            ok = j_c <= j_poly * (1.0 + SMOOTHING_COST_TOLERANCE) + 1e-9 and \
                keeps_separation(timed_target_margin_m(prep, traj, horizon_s), m_poly, settings)
        if ok:
            timed[id(curve)] = (traj, j_c)
        return ok

    try:
        curve = smooth_path(path, is_valid, sample_step_m=settings.sample_step_m, start_direction=start_direction,
                            max_curvature_1pm=1.0 / float(limits.min_turn_radius_m))
    except PlanningError as exc:
        # say why the last resort failed: the tree's path, timed from the boat's speed, is checked
        # exactly (no planning margin) at the times the boat would really be there
        if exc.code == "smoothing_failed" and "polyline" in faults:
            raise PlanningError(exc.code, f"{exc.message}; the polyline timed from {start_speed:.2f} m/s "
                                          f"{faults['polyline']}") from None
        raise
    if id(curve) not in timed:   # the ladder returned a candidate it did not validate last; check it here
        ok, j_c, traj = timed_cost(curve)
        if not ok:
            raise PlanningError("smoothing_failed", "smoothed curve failed its final validity check")
        timed[id(curve)] = (traj, j_c)
    traj, j_c = timed[id(curve)]
    return curve, traj, j_c
