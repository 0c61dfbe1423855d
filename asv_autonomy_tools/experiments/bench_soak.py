"""`asv-autonomy bench soak --minutes M`: the demo loop, continuously, with traffic.

The closed loop of `asv-autonomy demo` (simulated autopilot over signed-capable
MAVLink 2 and traffic on Zenoh in a simulator process, the node with the real
planner in this process), on :func:`encounters.soak_scenario`: the own ship shuttles
between two goals through three shuttling targets, for M minutes of wall time.

Every ``--window-s`` (default 60 s) one row: RSS of the node process and of the
simulator process, plans adopted and planning time (median / p95 / max) in the
window, legs completed, messages received/rejected, alarms.  At the end the drift:
RSS slope after the first window (MB/min) and the planning-time median of the last
window over the first.  Written as JSON with ``--out``.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

from sim_bridge.process import start_sim_process, stop_process

log = logging.getLogger(__name__)


def configure_parser(p: argparse.ArgumentParser) -> None:
    p.add_argument("--minutes", type=float, default=10.0, help="wall minutes to run (default 10)")
    p.add_argument("--window-s", type=float, default=60.0, help="report window in wall seconds (default 60)")
    p.add_argument("--speedup", type=float, default=4.0, help="simulation speed-up (default 4)")
    p.add_argument("--alpha", type=float, default=0.5)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default=None, help="write the rows and drift as JSON here")
    p.add_argument("--no-progress", action="store_true")


def rss_mb(pid: int | str = "self") -> float | None:
    """Resident set size from /proc (Linux); None where unavailable."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    except (OSError, ValueError):
        return None
    return None


class _TimedPlanner:
    """Wraps the core planner to record every planning time (the replanner keeps only a tail)."""

    def __init__(self, planner):
        self.planner = planner
        self.lock = threading.Lock()
        self.times_s: list[float] = []

    def __call__(self, *args, **kw):
        t0 = time.perf_counter()
        try:
            return self.planner(*args, **kw)
        finally:
            with self.lock:
                self.times_s.append(time.perf_counter() - t0)

    def take(self) -> list[float]:
        with self.lock:
            out, self.times_s = self.times_s, []
        return out


def _start_sim(scenario_path: Path, tmp: Path, vessel_id: str, zport: int, mport: int, epoch: float,
               speedup: float, seed: int) -> subprocess.Popen:
    return start_sim_process([str(scenario_path), "--vessel-id", vessel_id, "--speedup", repr(speedup),
                              "--clock-epoch", repr(epoch), "--zenoh-mode", "client",
                              "--zenoh-connect", f"tcp/127.0.0.1:{zport}", "--port", str(mport),
                              "--ekf-delay-s", "3.0", "--wp-radius", "1.5", "--seed", str(seed)],
                             tmp / "sim_ready.json", tmp / "sim.log")


def _q(xs, q):
    return round(float(np.percentile(xs, q)) * 1e3, 1) if xs else None


def run_soak(minutes: float, *, window_s: float = 60.0, speedup: float = 4.0, alpha: float = 0.5, seed: int = 0,
             progress=None) -> dict:
    """Run the loop; returns {"rows": [...], "drift": {...}, ...}.  ``progress(row)`` per window."""
    from asv_autonomy.mavlink.mission import chart_segment_checker
    from asv_autonomy.node.app import Node, pipeline_core
    from asv_autonomy.node.config import parse_config
    from asv_autonomy.node.mavlink_commander import create
    from asv_autonomy.interfaces.zenoh_util import free_port
    from asv_autonomy.scenario import load_scenario
    from asv_autonomy_tools.experiments import encounters as enc

    if not (minutes > 0 and window_s > 0 and speedup > 0):
        raise ValueError("minutes, window_s and speedup must be > 0")
    vid = "soak"
    with tempfile.TemporaryDirectory(prefix="asv-soak-") as td:
        tmp = Path(td)
        scenario_path = enc.write_scenario(enc.soak_scenario(seed), tmp / "soak.toml")
        sc = load_scenario(scenario_path)
        zport, mport = free_port(), free_port()
        cfg = parse_config({
            "node": {"vessel_id": vid, "scenario": str(scenario_path), "time_source": "messages",
                     "time_rate": float(speedup)},
            "zenoh": {"mode": "peer", "listen": [f"tcp/127.0.0.1:{zport}"], "lease_ms": 2000},
            "replan": {"seed": seed, "max_result_age_s": max(1.5, 0.4 * speedup)},
            "publish": {"risk_map": True},
            "planner": {**sc.planner, "alpha": float(alpha), "time_budget_s": 0.15},
            "mavlink": {"url": f"tcp:127.0.0.1:{mport}", "allow_arm": True, "allow_auto": True},
        }, "soak")
        core = pipeline_core(cfg)
        timed = _TimedPlanner(core.planner)
        core.planner = timed
        vehicle = create(cfg.mavlink, sc.datum,
                         segment_ok=chart_segment_checker(sc.chart, max(0.5, sc.limits.land_clearance_m - 0.5)))
        node = Node(cfg, scenario=sc, vehicle=vehicle, core=core)
        ends = [(sc.goal.east_m, sc.goal.north_m), (sc.start.east_m, sc.start.north_m)]
        rows: list[dict] = []
        legs = 0
        alarms = 0
        sim = None
        t0 = time.monotonic()
        try:
            node.start()
            sim = _start_sim(scenario_path, tmp, vid, zport, mport, time.time(), float(speedup), seed)
            next_row = t0 + window_s
            end = t0 + 60.0 * minutes + 0.25       # so the last full window is reported
            last_state = None
            prev = {"runs": 0, "received": 0, "rejected": 0}
            while time.monotonic() < end:
                state = node.replanner.state
                if state == "goal_reached" and last_state != "goal_reached":
                    legs += 1
                    e, n = ends[legs % 2]
                    why = node.world.set_route(f"leg-{legs}", [(e, n)])
                    if why is not None:
                        raise RuntimeError(f"soak: next leg rejected: {why}")
                    node.replanner.poke()
                if state == "alarm" and last_state != "alarm":
                    alarms += 1
                last_state = state
                if sim.poll() is not None:
                    raise RuntimeError("the simulator exited early")
                now = time.monotonic()
                if now >= next_row:
                    ts = timed.take()
                    with node._count_lock:
                        rec, rej = sum(node.received.values()), sum(node.rejected.values())
                    row = {"t_min": round((now - t0) / 60.0, 3), "node_rss_mb": rss_mb(),
                           "sim_rss_mb": rss_mb(sim.pid), "plans": len(ts), "plan_ms_p50": _q(ts, 50),
                           "plan_ms_p95": _q(ts, 95), "plan_ms_max": _q(ts, 100), "legs": legs,
                           "received": rec - prev["received"], "rejected": rej - prev["rejected"],
                           "alarms": alarms, "tracks": len(node.store), "state": state}
                    prev = {"runs": 0, "received": rec, "rejected": rej}
                    rows.append(row)
                    if progress is not None:
                        progress(row)
                    next_row += window_s
                time.sleep(0.05)
        finally:
            node.stop()
            if sim is not None:
                stop_process(sim)
    return {"minutes": minutes, "window_s": window_s, "speedup": speedup, "alpha": alpha, "rows": rows,
            "legs": legs, "alarms": alarms, "drift": drift(rows)}


