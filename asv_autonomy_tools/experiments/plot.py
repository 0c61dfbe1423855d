"""`asv-autonomy plot`: static figures (PNG + SVG) of a plan / risk snapshot or a recorded run.

Sources:
  * a scenario (shipped name or ``.toml``): planned offline with the real pipeline,
    drawn over its risk map (``--tree`` adds the RA-RRT* tree);
  * a JSON file holding an ``asv.plan/v1`` message (what the node publishes), with
    ``--risk FILE`` an ``asv.risk_map/v1`` message, and ``--scenario`` for the chart;
  * a recording (``.jsonl`` / ``.jsonl.gz`` from ``asv-autonomy monitor --record``),
    replayed up to ``--at`` seconds (default: the end).

Every source is turned into wire messages and fed through the monitor's state, so
the figure shows exactly what the live monitor would: the same frames, the same
CPA, the same hazard definition.
"""

from __future__ import annotations

import argparse
import base64
import json
import logging
import math
import sys
from pathlib import Path

import numpy as np

log = logging.getLogger(__name__)

LAYERS = ("hazard", "p_collision", "p_grounding", "none")
T0_UTC_S = 1.7e9       # offline plans have no wall time; any fixed epoch keeps stamps valid


CHART_SUFFIXES = (".000", ".zip", ".geojson", ".gpkg", ".shp", ".fgb")


def configure_parser(p: argparse.ArgumentParser) -> None:
    from asv_autonomy_tools.plan_cli import add_chart_arguments

    p.add_argument("source", nargs="?", help="scenario name / .toml, plan .json (asv.plan/v1), recording "
                   ".jsonl[.gz], or a chart file (S-57 .000 / .zip, .geojson, .gpkg, .shp): the whole chart, or "
                   "with --start/--goal a plan on it")
    p.add_argument("--out", metavar="PREFIX", help="output prefix: writes PREFIX.png and PREFIX.svg "
                   "(default out/<source name>)")
    p.add_argument("--scenario", metavar="NAME|FILE", help="chart and datum for plan/recording sources")
    p.add_argument("--risk", metavar="FILE", help="asv.risk_map/v1 JSON to draw under a plan file")
    p.add_argument("--layer", choices=LAYERS, default="hazard", help="risk layer (default hazard = P(col)+P(gr))")
    p.add_argument("--vessel", help="vessel id in a recording (default: the first)")
    p.add_argument("--at", type=float, metavar="S", help="recording: seconds from its start (default: the end)")
    p.add_argument("--sim-at", type=float, metavar="T", help="recording of a demo run: at simulated time T of the "
                   "run instead (the node log's t=, what `plan RUN --at T` takes)")
    p.add_argument("--alpha", type=float, help="scenario: planner alpha (default from the scenario)")
    p.add_argument("--seed", type=int, default=0, help="scenario: planner seed (default 0)")
    p.add_argument("--tree", action="store_true", help="scenario: draw the RA-RRT* tree")
    p.add_argument("--dpi", type=int, default=150)
    p.epilog = ("examples:\n  asv-autonomy plot harbour --alpha 0.3 --tree --out out/harbour_a03\n"
                "  asv-autonomy plot out/run.jsonl.gz --scenario harbour --at 60\n"
                "  asv-autonomy plot plan.json --risk risk.json --scenario harbour\n"
                "  asv-autonomy plot US4MD81M.zip --draught 1.2            (the chart: depths, land, not navigable)\n"
                "  asv-autonomy plot --chart US4MD81M.zip --start 38.70,-76.50,90 --goal 38.76,-76.45\n")
    add_chart_arguments(p)


# --------------------------------------------------------------------------- sources -> MonitorState
def _own_msg(vessel_id, datum, east_m, north_m, heading_rad, speed_mps, stamp):
    from asv_autonomy.interfaces import wire
    lat, lon = datum.to_wgs84(east_m, north_m)
    return wire.OwnShipStateMsg(vessel_id, stamp, lat, lon, math.degrees(heading_rad) % 360.0,
                                max(float(speed_mps), 0.0), source="scenario")


