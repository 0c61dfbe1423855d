"""Build Plan objects from a plain curve, for tests, benchmarks and the simulator's
self-checks.  The planner produces real Plans; this only fills the same fields."""

from __future__ import annotations

import numpy as np

from asv_autonomy.planning.types import Plan, Trajectory


def plan_from_curve(curve_enu_m, speed_mps=2.0, *, plan_id: str = "synthetic", stamp_s: float = 0.0,
                    alpha: float = 0.5, beta: float = 1.0) -> Plan:
    """A Plan whose smoothed curve is ``curve_enu_m`` (N, 2), timed at ``speed_mps``
    (a scalar, or one value per curve point)."""
    curve = np.asarray(curve_enu_m, dtype=float).reshape(-1, 2)
    seg = np.hypot(*np.diff(curve, axis=0).T)
    arc = np.concatenate([[0.0], np.cumsum(seg)])
    speed = np.broadcast_to(np.asarray(speed_mps, dtype=float), (len(curve),)).copy()
    mean_v = 0.5 * (speed[1:] + speed[:-1])
    dt = np.where(mean_v > 1e-6, seg / np.maximum(mean_v, 1e-6), 0.0)
    t = stamp_s + np.concatenate([[0.0], np.cumsum(dt)])
    d = np.diff(curve, axis=0)
    heading = np.mod(np.arctan2(d[:, 0], d[:, 1]), 2 * np.pi)
    heading = np.concatenate([heading, heading[-1:]]) if len(heading) else np.zeros(len(curve))
    traj = Trajectory(t_s=t, east_m=curve[:, 0].copy(), north_m=curve[:, 1].copy(), heading_rad=heading,
                      speed_mps=speed, curvature_1pm=np.zeros(len(curve)), arc_length_m=arc)
    length = float(arc[-1])
    return Plan(plan_id=plan_id, snapshot_stamp_s=stamp_s, alpha=alpha, beta=beta,
                waypoints_enu_m=curve[[0, -1]].copy(), smoothed_enu_m=curve, trajectory=traj,
                length_m=length, risk_integral=0.0, cost=alpha * length, hazard_mean=0.0, hazard_max=0.0,
                p_collision_max=0.0, p_grounding_max=0.0, min_clearance_land_m=float("inf"),
                min_distance_target_m=float("inf"), planning_time_s=0.0, iterations=0, tree_size=0,
                smoothing="polyline")


def arc_curve(radius_m: float = 40.0, sweep_rad: float = np.pi / 2, n: int = 200,
              centre_enu_m=(0.0, 0.0)) -> np.ndarray:
    """A circular arc starting due south of the centre, turning anticlockwise
    (seen from above) through ``sweep_rad``; handy smooth test geometry."""
    a = np.linspace(-np.pi / 2, -np.pi / 2 + sweep_rad, n)
    return np.column_stack([centre_enu_m[0] + radius_m * np.cos(a), centre_enu_m[1] + radius_m * np.sin(a)])


def waypoint_mission(points_enu_m, datum, speed_mps: float = 2.0, *, home_enu_m=None, plan_id: str = "waypoints",
                     acceptance_radius_m: float = 2.0):
    """A Mission through exactly these waypoints (the first point is the start, not
    an item), without simplification: for tests and the upload benchmark."""
    from asv_autonomy.mavlink.mission import (MAV_CMD_DO_CHANGE_SPEED, MAV_CMD_NAV_WAYPOINT, MAV_FRAME_MISSION, Mission, MissionItem,
                          _deg_e7)
    pts = np.asarray(points_enu_m, dtype=float).reshape(-1, 2)
    home = pts[0] if home_enu_m is None else np.asarray(home_enu_m, dtype=float)
    hlat, hlon = datum.to_wgs84(float(home[0]), float(home[1]))
    items = [MissionItem(0, MAV_CMD_NAV_WAYPOINT, x=_deg_e7(hlat), y=_deg_e7(hlon)),
             MissionItem(1, MAV_CMD_DO_CHANGE_SPEED, MAV_FRAME_MISSION, param1=1.0, param2=float(speed_mps), param3=-1.0)]
    seqs, firsts = [], []
    for k, (e, n) in enumerate(pts[1:]):
        lat, lon = datum.to_wgs84(float(e), float(n))
        firsts.append(1 if k == 0 else len(items))
        seqs.append(len(items))
        items.append(MissionItem(len(items), MAV_CMD_NAV_WAYPOINT, param2=acceptance_radius_m,
                                 x=_deg_e7(lat), y=_deg_e7(lon)))
    arc = np.cumsum(np.hypot(*np.diff(pts, axis=0).T))
    return Mission(plan_id=plan_id, items=tuple(items), start_enu_m=(float(pts[0, 0]), float(pts[0, 1])),
                   waypoints_enu_m=pts[1:].copy(), waypoint_seqs=tuple(seqs), leg_first_seqs=tuple(firsts),
                   leg_speeds_mps=tuple([float(speed_mps)] * len(seqs)), waypoint_arc_m=arc, max_xtrack_m=0.0,
                   curve_points=len(pts))
