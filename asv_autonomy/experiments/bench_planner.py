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

from .stats import median, p95


def configure_parser(p: argparse.ArgumentParser) -> None:
    p.add_argument("--scenes", default="harbour,channel,open_water", help="comma-separated scenes")
    p.add_argument("--alphas", default="0.1,0.5,0.9", help="comma-separated alpha values")
    p.add_argument("--runs", type=int, default=20, help="seeded runs per scene and alpha (default 20)")
    p.add_argument("--out", default="out/bench_planner", help="output directory")
    p.add_argument("--ompl", action="store_true",
                   help="also run OMPL RRT* and BIT* (budgets 0.1 s and 0.5 s) on the same objective -> ompl.md "
                        "(needs the optional 'ompl' extra)")


def map_throughput(risk, snapshot, n_points: int = 2_000_000, repeats: int = 5) -> dict:
    """Points per second: (a) raw table lookup from flat evidence indices, (b) full evaluation
    (evidence from rasters + CPA against every target + lookup)."""
    from ..risk.kernels import evaluate_points, lookup_indices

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

    from ..world.tracks import TargetState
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
    from ..planning.pipeline import plan
    from ..planning.settings import PlannerSettings
    from ..planning.types import PlanningError
    from ..scenario import load_scenario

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

    from ..planning.grid_reference import solve_reference
    from ..planning.pipeline import plan
    from ..planning.settings import PlannerSettings
    from ..planning.types import PlanningError
    from ..risk.model import load_risk_model
    from ..scenario import load_scenario

    scenes = [s for s in args.scenes.split(",") if s]
    alphas = [float(a) for a in args.alphas.split(",") if a]
    risk = load_risk_model()
    rows = []
    ompl_rows = []
    use_ompl = bool(getattr(args, "ompl", False))
    if use_ompl:
        from .ompl_compare import BUDGETS_S, PLANNERS, ompl_available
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
                from .ompl_compare import bench_rows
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
        from .ompl_compare import markdown as ompl_markdown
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