def plan_to_msg(plan, datum, vessel_id: str, t0_utc_s: float = T0_UTC_S, goal_id: str = "scenario",
                trigger: str = "goal"):
    """An offline :class:`~asv_autonomy.planning.types.Plan` as the asv.plan/v1 message."""
    from asv_autonomy.interfaces import wire
    tr = plan.trajectory
    lat, lon = datum.to_wgs84(tr.east_m, tr.north_m)
    # hazard is sampled on the smoothed curve; the wire wants it at the trajectory samples
    pts = np.asarray(plan.smoothed_enu_m, float)
    s_curve = np.r_[0.0, np.cumsum(np.hypot(*np.diff(pts, axis=0).T))]
    hz = (np.interp(tr.arc_length_m, s_curve, plan.hazard_along) if plan.hazard_along is not None
          else np.zeros(len(tr)))
    wlat, wlon = datum.to_wgs84(plan.waypoints_enu_m[:, 0], plan.waypoints_enu_m[:, 1])
    fin = lambda x: float(x) if math.isfinite(x) else None  # noqa: E731
    traj = wire.TrajectoryMsg(
        list(map(float, t0_utc_s + tr.t_s)), list(map(float, lat)), list(map(float, lon)),
        list(map(float, np.degrees(tr.heading_rad) % 360.0)), list(map(float, np.maximum(tr.speed_mps, 0))),
        list(map(float, tr.curvature_1pm)), list(map(float, np.maximum(tr.arc_length_m, 0))))
    return wire.PlanMsg(
        vessel_id, t0_utc_s + plan.snapshot_stamp_s, plan.plan_id, goal_id, trigger,
        t0_utc_s + plan.snapshot_stamp_s, float(plan.alpha), float(plan.beta),
        tuple(wire.Waypoint(float(a), float(b)) for a, b in zip(wlat, wlon)), traj,
        list(map(float, np.maximum(hz, 0.0))), float(plan.length_m), float(plan.risk_integral), float(plan.cost),
        float(plan.hazard_mean), float(plan.hazard_max), float(min(plan.p_collision_max, 1.0)),
        float(min(plan.p_grounding_max, 1.0)), fin(plan.min_clearance_land_m), fin(plan.min_distance_target_m),
        float(plan.planning_time_s), int(plan.iterations), str(plan.smoothing))


def grid_to_msg(grid, datum, vessel_id: str, t0_utc_s: float = T0_UTC_S):
    """A :class:`~asv_autonomy.risk.map.RiskMapGrid` as the asv.risk_map/v1 message."""
    from asv_autonomy.interfaces import wire
    lat0, lon0 = datum.to_wgs84(grid.east_m[0], grid.north_m[0])
    lat1, lon1 = datum.to_wgs84(grid.east_m[-1], grid.north_m[-1])
    return wire.RiskMapMsg(vessel_id, t0_utc_s + grid.stamp_s, t0_utc_s + grid.stamp_s,
                           wire.Waypoint(datum.lat_deg, datum.lon_deg), float(grid.east_m[0]), float(grid.north_m[0]),
                           float(grid.resolution_m), int(len(grid.east_m)), int(len(grid.north_m)),
                           {"lat_min_deg": lat0, "lat_max_deg": lat1, "lon_min_deg": lon0, "lon_max_deg": lon1},
                           np.clip(grid.p_collision, 0, 1).round(7).tolist(),
                           np.clip(grid.p_grounding, 0, 1).round(7).tolist())


def targets_to_msgs(scenario, vessel_id: str, t_s: float = 0.0, t0_utc_s: float = T0_UTC_S):
    from asv_autonomy.interfaces import keys, wire
    out = []
    for spec in scenario.targets:
        st = spec.state_at(t_s)
        lat, lon = scenario.datum.to_wgs84(st.east_m, st.north_m)
        course = math.degrees(spec.course_rad) % 360.0
        if spec.mmsi is not None:
            m = wire.AisTrackMsg(vessel_id, t0_utc_s + t_s, spec.mmsi, lat, lon, course, spec.speed_mps,
                                 length_m=spec.length_m, beam_m=spec.beam_m, name=spec.track_id)
            out.append((keys.ais_track(vessel_id, spec.mmsi), m))
        else:
            m = wire.RadarTrackMsg(vessel_id, t0_utc_s + t_s, spec.track_id, lat, lon, course, spec.speed_mps,
                                   length_m=spec.length_m, beam_m=spec.beam_m)
            out.append((keys.radar_track(vessel_id, spec.track_id), m))
    return out


