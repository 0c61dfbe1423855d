"""Planning scenes in TOML: load, validate, build the world snapshot.

Format (all lengths metres in the local ENU frame, angles degrees on the file,
courses/headings from north clockwise; see README "Scenario files")::

    [scenario]  name, description
    [datum]     lat_deg, lon_deg                      # origin of the local frame
    [bounds]    east_min_m, east_max_m, north_min_m, north_max_m
    [chart]     resolution_m = 0.5, default_depth_m = 20.0
    [[chart.land]]        name, polygon = [[e, n], ...]
    [[chart.depth_area]]  name, depth_m, polygon = [[e, n], ...]
    [start]     east_m, north_m, heading_deg = 0, speed_mps = 0
    [goal]      east_m, north_m, radius_m = 3
    [ownship]   cruise_speed_mps, max_speed_mps, max_accel_mps2, max_jerk_mps3,
                max_lateral_accel_mps2, safety_radius_m, land_clearance_m, draught_m,
                length_m, beam_m, min_turn_radius_m
    [[targets]] id, east_m, north_m, course_deg, speed_mps, length_m = 10, beam_m = 3,
                mmsi (optional), route = [[e, n], ...] (optional, simulator only)
    [planner]   optional defaults for the planner (alpha, iterations, time_budget_s, ...)

A scene on real charts names chart files instead of drawing polygons (docs/charts.md)::

    [chart]     sources = ["US4MD81M.000", {path = "land.gpkg", scale = 10000}],
                resolution_m, margin_m, default_depth_m, tide_m, hazard_radius_m, cache_dir
    [start]     lat_deg, lon_deg, heading_deg = 0, speed_mps = 0
    [goal]      lat_deg, lon_deg, radius_m
    [[targets]] lat_deg, lon_deg instead of east_m, north_m

``[datum]`` and ``[bounds]`` are then optional: the datum is the start/goal midpoint and the
bounds their box plus a margin (``world.charts.spec.area_around``).  Paths are relative to
the scenario file.

Every problem is reported as one :class:`ScenarioError` naming the field, e.g.
``harbour.toml: targets[0].speed_mps: expected a number >= 0, got -3``.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field, fields
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from asv_autonomy.geo import Datum
from asv_autonomy.world.chart import Bounds, Chart, DepthArea, Polygon, build_chart
from asv_autonomy.world.snapshot import Goal, OwnShipLimits, OwnShipState, WorldSnapshot
from asv_autonomy.world.tracks import TargetState

SHIPPED_SCENES = ("harbour", "channel", "open_water")


class ScenarioError(ValueError):
    """A scenario file is unreadable or invalid; the message names the field."""


@dataclass(frozen=True)
class TargetSpec:
    track_id: str
    east_m: float
    north_m: float
    course_rad: float
    speed_mps: float
    length_m: float = 10.0
    beam_m: float = 3.0
    mmsi: int | None = None
    route_enu_m: tuple[tuple[float, float], ...] = ()

    def state_at(self, t_s: float = 0.0) -> TargetState:
        """The target as a tracker would report it at t_s (constant velocity from t=0)."""
        base = TargetState(self.track_id, self.east_m, self.north_m, self.speed_mps, self.course_rad,
                           0.0, self.length_m, self.beam_m, "scenario", self.mmsi, self.route_enu_m)
        e, n = base.position_at(t_s)
        return TargetState(self.track_id, float(e), float(n), self.speed_mps, self.course_rad,
                           float(t_s), self.length_m, self.beam_m, "scenario", self.mmsi, self.route_enu_m)


@dataclass(frozen=True, eq=False)
class Scenario:
    name: str
    description: str
    datum: Datum
    chart: Chart
    start: OwnShipState
    goal: Goal
    limits: OwnShipLimits
    targets: tuple[TargetSpec, ...]
    planner: dict[str, Any] = field(default_factory=dict)
    source: str = ""
    chart_build: Any = None     # world.charts.raster.ChartBuild of a scene on chart files

    def on_datum(self, datum: Datum) -> "Scenario":
        """The same scene with its local frame at another datum: every point (chart polygons,
        start, goal, targets) goes through WGS84 to the new frame, the chart is rasterised
        again, and the bounds are the largest axis-aligned box inside the old ones (what lay
        outside them is unknown water).  Courses turn with the frames' grid north."""
        if datum == self.datum:
            return self
        from dataclasses import replace

        def move(pts):
            pts = np.asarray(pts, dtype=float).reshape(-1, 2)
            lat, lon = self.datum.to_wgs84(pts[:, 0], pts[:, 1])
            e, n = datum.to_enu(lat, lon)
            return tuple(zip(np.atleast_1d(e).tolist(), np.atleast_1d(n).tolist()))

        def turn(e: float, n: float, angle_rad: float) -> float:
            lat, lon = self.datum.to_wgs84(e, n)
            # an angle over the old grid north -> over true north -> over the new grid north
            true = angle_rad - (self.datum.true_to_grid_rad(lat, lon, 0.0))
            return float(datum.true_to_grid_rad(lat, lon, true))

        b = self.chart.bounds
        s = np.linspace(0.0, 1.0, 33)
        edges = {"w": [(b.east_min_m, b.north_min_m + f * b.height_m) for f in s],
                 "e": [(b.east_max_m, b.north_min_m + f * b.height_m) for f in s],
                 "s": [(b.east_min_m + f * b.width_m, b.north_min_m) for f in s],
                 "n": [(b.east_min_m + f * b.width_m, b.north_max_m) for f in s]}
        m = {k: np.array(move(v)) for k, v in edges.items()}
        bounds = Bounds(float(m["w"][:, 0].max()), float(m["e"][:, 0].min()),
                        float(m["s"][:, 1].max()), float(m["n"][:, 1].min()))
        c = self.chart
        land = tuple(Polygon(p.name, move(p.vertices_enu_m)) for p in c.land_polygons)
        depth = tuple(DepthArea(a.name, a.depth_m, move(a.vertices_enu_m)) for a in c.depth_areas)
        chart = build_chart(bounds, land, depth, default_depth_m=c.default_depth_m, draught_m=c.draught_m,
                            resolution_m=c.resolution_m)
        (se, sn), = move([(self.start.east_m, self.start.north_m)])
        start = replace(self.start, east_m=se, north_m=sn,
                        heading_rad=turn(self.start.east_m, self.start.north_m, self.start.heading_rad))
        (ge, gn), = move([(self.goal.east_m, self.goal.north_m)])
        targets = []
        for t in self.targets:
            (te, tn), = move([(t.east_m, t.north_m)])
            targets.append(replace(t, east_m=te, north_m=tn, course_rad=turn(t.east_m, t.north_m, t.course_rad),
                                   route_enu_m=move(t.route_enu_m) if t.route_enu_m else ()))
        return replace(self, datum=datum, chart=chart, start=start, goal=replace(self.goal, east_m=ge, north_m=gn),
                       targets=tuple(targets))

    def snapshot(self, t_s: float = 0.0) -> WorldSnapshot:
        """World as seen at scenario time t_s with the own ship at the start."""
        own = OwnShipState(self.start.east_m, self.start.north_m, self.start.heading_rad,
                           self.start.speed_mps, None, t_s)
        return WorldSnapshot(t_s, self.datum, self.chart, self.limits, own, self.goal,
                             tuple(t.state_at(t_s) for t in self.targets))