def drift(rows: list[dict]) -> dict:
    """RSS slope (MB/min) after the first window, and planning-time median ratio last/first."""
    out: dict = {"node_rss_mb_per_min": None, "sim_rss_mb_per_min": None, "plan_p50_last_over_first": None,
                 "node_rss_growth_mb": None}
    use = rows[1:] if len(rows) >= 3 else rows
    for key, name in (("node_rss_mb", "node_rss_mb_per_min"), ("sim_rss_mb", "sim_rss_mb_per_min")):
        pts = [(r["t_min"], r[key]) for r in use if r.get(key) is not None]
        if len(pts) >= 2:
            t, v = np.array(pts).T
            out[name] = round(float(np.polyfit(t, v, 1)[0]), 3)
    vals = [r["node_rss_mb"] for r in use if r.get("node_rss_mb") is not None]
    if vals:
        out["node_rss_growth_mb"] = round(vals[-1] - vals[0], 2)
    p = [r["plan_ms_p50"] for r in rows if r.get("plan_ms_p50")]
    if len(p) >= 2:
        out["plan_p50_last_over_first"] = round(p[-1] / p[0], 3)
    return out


def format_rows(result: dict) -> str:
    f = lambda x, d=1: "-" if x is None or (isinstance(x, float) and not math.isfinite(x)) else f"{x:.{d}f}"
    lines = ["| t (min) | node RSS (MB) | sim RSS (MB) | plans | plan ms p50 / p95 / max | legs | received | rejected | alarms |",
             "|---|---|---|---|---|---|---|---|---|"]
    for r in result["rows"]:
        lines.append(f"| {f(r['t_min'], 2)} | {f(r['node_rss_mb'])} | {f(r['sim_rss_mb'])} | {r['plans']} "
                     f"| {f(r['plan_ms_p50'])} / {f(r['plan_ms_p95'])} / {f(r['plan_ms_max'])} | {r['legs']} "
                     f"| {r['received']} | {r['rejected']} | {r['alarms']} |")
    d = result["drift"]
    lines.append(f"\ndrift: node RSS {f(d['node_rss_mb_per_min'], 2)} MB/min (growth {f(d['node_rss_growth_mb'], 1)} MB "
                 f"after the first window), simulator RSS {f(d['sim_rss_mb_per_min'], 2)} MB/min, "
                 f"planning-time median last/first window {f(d['plan_p50_last_over_first'], 2)}")
    return "\n".join(lines)


def main(args) -> int:
    def show(row):
        if not args.no_progress:
            sys.stderr.write(f"soak t={row['t_min']:.1f} min  node RSS {row['node_rss_mb'] or 0:.0f} MB  "
                             f"plans {row['plans']}  p50 {row['plan_ms_p50']} ms  legs {row['legs']}\n")
    try:
        result = run_soak(args.minutes, window_s=args.window_s, speedup=args.speedup, alpha=args.alpha,
                          seed=args.seed, progress=show)
    except (ValueError, RuntimeError, OSError) as exc:
        log.error("bench soak: %s", exc)
        return 2
    sys.stdout.write(format_rows(result) + "\n")     # CLI output
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(json.dumps(result, indent=2) + "\n")
    return 0 if result["rows"] else 1