def state_from_scenario(scenario, *, alpha=None, seed=0, keep_tree=False, vessel_id="asv1"):
    """Plan a scenario offline and return (MonitorState, plan) with everything fed in."""
    from asv_autonomy.monitor.state import MonitorState
    from asv_autonomy.interfaces import keys, wire
    from asv_autonomy.planning.pipeline import plan as run_plan, risk_map
    from asv_autonomy.planning.settings import PlannerSettings
    from asv_autonomy.risk.model import load_risk_model

    settings = PlannerSettings.from_dict(scenario.planner, alpha=alpha)
    snap = scenario.snapshot(0.0)
    risk = load_risk_model()
    p = run_plan(snap, settings, risk, seed=seed, keep_tree=keep_tree)
    grid = risk_map(snap, risk, resolution_m=max(scenario.chart.resolution_m, 1.0))
    state = MonitorState(scenario=scenario, clock=lambda: T0_UTC_S)
    own = _own_msg(vessel_id, scenario.datum, scenario.start.east_m, scenario.start.north_m,
                   scenario.start.heading_rad, scenario.start.speed_mps, T0_UTC_S)
    msgs = [(keys.ownship_state(vessel_id), own), *targets_to_msgs(scenario, vessel_id),
            (keys.plan(vessel_id), plan_to_msg(p, scenario.datum, vessel_id)),
            (keys.risk_map(vessel_id), grid_to_msg(grid, scenario.datum, vessel_id))]
    for key, m in msgs:
        state.ingest(key, wire.encode(m), wire.zenoh_encoding(m.schema))
    return state, p


def plan_doc_to_msg(doc: dict, vessel_id: str = "asv1", t0_utc_s: float = T0_UTC_S):
    """The ``plan`` command's plan.json (planning/export.py) as an asv.plan/v1 message.
    Its hazard is sampled on the smoothed curve at a uniform arc-length step, so it is
    mapped onto the trajectory by arc-length fraction (display only)."""
    from asv_autonomy.interfaces import wire
    tr, m = doc["trajectory"], doc["metrics"]
    arc = np.asarray(tr["arc_length_m"], float)
    h = np.asarray(doc.get("hazard_along_smoothed") or [0.0], float)
    frac = arc / arc[-1] if len(arc) and arc[-1] > 0 else np.zeros(len(arc))
    hz = np.interp(frac, np.linspace(0.0, 1.0, len(h)), h) if len(h) > 1 else np.full(len(arc), h[0])
    t0 = t0_utc_s + float(doc.get("snapshot_stamp_s", 0.0))
    traj = wire.TrajectoryMsg(
        [t0_utc_s + float(t) for t in tr["t_s"]], list(map(float, tr["lat_deg"])), list(map(float, tr["lon_deg"])),
        [math.degrees(float(x)) % 360.0 for x in tr["heading_rad"]], [max(float(v), 0.0) for v in tr["speed_mps"]],
        list(map(float, tr["curvature_1pm"])), [max(float(a), 0.0) for a in arc])
    fin = lambda x: None if x is None or not math.isfinite(x) else float(x)  # noqa: E731
    return wire.PlanMsg(
        vessel_id, t0, str(doc["plan_id"]), "scenario", "goal", t0, float(doc["alpha"]), float(doc["beta"]),
        tuple(wire.Waypoint(float(w["lat_deg"]), float(w["lon_deg"])) for w in doc["waypoints"]), traj,
        list(map(float, np.maximum(hz, 0.0))), float(m["D_m"]), float(m["B_m"]), float(m["J"]),
        float(m["hazard_mean"]), float(m["hazard_max"]), float(min(m["p_collision_max"], 1.0)),
        float(min(m["p_grounding_max"], 1.0)), fin(m.get("min_clearance_land_m")),
        fin(m.get("min_distance_target_m")), float(m["planning_time_s"]), int(m["iterations"]), str(m["smoothing"]))


