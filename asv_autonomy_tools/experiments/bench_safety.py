"""`asv-autonomy bench safety`: closed-loop Monte Carlo safety campaign.

Each run is one seeded encounter from :mod:`.encounters`, for each risk-aware alpha and for the
alpha = 1 geometry-only baseline, in lock-step by default (:mod:`.lockstep`: the simulator, the
traffic, the node's ingest and replanner and the GUIDED commander in one process, simulated time
advancing only when each has done its step, the planner's latency charged by a model: the same
result on any machine and load), or with ``--wall-clock`` the full demo loop on loopback
(simulated autopilot over MAVLink 2, traffic on Zenoh, the node with the real planner;
asv_autonomy_tools.demo).  Ground truth comes from the simulator.  The runs are tasks on Dask
distributed (:mod:`.campaign_engine`: all local cores, or a cluster with ``--address``); the
table gives every rate with its exact interval and the paired tests against the baseline
(:mod:`.campaign_stats`).  With ``--sitl`` the autopilot is ArduPilot Rover SITL (wall-clock),
each engine worker its own SITL instance (ports 5760 + 10 I with I = 20 + the worker's index).

Outcome definitions (per run):

* **reached goal**: the true own-ship position entered the goal radius;
* **collision**: the own safety domain was violated by a target, i.e. at some
  instant the centre distance minus the target's hull radius fell below the own
  ship's ``safety_radius_m`` (the same domain the planner keeps clear of);
  *hull contact* (hulls overlapping) is counted separately;
* **grounding**: the own ship entered land or water shallower than its draught;
* **time / path overhead**: arrival time over the straight-line distance at cruise
  speed (the start from rest is included), path length over the straight line;
* **replans**: plans adopted by the node in the run.

Results go to ``OUT/results.jsonl`` one line per run as they finish; a second
invocation with the same ``--out`` skips runs already there (resumable; use
``--max-runs`` to work in chunks).  Every failing run is written out as a scenario
TOML under ``OUT/failures/`` that reproduces it with ``asv-autonomy demo FILE``
(and plans offline with ``asv-autonomy plan FILE``), beside the run's recording
(``.jsonl.gz``) and the node's log at INFO (``.log.gz``: why plans were discarded,
held or slowed, stamped with the simulated time and the wall-clock UTC
(a recording's ``utc``)).
"""

from __future__ import annotations

import argparse
import io
import json
import logging
import math
import shutil
import time
from pathlib import Path

import numpy as np

from asv_autonomy_tools.experiments import campaign_engine, campaign_stats, lockstep
from asv_autonomy_tools.experiments import encounters as enc
from asv_autonomy.planning.types import FALLBACKS

log = logging.getLogger(__name__)

DEFAULT_ALPHAS = (0.2, 0.5)
DEFAULT_MODE = "lockstep"
DEFAULT_WALL_SPEEDUP = 8.0
# the lock-step planner latency: A + B x RRT* iterations (docs/bench_safety_lockstep.md, "Latency")
DEFAULT_LATENCY_FIXED_S = lockstep.DEFAULT_LATENCY.fixed_s
DEFAULT_LATENCY_PER_ITERATION_S = lockstep.DEFAULT_LATENCY.per_iteration_s
BASELINE_ALPHA = 1.0
DEFAULT_TIMEOUT_S = 240.0


def configure_parser(p: argparse.ArgumentParser) -> None:
    p.add_argument("--encounters", "-n", type=int, default=200, help="seeded encounters (default 200)")
    p.add_argument("--alphas", default=",".join(str(a) for a in DEFAULT_ALPHAS),
                   help="risk-aware alpha values, comma-separated (default 0.2,0.5)")
    p.add_argument("--no-baseline", action="store_true", help="skip the alpha = 1 geometry-only baseline")
    p.add_argument("--templates", default=",".join(enc.TEMPLATES), help="encounter templates to cycle through")
    p.add_argument("--seed0", type=int, default=0, help="first encounter seed")
    mode = p.add_mutually_exclusive_group()
    mode.add_argument("--lockstep", dest="mode", action="store_const", const="lockstep",
                      help="(the default) every run in lock-step in one process: simulated time advances only when "
                           "the autopilot, traffic, node and commander have each done their step, the planner on "
                           "iteration budgets with its latency charged to simulated time (--latency): the same "
                           "result on any machine and load, as fast as the CPU allows")
    mode.add_argument("--wall-clock", dest="mode", action="store_const", const="wallclock",
                      help="every run as the demo runs it: simulator process, node and MAVLink / Zenoh on loopback "
                           "against the wall clock at --speedup (results depend on the machine's load)")
    p.set_defaults(mode=None)
    p.add_argument("--latency", default=None, metavar="MODEL",
                   help="lock-step: the planner's latency in simulated seconds: affine:A,B (A + B x RRT* iterations "
                        "of the plan, default affine:%g,%g, calibrated on this machine: docs/bench_safety_lockstep.md), "
                        "fixed:A, or measured[:SCALE] (the wall time it took here: not repeatable)"
                        % (DEFAULT_LATENCY_FIXED_S, DEFAULT_LATENCY_PER_ITERATION_S))
    p.add_argument("--generator", default="seeded", choices=enc.GENERATORS,
                   help="seeded: each template's random draws from its seed (the encounters of every campaign so "
                        "far); sobol: the same templates' parameters (speeds, angles, miss distance, timing) and the "
                        "sensors' (detection delay, radar noise) covered evenly by a scrambled Sobol sequence, "
                        "encounters TEMPLATE-sI")
    p.add_argument("--speedup", type=float, default=None,
                   help="wall-clock: simulation speed-up of each run (default 8); lock-step: run no faster than this "
                        "many times real time (default: as fast as the CPU allows; the result is the same)")
    p.add_argument("--timeout-s", type=float, default=DEFAULT_TIMEOUT_S, help="simulated seconds before a run is a failure")
    p.add_argument("--only", default="", metavar="ENC[,ENC...]",
                   help="run just these encounters (ids as in the table, e.g. channel-8,turning-24) among the "
                        "first -n of --templates; with --repeat, to measure how often a hard one fails")
    p.add_argument("--repeat", type=int, default=1, metavar="K",
                   help="run every encounter K times (repeat r > 0 is keyed ENC@ALPHA#r and has its own run seed)")
    p.add_argument("--jobs", type=int, default=None,
                   help="local worker processes (default: every core; 1 runs in this process); a Dask LocalCluster "
                        "on 127.0.0.1 schedules the runs")
    p.add_argument("--address", default=None, metavar="tcp://HOST:8786",
                   help="run on this Dask cluster instead (start one: 'dask scheduler' on one machine, "
                        "'dask worker tcp://HOST:8786 --nthreads 1 --nworkers N' on each); this process writes the "
                        "results as they come")
    p.add_argument("--shard", default=None, metavar="I/N",
                   help="only every N-th run from the I-th (machines splitting a campaign without a shared "
                        "scheduler, each with its own --out; join them with --merge)")
    p.add_argument("--merge", nargs="+", default=None, metavar="DIR",
                   help="merge these campaign directories' results into --out (refused if they ran other "
                        "settings; a run twice with different outcomes is listed) and write the table; no new runs")
    p.add_argument("--sitl", nargs="?", const="", default=None, metavar="PATH",
                   help="run against ArduPilot Rover SITL instead of our simulator (PATH as for 'demo --sitl'; "
                        "each parallel job its own SITL instance)")
    p.add_argument("--max-runs", type=int, default=None, help="do at most this many new runs, then stop (chunking)")
    p.add_argument("--out", default="out/bench_safety", help="output directory (results.jsonl, failures/, table)")
    p.add_argument("--doc", default=None, metavar="FILE", help="also write the table as Markdown here (a campaign's page, e.g. results/safety/bench_safety_46.md)")
    p.add_argument("--no-record", action="store_true",
                   help="do not keep a recording of each failing run (by default every run is recorded "
                        "and a failing run's recording is kept beside its scenario file in failures/; "
                        "replay or plot it with `asv-autonomy plot FILE.jsonl.gz --sim-at T`, re-plan a moment "
                        "of it with `asv-autonomy plan FILE.jsonl.gz --at T`)")
    p.add_argument("--set", action="append", default=[], dest="planner_set", metavar="SECTION.KEY=VALUE",
                   help="change one of the node's planner, replan or ingest settings in every run (repeatable; "
                        "VALUE as in TOML), e.g. --set planner.deadline_s=0.75, --set replan.executor=process or "
                        "--set ingest.track_filter=false: "
                        "an A/B pair is two campaigns side by side, with and without it, in two --out directories")
    p.add_argument("--no-progress", action="store_true")