# --------------------------------------------------------------------------- validation helpers
class _Reader:
    def __init__(self, label: str):
        self.label = label

    def fail(self, path: str, msg: str):
        raise ScenarioError(f"{self.label}: {path}: {msg}")

    def table(self, data: Any, path: str, required: bool = True) -> dict:
        if data is None:
            if required:
                self.fail(path, "missing table")
            return {}
        if not isinstance(data, dict):
            self.fail(path, f"expected a table, got {type(data).__name__}")
        return data

    def number(self, tbl: dict, key: str, path: str, default: float | None = None,
               lo: float | None = None, hi: float | None = None, lo_open: bool = False) -> float:
        full = f"{path}.{key}" if path else key
        if key not in tbl:
            if default is None:
                self.fail(full, "missing (required number)")
            return float(default)
        v = tbl[key]
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(float(v)):
            self.fail(full, f"expected a finite number, got {v!r}")
        v = float(v)
        if lo is not None and (v < lo or (lo_open and v <= lo)):
            self.fail(full, f"expected a number {'>' if lo_open else '>='} {lo:g}, got {v:g}")
        if hi is not None and v > hi:
            self.fail(full, f"expected a number <= {hi:g}, got {v:g}")
        return v

    def string(self, tbl: dict, key: str, path: str, default: str | None = None) -> str:
        full = f"{path}.{key}" if path else key
        if key not in tbl:
            if default is None:
                self.fail(full, "missing (required string)")
            return default
        v = tbl[key]
        if not isinstance(v, str) or not v.strip():
            self.fail(full, f"expected a non-empty string, got {v!r}")
        return v

    def points(self, tbl: dict, key: str, path: str, min_len: int, required: bool = True):
        full = f"{path}.{key}"
        if key not in tbl:
            if required:
                self.fail(full, "missing (list of [east_m, north_m] pairs)")
            return ()
        v = tbl[key]
        if not isinstance(v, list) or len(v) < min_len:
            self.fail(full, f"expected a list of at least {min_len} [east_m, north_m] pairs")
        out = []
        for i, p in enumerate(v):
            if (not isinstance(p, list) or len(p) != 2
                    or any(isinstance(c, bool) or not isinstance(c, (int, float)) or not math.isfinite(c) for c in p)):
                self.fail(f"{full}[{i}]", f"expected [east_m, north_m] finite numbers, got {p!r}")
            out.append((float(p[0]), float(p[1])))
        return tuple(out)

    def unknown(self, tbl: dict, allowed: set[str], path: str):
        extra = sorted(set(tbl) - allowed)
        if extra:
            self.fail(f"{path}.{extra[0]}" if path else extra[0], f"unknown field (allowed: {', '.join(sorted(allowed))})")