def state_from_files(plan_path, risk_path=None, scenario=None):
    """A plan file - an asv.plan/v1 message or the ``plan`` command's plan.json - and
    optionally an asv.risk_map/v1 file.  plan.json names its scenario, used for the
    chart when none is given."""
    from asv_autonomy.monitor.state import MonitorState
    from asv_autonomy.interfaces import keys, wire
    from asv_autonomy.scenario import load_scenario
    raw = Path(plan_path).read_bytes()
    doc = json.loads(raw)
    if isinstance(doc, dict) and "schema" not in doc and "metrics" in doc and "trajectory" in doc:
        if scenario is None and doc.get("scenario"):
            scenario = load_scenario(doc["scenario"])
        msg = plan_doc_to_msg(doc)
        raw = wire.encode(msg)
    else:
        msg = wire.decode_plan(raw)            # WireError names what is wrong with the file
    state = MonitorState(scenario=scenario)
    if risk_path is not None:
        rraw = Path(risk_path).read_bytes()
        rmsg = wire.decode_risk_map(rraw)
        state.ingest(keys.risk_map(msg.vessel_id), rraw, wire.zenoh_encoding(rmsg.schema))
    state.ingest(keys.plan(msg.vessel_id), raw, wire.zenoh_encoding(msg.schema))
    return state


def state_from_recording(path, scenario=None, at_s=None, vessel_ids=None, recording=None):
    """(monitor state, time) of a recording at ``at_s`` s from its start; ``recording`` =
    (header, records) already read from ``path``."""
    from asv_autonomy.monitor.record import feed, iter_until, read_recording
    from asv_autonomy.monitor.state import MonitorState
    header, records = recording if recording is not None else read_recording(path)
    now = [float(header.get("started_utc_s", 0.0))]
    state = MonitorState(scenario=scenario, vessel_ids=vessel_ids, clock=lambda: now[0],
                         trail_points=100_000)
    t_end = records[-1]["t"] if records else 0.0
    at = t_end if at_s is None else float(at_s)
    for rec in iter_until(records, at):
        now[0] = float(header.get("started_utc_s", 0.0)) + float(rec["t"])
        feed(state, rec)
    now[0] = float(header.get("started_utc_s", 0.0)) + min(at, t_end)
    return state, at


# --------------------------------------------------------------------------- drawing
def _hull(ax, e, n, heading, length_m, beam_m, min_len_m, **kw):
    from matplotlib.patches import Polygon
    k = max(1.0, min_len_m / max(length_m, 1e-6))
    L, B = length_m * k, beam_m * k
    f = np.array([math.sin(heading), math.cos(heading)])
    sb = np.array([math.cos(heading), -math.sin(heading)])
    loc = [(L / 2, 0), (L / 6, B / 2), (-L / 2, B / 2), (-L / 2, -B / 2), (L / 6, -B / 2)]
    pts = [np.array([e, n]) + a * f + b * sb for a, b in loc]
    ax.add_patch(Polygon(pts, closed=True, **kw))