# --------------------------------------------------------------------------- one run
def run_key(encounter_id: str, alpha: float) -> str:
    return f"{encounter_id}@{alpha:g}"


def set_args(section: str, overrides: dict | None) -> list[str]:
    """The ``--set SECTION.KEY=VALUE`` arguments (as the demo and this command take them) of
    ``overrides``, each value as JSON (which TOML reads back the same)."""
    return [a for k, v in (overrides or {}).items() for a in ("--set", f"{section}.{k}={json.dumps(v)}")]


# the node's config sections a campaign may change besides [planner] (which is the scenario's)
NODE_SECTIONS = ("replan", "ingest")


def node_set_args(node: dict | None) -> list[str]:
    """``--set`` arguments of the node's overrides by section ({"replan": {...}, "ingest": {...}})."""
    return [a for section in NODE_SECTIONS for a in set_args(section, (node or {}).get(section))]


def _mode_of(args) -> str:
    """lock-step unless asked otherwise; against SITL (a real autopilot on its own clock) always
    the wall-clock loop."""
    if args.sitl is not None:
        return "wallclock"
    return args.mode or DEFAULT_MODE


def campaign_command(args, alphas, templates, planner: dict | None = None, node: dict | None = None) -> str:
    """The command line that runs this campaign again: every argument that changes which runs
    are made or how (not --out, --doc, progress or recording), so a table says what it measured."""
    parts = [f"asv-autonomy bench safety -n {args.encounters}",
             "--alphas " + ",".join(f"{a:g}" for a in alphas if a != BASELINE_ALPHA)]
    if tuple(templates) != tuple(enc.TEMPLATES):
        parts.append("--templates " + ",".join(templates))
    if args.no_baseline:
        parts.append("--no-baseline")
    if args.seed0:
        parts.append(f"--seed0 {args.seed0}")
    mode = _mode_of(args)
    if mode == "lockstep":
        parts.append("--lockstep")
        if getattr(args, "latency", None):
            parts.append(f"--latency {args.latency}")
    else:
        parts.append("--wall-clock")
    if getattr(args, "generator", "seeded") != "seeded":
        parts.append(f"--generator {args.generator}")
    if args.speedup is not None:
        parts.append(f"--speedup {args.speedup:g}")
    if args.timeout_s != DEFAULT_TIMEOUT_S:
        parts.append(f"--timeout-s {args.timeout_s:g}")
    if getattr(args, "only", ""):
        parts.append(f"--only {args.only}")
    if getattr(args, "repeat", 1) != 1:
        parts.append(f"--repeat {args.repeat}")
    if args.jobs is not None:
        parts.append(f"--jobs {args.jobs}")
    if getattr(args, "sitl", None) is not None:
        parts.append("--sitl" + (f" {args.sitl}" if args.sitl else ""))
    return " ".join(parts + set_args("planner", planner) + node_set_args(node))


# each engine worker its own SITL instance (ports 5760 + 10 I): I = this + the worker's index
SITL_INSTANCE_BASE = 20


def _worker_sitl_instance() -> int | None:
    """This Dask worker's SITL instance; None (any free one) off a worker or for a worker without
    a numeric name."""
    i = campaign_engine.worker_index()
    return None if i is None else SITL_INSTANCE_BASE + i


def _demo_args(scenario_path: str, alpha: float, seed: int, speedup: float, timeout_s: float,
               record_path: str | None = None, log_path: str | None = None, node: dict | None = None,
               sim_log_dir: str | None = None, sitl: str | None = None):
    from asv_autonomy_tools import demo
    p = argparse.ArgumentParser()
    demo.configure_parser(p)
    extra = ["--record", record_path] if record_path else []
    if sitl is not None:
        extra += ["--sitl"] + ([sitl] if sitl else [])
        inst = _worker_sitl_instance()
        if inst is not None:
            extra += ["--sitl-instance", str(inst)]
    extra += ["--node-log", log_path] if log_path else []
    extra += ["--keep-logs", sim_log_dir] if sim_log_dir else []
    extra += node_set_args(node)
    return p.parse_args([scenario_path, "--alpha", repr(float(alpha)), "--seed", str(seed), "--speedup",
                         repr(float(speedup)), "--timeout-s", repr(float(timeout_s)), "--no-monitor", "--headless",
                         *extra])


def summarise_run(report: dict, scenario: dict) -> dict:
    """The campaign's per-run outcome from a demo report (pure)."""
    own = scenario["ownship"]
    own_radius = 0.5 * math.hypot(own["length_m"], own["beam_m"])
    safety = float(own["safety_radius_m"])
    straight = math.hypot(scenario["goal"]["east_m"] - scenario["start"]["east_m"],
                          scenario["goal"]["north_m"] - scenario["start"]["north_m"])
    margins = {k: v for k, v in (report.get("min_hull_margin_m") or {}).items() if v is not None}
    dists = {k: v for k, v in (report.get("min_distance_target_m") or {}).items() if v is not None}
    # distance from the own centre to the target's hull = hull margin + own radius
    domain = min((m + own_radius for m in margins.values()), default=math.inf)
    arrival = report.get("arrival_time_s")
    path = report.get("path_length_m")
    arrived = bool(report.get("arrived"))
    return {
        "arrived": arrived,
        "collision": bool(domain < safety),
        "hull_contacts": int(report.get("collisions") or 0),
        "groundings": int(report.get("groundings") or 0),
        "min_target_m": min(dists.values(), default=None),
        "min_domain_m": None if not math.isfinite(domain) else round(domain, 3),
        "min_shore_m": report.get("min_distance_land_m"),
        "min_clearance_m": report.get("min_clearance_m"),
        "time_overhead": (arrival / (straight / own["cruise_speed_mps"]) - 1.0) if arrived and arrival else None,
        "path_overhead": (path / straight - 1.0) if arrived and path else None,
        "replans": int(report.get("replans") or 0),
        "uploads": report.get("uploads"),
        "upload_failures": report.get("upload_failures"),
        "join_slow": report.get("join_slow"), "join_holds": report.get("join_holds"),
        "planning_ms_mean": _ms((report.get("planner") or {}).get("mean_time_s")),
        "planning_ms_max": _ms((report.get("planner") or {}).get("max_time_s")),
        "planning_failures": (report.get("planner") or {}).get("failures"),
        # HOLD commands (goal reached excluded: the node holds there by design) and plans slowed
        # for traffic (the speed ladder)
        "holds": _holds_en_route(report),
        "slow_plans": (report.get("planner") or {}).get("slow_plans"),
        # the vehicle made no headway while its plans asked for way (node/progress.py)
        "not_following_alarms": (report.get("planner") or {}).get("not_following_alarms"),
        "invalid_while_planning": (report.get("planner") or {}).get("invalid_while_planning"),
        # adopted plans per rule relaxed to find them (Plan.fallbacks): how often each fallback fired
        "fallback_plans": dict((report.get("planner") or {}).get("fallback_plans") or {}),
        # times the node's publish loop came round more than publish.stall_report_s late: the
        # node (the Zenoh hub) stopped for seconds - the run says more about the machine than the planner
        "node_stalls": report.get("node_stalls"),
        # steps of the machine's wall clock during the run, seen by the simulator (simulated time
        # no longer follows them: sim_bridge.clock)
        "wall_clock_steps": len(report.get("wall_clock_steps") or ()),
        # results adopted after max_result_age_s / dropped (stale, invalid on arrival, superseded):
        # how much the machine's load cost the loop
        "late_plans": (report.get("planner") or {}).get("late_plans"),
        "discarded_plans": (report.get("planner") or {}).get("discarded"),
        # where it ended, for runs that did not arrive
        "final_enu_m": (report.get("autopilot") or {}).get("final_enu_m"),
        "autopilot_mode": (report.get("autopilot") or {}).get("mode"),
        "mission_state": (report.get("autopilot") or {}).get("mission_state"),
    }