def _limits(r: _Reader, tbl: dict) -> OwnShipLimits:
    d = OwnShipLimits()
    allowed = {f.name for f in fields(OwnShipLimits)}
    r.unknown(tbl, allowed, "ownship")
    vals = {f.name: r.number(tbl, f.name, "ownship", default=getattr(d, f.name), lo=0.0, lo_open=True)
            for f in fields(OwnShipLimits)}
    lim = OwnShipLimits(**vals)
    if lim.cruise_speed_mps > lim.max_speed_mps:
        r.fail("ownship.cruise_speed_mps", f"{lim.cruise_speed_mps:g} exceeds max_speed_mps {lim.max_speed_mps:g}")
    return lim


def parse_scenario(data: dict, label: str = "<scenario>", base_dir: Path | None = None,
                   chart_spec=None) -> Scenario:
    """``chart_spec`` (a ``world.charts.ChartSpec``) replaces the file's chart with one built from
    chart files around the scene's start and goal (the node config's ``[chart]``)."""
    r = _Reader(label)
    ct0 = data.get("chart")
    if chart_spec is not None or (isinstance(ct0, dict) and "sources" in ct0):
        return _parse_chart_scene(r, data, label, base_dir, chart_spec)
    r.unknown(data, {"scenario", "datum", "bounds", "chart", "start", "goal", "ownship", "targets", "planner"}, "")
    meta = r.table(data.get("scenario"), "scenario", required=False)
    name = r.string(meta, "name", "scenario", default=label)
    description = meta.get("description", "") if isinstance(meta.get("description", ""), str) else r.fail("scenario.description", "expected a string")

    dt = r.table(data.get("datum"), "datum")
    r.unknown(dt, {"lat_deg", "lon_deg"}, "datum")
    datum = Datum(r.number(dt, "lat_deg", "datum", lo=-89, hi=89), r.number(dt, "lon_deg", "datum", lo=-180, hi=180))

    bt = r.table(data.get("bounds"), "bounds")
    r.unknown(bt, {"east_min_m", "east_max_m", "north_min_m", "north_max_m"}, "bounds")
    bounds = Bounds(*(r.number(bt, k, "bounds", lo=-50_000, hi=50_000) for k in ("east_min_m", "east_max_m", "north_min_m", "north_max_m")))
    if bounds.width_m <= 0:
        r.fail("bounds.east_max_m", "must be greater than east_min_m")
    if bounds.height_m <= 0:
        r.fail("bounds.north_max_m", "must be greater than north_min_m")

    ot = r.table(data.get("ownship"), "ownship", required=False)
    limits = _limits(r, ot)

    ct = r.table(data.get("chart"), "chart", required=False)
    r.unknown(ct, {"resolution_m", "default_depth_m", "land", "depth_area"}, "chart")
    resolution = r.number(ct, "resolution_m", "chart", default=0.5, lo=0.05, hi=50.0)
    if bounds.width_m * bounds.height_m / resolution**2 > 16e6:
        r.fail("chart.resolution_m", f"{resolution:g} m gives more than 16 million cells over these bounds; use a coarser grid")
    default_depth = r.number(ct, "default_depth_m", "chart", default=20.0, lo=0.0)
    land = []
    for i, lt in enumerate(ct.get("land", []) if isinstance(ct.get("land", []), list) else r.fail("chart.land", "expected an array of tables")):
        p = f"chart.land[{i}]"
        lt = r.table(lt, p)
        r.unknown(lt, {"name", "polygon"}, p)
        land.append(Polygon(r.string(lt, "name", p, default=f"land {i}"), r.points(lt, "polygon", p, 3)))
    depth_areas = []
    for i, at in enumerate(ct.get("depth_area", []) if isinstance(ct.get("depth_area", []), list) else r.fail("chart.depth_area", "expected an array of tables")):
        p = f"chart.depth_area[{i}]"
        at = r.table(at, p)
        r.unknown(at, {"name", "depth_m", "polygon"}, p)
        depth_areas.append(DepthArea(r.string(at, "name", p, default=f"area {i}"), r.number(at, "depth_m", p, lo=0.0),
                                     r.points(at, "polygon", p, 3)))

    chart = build_chart(bounds, tuple(land), tuple(depth_areas), default_depth_m=default_depth,
                        draught_m=limits.draught_m, resolution_m=resolution)

    st = r.table(data.get("start"), "start")
    r.unknown(st, {"east_m", "north_m", "heading_deg", "speed_mps"}, "start")
    start = OwnShipState(r.number(st, "east_m", "start"), r.number(st, "north_m", "start"),
                         math.radians(r.number(st, "heading_deg", "start", default=0.0, lo=-360, hi=360)),
                         r.number(st, "speed_mps", "start", default=0.0, lo=0.0, hi=limits.max_speed_mps))
    gt = r.table(data.get("goal"), "goal")
    r.unknown(gt, {"east_m", "north_m", "radius_m"}, "goal")
    goal = Goal(r.number(gt, "east_m", "goal"), r.number(gt, "north_m", "goal"),
                r.number(gt, "radius_m", "goal", default=3.0, lo=0.0, lo_open=True))
    for what, path, e, n in (("start", "start", start.east_m, start.north_m), ("goal", "goal", goal.east_m, goal.north_m)):
        if not bool(bounds.contains(e, n)):
            r.fail(f"{path}.east_m", f"{what} ({e:g}, {n:g}) is outside the bounds")
        if bool(chart.is_land(e, n)):
            r.fail(f"{path}.east_m", f"{what} ({e:g}, {n:g}) is on land")
        if float(chart.clearance_at(e, n)) <= 0.0:
            r.fail(f"{path}.east_m", f"{what} ({e:g}, {n:g}) is in water shallower than the draught {limits.draught_m:g} m")

    targets = []
    raw_targets = data.get("targets", [])
    if not isinstance(raw_targets, list):
        r.fail("targets", "expected an array of tables [[targets]]")
    seen = set()
    for i, tt in enumerate(raw_targets):
        p = f"targets[{i}]"
        tt = r.table(tt, p)
        r.unknown(tt, {"id", "east_m", "north_m", "course_deg", "speed_mps", "length_m", "beam_m", "mmsi", "route"}, p)
        tid = r.string(tt, "id", p)
        if tid in seen:
            r.fail(f"{p}.id", f"duplicate target id {tid!r}")
        seen.add(tid)
        mmsi = None
        if "mmsi" in tt:
            mmsi = tt["mmsi"]
            if isinstance(mmsi, bool) or not isinstance(mmsi, int) or not (100_000_000 <= mmsi <= 999_999_999):
                r.fail(f"{p}.mmsi", f"expected a 9-digit integer, got {mmsi!r}")
        targets.append(TargetSpec(
            tid, r.number(tt, "east_m", p), r.number(tt, "north_m", p),
            math.radians(r.number(tt, "course_deg", p, lo=-360, hi=360)),
            r.number(tt, "speed_mps", p, lo=0.0, hi=30.0),
            r.number(tt, "length_m", p, default=10.0, lo=0.0, lo_open=True, hi=500.0),
            r.number(tt, "beam_m", p, default=3.0, lo=0.0, lo_open=True, hi=100.0),
            mmsi, r.points(tt, "route", p, 1, required=False)))

    planner = r.table(data.get("planner"), "planner", required=False)
    return Scenario(name, description, datum, chart, start, goal, limits, tuple(targets), dict(planner), label)