def draw(snapshot: dict, vessel_id: str | None = None, *, layer: str = "hazard", tree_edges=None,
         title: str | None = None):
    """A matplotlib Figure of one monitor snapshot (MonitorState.snapshot())."""
    import matplotlib
    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt
    from matplotlib.collections import LineCollection
    from matplotlib.colors import LogNorm
    from matplotlib.patches import Circle, Polygon, Rectangle
    from mpl_toolkits.axes_grid1.anchored_artists import AnchoredSizeBar

    from asv_autonomy.monitor.state import dequantise_log

    live = snapshot["live"]["vessels"]
    vids = [vessel_id] if vessel_id else sorted(live)
    chart = (snapshot.get("chart") or {}).get("chart")
    fig, ax = plt.subplots(figsize=(8.2, 7.2), constrained_layout=True)
    ax.set_facecolor("#cfe6f5")
    extent_pts = []
    if chart:
        b = chart["bounds"]
        ax.add_patch(Rectangle((b["east_min_m"], b["north_min_m"]), b["east_max_m"] - b["east_min_m"],
                               b["north_max_m"] - b["north_min_m"], facecolor="#b7d8ee", edgecolor="#5a7890",
                               lw=1.0, zorder=0))
        extent_pts += [(b["east_min_m"], b["north_min_m"]), (b["east_max_m"], b["north_max_m"])]
        for a in chart["depth"]:
            ax.add_patch(Polygon(a["polygon"], closed=True, facecolor="#e7d9a8" if a["shallow"] else "#d5e9d9",
                                 edgecolor="#6f8fa3", ls="--", lw=0.8, hatch="...." if a["shallow"] else None,
                                 zorder=1, label=None))
            if chart.get("labels", True):
                c = np.mean(a["polygon"], axis=0)
                ax.text(c[0], c[1], f'{a["depth_m"]:g} m', fontsize=7, color="#41657c", ha="center", zorder=6)
    im = None
    rk = None
    for vid in vids:
        rk = (snapshot.get(f"risk/{vid}") or {}).get("risk")
        if rk:
            break
    if rk and layer != "none":
        codes = np.frombuffer(base64.b64decode(rk["layers"][layer]), dtype=np.uint8).reshape(rk["ny"], rk["nx"])
        vals = np.ma.masked_equal(dequantise_log(codes), 0.0)
        h = rk["resolution_m"] / 2
        ext = (rk["east_min_m"] - h, rk["east_min_m"] + (rk["nx"] - 1) * rk["resolution_m"] + h,
               rk["north_min_m"] - h, rk["north_min_m"] + (rk["ny"] - 1) * rk["resolution_m"] + h)
        im = ax.imshow(vals, origin="lower", extent=ext, cmap="YlOrRd", norm=LogNorm(1e-4, 1.0), alpha=0.65,
                       interpolation="nearest", zorder=2)
        extent_pts += [(ext[0], ext[2]), (ext[1], ext[3])]
    if chart:
        for p in chart["land"]:
            ax.add_patch(Polygon(p["polygon"], closed=True, facecolor="#d9c9a3", edgecolor="#7d6a45", lw=1.0,
                                 zorder=3))
            if chart.get("labels", True):
                c = np.mean(p["polygon"], axis=0)
                ax.text(c[0], c[1], p["name"], fontsize=8, color="#5d4d2e", ha="center", va="center", zorder=6)
        if chart.get("sources"):
            ax.text(0.01, 0.01, "\n".join(chart["sources"]), transform=ax.transAxes, fontsize=6, color="#333333",
                    va="bottom", zorder=9, bbox=dict(fc="white", alpha=0.7, lw=0))
        if chart.get("goal"):
            g = chart["goal"]
            ax.add_patch(Circle((g["east_m"], g["north_m"]), g["radius_m"], fill=False, ec="#1b5e20", ls=":",
                                lw=1.2, zorder=4))
    if tree_edges is not None and len(tree_edges):
        ax.add_collection(LineCollection(np.asarray(tree_edges), colors="#546e7a", linewidths=0.35, alpha=0.55,
                                         zorder=4, label="RA-RRT* tree"))
    span = 160.0
    if extent_pts:
        arr = np.asarray(extent_pts)
        span = float(max(np.ptp(arr[:, 0]), np.ptp(arr[:, 1]), 1.0))
    min_hull = span / 60.0
    colours = ["#1565c0", "#00897b", "#6a1b9a", "#ef6c00"]
    summary = []
    for k, vid in enumerate(vids):
        col = colours[k % len(colours)]
        v = live[vid]
        pl = (snapshot.get(f"plan/{vid}") or {})
        if pl.get("previous"):
            pp = np.asarray(pl["previous"]["smoothed"])
            ax.plot(pp[:, 0], pp[:, 1], color="#37474f", ls="--", lw=1.4, alpha=0.4, zorder=5, label="previous plan")
        if pl.get("plan"):
            p = pl["plan"]
            wp = np.asarray(p["waypoints"])
            if len(wp):
                ax.plot(wp[:, 0], wp[:, 1], ls=":", marker="s", ms=3, color="#263238", lw=0.9, zorder=5,
                        label="planner waypoints")
            sm = np.asarray(p["smoothed"])
            ax.plot(sm[:, 0], sm[:, 1], color="white", lw=4.2, zorder=5)
            ax.plot(sm[:, 0], sm[:, 1], color=col, lw=2.2, zorder=5, label=f"plan {p['plan_id']}")
            extent_pts += [tuple(x) for x in sm]
            summary.append(f"{vid}: α={p['alpha']:.2f}  D={p['length_m']:.1f} m  B={p['risk_integral']:.3f} m  "
                           f"J={p['cost']:.2f}  h_max={p['hazard_max']:.3f}")
        tr = np.asarray(v["trail"]) if v["trail"] else None
        if tr is not None and len(tr) > 1:
            ax.plot(tr[:, 0], tr[:, 1], color=col, lw=1.4, alpha=0.7, zorder=6, label="trail")
            extent_pts += [tuple(x) for x in tr]
        for t in v["targets"]:
            pr = np.asarray(t["predicted"])
            ax.plot(pr[:, 0], pr[:, 1], color="#b71c1c", ls="--", lw=1.0, alpha=0.75, zorder=6)
            ax.annotate("", xy=(t["east_m"] + 30 * t["ve_mps"], t["north_m"] + 30 * t["vn_mps"]),
                        xytext=(t["east_m"], t["north_m"]), zorder=7,
                        arrowprops=dict(arrowstyle="-|>", color="#b71c1c", lw=1.3))
            _hull(ax, t["east_m"], t["north_m"], t["heading_rad"], t["length_m"] or 8, t["beam_m"] or 3, min_hull,
                  facecolor="#ef5350" if t["kind"] == "ais" else "#ffa726", edgecolor="#5d1010", lw=0.8, zorder=8)
            ax.text(t["east_m"] + span / 80, t["north_m"] + span / 80, t["id"], fontsize=7, color="#3e0c0c",
                    zorder=9, weight="bold")
            if t.get("cpa"):
                c = t["cpa"]
                ax.plot([c["own_east_m"], c["east_m"]], [c["own_north_m"], c["north_m"]], color="#d81b60", ls=":",
                        lw=1.0, zorder=7)
                ax.plot(c["east_m"], c["north_m"], marker="x", color="#d81b60", ms=7, mew=2, zorder=8)
                ax.text(c["east_m"] + span / 80, c["north_m"] - span / 40,
                        f'CPA {c["dcpa_m"]:.0f} m / {c["tcpa_s"]:.0f} s', fontsize=6.5, color="#880e4f", zorder=9)
            extent_pts.append((t["east_m"], t["north_m"]))
        o = v["ownship"]
        if o:
            dims = (chart or {}).get("ownship") or {"length_m": 2.0, "beam_m": 1.0}
            _hull(ax, o["east_m"], o["north_m"], o["heading_rad"], dims["length_m"], dims["beam_m"], min_hull,
                  facecolor=col, edgecolor="#0b2545", lw=0.8, zorder=10)
            ax.text(o["east_m"] + span / 70, o["north_m"] - span / 35, vid, fontsize=8, weight="bold",
                    color="#0b2545", zorder=10)
            extent_pts.append((o["east_m"], o["north_m"]))
    if extent_pts and not chart:
        arr = np.asarray(extent_pts)
        pad = 0.08 * span
        ax.set_xlim(arr[:, 0].min() - pad, arr[:, 0].max() + pad)
        ax.set_ylim(arr[:, 1].min() - pad, arr[:, 1].max() + pad)
    elif chart:
        b = chart["bounds"]
        ax.set_xlim(b["east_min_m"], b["east_max_m"])
        ax.set_ylim(b["north_min_m"], b["north_max_m"])
    ax.set_aspect("equal")
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    if im is not None:
        cb = fig.colorbar(im, ax=ax, shrink=0.8, pad=0.01)
        cb.set_label({"hazard": "hazard h = P(collision) + P(grounding)", "p_collision": "P(collision)",
                      "p_grounding": "P(grounding)"}[layer])
    x0, x1 = ax.get_xlim()
    bar = 10 ** math.floor(math.log10((x1 - x0) / 4))
    for m in (5, 2):
        if m * bar <= (x1 - x0) / 4:
            bar *= m
            break
    ax.add_artist(AnchoredSizeBar(ax.transData, bar, f"{bar:g} m", "lower left", pad=0.5, sep=4,
                                  frameon=True, size_vertical=(x1 - x0) / 250))
    ax.annotate("N", xy=(0.95, 0.95), xytext=(0.95, 0.85), xycoords="axes fraction", ha="center", va="center",
                fontsize=11, weight="bold", arrowprops=dict(facecolor="black", width=3, headwidth=9), zorder=11)
    handles, labels = ax.get_legend_handles_labels()
    uniq = dict(zip(labels, handles))
    if uniq:
        ax.legend(uniq.values(), uniq.keys(), loc="upper left", fontsize=7, framealpha=0.85)
    ax.set_title(title or "\n".join(summary) or "asv-autonomy", fontsize=9)
    return fig