def _holds_en_route(report: dict):
    h = (report.get("planner") or {}).get("holds")
    if h is None:
        return None
    return max(int(h) - (1 if report.get("arrived") else 0), 0)


def _ms(x):
    return None if x is None else round(1e3 * float(x), 1)


def _check_truth(rec: dict) -> dict:
    """A run without the simulator's ground-truth report (it did not shut down cleanly) is a
    harness error, not a run that missed its goal."""
    if not rec.get("error") and rec.get("final_enu_m") is None and rec.get("min_target_m") is None:
        rec["error"] = "no ground truth: the simulator's report is missing"
    return rec


def failed(rec: dict) -> bool:
    return bool(rec.get("error")) or not rec.get("arrived") or rec.get("collision") or rec.get("groundings", 0) > 0


def failure_stem(rec: dict) -> str:
    """File name (without suffix) of a failing run's scenario and recording under failures/."""
    return f"{rec['encounter']}-a{rec['alpha']:g}" + (f"-r{rec['repeat']}" if rec.get("repeat") else "")


START_ATTEMPTS = 3       # a run whose simulator lost its port to another process is started again


def run_one(task: dict) -> dict:
    """One closed-loop run (worker entry point; also called in-process).  Never raises.

    With ``task["keep_failed_recording"]`` (an output directory) the run is recorded and, if it
    fails, the recording is kept as ``failures/<stem>.jsonl.gz`` there: a closed-loop run is not
    bit-for-bit repeatable (the anytime planner's budget is wall-clock time, so a replay on a
    differently loaded machine plans differently), and the recording is what actually happened."""
    import tempfile
    from asv_autonomy_tools import demo
    t0 = time.monotonic()
    generator = task.get("generator", "seeded")
    sc, sensors = enc.encounter_for(generator, task["template"], task["seed"])
    sc = with_planner(sc, task.get("planner"))
    rec = {"key": task["key"], "encounter": task["encounter"], "template": task["template"], "seed": task["seed"],
           "alpha": task["alpha"], **({"repeat": task["repeat"], "run_seed": task["run_seed"]} if task.get("repeat") else {}),
           "mode": task.get("mode", "wallclock"), **({"generator": generator} if generator != "seeded" else {}),
           **({"sensors": sensors} if sensors else {})}
    if rec["mode"] == "lockstep":
        return _run_lockstep(task, sc, sensors, rec, t0)
    if sensors:
        rec["error"] = "the wall-clock loop takes the simulator's own sensors: --generator sobol needs --lockstep"
        return rec
    keep_dir = task.get("keep_failed_recording")
    with tempfile.TemporaryDirectory(prefix="asv-safety-") as td:
        recording = Path(td) / "run.jsonl.gz" if keep_dir else None
        node_log = Path(td) / "node.log.gz" if keep_dir else None
        sim_log_dir = Path(td) / "sim" if keep_dir else None
        try:
            path = enc.write_scenario(sc, Path(td) / f"{task['encounter']}.toml")
            args = _demo_args(str(path), task["alpha"], task.get("run_seed", task["seed"]), task["speedup"], task["timeout_s"],
                              str(recording) if recording else None, str(node_log) if node_log else None,
                              task.get("node"), str(sim_log_dir) if sim_log_dir else None, task.get("sitl"))
            for attempt in range(START_ATTEMPTS):
                try:
                    report = demo.run_demo(args, out=io.StringIO())
                    break
                except RuntimeError as exc:
                    # two runs side by side can be handed the same free port between its
                    # probe and the simulator's bind: that is no result, start it afresh
                    if "Address already in use" not in str(exc) or attempt == START_ATTEMPTS - 1:
                        raise
                    log.warning("run %s: the simulator's port was taken (%s); starting it again", task["key"],
                                str(exc).splitlines()[0])
            rec.update(summarise_run(report, sc))
            rec["error"] = None
            _check_truth(rec)
        except Exception as exc:   # a crashed run is a failure to record, not a reason to stop the campaign
            log.exception("run %s failed", task["key"])
            rec["error"] = f"{type(exc).__name__}: {exc}"[:500]
        if recording is not None and failed(rec) and recording.exists():
            try:
                rec["recording"] = keep_recording(recording, Path(keep_dir) / "failures", failure_stem(rec))
                if node_log.exists():    # why the node discarded, held, slowed: not in the recording
                    dest = Path(keep_dir) / "failures" / f"{failure_stem(rec)}.log.gz"
                    shutil.copyfile(node_log, dest)
                    rec["node_log"] = dest.name
                sim_log = sim_log_dir / "sim.log"
                if sim_log.exists() and sim_log.stat().st_size > 0:    # why the simulator's report is missing, say
                    dest = Path(keep_dir) / "failures" / f"{failure_stem(rec)}.sim.log"
                    shutil.copyfile(sim_log, dest)
                    rec["sim_log"] = dest.name
                stacks = demo.stacks_path(node_log)
                if stacks.exists() and stacks.stat().st_size > 0:   # a node stall's thread stacks
                    dest = Path(keep_dir) / "failures" / f"{failure_stem(rec)}.stacks.txt"
                    shutil.copyfile(stacks, dest)
                    rec["stacks"] = dest.name
            except OSError as exc:
                log.warning("run %s: could not keep its recording: %s", task["key"], exc)
    rec["wall_s"] = round(time.monotonic() - t0, 2)
    return rec


def _run_lockstep(task: dict, sc: dict, sensors: dict, rec: dict, t0: float) -> dict:
    """One run in lock-step (experiments/lockstep.py); never raises."""
    from asv_autonomy.scenario import parse_scenario
    cpu0 = time.process_time()
    try:
        scenario = parse_scenario(sc, task["encounter"])
        model = lockstep.LatencyModel.parse(task["latency"]) if task.get("latency") else lockstep.DEFAULT_LATENCY
        rec["latency"] = model.describe()
        rec["geometry"] = enc.unmanoeuvred_geometry(scenario)
        report = lockstep.run_lockstep(scenario, alpha=task["alpha"], seed=task.get("run_seed", task["seed"]),
                                       node_set=node_set_args(task.get("node"))[1::2], latency=model,
                                       timeout_s=task["timeout_s"], pace=task.get("speedup"), sensors=sensors)
        rec.update(summarise_run(report, sc))
        rec["error"] = None
        rec["sim_s"] = report["sim_time_s"]
        rec["planning_calls"] = report["planning_calls"]
        rec["planning_measured_ms_p50"] = report["planning_measured_ms_p50"]
        rec["planning_measured_ms_p95"] = report["planning_measured_ms_p95"]
        rec["planning_measured_s"] = report["planning_measured_s"]
        rec["planning_charged_s"] = report["planning_charged_s"]
        rec["planning_undercharged"] = report["planning_undercharged"]
        rec["digest"] = run_digest(report)
        _check_truth(rec)
    except Exception as exc:    # a crashed run is a failure to record, not a reason to stop the campaign
        log.exception("run %s failed", task["key"])
        rec["error"] = f"{type(exc).__name__}: {exc}"[:500]
    rec["wall_s"] = round(time.monotonic() - t0, 2)
    rec["cpu_s"] = round(time.process_time() - cpu0, 2)     # this worker's CPU: the run's cost on a core of its own
    return rec


# what a lock-step run's digest covers: everything it decided, nothing the machine measured
DIGEST_DROP = ("wall_time_s", "planning_measured_s", "planning_measured_ms_p50", "planning_measured_ms_p95",
             "planning_undercharged")


def run_digest(report: dict) -> str:
    """SHA-256 (16 hex digits) of a lock-step run's report without the wall-clock measurements and
    the measured planning times: two runs of one task agree on it exactly when they made the same
    plans at the same simulated times and the boat and the targets went the same way."""
    import hashlib
    r = {k: v for k, v in report.items() if k not in DIGEST_DROP}
    r["plans_log"] = [{k: v for k, v in p.items() if k != "measured_s"} for p in report.get("plans_log") or ()]
    if (report.get("latency_model") or "").startswith("measured"):
        r["plans_log"] = []        # charged from a measurement: the digest says so by differing
    return hashlib.sha256(json.dumps(r, sort_keys=True, default=str).encode()).hexdigest()[:16]


