"""Build Plan objects from a plain curve, for tests, benchmarks and the simulator's
self-checks.  The planner produces real Plans; this only fills the same fields."""

from __future__ import annotations

import numpy as np

from ..planning.types import Plan, Trajectory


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
