"""`asv-autonomy plan SCENARIO`: plan one scene offline and write plan.json, plan.geojson, plan.png."""

from __future__ import annotations

import argparse
import json
import logging
import math
import sys
from pathlib import Path

from asv_autonomy_tools.extras import require

log = logging.getLogger(__name__)

DESCRIPTION = """\
Plan a path from the scenario's start to its goal with RA-RRT* on the BBN risk map,
smooth it with a B-spline, time it with ruckig, and write:
  OUT/plan.json     waypoints, timed trajectory (ENU + WGS84), D, B, J, hazard stats, timing
  OUT/plan.geojson  chart, path, waypoints, targets (opens in QGIS or geojson.io)
  OUT/plan.png      chart + risk heat map + RRT* tree + raw and smoothed path

alpha selects the mode: 1 = shortest path (classical RRT*), 0 = minimum risk,
in between = J = alpha*D + (1-alpha)*beta*B.  Same seed + same inputs -> same path.

Given a recording of a demo run (demo --record RUN.jsonl.gz, or a failing seed kept by
bench safety) and --at T, it re-plans that run's moment T instead: the node's world at T
is rebuilt from the recorded messages through the node's own ingest, the plan the node was
following is re-checked, and the planner runs with the node's settings: the demo's
--set ones, which the recording's header keeps, then this command's --set planner.KEY=VALUE
(or replan. / ingest. for the node's others).  T is simulated seconds into the run: the node
log's t=.  Runs recorded before the track filter (safety campaign 37 and earlier) came from
nodes that took each target's newest report: --set ingest.track_filter=false replays them so.
"""

EXAMPLES = """\
examples:
  asv-autonomy plan harbour --alpha 0.5 --seed 1 --out out/harbour
  asv-autonomy plan --chart US4MD81M.zip --start 38.7095,-76.5000,90 --goal 38.7300,-76.4400 --draught 1.2
  asv-autonomy plan --chart ENC_ROOT/US5MD1MC/US5MD1MC.000 --chart land.gpkg --start ... --goal ... --resolution 2
  asv-autonomy plan channel --alpha 0.9 --iterations 3000
  asv-autonomy plan my_scene.toml --bbn my_network.xdsl --out out/mine
  asv-autonomy plan failures/turning-3-a0.5.jsonl.gz --at 44.5 --out out/why
  asv-autonomy plan run.jsonl.gz --at 44.5 --set planner.stall_iterations=0 --urgent
  asv-autonomy plan failures/turning-24-a0.5.jsonl.gz --at 36.5 --escapes --no-png
  asv-autonomy plan old-run.jsonl.gz --at 50 --set ingest.track_filter=false
  asv-autonomy plan failures/channel-19-a0.5.jsonl.gz --truth 40:60:1
"""


def configure_parser(p: argparse.ArgumentParser) -> None:
    p.description = DESCRIPTION
    p.epilog = EXAMPLES
    p.add_argument("scenario", nargs="?", help="shipped scene name (harbour, channel, open_water), a scenario TOML "
                   "file, or a demo recording (.jsonl / .jsonl.gz) with --at; none with --chart")
    p.add_argument("--alpha", type=float, default=None, help="weight of length vs risk in [0, 1] (default: scene's, else 0.5)")
    p.add_argument("--beta", type=float, default=None, help="risk normalisation beta (default 10 = 1/h_ref, h_ref 0.1)")
    p.add_argument("--seed", type=int, default=None, help="random seed (default 0; a recording: the node's)")
    p.add_argument("--iterations", type=int, default=None, help="RA-RRT* iteration budget")
    p.add_argument("--time-budget", type=float, default=None, dest="time_budget_s", help="planner wall-time budget [s]")
    p.add_argument("--hard-risk-limit", type=float, default=None, help="reject edges with hazard above this")
    from asv_autonomy.risk.bbn import add_bbn_arguments

    add_bbn_arguments(p)   # --bbn FILE (.xmlbif / GeNIe .xdsl), --bbn-cache DIR
    p.add_argument("--t", type=float, default=0.0, dest="t_s", help="scenario time of the snapshot [s] (targets move)")
    p.add_argument("--out", default="out/plan", help="output directory (default out/plan)")
    p.add_argument("--no-png", action="store_true", help="skip the figure")
    add_chart_arguments(p)
    g = p.add_argument_group("re-planning a recorded run")
    g.add_argument("--at", type=float, default=None, dest="at_s", metavar="T",
                   help="simulated seconds into the recorded run (the node log's t=)")
    g.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE",
                   help="change one of the node's planner, replan or ingest settings (repeatable; VALUE as in "
                        "TOML; a bare KEY is the planner's), e.g. --set ingest.track_filter=false to rebuild "
                        "the targets as a node without the track filter saw them")
    g.add_argument("--urgent", action="store_true",
                   help="plan with the node's urgent settings (its replans after an invalid plan)")
    g.add_argument("--speedup", type=float, default=None,
                   help="the demo's speed-up, for a recording whose header does not say it")
    g.add_argument("--escapes", action="store_true",
                   help="also say whether any constant command (speed, heading) held from T would have kept "
                        "the safety domain against the targets' true routes, in the simulator's vessel model "
                        "(experiments.avoidability: an oracle - it knows where the targets really go)")
    g.add_argument("--truth", nargs="?", const=":", default=None, metavar="FROM:TO[:STEP]",
                   help="instead of re-planning, compare the node's picture with the truth through the run "
                        "(a simulated one: its AIS reports and own-ship states are exact), every STEP s (default "
                        "0.5) from FROM to TO (default: all of it): how far the boat was from its plan, how far "
                        "the node's estimate of each target from the target, and the true domain distance; "
                        "then each target's true closest approach (experiments.truth)")