def keep_recording(src: Path, dest_dir: Path, stem: str) -> str:
    """Copy a run's recording to ``dest_dir/stem.jsonl.gz`` with its header naming the scenario
    file beside it (``stem.toml``, relative: the pair can be moved together).  Returns the name."""
    import gzip
    import shutil
    dest_dir.mkdir(parents=True, exist_ok=True)
    dest = dest_dir / f"{stem}.jsonl.gz"
    with gzip.open(src, "rt", encoding="utf-8") as fin, gzip.open(dest, "wt", encoding="utf-8") as fout:
        header = json.loads(fin.readline())
        header["scenario"] = f"{stem}.toml"
        fout.write(json.dumps(header) + "\n")
        shutil.copyfileobj(fin, fout)
    return dest.name


def with_planner(scenario: dict, overrides: dict | None) -> dict:
    """The encounter with the campaign's planner overrides (``--set``) in its [planner] table."""
    if overrides:
        scenario["planner"] = {**scenario.get("planner", {}), **overrides}
    return scenario


def write_failure(rec: dict, out_dir: Path, speedup: float, planner: dict | None = None,
                  node: dict | None = None) -> Path:
    """The failing run's scenario, with its alpha and the campaign's planner overrides, as a
    reproducible TOML file (the node's replan / ingest overrides, which are not the scenario's, in
    the reproducing command)."""
    sc, sensors = enc.encounter_for(rec.get("generator", "seeded"), rec["template"], rec["seed"])
    sc = with_planner(sc, planner)
    sc["planner"] = {**sc.get("planner", {}), "alpha": float(rec["alpha"])}
    why = ("error: " + rec["error"]) if rec.get("error") else ", ".join(
        w for w, bad in (("did not reach the goal", not rec.get("arrived")),
                         ("safety domain violated (min %.2f m)" % (rec.get("min_domain_m") or float("nan")),
                          rec.get("collision")),
                         ("grounded", rec.get("groundings", 0) > 0)) if bad)
    name = failure_stem(rec) + ".toml"
    seed = rec.get("run_seed", rec["seed"])
    sets = "".join(" " + a for a in node_set_args(node))
    if rec.get("mode") == "lockstep":
        # deterministic: the same command gives the same run, on any machine
        latency = f" --latency {rec['latency']}" if rec.get("latency") else ""
        again = (f"reproduce: asv-autonomy demo FILE --lockstep{latency} --alpha {rec['alpha']:g} --seed {seed}{sets}"
                 + "".join(f" --sensor {k}={v:g}" for k, v in sensors.items()) + " (the same run exactly)\n"
                 f"the same in the wall-clock loop: asv-autonomy demo FILE --alpha {rec['alpha']:g} --seed {seed} "
                 f"--speedup 2{sets}\n")
    else:
        again = f"reproduce: asv-autonomy demo FILE --alpha {rec['alpha']:g} --seed {seed} --speedup {speedup:g}{sets}\n"
    comment = (f"Failing run of `asv-autonomy bench safety`: {rec['key']}: {why}\n" + again
               + "offline:   asv-autonomy plan FILE")
    if planner:
        comment += "\nthe campaign changed planner settings (in [planner] below): " + ", ".join(
            f"{k} = {json.dumps(v)}" for k, v in planner.items())
    if rec.get("recording"):
        comment += (f"\nthe failing run as it happened: {rec['recording']} (a rerun plans afresh and may pass); "
                    f"asv-autonomy plot {rec['recording']} --sim-at T\n"
                    f"re-plan its moment T (simulated s, the log's t=): asv-autonomy plan {rec['recording']} --at T\n"
                    f"its estimate and its following against the truth: asv-autonomy plan {rec['recording']} --truth")
    if rec.get("node_log"):
        comment += f"\nthe node's log of that run (INFO, stamped with simulated time t= and utc= as in the recording): {rec['node_log']}"
    if rec.get("sim_log"):
        comment += f"\nthe simulator's log of that run: {rec['sim_log']}"
    return enc.write_scenario(sc, out_dir / "failures" / name, comment)


# --------------------------------------------------------------------------- table
def _q(xs, q):
    xs = [x for x in xs if x is not None]
    return float(np.percentile(xs, q)) if xs else float("nan")


def summarise(records: list[dict], alphas) -> list[dict]:
    rows = []
    for a in alphas:
        rs = [r for r in records if abs(r["alpha"] - a) < 1e-9]
        if not rs:
            continue
        ok = [r for r in rs if not r.get("error")]
        rows.append({
            "alpha": a, "runs": len(rs), "errors": len(rs) - len(ok),
            "reached": sum(bool(r.get("arrived")) for r in ok),
            "collisions": sum(bool(r.get("collision")) for r in ok),
            "hull_contacts": sum(int(r.get("hull_contacts") or 0) > 0 for r in ok),
            "groundings": sum(int(r.get("groundings") or 0) > 0 for r in ok),
            "domain_min": _q([r.get("min_domain_m") for r in ok], 0), "domain_p5": _q([r.get("min_domain_m") for r in ok], 5),
            "domain_p50": _q([r.get("min_domain_m") for r in ok], 50),
            "target_p50": _q([r.get("min_target_m") for r in ok], 50),
            # shore distance only where there is a shore near the track (the channel scenes)
            "shore_min": _q([r.get("min_shore_m") for r in ok if r["template"] == "channel"], 0),
            "shore_p5": _q([r.get("min_shore_m") for r in ok if r["template"] == "channel"], 5),
            "shore_p50": _q([r.get("min_shore_m") for r in ok if r["template"] == "channel"], 50),
            "clearance_min": _q([r.get("min_clearance_m") for r in ok], 0),
            "time_ovh_p50": _q([r.get("time_overhead") for r in ok], 50), "time_ovh_p95": _q([r.get("time_overhead") for r in ok], 95),
            "path_ovh_p50": _q([r.get("path_overhead") for r in ok], 50), "path_ovh_p95": _q([r.get("path_overhead") for r in ok], 95),
            "replans_p50": _q([r.get("replans") for r in ok], 50),
            "replans_mean": float(np.mean([r.get("replans") or 0 for r in ok])) if ok else float("nan"),
            "hold_runs": sum(int(r.get("holds") or 0) > 0 for r in ok),
            "slow_runs": sum(int(r.get("slow_plans") or 0) > 0 for r in ok),
            "not_following_runs": sum(int(r.get("not_following_alarms") or 0) > 0 for r in ok),
            # the commander's join check (mavlink.join): runs it slowed onto a leg / held unable to join
            "join_slow_runs": sum(int(r.get("join_slow") or 0) > 0 for r in ok),
            "join_hold_runs": sum(int(r.get("join_holds") or 0) > 0 for r in ok),
            "failed_runs": sorted(r["key"] for r in rs if failed(r)),
            # per fallback: (runs that adopted a plan found with it, plans adopted with it)
            "fallbacks": fallback_counts(ok),
            "stall_runs": sorted(r["key"] for r in ok if int(r.get("node_stalls") or 0) > 0),
            "clock_step_runs": sorted(r["key"] for r in ok if int(r.get("wall_clock_steps") or 0) > 0),
        })
    return rows


def fallback_counts(records: list[dict]) -> dict[str, tuple[int, int]]:
    """Per fallback (Plan.fallbacks): runs that adopted at least one plan found with it, and such
    plans in all; fallbacks that never fired are left out (the names of rules since removed, from
    older campaigns' results, after today's)."""
    out = {}
    named = {k for r in records for k in (r.get("fallback_plans") or {})}
    for k in (*FALLBACKS, *sorted(named - set(FALLBACKS))):
        n = [int((r.get("fallback_plans") or {}).get(k) or 0) for r in records]
        if any(n):
            out[k] = (sum(x > 0 for x in n), sum(n))
    return out


def per_template(records: list[dict], alphas) -> list[tuple]:
    out = []
    for tpl in sorted({r["template"] for r in records}):
        cells = []
        for a in alphas:
            rs = [r for r in records if r["template"] == tpl and abs(r["alpha"] - a) < 1e-9]
            cells.append((len(rs), sum(failed(r) for r in rs), _q([r.get("min_domain_m") for r in rs], 0)))
        out.append((tpl, cells))
    return out