def load_scenario(name_or_path: str | Path, chart_spec=None) -> Scenario:
    """Load a shipped scene by name (``harbour``) or a TOML file by path; ``chart_spec`` puts the
    scene on chart files instead of its own chart (see :func:`parse_scenario`)."""
    p = Path(name_or_path)
    if p.suffix != ".toml" and not p.exists() and str(name_or_path) in SHIPPED_SCENES:
        text = resources.files("asv_autonomy.scenarios").joinpath(f"{name_or_path}.toml").read_text()
        label = f"{name_or_path}.toml"
        base_dir = None
    else:
        if not p.exists():
            raise ScenarioError(f"{name_or_path}: no such file, and not a shipped scene ({', '.join(SHIPPED_SCENES)})")
        try:
            text = p.read_text()
        except (OSError, UnicodeDecodeError) as exc:
            raise ScenarioError(f"{p}: cannot read: {exc}") from None
        label = p.name
        base_dir = p.resolve().parent
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{label}: not valid TOML: {exc}") from None
    return parse_scenario(data, label, base_dir, chart_spec)


# --------------------------------------------------------------------------- scenes on chart files
def chart_planner_defaults(chart: Chart, start_enu, goal_enu) -> dict[str, Any]:
    """Planner steps scaled to a chart scene.  The defaults are for a 160 m basin at 0.5 m
    (8 m steer, 0.5 m edge checks); a passage of kilometres on a 10 m grid needs steps of
    tens of metres to reach the goal within the iteration budget, and checking an edge
    finer than the grid only repeats the same cells."""
    dist = math.hypot(goal_enu[0] - start_enu[0], goal_enu[1] - start_enu[1])
    res = chart.resolution_m
    out: dict[str, Any] = {}
    step = min(250.0, max(8.0, dist / 40.0, 4.0 * res))
    if step > 8.0:
        out["step_m"] = round(step, 1)
    if res > 0.5:
        out["edge_step_m"] = round(min(res, step / 4.0) / 2.0, 2)
        out["risk_step_m"] = round(max(1.0, min(res, step / 4.0)), 2)
        out["sample_step_m"] = round(max(0.5, min(res, step / 4.0) / 2.0), 2)
    return out


