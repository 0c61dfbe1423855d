"""`asv-autonomy bench planner`: full pipeline time and J/J* on the shipped scenes, side by side.

Per scene and alpha: R seeded runs of the whole pipeline (risk preparation + RA-RRT* +
refinement + B-spline smoothing + ruckig timing) at the default budget; median/p95 time,
success rate, and J/J* of the planner's path against the dense-grid Dijkstra reference on
the same objective.  Also the risk-map throughput through the compiled table and peak RSS.
"""

from __future__ import annotations

import argparse
import csv
import json
import resource
import time
from pathlib import Path

import numpy as np

from asv_autonomy_tools.experiments.stats import median, p95


def configure_parser(p: argparse.ArgumentParser) -> None:
    p.add_argument("--scenes", default="harbour,channel,open_water", help="comma-separated scenes")
    p.add_argument("--alphas", default="0.1,0.5,0.9", help="comma-separated alpha values")
    p.add_argument("--runs", type=int, default=20, help="seeded runs per scene and alpha (default 20)")
    p.add_argument("--out", default="out/bench_planner", help="output directory")
    p.add_argument("--charts", nargs="+", metavar="FILE", default=None,
                   help="instead of the scenes: chart load + rasterisation time and memory (first load and "
                        "cached) and planning time on ENC / coastline files, for a harbour-sized and a 20 x 20 km "
                        "area (-> charts.md); the areas' start/goal are --chart-points (default: in the "
                        "tests' NOAA cell US4MD81M)")
    p.add_argument("--chart-points", default=CHART_POINTS_DEFAULT, metavar="SIDE_KM:LAT,LON:LAT,LON;...",
                   help="per area: side of the square (km) centred between start and goal, start, goal "
                        f"(default {CHART_POINTS_DEFAULT!r})")
    p.add_argument("--draught", type=float, default=1.0, help="draught for the chart areas (default 1 m)")
    p.add_argument("--ompl", action="store_true",
                   help="also run OMPL RRT* and BIT* (budgets 0.1 s and 0.5 s) on the same objective -> ompl.md "
                        "(needs the optional 'ompl' extra)")


CHART_POINTS_DEFAULT = "5:38.8619,-76.5135:38.8748,-76.4755;20:38.6700,-76.4900:38.7900,-76.4000"

_CHART_PROBE = """
import json, sys, time
t_import = time.perf_counter()
from asv_autonomy.geo import Datum
from asv_autonomy.world.chart import Bounds
from asv_autonomy.world.charts.spec import ChartArea, ChartSpec, SourceSpec, area_around
from asv_autonomy.world.charts.raster import build_chart_area
a = json.loads(sys.argv[1])
spec = ChartSpec(tuple(SourceSpec(f) for f in a["files"]), cache_dir=a["cache"])
(s_lat, s_lon), (g_lat, g_lon) = a["start"], a["goal"]
d = Datum(0.5 * (s_lat + g_lat), 0.5 * (s_lon + g_lon))
h = 500.0 * a["side_km"]
area = area_around([a["start"], a["goal"]], spec, datum=d, bounds=Bounds(-h, h, -h, h))
hwm0 = [int(l.split()[1]) for l in open("/proc/self/status") if l.startswith("VmHWM")][0] / 1024.0
build = build_chart_area(spec, area, a["draught"])
out = {"load_s": build.load_s, "cached": build.cached, "cells": area.shape[0] * area.shape[1],
       "resolution_m": area.resolution_m, "shape": area.shape}
if a["plan_runs"]:
    from asv_autonomy.planning.pipeline import plan
    from asv_autonomy.planning.settings import PlannerSettings
    from asv_autonomy.planning.types import PlanningError
    from asv_autonomy.risk.model import load_risk_model
    from asv_autonomy.scenario import scenario_on_charts
    from asv_autonomy.world.snapshot import OwnShipLimits
    sc = scenario_on_charts(spec, tuple(a["start"]), tuple(a["goal"]), limits=OwnShipLimits(draught_m=a["draught"]),
                            datum=d, bounds=area.bounds)
    risk = load_risk_model()
    snap = sc.snapshot(0.0)
    st = PlannerSettings.from_dict(sc.planner, alpha=0.5)
    t0 = time.perf_counter(); risk.static_layers(sc.chart); out["static_layers_s"] = time.perf_counter() - t0
    walls, pipes, fails, lengths = [], [], 0, []
    for seed in range(a["plan_runs"] + 1):       # the first run compiles / warms up: not counted
        t0 = time.perf_counter()
        try:
            p = plan(snap, st, risk, seed=seed)
        except PlanningError:
            fails += seed > 0
            continue
        if seed:
            walls.append(time.perf_counter() - t0); pipes.append(p.planning_time_s); lengths.append(p.length_m)
    out.update(plan_wall_s=walls, plan_pipeline_s=pipes, plan_fails=fails, path_m=lengths,
               direct_m=float(((sc.goal.east_m - sc.start.east_m) ** 2 + (sc.goal.north_m - sc.start.north_m) ** 2) ** 0.5))
out["peak_rss_mb"] = [int(l.split()[1]) for l in open("/proc/self/status") if l.startswith("VmHWM")][0] / 1024.0
out["rss_before_chart_mb"] = hwm0
print(json.dumps(out))
"""