def paired_with_baseline(records: list[dict], alphas) -> list[dict]:
    """Per risk-aware alpha, each run set beside the baseline's run of the same encounter (and
    repeat): the closest approach is a per-encounter quantity - a hard seed is hard at every alpha -
    so the margin over the baseline is read from the paired differences, not from two
    distributions.  Runs with an error or without a domain distance on either side are left out."""
    def pair_key(r):
        return (r.get("encounter") or r["key"].split("@", 1)[0], int(r.get("repeat") or 0))

    def usable(r, alpha):
        return abs(r["alpha"] - alpha) < 1e-9 and not r.get("error") and r.get("min_domain_m") is not None

    base = {pair_key(r): r for r in records if usable(r, BASELINE_ALPHA)}
    out = []
    for a in alphas:
        if abs(a - BASELINE_ALPHA) < 1e-9:
            continue
        pairs = [(r, base[pair_key(r)]) for r in records if usable(r, a) and pair_key(r) in base]
        if not pairs:
            continue
        diff = [float(r["min_domain_m"]) - float(b["min_domain_m"]) for r, b in pairs]
        out.append({
            "alpha": a, "pairs": len(pairs),
            "diff_min": _q(diff, 0), "diff_p5": _q(diff, 5), "diff_p50": _q(diff, 50),
            "higher": sum(d > 0 for d in diff),
            # outcomes that differ: one side violated the domain (or grounded), the other did not
            "only_baseline_failed": sum(failed(b) and not failed(r) for r, b in pairs),
            "only_risk_aware_failed": sum(failed(r) and not failed(b) for r, b in pairs),
        })
    return out


def _which(meta: dict) -> str:
    """The encounters a table is about: all the first -n, or the --only ones, --repeat times."""
    only, repeat = tuple(meta.get("only") or ()), int(meta.get("repeat") or 1)
    what = (f"{len(only)} chosen encounter{'s' if len(only) != 1 else ''} ({', '.join(only)}) of the first {meta['encounters']}" if only
            else f"{meta['encounters']} {'Sobol-design' if meta.get('generator') == 'sobol' else 'seeded'} encounters")
    return what + (f", each run {repeat} times" if repeat > 1 else "")


def markdown(rows: list[dict], records: list[dict], alphas, meta: dict) -> str:
    f = lambda x, d=1: "-" if x is None or (isinstance(x, float) and not math.isfinite(x)) else f"{x:.{d}f}"
    pct = lambda x: "-" if x is None or not math.isfinite(x) else f"{100 * x:.0f} %"
    lab = lambda a: f"{a:g} (baseline, geometry only)" if a == BASELINE_ALPHA else f"{a:g}"
    lines = [
        "# Safety campaign (`asv-autonomy bench safety`)", "",
        f"{_which(meta)} ({', '.join(meta['templates'])}"
        + (f"; {meta['generator']} generator" if meta.get("generator", "seeded") != "seeded" else "") + "), "
        + (f"closed loop in lock-step (sim_bridge autopilot and traffic, the node's ingest and replanner, the GUIDED "
           f"commander, one process, the planner on iteration budgets, its latency charged as {meta.get('latency')})"
           if meta.get("mode") == "lockstep" else
           f"closed loop on loopback ({meta.get('autopilot', 'sim_bridge')} autopilot over MAVLink 2, traffic on Zenoh, "
           f"node with the real planner), speed-up {meta['speedup']:g}")
        + f", timeout {meta['timeout_s']:g} s simulated.  Command: `{meta['command']}`.", "",
        "Collision = own safety domain violated (centre distance minus target hull radius below the own "
        "`safety_radius_m`, 5 m); hull contact = hulls overlapping; grounding = land or water shallower than "
        "the draught.  Domain distance = min over the run of (centre distance - target hull radius).  "
        "Overheads versus the straight line (time at cruise speed, from rest).", "",
        "| alpha | runs | reached goal | collisions | hull contacts | groundings | domain dist. min / p5 / median (m) "
        "| shore dist. (channel runs) min / p5 / median (m) | min clearance to non-navigable water (m) | time overhead median / p95 | path overhead median / p95 "
        "| replans per run median (mean) | runs with a HOLD en route | runs slowed for traffic | runs with a "
        "'not following' alarm | runs joined slowly / held unable to join | errors |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {lab(r['alpha'])} | {r['runs']} | {r['reached']} | {r['collisions']} | {r['hull_contacts']} "
            f"| {r['groundings']} | {f(r['domain_min'])} / {f(r['domain_p5'])} / {f(r['domain_p50'])} "
            f"| {f(r['shore_min'])} / {f(r['shore_p5'])} / {f(r['shore_p50'])} | {f(r['clearance_min'])} "
            f"| {pct(r['time_ovh_p50'])} / {pct(r['time_ovh_p95'])} | {pct(r['path_ovh_p50'])} / {pct(r['path_ovh_p95'])} "
            f"| {f(r['replans_p50'], 0)} ({f(r['replans_mean'])}) | {r.get('hold_runs', '-')} | {r.get('slow_runs', '-')} "
            f"| {r.get('not_following_runs', '-')} | {r.get('join_slow_runs', '-')} / {r.get('join_hold_runs', '-')} "
            f"| {r['errors']} |")
    lines += ["", "Per template: runs / failed runs / min domain distance (m)", "",
              "| template | " + " | ".join(f"alpha {a:g}" for a in alphas) + " |",
              "|---|" + "---|" * len(alphas)]
    for tpl, cells in per_template(records, alphas):
        lines.append(f"| {tpl} | " + " | ".join(f"{n} / {k} / {f(m)}" for n, k, m in cells) + " |")
    paired = paired_with_baseline(records, alphas)
    if paired:
        lines += ["", "Paired with the baseline (alpha 1) on the same encounter: closest approach "
                  "(domain distance) of the risk-aware run minus the baseline's", "",
                  "| alpha | pairs | difference min / p5 / median (m) | risk-aware run higher "
                  "| failed at alpha 1 only | failed at this alpha only |",
                  "|---|---|---|---|---|---|"]
        for p in paired:
            lines.append(f"| {p['alpha']:g} | {p['pairs']} | {f(p['diff_min'])} / {f(p['diff_p5'])} / {f(p['diff_p50'])} "
                         f"| {p['higher']} of {p['pairs']} | {p['only_baseline_failed']} | {p['only_risk_aware_failed']} |")
    lines += ["", "Plans adopted that were found only by relaxing a rule, and escape manoeuvres (`Plan.fallbacks`): runs / plans", "",
              "| fallback | " + " | ".join(f"alpha {lab(r['alpha'])}" for r in rows) + " |",
              "|---|" + "---|" * len(rows)]
    named = {k for r in rows for k in r.get("fallbacks", {})}
    for k in (*FALLBACKS, *sorted(named - set(FALLBACKS))):     # (rules since removed: older results)
        cells = [r.get("fallbacks", {}).get(k) for r in rows]
        if any(cells):
            lines.append(f"| {k} | " + " | ".join(f"{c[0]} / {c[1]}" if c else "0 / 0" for c in cells) + " |")
    if not any(r.get("fallbacks") for r in rows):
        lines.append("| (none fired) |" + " - |" * len(rows))
    stalled = [k for r in rows for k in r.get("stall_runs", ())]
    lines += ["", "Runs in which the node stalled (its publish loop came round more than "
              "`publish.stall_report_s` late; every thread's stack in the failing run's `.stacks.txt`): "
              + (", ".join(f"`{k}`" for k in stalled) if stalled else "none") + "."]
    stepped = [k for r in rows for k in r.get("clock_step_runs", ())]
    lines += ["", "Runs during which the machine's wall clock stepped (the simulated clock does not follow: "
              "`sim_bridge.clock`): " + (", ".join(f"`{k}`" for k in stepped) if stepped else "none") + "."]
    fails = [k for r in rows for k in r["failed_runs"]]
    lines += ["", f"Failing runs ({len(fails)}), each written as a scenario TOML under `failures/`: "
              + (", ".join(f"`{k}`" for k in fails) if fails else "none") + ".", ""]
    return "\n".join(lines)