def _require_plot_unless_no_png(args) -> None:
    if not args.no_png:
        require("asv-autonomy plan (for plan.png; --no-png skips the figure)", "plot")


def main(args) -> int:
    from asv_autonomy_tools.experiments.replay_plan import is_recording
    from asv_autonomy.scenario import ScenarioError, load_scenario
    from asv_autonomy.planning.types import PlanningError

    if args.scenario is None and not args.chart:
        print("error: give a scene (harbour, a .toml, a recording) or --chart FILE --start LAT,LON --goal LAT,LON",
              file=sys.stderr)
        return 2
    if args.chart and args.scenario is not None and args.scenario.endswith((".jsonl", ".jsonl.gz")):
        print("error: --chart plans a new scene on chart files; it does not apply to a recording", file=sys.stderr)
        return 2
    if args.scenario is not None and is_recording(args.scenario):
        if args.truth is not None:
            from asv_autonomy_tools.experiments.truth import run_cli
            return run_cli(args)
        _require_plot_unless_no_png(args)
        from asv_autonomy_tools.experiments.replay_plan import run
        return run(args)
    if args.at_s is not None or args.set or args.urgent or args.escapes or args.truth is not None:
        print("error: --at, --set, --urgent, --escapes and --truth are for a recorded run: give a .jsonl / .jsonl.gz "
              "recording",
              file=sys.stderr)
        return 2
    if args.seed is None:
        args.seed = 0
    _require_plot_unless_no_png(args)

    try:
        scenario = scenario_from_chart_args(args) if args.chart else load_scenario(args.scenario)
    except ScenarioError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if scenario.chart_build is not None:
        b = scenario.chart_build
        print(f"chart: {'; '.join(scenario.chart.sources)}\n       {b.area.shape[1]} x {b.area.shape[0]} cells, "
              f"{b.area.how}; {'from the cache' if b.cached else 'rasterised'} in {b.load_s:.2f} s")
        for note in b.notes():
            print(f"       {note}")
    try:
        from asv_autonomy.risk.model import load_risk_model
        from asv_autonomy_tools.export import plan_to_dict
        from asv_autonomy.planning.pipeline import plan
        from asv_autonomy.planning.settings import PlannerSettings

        settings = PlannerSettings.from_dict(scenario.planner, alpha=args.alpha, beta=args.beta,
                                             iterations=args.iterations, time_budget_s=args.time_budget_s,
                                             hard_risk_limit=args.hard_risk_limit)
        risk = load_risk_model(args.bbn, cache_dir=args.bbn_cache)
    except (ValueError, OSError) as exc:   # BBNError is a ValueError
        print(f"error: {exc}", file=sys.stderr)
        return 2
    snapshot = scenario.snapshot(args.t_s)
    try:
        p = plan(snapshot, settings, risk, seed=args.seed, keep_tree=not args.no_png)
    except PlanningError as exc:
        print(f"error: no plan: {exc.code}: {exc.message}", file=sys.stderr)
        return 3
    doc = plan_to_dict(p, scenario.datum, scenario=scenario.name, seed=args.seed)
    from asv_autonomy_tools.export import write_plan_files
    wrote = write_plan_files(Path(args.out), p, doc, scenario, snapshot, risk, png=not args.no_png)
    m = doc["metrics"]
    print(f"{scenario.name}: alpha={p.alpha:g} seed={args.seed}  D={m['D_m']:.1f} m  B={m['B_m']:.3f} m  J={m['J']:.2f}  "
          f"mean h={m['hazard_mean']:.4f}  max h={m['hazard_max']:.3f}  duration {m['duration_s']:.1f} s  "
          f"planned in {1000 * m['planning_time_s']:.0f} ms ({p.iterations} it, {p.smoothing})")
    print(wrote)
    return 0