def save(fig, prefix: str | Path, dpi: int = 150) -> list[Path]:
    prefix = Path(prefix)
    prefix.parent.mkdir(parents=True, exist_ok=True)
    out = [prefix.with_name(prefix.name + ".png"), prefix.with_name(prefix.name + ".svg")]
    fig.savefig(out[0], dpi=dpi)
    import matplotlib
    with matplotlib.rc_context({"svg.fonttype": "none"}):   # text stays text: editable in reports
        fig.savefig(out[1])
    import matplotlib.pyplot as plt
    plt.close(fig)
    return out


def _recorded_scenario(path: Path):
    """The scenario a recording's header names (demo --record writes it), or None."""
    from asv_autonomy.monitor.record import RecordingError, read_header
    from asv_autonomy.scenario import ScenarioError, load_scenario
    try:
        ref = read_header(path).get("scenario")
    except RecordingError:
        return None
    if not ref:
        return None
    beside = path.parent / ref    # a relative name is the file beside the recording (bench safety's failures/)
    if not Path(ref).is_absolute() and beside.is_file():
        ref = str(beside)
    try:
        return load_scenario(ref)
    except ScenarioError as exc:
        log.warning("the recording names scenario %s, which cannot be loaded (%s): no chart; "
                    "give --scenario", ref, exc)
        return None