def plot_campaign(records: list[dict], alphas, path: Path, safety_radius_m: float = 5.0) -> None:
    """Closest approach per run: box plot per alpha and per template (domain distance), with the
    own safety radius (a violation below it) and the own hull radius (contact below it)."""
    from asv_autonomy_tools.experiments.figures import plt
    own_r = 0.5 * math.hypot(enc.OWNSHIP["length_m"], enc.OWNSHIP["beam_m"])
    lab = lambda a: "1 (baseline)" if a == BASELINE_ALPHA else f"{a:g}"
    ok = [r for r in records if not r.get("error") and r.get("min_domain_m") is not None]
    templates = sorted({r["template"] for r in ok})
    fig, axes = plt.subplots(1, 2, figsize=(14, 5), gridspec_kw={"width_ratios": [1, 2.6]})
    data = [[r["min_domain_m"] for r in ok if abs(r["alpha"] - a) < 1e-9] for a in alphas]
    axes[0].boxplot(data, tick_labels=[lab(a) for a in alphas], whis=(0, 100))
    axes[0].set_xlabel("alpha")
    axes[0].set_title("all encounters")
    width = 0.8 / max(len(alphas), 1)
    colors = ["#1f77b4", "#2ca02c", "#d62728", "#9467bd", "#8c564b"]
    for k, a in enumerate(alphas):
        pos = [i + (k - (len(alphas) - 1) / 2) * width for i in range(len(templates))]
        d = [[r["min_domain_m"] for r in ok if r["template"] == t and abs(r["alpha"] - a) < 1e-9] or [float("nan")]
             for t in templates]
        bp = axes[1].boxplot(d, positions=pos, widths=width * 0.9, whis=(0, 100), patch_artist=True,
                             manage_ticks=False)
        for b in bp["boxes"]:
            b.set_facecolor(colors[k % len(colors)])
            b.set_alpha(0.55)
        axes[1].plot([], [], "s", color=colors[k % len(colors)], label=f"alpha {lab(a)}")
    axes[1].set_xticks(range(len(templates)), templates, rotation=20)
    axes[1].set_title("per encounter template")
    axes[1].legend(loc="upper right", fontsize=8)
    for ax in axes:
        ax.axhline(safety_radius_m, color="#d62728", lw=1, ls="--")
        ax.axhline(own_r, color="k", lw=1, ls=":")
        ax.set_ylabel("closest approach: centre distance - target hull radius [m]")
        ax.grid(alpha=0.3, axis="y")
    axes[0].text(0.02, safety_radius_m, " own safety radius", color="#d62728", va="bottom", fontsize=8,
                 transform=axes[0].get_yaxis_transform())
    axes[0].text(0.02, own_r, " hull contact", va="bottom", fontsize=8, transform=axes[0].get_yaxis_transform())
    fig.suptitle(f"bench safety: closest approach per run ({len(ok)} runs; whiskers = min / max)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


# --------------------------------------------------------------------------- campaign
def load_results(path: Path) -> list[dict]:
    out = []
    if path.exists():
        for line in path.read_text().splitlines():
            try:
                out.append(_check_truth(json.loads(line)))
            except json.JSONDecodeError:
                log.warning("%s: skipping a truncated line (interrupted run)", path)
    return out


# A repeat's run seed (the planner's random stream): the encounter's seed + this x the repeat
RUN_SEED_STRIDE = 100_000


def tasks_for(n: int, alphas, seed0: int, templates, speedup: float | None, timeout_s: float,
              planner: dict | None = None, node: dict | None = None, *, only=(), repeat: int = 1,
              sitl: str | None = None, mode: str = "wallclock", latency: str | None = None,
              generator: str = "seeded") -> list[dict]:
    """The campaign's runs: each encounter at each alpha, ``repeat`` times (repeat r > 0: key
    ``ENC@A#r``, the same encounter with another run seed - repeats of the hard encounters measure
    how often each fails on a wall-clock loop); ``only``: just these encounter ids among the first
    ``n`` (ValueError for one that is not).  ``generator``: "seeded" (the encounters of every
    campaign so far: TEMPLATE-SEED) or "sobol" (TEMPLATE-sI, encounters.make_systematic)."""
    if generator not in enc.GENERATORS:
        raise ValueError(f"unknown encounter generator {generator!r} (known: {', '.join(enc.GENERATORS)})")
    campaign = [(enc.encounter_id(generator, templates[i % len(templates)], seed0 + i // len(templates)),
                 seed0 + i // len(templates), templates[i % len(templates)]) for i in range(n)]
    only = tuple(only or ())
    missing = sorted(set(only) - {eid for eid, _, _ in campaign})
    if missing:
        raise ValueError(f"--only: {', '.join(missing)} not among the first {n} encounters of "
                         f"{', '.join(templates)} from seed {seed0}")
    tasks = []
    for r in range(max(1, int(repeat))):       # repeats outermost: a partial campaign covers every encounter
        for eid, seed, tpl in campaign:
            if only and eid not in only:
                continue
            for a in alphas:      # interleaved: a partial campaign covers every alpha equally
                tasks.append({"key": run_key(eid, a) + (f"#{r}" if r else ""), "encounter": eid, "template": tpl,
                              "seed": seed, "alpha": float(a), "speedup": speedup, "timeout_s": timeout_s,
                              "mode": mode,
                              **({"latency": latency} if latency and mode == "lockstep" else {}),
                              **({"generator": generator} if generator != "seeded" else {}),
                              **({"repeat": r, "run_seed": seed + RUN_SEED_STRIDE * r} if r else {}),
                              **({"planner": planner} if planner else {}),
                              **({"node": node} if node else {}),
                              **({"sitl": sitl} if sitl is not None else {})})
    return tasks


def _identity(mode: str, latency: str | None, generator: str, sitl) -> dict:
    """What a campaign directory's results were made with besides the node's settings: results of
    another kind are never mixed into it (campaign.json)."""
    return {"mode": mode, "autopilot": "sitl" if sitl is not None else "sim",
            **({"latency": lockstep.LatencyModel.parse(latency).describe() if latency
                else lockstep.DEFAULT_LATENCY.describe()} if mode == "lockstep" else {}),
            "generator": generator}


def _check_identity(out: Path, records: list, planner: dict, node: dict, ident: dict, write: bool = True) -> None:
    """Refuse (ValueError) a directory holding results of other settings; record ours."""
    sections = (("planner", planner),) + tuple((s_, node.get(s_, {})) for s_ in NODE_SECTIONS)
    for section, wanted_ov in sections:
        ov_path = out / f"{section}_overrides.json"
        before = json.loads(ov_path.read_text()) if ov_path.exists() else {}
        if records and before != wanted_ov:
            raise ValueError(f"{out} holds results of a campaign with {section} overrides {before or 'none'}, "
                             f"not {wanted_ov or 'none'}: use another --out")
    ap_path = out / "autopilot.json"
    ap_before = json.loads(ap_path.read_text()).get("autopilot", "sim") if ap_path.exists() else "sim"
    if records and ap_before != ident["autopilot"]:
        raise ValueError(f"{out} holds results of a campaign against {ap_before}, not {ident['autopilot']}: "
                         "use another --out")
    c_path = out / "campaign.json"
    # a directory from before campaign.json: wall-clock runs of seeded encounters
    c_before = json.loads(c_path.read_text()) if c_path.exists() else \
        {"mode": "wallclock", "autopilot": ap_before, "generator": "seeded"}
    if records and c_before != ident:
        raise ValueError(f"{out} holds results of a campaign run as {c_before}, not {ident}: use another --out")
    if write:
        ap_path.write_text(json.dumps({"autopilot": ident["autopilot"]}) + "\n")
        c_path.write_text(json.dumps(ident) + "\n")
        for section, wanted_ov in sections:
            (out / f"{section}_overrides.json").write_text(json.dumps(wanted_ov) + "\n")


def run_campaign(n: int, alphas, *, out_dir: str | Path, seed0: int = 0, templates=enc.TEMPLATES,
                 speedup: float | None = DEFAULT_WALL_SPEEDUP, timeout_s: float = DEFAULT_TIMEOUT_S,
                 jobs: int | None = 1, max_runs: int | None = None, progress: bool = True, runner=run_one,
                 record_failures: bool = True, planner: dict | None = None, node: dict | None = None, only=(),
                 repeat: int = 1, sitl: str | None = None, mode: str = "wallclock", latency: str | None = None,
                 generator: str = "seeded", address: str | None = None,
                 shard: tuple[int, int] | None = None) -> tuple[list[dict], list[dict]]:
    """Run (or resume) the campaign; returns (table rows, all records).  Each run is a task on the
    engine (campaign_engine: Dask, ``jobs`` local workers or the cluster at ``address``; one job
    runs them here), its record appended to ``out_dir/results.jsonl`` as it completes.  With
    ``record_failures`` a wall-clock run is recorded and a failing run's recording kept in
    ``out_dir/failures/``.  ``planner``, ``node`` ({"replan": {...}, "ingest": {...}}): the node's
    settings changed in every run (``--set``); a campaign is resumed only with the same ones, the
    same mode, latency model, generator and autopilot (ValueError otherwise: the results would mix
    two kinds of run).  ``shard`` (i, n): only every n-th run from the i-th."""
    from tqdm import tqdm
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    results_path = out / "results.jsonl"
    records = load_results(results_path)
    planner = dict(planner or {})
    node = {k: dict(v) for k, v in (node or {}).items() if v}
    ident = _identity(mode, latency, generator, sitl)
    _check_identity(out, records, planner, node, ident)
    done = {r["key"] for r in records}
    everything = tasks_for(n, alphas, seed0, templates, speedup, timeout_s, planner, node, only=only, repeat=repeat,
                           sitl=sitl, mode=mode, latency=latency, generator=generator)
    todo = [t for t in campaign_engine.tasks_of_shard(everything, shard) if t["key"] not in done]
    if max_runs is not None:
        todo = todo[:max(0, max_runs)]
    if record_failures and mode != "lockstep":
        todo = [{**t, "keep_failed_recording": str(out.resolve())} for t in todo]
    wanted = {t["key"] for t in everything}
    bar = tqdm(total=len(todo), desc="bench safety", unit="run", disable=not progress)
    fails = sum(failed(r) for r in records if r["key"] in wanted)

    def record(rec: dict) -> None:
        nonlocal fails
        with results_path.open("a") as fh:
            fh.write(json.dumps(rec) + "\n")
        records.append(rec)
        if failed(rec):
            fails += 1
            write_failure(rec, out, speedup, planner, node)
        bar.update(1)
        bar.set_postfix(failed=fails, last=rec["key"])

    def lost(task: dict, exc: BaseException) -> None:
        log.error("run %s was lost by the engine (%s: %s); a resumed campaign runs it again", task["key"],
                  type(exc).__name__, exc)

    try:
        campaign_engine.run_tasks(todo, runner, record, jobs=jobs, address=address, on_lost=lost)
    finally:
        bar.close()
    mine = [r for r in records if r["key"] in wanted]
    return summarise(mine, alphas), mine


def merge_results(sources, out_dir: str | Path) -> tuple[int, list[str]]:
    """Join the results of campaign directories (shards run on several machines) into ``out_dir``:
    every source must have run the same settings (ValueError otherwise); a run already there is
    kept, and a key that two sources ran with different outcomes is returned in the conflicts
    (lock-step runs are deterministic: a conflict means other code or a broken machine).
    Returns (records added, conflicting keys)."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    results_path = out / "results.jsonl"
    have = {r["key"]: r for r in load_results(results_path)}
    ref = None
    for src in map(Path, sources):
        if not (src / "results.jsonl").exists():
            raise ValueError(f"--merge: {src} holds no results.jsonl")
        settings = {name: json.loads((src / name).read_text()) if (src / name).exists() else None
                    for name in ("campaign.json", "autopilot.json", "planner_overrides.json",
                                 "replan_overrides.json", "ingest_overrides.json")}
        if settings["campaign.json"] is None:
            settings["campaign.json"] = {"mode": "wallclock", "autopilot": (settings["autopilot.json"] or {}).get(
                "autopilot", "sim"), "generator": "seeded"}
        if ref is None:
            ref = (src, settings)
            if have:       # the destination's own settings must match too
                ident = settings["campaign.json"]
                _check_identity(out, list(have.values()), settings["planner_overrides.json"] or {},
                                {s_: settings[f"{s_}_overrides.json"] or {} for s_ in NODE_SECTIONS}, ident, write=False)
            for name, v in settings.items():
                if v is not None:
                    (out / name).write_text(json.dumps(v) + "\n")
        elif settings != ref[1]:
            diff = [k for k in settings if settings[k] != ref[1][k]]
            raise ValueError(f"--merge: {src} ran other settings than {ref[0]} ({', '.join(diff)}): not merged")
    added, conflicts = 0, []
    with results_path.open("a") as fh:
        for src in map(Path, sources):
            for r in load_results(src / "results.jsonl"):
                prev = have.get(r["key"])
                if prev is None:
                    have[r["key"]] = r
                    fh.write(json.dumps(r) + "\n")
                    added += 1
                elif _outcome(prev) != _outcome(r):
                    conflicts.append(r["key"])
    return added, sorted(set(conflicts))


def _outcome(r: dict) -> tuple:
    """What two runs of one task must agree on (lock-step: the digest of everything it decided)."""
    if r.get("digest"):
        return (r["digest"],)
    return (bool(r.get("error")), r.get("arrived"), r.get("collision"), r.get("groundings"), r.get("min_domain_m"))




def main(args) -> int:
    import sys
    alphas = [float(a) for a in str(args.alphas).split(",") if a.strip()]
    if not args.no_baseline and BASELINE_ALPHA not in alphas:
        alphas.append(BASELINE_ALPHA)
    templates = tuple(t.strip() for t in str(args.templates).split(",") if t.strip())
    bad = [t for t in templates if t not in enc.TEMPLATES]
    if args.sitl is not None and args.mode == "lockstep":
        log.error("bench safety: --lockstep runs our simulated autopilot in this process; --sitl needs the "
                  "wall-clock loop (--wall-clock)")
        return 2
    mode = _mode_of(args)
    args.mode = mode
    if args.speedup is None and mode == "wallclock":
        args.speedup = DEFAULT_WALL_SPEEDUP
    if bad or not alphas or any(not 0 <= a <= 1 for a in alphas) or args.encounters < 1 or \
            (args.speedup is not None and not args.speedup > 0) or (args.jobs is not None and args.jobs < 1):
        log.error("bench safety: bad arguments (templates %s, alphas %s, encounters %d, speedup %s, jobs %s)",
                  bad or "ok", alphas, args.encounters, args.speedup, args.jobs)
        return 2
    if args.generator != "seeded" and mode != "lockstep":
        log.error("bench safety: --generator %s sets the sensors' detection delay and noise: it needs --lockstep",
                  args.generator)
        return 2
    try:
        if args.latency is not None:
            if mode != "lockstep":
                raise ValueError("--latency is the lock-step loop's (the wall-clock loop measures its own)")
            lockstep.LatencyModel.parse(args.latency)
        shard = campaign_engine.parse_shard(args.shard)
    except ValueError as exc:
        log.error("bench safety: %s", exc)
        return 2
    from asv_autonomy.node.config import parse_config
    from asv_autonomy.planning.settings import PlannerSettings, parse_section_overrides
    try:
        overrides = parse_section_overrides(getattr(args, "planner_set", None), ("planner",) + NODE_SECTIONS)
        planner = overrides["planner"]
        node = {s_: overrides[s_] for s_ in NODE_SECTIONS if overrides[s_]}
        PlannerSettings.from_dict(planner)          # a bad key or value stops here, not in 600 runs
        parse_config(node, "--set")
        if mode == "lockstep" and planner.get("deadline_s") is not None:
            raise ValueError("planner.deadline_s is a wall-clock budget: the lock-step loop plans on iterations")
    except (ValueError, TypeError) as exc:
        log.error("bench safety: --set: %s", exc)
        return 2
    only = tuple(e.strip() for e in str(args.only or "").split(",") if e.strip())
    if args.repeat < 1:
        log.error("bench safety: --repeat must be >= 1, got %d", args.repeat)
        return 2
    conflicts: list[str] = []
    if args.merge:
        try:
            added, conflicts = merge_results(args.merge, args.out)
        except (ValueError, OSError) as exc:
            log.error("bench safety: %s", exc)
            return 2
        sys.stdout.write(f"merged {added} new runs from {len(args.merge)} directories into {args.out}"
                         + (f"; {len(conflicts)} run(s) had different outcomes in two sources (kept the first): "
                            + ", ".join(conflicts) if conflicts else "") + "\n")
    jobs = args.jobs
    t0 = time.monotonic()
    try:
        rows, records = run_campaign(args.encounters, alphas, out_dir=args.out, seed0=args.seed0, templates=templates,
                                     speedup=args.speedup, timeout_s=args.timeout_s, jobs=jobs,
                                     max_runs=0 if args.merge else args.max_runs, progress=not args.no_progress,
                                     record_failures=not args.no_record, planner=planner, node=node,
                                     only=only, repeat=args.repeat, sitl=args.sitl, mode=mode, latency=args.latency,
                                     generator=args.generator, address=args.address, shard=shard)
    except (ValueError, RuntimeError) as exc:
        log.error("bench safety: %s", exc)
        return 2
    wall = time.monotonic() - t0
    cmd = campaign_command(args, alphas, templates, planner, node)
    meta = {"encounters": args.encounters, "only": list(only), "repeat": args.repeat, "templates": templates,
            "speedup": args.speedup, "autopilot": "ArduPilot Rover SITL" if args.sitl is not None else "sim_bridge",
            "timeout_s": args.timeout_s, "command": cmd, "planner": planner, "mode": mode,
            "latency": (args.latency or lockstep.DEFAULT_LATENCY.describe()) if mode == "lockstep" else None,
            "generator": args.generator, **{s_: node.get(s_, {}) for s_ in NODE_SECTIONS}}
    md = markdown(rows, records, alphas, meta)
    md += "\n".join(campaign_stats.markdown_section(records, alphas, BASELINE_ALPHA)) + "\n"
    total = len(tasks_for(args.encounters, alphas, args.seed0, templates, args.speedup, args.timeout_s,
                          only=only, repeat=args.repeat, generator=args.generator))
    wall_sum = sum(r.get("wall_s") or 0 for r in records)
    md += (f"\n{len(records)} of {total} runs done; {wall_sum / 60:.1f} min of run time in total "
           f"({wall_sum / max(1, len(records)):.1f} s per run on one worker).\n")
    md += "\n".join(campaign_stats.projection_lines(records, len(alphas), jobs or campaign_engine.default_jobs())) + "\n"
    if conflicts:
        md += ("\nRuns merged from two sources with different outcomes (the first kept): "
               + ", ".join(f"`{k}`" for k in conflicts) + ".\n")
    out = Path(args.out)
    (out / "table.md").write_text(md)
    (out / "summary.json").write_text(json.dumps({"meta": {**meta, "templates": list(templates)}, "rows": rows,
                                                  "paired_with_baseline": paired_with_baseline(records, alphas),
                                                  "statistics": {f"{a:g}": campaign_stats.rates(
                                                      [r for r in records if abs(r["alpha"] - a) < 1e-9])
                                                      for a in alphas}},
                                                 indent=2, default=float) + "\n")
    figure = out / "closest_approach.png"
    space = out / "closest_approach_space.png"
    try:
        plot_campaign(records, alphas, figure)
        md += f"\n![closest approach per run]({'bench_safety.png' if args.doc else figure.name})\n"
    except Exception:     # a figure must not lose the table
        log.exception("campaign figure failed")
        figure = None
    try:
        if plot_space(records, alphas, space):
            md += (f"\n![closest approach over the encounter space]"
                   f"({Path(args.doc).stem + '_space.png' if args.doc else space.name})\n")
        else:
            space = None
    except Exception:
        log.exception("campaign space figure failed")
        space = None
    (out / "table.md").write_text(md)
    if args.doc:
        Path(args.doc).parent.mkdir(parents=True, exist_ok=True)
        Path(args.doc).write_text(md)
        if figure is not None:
            shutil.copyfile(figure, Path(args.doc).with_name("bench_safety.png"))
        if space is not None:
            shutil.copyfile(space, Path(args.doc).with_name(Path(args.doc).stem + "_space.png"))
    where = campaign_engine.describe(args.address, jobs) if (args.address or (jobs or 2) > 1) else "this process"
    sys.stdout.write(md + f"\nthis invocation: {wall:.0f} s on {where}; results in {out}/\n")   # CLI output
    risk_aware_ok = all(r["collisions"] == 0 and r["groundings"] == 0 and r["errors"] == 0
                        for r in rows if r["alpha"] != BASELINE_ALPHA)
    return 0 if risk_aware_ok else 1


SPACE_AXES = (("geometry", "cpa0_m", "CPA if nobody manoeuvred [m]"),
              ("geometry", "relative_course_deg", "target course relative to own [deg]"),
              ("geometry", "target_speed_mps", "target speed [m/s]"),
              ("sensors", "detect_after_s", "target first reported after [s]"),
              ("sensors", "radar_position_sigma_m", "radar position noise (1 sigma) [m]"))


def plot_space(records: list[dict], alphas, path: Path, safety_radius_m: float = 5.0) -> bool:
    """Where in the encounter space the closest approaches lie: each run's domain distance against
    each parameter of its encounter (lock-step records carry them), one colour per alpha, the
    templates pooled.  False (no figure) when no record has the parameters."""
    from asv_autonomy_tools.experiments.figures import plt
    ok = [r for r in records if not r.get("error") and r.get("min_domain_m") is not None and r.get("geometry")]
    axes_used = [(g, k, lab) for g, k, lab in SPACE_AXES if any(k in (r.get(g) or {}) for r in ok)]
    if not ok or not axes_used:
        return False
    colors = ["#1f77b4", "#2ca02c", "#d62728", "#9467bd", "#8c564b"]
    ncol = 3
    nrow = -(-(len(axes_used) + 1) // ncol)
    fig, axes = plt.subplots(nrow, ncol, figsize=(5.0 * ncol, 4.0 * nrow), sharey=True, squeeze=False)
    flat = [ax for row in axes for ax in row]
    for ax, (group, key, label) in zip(flat, axes_used):
        for c, a in enumerate(alphas):
            pts = [((r.get(group) or {}).get(key), r["min_domain_m"]) for r in ok if abs(r["alpha"] - a) < 1e-9]
            pts = [p for p in pts if p[0] is not None]
            if pts:
                x, y = zip(*pts)
                ax.scatter(x, y, s=7, alpha=0.55, color=colors[c % len(colors)],
                           label="alpha 1 (baseline)" if a == BASELINE_ALPHA else f"alpha {a:g}")
        ax.axhline(safety_radius_m, color="#d62728", lw=1, ls="--")
        ax.set_xlabel(label)
        ax.grid(alpha=0.3)
    # the last panel: per template, the closest approach of each run
    ax = flat[len(axes_used)]
    templates = sorted({r["template"] for r in ok})
    for c, a in enumerate(alphas):
        pts = [(templates.index(r["template"]) + (c - (len(alphas) - 1) / 2) * 0.22, r["min_domain_m"])
               for r in ok if abs(r["alpha"] - a) < 1e-9]
        if pts:
            x, y = zip(*pts)
            ax.scatter(x, y, s=7, alpha=0.55, color=colors[c % len(colors)],
                       label="alpha 1 (baseline)" if a == BASELINE_ALPHA else f"alpha {a:g}")
    ax.axhline(safety_radius_m, color="#d62728", lw=1, ls="--")
    ax.set_xticks(range(len(templates)), templates, rotation=30, fontsize=8)
    ax.grid(alpha=0.3)
    ax.legend(loc="upper right", fontsize=8)
    for extra in flat[len(axes_used) + 1:]:
        extra.set_visible(False)
    for row in axes:
        row[0].set_ylabel("closest approach [m]\n(centre distance - target hull radius)")
    fig.suptitle(f"bench safety: closest approach over the encounter space ({len(ok)} runs; dashed: own safety radius)")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return True