def scenario_on_charts(spec, start_ll: tuple[float, float], goal_ll: tuple[float, float], *,
                       heading_deg: float = 0.0, speed_mps: float = 0.0, goal_radius_m: float | None = None,
                       limits: OwnShipLimits | None = None, name: str = "chart", description: str = "",
                       datum: Datum | None = None, bounds: Bounds | None = None, targets_ll=(),
                       planner: dict | None = None, label: str = "") -> Scenario:
    """A scene on chart files: the chart rasterised around start and goal (``(lat_deg, lon_deg)``),
    both checked (covered, not on land, deep enough).  ``targets_ll``: (TargetSpec with
    east_m/north_m ignored, lat_deg, lon_deg).  Raises ``world.charts.ChartError``."""
    from asv_autonomy.world.charts.raster import build_chart_area, check_point
    from asv_autonomy.world.charts.spec import area_around

    limits = limits or OwnShipLimits()
    area = area_around([start_ll, goal_ll], spec, datum=datum, bounds=bounds)
    build = build_chart_area(spec, area, limits.draught_m)
    check_point(build, "start", *start_ll, limits.draught_m)
    check_point(build, "goal", *goal_ll, limits.draught_m)
    chart = build.chart
    se, sn = area.datum.to_enu(*start_ll)
    ge, gn = area.datum.to_enu(*goal_ll)
    radius = goal_radius_m if goal_radius_m is not None else max(3.0, 2.0 * chart.resolution_m)
    targets = []
    for t, lat, lon in targets_ll:
        e, n = area.datum.to_enu(lat, lon)
        targets.append(TargetSpec(t.track_id, e, n, t.course_rad, t.speed_mps, t.length_m, t.beam_m, t.mmsi,
                                  t.route_enu_m))
    pl = chart_planner_defaults(chart, (se, sn), (ge, gn))
    pl.update(planner or {})
    desc = description or "; ".join(chart.sources)
    return Scenario(name, desc, area.datum, chart, OwnShipState(se, sn, math.radians(heading_deg), speed_mps),
                    Goal(ge, gn, radius), limits, tuple(targets), pl, label or name, build)


