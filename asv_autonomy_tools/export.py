"""Plan -> plain data (plan.json) and GeoJSON (plan.geojson), and the files of one plan (plan.json,
plan.geojson, plan.png)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from asv_autonomy.geo import Datum
from asv_autonomy.planning.types import Plan


def _r(a, nd=3):
    return [round(float(x), nd) for x in np.asarray(a).ravel()]


def _finite_or_none(x: float):
    return float(x) if math.isfinite(x) else None


def plan_to_dict(plan: Plan, datum: Datum, *, scenario: str | None = None, seed: int | None = None) -> dict:
    traj = plan.trajectory
    lat, lon = traj.wgs84(datum)
    wlat, wlon = datum.to_wgs84(plan.waypoints_enu_m[:, 0], plan.waypoints_enu_m[:, 1])
    h = plan.hazard_along if plan.hazard_along is not None else np.zeros(0)
    return {
        "plan_id": plan.plan_id,
        "scenario": scenario,
        "seed": seed,
        "alpha": plan.alpha,
        "beta": plan.beta,
        "snapshot_stamp_s": plan.snapshot_stamp_s,
        "frame": {"local": "ENU metres at datum", "datum": {"lat_deg": datum.lat_deg, "lon_deg": datum.lon_deg},
                  "heading": "radians from north, clockwise"},
        "metrics": {
            "D_m": plan.length_m, "B_m": plan.risk_integral, "J": plan.cost,
            "raw_D_m": plan.raw_length_m, "raw_J": plan.raw_cost, "refined_J": plan.extra.get("refined_cost"),
            "hazard_mean": plan.hazard_mean, "hazard_max": plan.hazard_max,
            "p_collision_max": plan.p_collision_max, "p_grounding_max": plan.p_grounding_max,
            "min_clearance_land_m": plan.min_clearance_land_m,
            "min_distance_target_m": _finite_or_none(plan.min_distance_target_m),
            "duration_s": traj.duration_s, "planning_time_s": plan.planning_time_s,
            "iterations": plan.iterations, "tree_size": plan.tree_size, "smoothing": plan.smoothing,
        },
        "waypoints": [{"east_m": round(float(e), 3), "north_m": round(float(n), 3), "lat_deg": float(a), "lon_deg": float(o)}
                      for e, n, a, o in zip(plan.waypoints_enu_m[:, 0], plan.waypoints_enu_m[:, 1], wlat, wlon)],
        "trajectory": {
            "t_s": _r(traj.t_s), "east_m": _r(traj.east_m), "north_m": _r(traj.north_m),
            "heading_rad": _r(traj.heading_rad, 5), "speed_mps": _r(traj.speed_mps), "curvature_1pm": _r(traj.curvature_1pm, 5),
            "arc_length_m": _r(traj.arc_length_m), "lat_deg": _r(lat, 8), "lon_deg": _r(lon, 8),
        },
        "hazard_along_smoothed": _r(h, 6),
    }


def plan_to_geojson(plan: Plan, datum: Datum, chart=None, *, goal=None, targets=()) -> dict:
    def ll(e, n):
        lat, lon = datum.to_wgs84(np.asarray(e), np.asarray(n))
        return [[round(float(o), 8), round(float(a), 8)] for a, o in zip(np.atleast_1d(lat), np.atleast_1d(lon))]

    feats = []
    if chart is not None:
        for p in chart.land_polygons:
            v = np.asarray(p.vertices_enu_m + (p.vertices_enu_m[0],))
            feats.append({"type": "Feature", "properties": {"kind": "land", "name": p.name, "fill": "#c8b88a"},
                          "geometry": {"type": "Polygon", "coordinates": [ll(v[:, 0], v[:, 1])]}})
        for a in chart.depth_areas:
            v = np.asarray(a.vertices_enu_m + (a.vertices_enu_m[0],))
            feats.append({"type": "Feature", "properties": {"kind": "depth_area", "name": a.name, "depth_m": a.depth_m,
                                                            "fill": "#9ecae1"},
                          "geometry": {"type": "Polygon", "coordinates": [ll(v[:, 0], v[:, 1])]}})
    tr = plan.trajectory
    feats.append({"type": "Feature", "properties": {"kind": "trajectory", "plan_id": plan.plan_id, "alpha": plan.alpha,
                                                    "D_m": round(plan.length_m, 2), "J": round(plan.cost, 3),
                                                    "stroke": "#d62728", "stroke-width": 3},
                  "geometry": {"type": "LineString", "coordinates": ll(tr.east_m, tr.north_m)}})
    w = plan.waypoints_enu_m
    feats.append({"type": "Feature", "properties": {"kind": "raw_path", "stroke": "#7f7f7f"},
                  "geometry": {"type": "LineString", "coordinates": ll(w[:, 0], w[:, 1])}})
    for i, (e, n) in enumerate(w):
        feats.append({"type": "Feature", "properties": {"kind": "waypoint", "index": i},
                      "geometry": {"type": "Point", "coordinates": ll(e, n)[0]}})
    if goal is not None:
        feats.append({"type": "Feature", "properties": {"kind": "goal", "radius_m": goal.radius_m, "marker-color": "#2ca02c"},
                      "geometry": {"type": "Point", "coordinates": ll(goal.east_m, goal.north_m)[0]}})
    for t in targets:
        feats.append({"type": "Feature", "properties": {"kind": "target", "id": t.track_id, "speed_mps": t.speed_mps,
                                                        "course_deg": round(math.degrees(t.course_rad) % 360, 1),
                                                        "marker-color": "#ff7f0e"},
                      "geometry": {"type": "Point", "coordinates": ll(t.east_m, t.north_m)[0]}})
    return {"type": "FeatureCollection", "features": feats}


def write_plan_files(out: Path, p, doc: dict, scenario, snapshot, risk, *, png: bool = True, title: str | None = None,
                     followed=None) -> str:
    """OUT/plan.json (``doc``), plan.geojson and (``png``) plan.png; returns the line that says so."""
    from asv_autonomy.risk.map import risk_map
    out.mkdir(parents=True, exist_ok=True)
    (out / "plan.json").write_text(json.dumps(doc, indent=1, default=str))
    gj = plan_to_geojson(p, scenario.datum, scenario.chart, goal=scenario.goal, targets=snapshot.targets)
    (out / "plan.geojson").write_text(json.dumps(gj))
    if png:
        from asv_autonomy_tools.experiments.figures import plot_plan

        plot_plan(str(out / "plan.png"), scenario, snapshot, p,
                  risk_map(snapshot, risk, resolution_m=figure_risk_resolution_m(scenario.chart)),
                  title=title, followed=followed)
    return f"wrote {out / 'plan.json'}, {out / 'plan.geojson'}" + (f", {out / 'plan.png'}" if png else "")


def figure_risk_resolution_m(chart, max_cells: int = 1_000_000) -> float:
    """The risk map drawn under a plan: 1 m on a harbour scene, coarser on kilometres of chart."""
    return max(1.0, chart.resolution_m, math.sqrt(chart.bounds.width_m * chart.bounds.height_m / max_cells))