def add_chart_arguments(p: argparse.ArgumentParser) -> None:
    """--chart FILE... --start --goal and the chart raster's options (plan and plot)."""
    c = p.add_argument_group("a scene on chart files (needs the charts extra: pip install 'asv-autonomy[charts]')")
    c.add_argument("--chart", action="append", default=[], metavar="FILE",
                   help="S-57 ENC cell (.000, its .001... updates beside it, applied), a .zip of cells as NOAA "
                        "ships them, a directory of cells, or GeoJSON / GeoPackage / shapefile land and depth "
                        "polygons (any CRS); repeat for several, the largest scale wins where they overlap")
    c.add_argument("--start", metavar="LAT,LON[,HEADING]", help="start in WGS84 degrees, heading degrees from north")
    c.add_argument("--goal", metavar="LAT,LON", help="goal in WGS84 degrees")
    c.add_argument("--resolution", type=float, default=None, metavar="M",
                   help="grid cell size in metres (default: the finest of 0.5, 1, 2, 2.5, 5, 10... m that keeps the "
                        "area within 4 million cells)")
    c.add_argument("--margin", type=float, default=None, metavar="M",
                   help="area around the start/goal box (default max(300 m, 0.3 x their distance))")
    c.add_argument("--draught", type=float, default=None, metavar="M", help="own ship's draught (default 0.5 m)")
    c.add_argument("--tide", type=float, default=0.0, metavar="M",
                   help="height of tide above chart datum added to every charted depth (default 0)")
    c.add_argument("--default-depth", type=float, default=None, metavar="M",
                   help="depth of water in a vector file without depth areas (default 10 m)")
    c.add_argument("--chart-cache", default=None, metavar="DIR",
                   help="chart raster cache (default $ASV_AUTONOMY_CACHE/charts or ~/.cache/asv-autonomy/charts)")
    c.add_argument("--no-chart-cache", action="store_true", help="rasterise again and do not keep the result")


def _lat_lon(text: str | None, what: str, with_heading: bool):
    from asv_autonomy.scenario import ScenarioError

    if not text:
        raise ScenarioError(f"--{what}: missing (LAT,LON{',HEADING' if with_heading else ''} in degrees)")
    try:
        vals = [float(v) for v in text.split(",")]
    except ValueError:
        vals = []
    if len(vals) not in ((2, 3) if with_heading else (2,)) or not all(map(math.isfinite, vals)):
        raise ScenarioError(f"--{what} {text!r}: expected LAT,LON{'[,HEADING]' if with_heading else ''} in degrees")
    if not (-89 <= vals[0] <= 89 and -180 <= vals[1] <= 180):
        raise ScenarioError(f"--{what} {text!r}: latitude must be in [-89, 89] and longitude in [-180, 180]")
    return vals


def chart_spec_from_args(args):
    from asv_autonomy.world.charts.spec import ChartSpec, SourceSpec

    return ChartSpec(tuple(SourceSpec(str(Path(c).expanduser())) for c in args.chart), resolution_m=args.resolution,
                     margin_m=args.margin, tide_m=args.tide,
                     default_depth_m=10.0 if args.default_depth is None else args.default_depth,
                     cache_dir=args.chart_cache, use_cache=not args.no_chart_cache)


def scenario_from_chart_args(args):
    """The scene ``--chart ... --start ... --goal ...`` describes (errors as ScenarioError)."""
    from asv_autonomy.scenario import ScenarioError, scenario_on_charts
    from asv_autonomy.world.charts.spec import ChartError
    from asv_autonomy.world.snapshot import OwnShipLimits

    start = _lat_lon(args.start, "start", True)
    goal = _lat_lon(args.goal, "goal", False)
    for name in ("resolution", "margin", "draught", "default_depth"):
        v = getattr(args, name)
        if v is not None and not (math.isfinite(v) and v >= 0 and (v > 0 or name in ("margin", "default_depth"))):
            raise ScenarioError(f"--{name.replace('_', '-')} {v!r}: expected a positive number of metres")
    limits = OwnShipLimits() if args.draught is None else OwnShipLimits(draught_m=args.draught)
    try:
        return scenario_on_charts(chart_spec_from_args(args), (start[0], start[1]), (goal[0], goal[1]),
                                  heading_deg=start[2] if len(start) > 2 else 0.0, limits=limits,
                                  name=Path(args.chart[0]).name.split(".")[0])
    except ChartError as exc:
        raise ScenarioError(str(exc)) from None