def _parse_chart_scene(r: _Reader, data: dict, label: str, base_dir: Path | None, chart_spec) -> Scenario:
    from asv_autonomy.world.charts.spec import ChartError, parse_chart_spec

    r.unknown(data, {"scenario", "datum", "bounds", "chart", "start", "goal", "ownship", "targets", "planner"}, "")
    meta = r.table(data.get("scenario"), "scenario", required=False)
    name = r.string(meta, "name", "scenario", default=label)
    description = meta.get("description", "")
    if not isinstance(description, str):
        r.fail("scenario.description", "expected a string")
    limits = _limits(r, r.table(data.get("ownship"), "ownship", required=False))
    try:
        spec = chart_spec if chart_spec is not None else parse_chart_spec(r.table(data.get("chart"), "chart"), "chart",
                                                                          base_dir)
    except ChartError as exc:
        raise ScenarioError(f"{label}: {exc}") from None
    datum = None
    if "datum" in data:
        dt = r.table(data.get("datum"), "datum")
        r.unknown(dt, {"lat_deg", "lon_deg"}, "datum")
        datum = Datum(r.number(dt, "lat_deg", "datum", lo=-89, hi=89), r.number(dt, "lon_deg", "datum", lo=-180, hi=180))

    def point(tbl, path, extra):
        if "lat_deg" in tbl or "lon_deg" in tbl:
            r.unknown(tbl, {"lat_deg", "lon_deg", *extra}, path)
            return r.number(tbl, "lat_deg", path, lo=-89, hi=89), r.number(tbl, "lon_deg", path, lo=-180, hi=180)
        if datum is None:
            r.fail(f"{path}.lat_deg", "a scene on chart files needs lat_deg / lon_deg (or a [datum] for east_m / north_m)")
        r.unknown(tbl, {"east_m", "north_m", *extra}, path)
        return datum.to_wgs84(r.number(tbl, "east_m", path), r.number(tbl, "north_m", path))

    st = r.table(data.get("start"), "start")
    start_ll = point(st, "start", {"heading_deg", "speed_mps"})
    gt = r.table(data.get("goal"), "goal")
    goal_ll = point(gt, "goal", {"radius_m"})
    bounds = None
    if "bounds" in data:
        if datum is None:
            r.fail("bounds", "bounds in east_m / north_m need a [datum]")
        bt = r.table(data.get("bounds"), "bounds")
        r.unknown(bt, {"east_min_m", "east_max_m", "north_min_m", "north_max_m"}, "bounds")
        bounds = Bounds(*(r.number(bt, k, "bounds", lo=-50_000, hi=50_000)
                          for k in ("east_min_m", "east_max_m", "north_min_m", "north_max_m")))
        if bounds.width_m <= 0 or bounds.height_m <= 0:
            r.fail("bounds", "east_max_m / north_max_m must be greater than east_min_m / north_min_m")
    targets = []
    raw_targets = data.get("targets", [])
    if not isinstance(raw_targets, list):
        r.fail("targets", "expected an array of tables [[targets]]")
    for i, tt in enumerate(raw_targets):
        p = f"targets[{i}]"
        tt = r.table(tt, p)
        ll = point(tt, p, {"id", "course_deg", "speed_mps", "length_m", "beam_m", "mmsi"})
        t = TargetSpec(r.string(tt, "id", p), 0.0, 0.0, math.radians(r.number(tt, "course_deg", p, lo=-360, hi=360)),
                       r.number(tt, "speed_mps", p, lo=0.0, hi=30.0),
                       r.number(tt, "length_m", p, default=10.0, lo=0.0, lo_open=True, hi=500.0),
                       r.number(tt, "beam_m", p, default=3.0, lo=0.0, lo_open=True, hi=100.0),
                       tt.get("mmsi") if isinstance(tt.get("mmsi"), int) else None)
        targets.append((t, *ll))
    planner = r.table(data.get("planner"), "planner", required=False)
    try:
        return scenario_on_charts(
            spec, start_ll, goal_ll,
            heading_deg=r.number(st, "heading_deg", "start", default=0.0, lo=-360, hi=360),
            speed_mps=r.number(st, "speed_mps", "start", default=0.0, lo=0.0, hi=limits.max_speed_mps),
            goal_radius_m=r.number(gt, "radius_m", "goal", default=0.0, lo=0.0) or None,
            limits=limits, name=name, description=description, datum=datum, bounds=bounds, targets_ll=targets,
            planner=dict(planner), label=label)
    except ChartError as exc:
        raise ScenarioError(f"{label}: {exc}") from None