def _is_recording(p: Path) -> bool:
    return p.name.endswith((".jsonl", ".jsonl.gz", ".ndjson"))


def _plot_charts(args, charts: list[str]) -> int:
    """Chart files: the whole chart, or (--start/--goal) a plan on it, as for a scenario."""
    from asv_autonomy_tools.plan_cli import chart_spec_from_args, scenario_from_chart_args
    from asv_autonomy.planning.types import PlanningError
    from asv_autonomy.scenario import ScenarioError
    from asv_autonomy.world.charts.spec import ChartError

    args.chart = charts
    try:
        if args.start or args.goal:
            scenario = scenario_from_chart_args(args)
            state, p = state_from_scenario(scenario, alpha=args.alpha, seed=args.seed, keep_tree=args.tree)
            fig = draw(state.snapshot(), None, layer=args.layer, tree_edges=p.tree_edges_enu_m,
                       title=f"{scenario.name}: α={p.alpha:.2f}  D={p.length_m:.1f} m  h_max={p.hazard_max:.3f}")
            name = scenario.name
        else:
            import matplotlib
            matplotlib.use("Agg", force=False)
            import matplotlib.pyplot as plt

            from asv_autonomy_tools.experiments.figures import draw_chart
            from asv_autonomy.world.charts.raster import build_chart_area, whole_chart_area

            spec = chart_spec_from_args(args).with_overrides(max_cells=2_000_000)
            area = whole_chart_area(spec)
            build = build_chart_area(spec, area, 0.5 if args.draught is None else args.draught)
            fig, ax = plt.subplots(figsize=(8.5, 8.5), constrained_layout=True)
            draw_chart(ax, build.chart)
            ax.set_title(f"{Path(charts[0]).name}: {area.shape[1]} x {area.shape[0]} cells of "
                         f"{area.resolution_m:g} m; origin {area.datum.lat_deg:.5f}, {area.datum.lon_deg:.5f}")
            name = Path(charts[0]).name.split(".")[0]
    except (ScenarioError, ChartError, PlanningError) as exc:
        sys.stderr.write(f"plot: {exc}\n")
        return 2
    for p in save(fig, args.out or Path("out") / name, dpi=args.dpi):
        sys.stdout.write(f"wrote {p}\n")
    return 0