def _chart_probe(args: dict) -> dict:
    import subprocess
    import sys

    r = subprocess.run([sys.executable, "-c", _CHART_PROBE, json.dumps(args)], capture_output=True, text=True,
                       timeout=900)
    if r.returncode != 0:
        raise RuntimeError(f"chart probe failed: {r.stderr.strip().splitlines()[-1] if r.stderr.strip() else r.returncode}")
    return json.loads(r.stdout.strip().splitlines()[-1])


def chart_bench(files, points: str, runs: int, draught_m: float, out: Path) -> str:
    """charts.md: per area, first load (empty cache) and cached load in fresh processes (time,
    peak RSS), then planning on it (median of ``runs`` seeds after one warm-up)."""
    import tempfile

    from tqdm import tqdm

    areas = []
    for part in points.split(";"):
        side, s, g = part.split(":")
        areas.append((float(side), [float(v) for v in s.split(",")], [float(v) for v in g.split(",")]))
    files = [str(Path(f).resolve()) for f in files]
    rows = []
    bar = tqdm(total=len(areas) * (2 * 3 + 1), desc="bench planner --charts", unit="probe")
    for side, start, goal in areas:
        first, cached = [], []
        for rep in range(3):
            with tempfile.TemporaryDirectory() as cache:
                a = {"files": files, "cache": cache, "start": start, "goal": goal, "side_km": side,
                     "draught": draught_m, "plan_runs": 0}
                first.append(_chart_probe(a))
                bar.update(1)
                cached.append(_chart_probe(a))
                bar.update(1)
                if rep == 0:
                    planned = _chart_probe({**a, "plan_runs": runs})
                    bar.update(1)
        rows.append({"side_km": side, "start": start, "goal": goal, "first": first, "cached": cached,
                     "planned": planned})
    bar.close()
    md = [f"chart files: {', '.join(Path(f).name for f in files)}; draught {draught_m:g} m; each load in a fresh "
          f"process (3 repeats, median), planning {runs} seeds after a warm-up run, alpha 0.5",
          "",
          "| area | grid | first load [s] | cached load [s] | peak RSS first / cached [MB] | risk layers [s] | "
          "plan median / p95 [s] | pipeline median [s] | path / direct [m] | failures | peak RSS planning [MB] |",
          "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        f0, c0, pl = r["first"][0], r["cached"][0], r["planned"]
        md.append(
            f"| {r['side_km']:g} x {r['side_km']:g} km | {f0['shape'][1]} x {f0['shape'][0]} at {f0['resolution_m']:g} m | "
            f"{median([x['load_s'] for x in r['first']]):.2f} | {median([x['load_s'] for x in r['cached']]):.2f} | "
            f"{median([x['peak_rss_mb'] for x in r['first']]):.0f} / {median([x['peak_rss_mb'] for x in r['cached']]):.0f} "
            f"(before: {f0['rss_before_chart_mb']:.0f}) | {pl.get('static_layers_s', float('nan')):.2f} | "
            f"{median(pl['plan_wall_s']):.2f} / {p95(pl['plan_wall_s']):.2f} | {median(pl['plan_pipeline_s']):.2f} | "
            f"{median(pl['path_m']):.0f} / {pl['direct_m']:.0f} | {pl['plan_fails']}/{runs} | {pl['peak_rss_mb']:.0f} |")
    text = "\n".join(md)
    out.mkdir(parents=True, exist_ok=True)
    (out / "charts.md").write_text(text + "\n")
    (out / "charts.json").write_text(json.dumps(rows, indent=1))
    return text


def map_throughput(risk, snapshot, n_points: int = 2_000_000, repeats: int = 5) -> dict:
    """Points per second: (a) raw table lookup from flat evidence indices, (b) full evaluation
    (evidence from rasters + CPA against every target + lookup)."""
    from asv_autonomy.risk.kernels import evaluate_points, lookup_indices

    rd = risk.prepare(snapshot)
    rng = np.random.default_rng(0)
    b = snapshot.chart.bounds
    e = rng.uniform(b.east_min_m, b.east_max_m, n_points)
    n = rng.uniform(b.north_min_m, b.north_max_m, n_points)
    t = rng.uniform(0, 60, n_points)
    hd = rng.uniform(0, 2 * np.pi, n_points)
    ve, vn = np.ascontiguousarray(2 * np.sin(hd)), np.ascontiguousarray(2 * np.cos(hd))
    idx = rng.integers(0, rd.table.shape[0], n_points)
    pc, pg = np.empty(n_points), np.empty(n_points)
    lookup_indices(rd, idx[:10], pc[:10], pg[:10])
    evaluate_points(rd, e[:10], n[:10], t[:10], ve[:10], vn[:10], pc[:10], pg[:10])
    tl, tf = [], []
    for _ in range(repeats):
        t0 = time.perf_counter()
        lookup_indices(rd, idx, pc, pg)
        tl.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        evaluate_points(rd, e, n, t, ve, vn, pc, pg)
        tf.append(time.perf_counter() - t0)
    # the map itself: a raster in row-major order (how risk_map evaluates), 0.2 m cells
    ge, gn = np.meshgrid(np.arange(b.east_min_m, b.east_max_m, 0.2), np.arange(b.north_min_m, b.north_max_m, 0.2))
    ge, gn = np.ascontiguousarray(ge.ravel()), np.ascontiguousarray(gn.ravel())
    m = ge.shape[0]
    gt = np.ascontiguousarray(np.hypot(ge, gn) / 2.0)
    gve, gvn = np.full(m, 1.4), np.full(m, 1.4)
    gpc, gpg = np.empty(m), np.empty(m)
    tg = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        evaluate_points(rd, ge, gn, gt, gve, gvn, gpc, gpg)
        tg.append(time.perf_counter() - t0)
    return {"points": n_points, "targets": int(rd.targets.shape[0]),
            "lookup_points_per_s": n_points / median(tl), "full_eval_points_per_s": n_points / median(tf),
            "raster_eval_points_per_s": m / median(tg)}


_PIPELINE_RSS_PROBE = """
import sys
from asv_autonomy.planning.pipeline import plan
from asv_autonomy.planning.settings import PlannerSettings
from asv_autonomy.risk.model import load_risk_model
from asv_autonomy.scenario import load_scenario
risk = load_risk_model()
for name in sys.argv[1:]:
    sc = load_scenario(name)
    for alpha in (0.1, 0.5, 0.9):
        plan(sc.snapshot(0.0), PlannerSettings.from_dict(sc.planner, alpha=alpha), risk, seed=1)
# VmHWM, not ru_maxrss: after fork+exec ru_maxrss still carries the parent's peak
print([int(l.split()[1]) for l in open("/proc/self/status") if l.startswith("VmHWM")][0] / 1024.0)
"""


def boxed_in_snapshot(scenario):
    """``scenario`` at t = 0 with the own ship stopped in a ring of 12 anchored 10 m boats whose
    domains close the ring and leave it a pocket about 2 m across: no edge leaves the pocket,
    every plan fails (no_solution)."""
    import math

    from asv_autonomy.world.tracks import TargetState
    base = scenario.snapshot(0.0)
    o = base.ownship
    ring = 0.5 * math.hypot(10.0, 3.0) + scenario.limits.safety_radius_m + 1.0
    tg = [TargetState(f"anchored-{k}", o.east_m + ring * math.sin(a), o.north_m + ring * math.cos(a), 0.0, 0.0, 0.0)
          for k, a in enumerate(np.linspace(0.0, 2 * math.pi, 12, endpoint=False))]
    return base.with_targets(tg)


def time_to_fail(risk, runs: int, on_run=lambda: None) -> dict:
    """How long the whole pipeline (speed ladder included) takes to give up on a start boxed
    in by traffic (open water, :func:`boxed_in_snapshot`), with the stall rule
    (planner.stall_iterations, default) and without it (0), the two interleaved run by run."""
    from asv_autonomy.planning.pipeline import plan
    from asv_autonomy.planning.settings import PlannerSettings
    from asv_autonomy.planning.types import PlanningError
    from asv_autonomy.scenario import load_scenario

    sc = load_scenario("open_water")
    snap = boxed_in_snapshot(sc)
    arms = {"stall rule": PlannerSettings.from_dict(sc.planner, alpha=0.5),
            "no stall rule": PlannerSettings.from_dict(sc.planner, alpha=0.5, stall_iterations=0)}
    times: dict = {k: [] for k in arms}
    for seed in range(runs):
        for name, st in arms.items():
            t0 = time.perf_counter()
            try:
                plan(snap, st, risk, seed=seed)
                raise RuntimeError("a boxed-in start was planned out of: the benchmark's premise is broken")
            except PlanningError:
                pass
            times[name].append(time.perf_counter() - t0)
            on_run()
    med = {k: median(v) for k, v in times.items()}
    return {"runs": runs, "median_s": med, "p95_s": {k: p95(v) for k, v in times.items()},
            "ratio": med["stall rule"] / med["no stall rule"]}


def pipeline_peak_rss_mb(scenes) -> float:
    """Peak RSS of a fresh process that only plans (what a node pays), without the grid reference."""
    import subprocess
    import sys

    out = subprocess.run([sys.executable, "-c", _PIPELINE_RSS_PROBE, *scenes], capture_output=True, text=True,
                         timeout=600, check=True)
    return float(out.stdout.strip().splitlines()[-1])


def main(args) -> int:
    from tqdm import tqdm

    from asv_autonomy.planning.grid_reference import solve_reference
    from asv_autonomy.planning.pipeline import plan
    from asv_autonomy.planning.settings import PlannerSettings
    from asv_autonomy.planning.types import PlanningError
    from asv_autonomy.risk.model import load_risk_model
    from asv_autonomy.scenario import load_scenario

    if getattr(args, "charts", None):
        from asv_autonomy.world.charts.spec import ChartError, charts_available
        if not charts_available():
            print("--charts: the charts extra is not installed (pip install 'asv-autonomy[charts]')")
            return 2
        try:
            print(chart_bench(args.charts, args.chart_points, args.runs, args.draught, Path(args.out)))
        except (ChartError, RuntimeError, ValueError) as exc:
            print(f"error: {exc}")
            return 2
        return 0
    scenes = [s for s in args.scenes.split(",") if s]
    alphas = [float(a) for a in args.alphas.split(",") if a]
    risk = load_risk_model()
    rows = []
    ompl_rows = []
    use_ompl = bool(getattr(args, "ompl", False))
    if use_ompl:
        from asv_autonomy_tools.experiments.ompl_compare import BUDGETS_S, PLANNERS, ompl_available
        if not ompl_available():
            print("--ompl: the 'ompl' package is not installed (pip install 'asv-autonomy[ompl]'); skipping OMPL")
            use_ompl = False
    per_alpha = args.runs + 1 + (args.runs * len(PLANNERS) * len(BUDGETS_S) if use_ompl else 0)
    bar = tqdm(total=len(scenes) * len(alphas) * per_alpha + 2 * args.runs, desc="bench planner", unit="plan")
    for name in scenes:
        sc = load_scenario(name)
        snap = sc.snapshot(0.0)
        for alpha in alphas:
            # J* (grid reference) schedules without a start-turn lag and holds no rule sides: plan
            # the same way to compare
            st = PlannerSettings.from_dict(sc.planner, alpha=alpha, start_turn_lag=False, colreg_sides=False)
            t0 = time.perf_counter()
            ref = solve_reference(snap, st, risk)
            t_ref = time.perf_counter() - t0
            bar.update(1)
            times, ratios, ratios_smooth, ratios_raw, iters, fails = [], [], [], [], [], 0
            for seed in range(args.runs):
                try:
                    p = plan(snap, st, risk, seed=seed)
                except PlanningError:
                    fails += 1
                    bar.update(1)
                    continue
                times.append(p.planning_time_s)
                ratios.append(p.extra["refined_cost"] / ref.cost)
                ratios_smooth.append(p.cost / ref.cost)
                ratios_raw.append(p.raw_cost / ref.cost)
                iters.append(p.iterations)
                bar.update(1)
            rows.append({"scene": name, "alpha": alpha, "runs": args.runs, "success": args.runs - fails,
                         "time_median_ms": 1000 * median(times), "time_p95_ms": 1000 * p95(times),
                         "J_ratio_median": median(ratios), "J_ratio_p95": p95(ratios),
                         "J_smoothed_ratio_median": median(ratios_smooth), "J_star": ref.cost,
                         "reference_time_s": t_ref})
            if use_ompl:
                from asv_autonomy_tools.experiments.ompl_compare import bench_rows
                # RA-RRT* on the same footing: raw tree path and refined path, pipeline time
                ompl_rows.append({"scene": name, "alpha": alpha, "planner": "RA-RRT* (ours)",
                                  "budget_s": f"{st.time_budget_s:g} or {st.iterations} it", "runs": args.runs,
                                  "success": args.runs - fails, "J_ratio_median": median(ratios_raw),
                                  "J_ratio_p95": p95(ratios_raw), "J_refined_ratio_median": median(ratios),
                                  "time_median_ms": 1000 * median(times), "iterations_median": median(iters),
                                  "failures": f"no_solution: {fails}" if fails else ""})
                ompl_rows += bench_rows(name, snap, st, risk, ref.cost, args.runs, on_run=lambda: bar.update(1))
    fail = time_to_fail(risk, args.runs, on_run=lambda: bar.update(1))
    bar.close()
    tp = map_throughput(risk, load_scenario("harbour").snapshot(0.0))
    peak_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    pipeline_mb = pipeline_peak_rss_mb(scenes)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    with open(out / "results.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0].keys()))
        w.writeheader()
        w.writerows(rows)
    md = ["| scene | alpha | success | pipeline median [ms] | p95 [ms] | J/J* median | J/J* p95 | smoothed J/J* | reference [s] |",
          "|---|---|---|---|---|---|---|---|---|"]
    md += [f"| {r['scene']} | {r['alpha']:g} | {r['success']}/{r['runs']} | {r['time_median_ms']:.0f} | {r['time_p95_ms']:.0f} | "
           f"{r['J_ratio_median']:.3f} | {r['J_ratio_p95']:.3f} | {r['J_smoothed_ratio_median']:.3f} | {r['reference_time_s']:.2f} |"
           for r in rows]
    md.append("")
    md.append(f"risk map through the compiled table: {tp['lookup_points_per_s'] / 1e6:.0f} M points/s (lookup), "
              f"{tp['full_eval_points_per_s'] / 1e6:.1f} M points/s (full evaluation at random points, {tp['targets']} target), "
              f"{tp['raster_eval_points_per_s'] / 1e6:.1f} M points/s (full evaluation of a map raster); "
              f"peak RSS of the planning pipeline alone (fresh process, all scenes) {pipeline_mb:.0f} MB; "
              f"of this benchmark incl. the grid reference {peak_mb:.0f} MB")
    fm, fp = fail["median_s"], fail["p95_s"]
    md.append("")
    md.append(f"time to fail, a start boxed in by anchored boats (open water, speed ladder included, "
              f"{fail['runs']} runs each, interleaved): {1000 * fm['stall rule']:.0f} ms median "
              f"(p95 {1000 * fp['stall rule']:.0f}) with the stall rule, {1000 * fm['no stall rule']:.0f} ms "
              f"(p95 {1000 * fp['no stall rule']:.0f}) without (planner.stall_iterations = 0): ratio {fail['ratio']:.2f}")
    text = "\n".join(md)
    (out / "table.md").write_text(text + "\n")
    (out / "meta.json").write_text(json.dumps({"throughput": tp, "peak_rss_mb": peak_mb, "time_to_fail": fail,
                                                   "pipeline_peak_rss_mb": pipeline_mb}, indent=1))
    print(text)
    if ompl_rows:
        from asv_autonomy_tools.experiments.ompl_compare import markdown as ompl_markdown
        with open(out / "ompl.csv", "w", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=list(ompl_rows[-1].keys()))
            w.writeheader()
            w.writerows(ompl_rows)
        otext = ompl_markdown(ompl_rows) + (
            "\n\nJ/J*: raw planner path scored by the exact evaluator (arrival times from arc length) against the "
            "dense-grid reference; refined: after the same path refinement RA-RRT*'s output gets. "
            "OMPL time is solve() wall time (callbacks into our compiled kernels from Python); "
            "RA-RRT* time is the whole pipeline after preparation (tree, refinement, smoothing, timing).")
        (out / "ompl.md").write_text(otext + "\n")
        print()
        print(otext)
    return 0