def main(args) -> int:
    from asv_autonomy_tools.extras import require
    require("asv-autonomy plot", "plot")
    from asv_autonomy.monitor.record import RecordingError
    from asv_autonomy.interfaces.wire import WireError
    from asv_autonomy.planning.types import PlanningError
    from asv_autonomy.scenario import SHIPPED_SCENES, ScenarioError, load_scenario

    charts = list(getattr(args, "chart", []) or [])
    if args.source and args.source.lower().endswith(CHART_SUFFIXES):
        charts.insert(0, args.source)
    if charts:
        return _plot_charts(args, charts)
    if not args.source:
        sys.stderr.write("plot: give a scenario, plan .json, recording or chart file\n")
        return 2
    src = Path(args.source)
    try:
        scenario = load_scenario(args.scenario) if args.scenario else None
        tree = None
        vid = args.vessel
        if _is_recording(src):
            if scenario is None:
                scenario = _recorded_scenario(src)
            at_s, sim_note, recording = args.at, "", None
            if getattr(args, "sim_at", None) is not None:
                from asv_autonomy.monitor.record import read_recording
                from asv_autonomy_tools.experiments.replay_plan import recording_t_of_sim_s
                recording = read_recording(src)
                at_s = recording_t_of_sim_s(*recording, args.sim_at, vid)
                sim_note = f" (simulated {args.sim_at:.1f} s)"
            state, at = state_from_recording(src, scenario, at_s, [vid] if vid else None, recording)
            vids = state.vessel_ids()
            if not vids:
                sys.stderr.write(f"plot: {src}: no vessel in the recording\n")
                return 2
            vid = vid or vids[0]
            name = src.name.split(".")[0]
            snap = state.snapshot()
            snap_title = f"{src.name} at t = {at:.1f} s{sim_note}"
        elif src.suffix == ".json":
            state = state_from_files(src, args.risk, scenario)
            snap = state.snapshot()
            name = src.stem
            snap_title = None
        elif src.suffix == ".toml" or str(args.source) in SHIPPED_SCENES:
            scenario = load_scenario(args.source)
            state, p = state_from_scenario(scenario, alpha=args.alpha, seed=args.seed, keep_tree=args.tree)
            tree = p.tree_edges_enu_m
            snap = state.snapshot()
            name = scenario.name
            snap_title = (f"{scenario.name}: α={p.alpha:.2f} seed={args.seed}  D={p.length_m:.1f} m  "
                          f"B={p.risk_integral:.3f} m  J={p.cost:.2f}  h_max={p.hazard_max:.3f}  "
                          f"({p.smoothing}, {p.iterations} it, {1000 * p.planning_time_s:.0f} ms)")
        else:
            sys.stderr.write(f"plot: {src}: not a scenario, plan .json or recording .jsonl[.gz]\n")
            return 2
    except (ScenarioError, RecordingError, WireError, PlanningError, OSError, ValueError) as exc:
        sys.stderr.write(f"plot: {exc}\n")
        return 2
    if snap_title and _is_recording(src):
        plan = (snap.get(f"plan/{vid}") or {}).get("plan")
        if plan:
            snap_title += (f"\n{vid}: plan {plan['plan_id']}  α={plan['alpha']:.2f}  D={plan['length_m']:.1f} m  "
                           f"B={plan['risk_integral']:.3f} m  J={plan['cost']:.2f}")
    fig = draw(snap, vid, layer=args.layer, tree_edges=tree, title=snap_title)
    out = save(fig, args.out or Path("out") / name, dpi=args.dpi)
    for p in out:
        sys.stdout.write(f"wrote {p}\n")
    return 0
