"""`asv-autonomy bench node`: end-to-end replanning latency and ingest throughput.

Processes (all on 127.0.0.1, Zenoh scouting and gossip off):

* the node: ``python -m asv_autonomy run --config <tmp>`` with the real planner,
  listening (it is the hub);
* this process (a client): publishes own-ship state and N background targets,
  injects the invalidating events and receives the plans, like a monitor;
* a flood worker process (a client) for the throughput phase.

Latency event: a stationary radar target is put on the plan currently served,
half-way along it.  Latency = time from just before that Zenoh put to the
receipt here of the first plan whose snapshot is no older than the put (i.e. a
plan made with the new target in view).  Timing is one clock (this process).

Throughput: the flood worker publishes track messages at a target rate for a
few seconds; the node's status counters give what it ingested.  "No queue
growth" is checked by how long the node keeps counting after the flood stops
(drain time) and by its plan latency staying bounded.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import os
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from collections import Counter
from pathlib import Path

import numpy as np

from asv_autonomy.interfaces import keys, wire
from asv_autonomy.interfaces.zenoh_util import free_port, loopback_config, open_session
from sim_bridge.process import stop_process

log = logging.getLogger(__name__)
VID = "benchboat"


def configure_parser(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--events", type=int, default=100, help="invalidating events (>= 100 for the figure)")
    parser.add_argument("--targets", type=int, default=20, help="background targets tracked by the node")
    parser.add_argument("--flood-rate", type=float, default=6000.0, help="track messages/s in the throughput phase")
    parser.add_argument("--flood-seconds", type=float, default=5.0)
    parser.add_argument("--time-budget", type=float, default=0.05, help="planner time_budget_s")
    parser.add_argument("--refine-iterations", type=int, default=150, help="planner refine_iterations")
    parser.add_argument("--executor", choices=("thread", "process"), default="thread",
                        help="where the node plans: a worker thread or a child process")
    parser.add_argument("--scenario", default="harbour")
    parser.add_argument("--out", default=None, help="write results JSON here")
    parser.add_argument("--seed", type=int, default=1)
    g = parser.add_argument_group("real AIS traffic (--nmea FILE)", description=(
        "Replay NMEA lines (e.g. public captures moved around the own ship: python -m "
        "asv_autonomy_tools.experiments.nmea_replay) on the node's raw ais/nmea key, the way a feed bridge "
        "does (batches, congestion control BLOCK): an ingest burst, then a cruise along the served "
        "plans with the traffic replayed at a steady rate. Reports planning time, plans discarded "
        "for age, ingest rate and loss (every line sent against the node's line count) and the "
        "node's CPU while cruising."))
    g.add_argument("--nmea", default=None, metavar="FILE", help="NMEA replay file: run the traffic bench instead")
    g.add_argument("--nmea-rate", type=float, default=6000.0, help="lines/s in the ingest burst")
    g.add_argument("--nmea-passes", type=int, default=3, help="times the file is sent in the ingest burst")
    g.add_argument("--nmea-batch", type=int, default=50, help="lines per Zenoh sample")
    g.add_argument("--cruise-rate", type=float, default=500.0, help="lines/s while cruising")
    g.add_argument("--cruise-seconds", type=float, default=40.0, help="length of the cruise")
    g.add_argument("--no-relevance", action="store_true", help="pass every track to the planner (the old way)")
    g.add_argument("--set-ingest", action="append", default=[], metavar="KEY=VALUE",
                   help="an [ingest] setting of the node, e.g. relevance_max_targets=30 (repeatable)")


# --------------------------------------------------------------------------- flood worker (separate process)
def flood_worker(port: int, vessel_id: str, rate_hz: float, seconds: float, lat: float, lon: float) -> None:
    """Publish radar track messages for 50 ids at ``rate_hz`` total (pre-encoded, stamped now)."""
    with open_session(loopback_config("client", connect=[f"tcp/127.0.0.1:{port}"])) as s:
        ids = [f"flood{i}" for i in range(50)]
        pubs = [s.declare_publisher(keys.radar_track(vessel_id, i)) for i in ids]
        sys.stdout.write("READY\n")
        sys.stdout.flush()
        sys.stdin.readline()           # go
        t0 = time.time()
        sent = 0
        msgs = {}
        while True:
            now = time.time()
            el = now - t0
            if el >= seconds:
                break
            due = int(el * rate_hz)
            while sent < due:
                k = sent % len(ids)
                if k == 0 or k not in msgs:
                    for j, tid in enumerate(ids):   # re-stamp each round; far outside the basin
                        msgs[j] = wire.encode_radar_track(wire.RadarTrackMsg(
                            vessel_id, now, tid, lat + 0.02 + 1e-4 * j, lon + 0.02, 90.0, 0.0))
                pubs[k].put(msgs[k])
                sent += 1
            time.sleep(0.0005)
        sys.stdout.write(json.dumps({"sent": sent, "seconds": time.time() - t0}) + "\n")
        sys.stdout.flush()


# --------------------------------------------------------------------------- the bench
class _Monitor:
    def __init__(self, session):
        self.lock = threading.Lock()
        self.plans: list[tuple[float, dict]] = []     # (receipt time.time(), plan)
        self.status: dict | None = None
        self.status_t = 0.0
        self.cond = threading.Condition(self.lock)
        session.declare_subscriber(keys.plan(VID), self._on_plan)
        session.declare_subscriber(keys.status(VID), self._on_status)

    def _on_plan(self, smp):
        t = time.time()
        p = json.loads(smp.payload.to_bytes())
        with self.cond:
            self.plans.append((t, p))
            self.cond.notify_all()

    def _on_status(self, smp):
        st = json.loads(smp.payload.to_bytes())
        with self.cond:
            self.status, self.status_t = st, time.time()
            self.cond.notify_all()


def _write_config(path: Path, port: int, scenario: str, time_budget_s: float, refine_iterations: int,
                  executor: str = "thread", ingest_extra: str = "") -> None:
    path.write_text(f"""
[node]
vessel_id = "{VID}"
scenario = "{scenario}"
[zenoh]
listen = ["tcp/127.0.0.1:{port}"]
lease_ms = 2000
[ingest]
radar_timeout_s = 30.0
{ingest_extra}
[replan]
period_s = 1.0
check_period_s = 0.1
max_result_age_s = 1.5
executor = "{executor}"
[replan.urgent_planner]
time_budget_s = 0.04
refine_iterations = 100
schedule_passes = 0
[publish]
status_period_s = 0.25
risk_map = false
[planner]
time_budget_s = {time_budget_s}
refine_iterations = {refine_iterations}
""")


def _event(mon: _Monitor, blocker, sc, rng) -> tuple[float, str] | None:
    """Put the blocker half-way along the served plan; (latency_s, trigger) of the first
    plan made from a snapshot that includes it, or None after 3 s."""
    with mon.lock:
        _, cur = mon.plans[-1]
        n_before = len(mon.plans)
    tr = cur["trajectory"]
    j = int(len(tr["lat_deg"]) * rng.uniform(0.35, 0.65))
    t0 = time.time()
    blocker.put(wire.encode_radar_track(wire.RadarTrackMsg(VID, t0, "blocker", tr["lat_deg"][j], tr["lon_deg"][j],
                                                           0.0, 0.0)))

    def arrived():
        for t, p in mon.plans[n_before:]:
            if p["snapshot_utc_s"] >= t0 - 1e-3:
                return t, p
        return None
    with mon.cond:
        got = mon.cond.wait_for(arrived, timeout=3.0)
    return None if not got else (got[0] - t0, got[1]["trigger"])


def _pct(xs, q):
    return float(np.percentile(xs, q)) if xs else float("nan")


def run_bench(args) -> dict:
    from asv_autonomy.scenario import load_scenario
    sc = load_scenario(args.scenario)
    rng = np.random.default_rng(args.seed)
    port = free_port()
    tmp = Path(tempfile.mkdtemp(prefix="bench_node_"))
    cfg = tmp / "node.toml"
    _write_config(cfg, port, args.scenario, args.time_budget, args.refine_iterations, args.executor)
    env = dict(os.environ)
    node = subprocess.Popen([sys.executable, "-m", "asv_autonomy", "run", "--config", str(cfg)],
                            stdout=subprocess.DEVNULL, stderr=open(tmp / "node.log", "w"), env=env)
    flood = None
    stop = threading.Event()
    ok_run = False
    result: dict = {"scenario": args.scenario, "targets": args.targets, "events_requested": args.events,
                    "time_budget_s": args.time_budget, "refine_iterations": args.refine_iterations,
                    "executor": args.executor}
    try:
        with open_session(loopback_config("client", connect=[f"tcp/127.0.0.1:{port}"],
                                          extra={"connect/timeout_ms": 30000})) as s:
            mon = _Monitor(s)
            own_pub = s.declare_publisher(keys.ownship_state(VID))
            b = sc.chart.bounds
            own_lat, own_lon = sc.datum.to_wgs84(sc.start.east_m, sc.start.north_m)
            # background targets: outside the basin, moving along its edges (tracked, never in the way)
            bg = []
            for i in range(args.targets):
                side = i % 4
                f = (i // 4 + 0.5) / max(1, math.ceil(args.targets / 4))
                e = b.east_min_m + f * b.width_m if side < 2 else (b.east_min_m - 60 if side == 2 else b.east_max_m + 60)
                n = (b.north_min_m - 60 if side == 0 else b.north_max_m + 60) if side < 2 else b.north_min_m + f * b.height_m
                course = 90.0 if side < 2 else 0.0
                bg.append((257100000 + i, e, n, course))
            ais_pubs = {m: s.declare_publisher(keys.ais_track(VID, m)) for m, *_ in bg}
            t_start = time.time()

            def feed():
                k = 0
                while not stop.is_set():
                    now = time.time()
                    own_pub.put(wire.encode_ownship_state(wire.OwnShipStateMsg(
                        VID, now, own_lat, own_lon, math.degrees(sc.start.heading_rad) % 360, 0.0)))
                    if k % 5 == 0:
                        for m, e, n, course in bg:
                            de = 0.3 * (now - t_start) if course == 90.0 else 0.0
                            dn = 0.3 * (now - t_start) if course == 0.0 else 0.0
                            la, lo = sc.datum.to_wgs84(e + de, n + dn)
                            ais_pubs[m].put(wire.encode_ais_track(wire.AisTrackMsg(VID, now, m, la, lo, course, 0.3)))
                    k += 1
                    stop.wait(0.1)
            feeder = threading.Thread(target=feed, daemon=True)
            feeder.start()
            blocker = s.declare_publisher(keys.radar_track(VID, "blocker"))

            # ---- wait for the first plan (includes node start-up and JIT warm-up)
            with mon.cond:
                ok = mon.cond.wait_for(lambda: mon.plans, timeout=90)
            if not ok:
                raise RuntimeError(f"no first plan from the node; see {tmp / 'node.log'}")
            time.sleep(1.0)

            # ---- latency events
            lat_s, misses, triggers = [], 0, {}
            for ev in range(args.events):
                r = _event(mon, blocker, sc, rng)
                if r is None:
                    misses += 1
                else:
                    lat_s.append(r[0])
                    triggers[r[1]] = triggers.get(r[1], 0) + 1
                # keep the blocker alive (radar timeout) but let the next event move it
                time.sleep(0.25 + 0.1 * rng.random())
            with mon.lock:
                st = mon.status or {}
            result["latency"] = {
                "events": len(lat_s), "missed": misses,
                "median_ms": 1e3 * _pct(lat_s, 50), "p95_ms": 1e3 * _pct(lat_s, 95),
                "max_ms": 1e3 * max(lat_s) if lat_s else float("nan"), "triggers": triggers,
                "planner_mean_ms": 1e3 * (st.get("planner", {}).get("mean_time_s") or float("nan")),
                "planner_max_ms": 1e3 * (st.get("planner", {}).get("max_time_s") or float("nan")),
            }

            # ---- throughput
            flood = subprocess.Popen([sys.executable, "-m", "asv_autonomy_tools.experiments.bench_node", "--flood-worker",
                                      str(port), VID, str(args.flood_rate), str(args.flood_seconds),
                                      repr(own_lat), repr(own_lon)],
                                     stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
            if flood.stdout.readline().strip() != "READY":
                raise RuntimeError("flood worker did not start")
            time.sleep(0.5)

            def radar_count():
                with mon.lock:
                    return (mon.status or {}).get("received", {}).get("radar", 0), mon.status_t
            c0, _ = radar_count()
            flood.stdin.write("go\n")
            flood.stdin.flush()
            t_go = time.time()
            # latency while the flood runs: keep injecting events
            flood_lat, flood_miss = [], 0
            time.sleep(0.3)
            while time.time() < t_go + args.flood_seconds - 0.4:
                r = _event(mon, blocker, sc, rng)
                if r is None:
                    flood_miss += 1
                else:
                    flood_lat.append(r[0])
                time.sleep(0.1)
            report = json.loads(flood.stdout.readline())
            t_end = time.time()
            flood.wait(10)
            # drain: when does the node's counter stop moving after the flood ends?
            last_c, last_change = radar_count()[0], time.time()
            while time.time() - t_end < 5.0:
                time.sleep(0.05)
                c, _ = radar_count()
                if c != last_c:
                    last_c, last_change = c, time.time()
                elif time.time() - last_change > 1.0:
                    break
            c1 = last_c
            ingested = c1 - c0
            result["throughput"] = {
                "sent": report["sent"], "publish_seconds": report["seconds"],
                "offered_msgs_per_s": report["sent"] / report["seconds"],
                "ingested": ingested, "ingested_msgs_per_s": ingested / report["seconds"],
                "loss_fraction": max(0.0, 1.0 - ingested / max(1, report["sent"])),
                "drain_s": max(0.0, last_change - t_end),
                "flood_events": len(flood_lat), "flood_missed": flood_miss,
                "flood_latency_median_ms": 1e3 * _pct(flood_lat, 50),
                "flood_latency_p95_ms": 1e3 * _pct(flood_lat, 95),
            }
            with mon.lock:
                result["node_status"] = {k: (mon.status or {}).get(k) for k in ("state", "rejected", "planner", "tracks")}
            stop.set()
            feeder.join(2)
        ok_run = True
    finally:
        stop.set()
        if flood is not None and flood.poll() is None:
            flood.kill()
            flood.wait(5)
        stop_process(node)
        if ok_run:
            shutil.rmtree(tmp, ignore_errors=True)     # keep node.log only when something failed
    return result


def _write_result(res: dict, out: str | None) -> None:
    if out:
        Path(out).parent.mkdir(parents=True, exist_ok=True)
        Path(out).write_text(json.dumps(res, indent=2, default=float) + "\n")


def main(args) -> int:
    if args.nmea:
        return nmea_main(args)
    res = run_bench(args)
    _write_result(res, args.out)
    lat, thr = res["latency"], res["throughput"]
    sys.stdout.write(
        f"replan latency (message -> plan at monitor), {lat['events']} events, {res['targets']} targets: "
        f"median {lat['median_ms']:.0f} ms, p95 {lat['p95_ms']:.0f} ms, max {lat['max_ms']:.0f} ms, "
        f"missed {lat['missed']}\n"
        f"ingest: offered {thr['offered_msgs_per_s']:.0f} msg/s, ingested {thr['ingested_msgs_per_s']:.0f} msg/s, "
        f"loss {100 * thr['loss_fraction']:.1f} %, drain {thr['drain_s']:.2f} s, "
        f"replan latency during the flood: median {thr['flood_latency_median_ms']:.0f} ms, "
        f"p95 {thr['flood_latency_p95_ms']:.0f} ms over {thr['flood_events']} events\n")
    return 0


# --------------------------------------------------------------------------- real AIS traffic
def _proc_cpu_s(pid: int) -> float:
    """User + system CPU seconds of a process (Linux /proc)."""
    f = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(f[11]) + int(f[12])) / os.sysconf("SC_CLK_TCK")


def _children_cpu_s(pid: int) -> float:
    """CPU seconds of a process's live children (the planner process of ``--executor process``)."""
    total = 0.0
    for task in Path(f"/proc/{pid}/task").iterdir():
        try:
            kids = (task / "children").read_text().split()
        except OSError:
            continue
        for k in kids:
            try:
                total += _proc_cpu_s(int(k))
            except OSError:
                pass
    return total


class _NmeaPublisher:
    """The replay's lines onto the raw key in batches at a rate (a bridge's behaviour)."""

    def __init__(self, session, lines: list[bytes], batch: int):
        import zenoh
        self.pub = session.declare_publisher(keys.ais_nmea(VID), encoding=zenoh.Encoding("text/plain"),
                                             congestion_control=zenoh.CongestionControl.BLOCK)
        self.lines = lines
        self.batch = max(1, batch)
        self.sent = 0

    def send(self, rate_hz: float, passes: float, stop: threading.Event | None = None) -> tuple[int, float]:
        """Send ``passes`` times the file at ``rate_hz`` lines/s; (lines sent, seconds)."""
        total = int(len(self.lines) * passes)
        t0 = time.monotonic()
        i = 0
        while i < total and not (stop is not None and stop.is_set()):
            due = t0 + i / rate_hz
            wait = due - time.monotonic()
            if wait > 0:
                time.sleep(wait)
            k = min(self.batch, total - i)
            chunk = [self.lines[(i + j) % len(self.lines)] for j in range(k)]
            self.pub.put(b"\n".join(chunk))
            i += k
        self.sent += i
        return i, time.monotonic() - t0


def _plan_position(plan: dict, now_utc: float):
    """(lat, lon, heading_deg, speed_mps) on a plan's trajectory at a time (its end after it)."""
    tr = plan["trajectory"]
    t = tr["t_utc_s"]
    if not t:
        return None
    j = int(np.searchsorted(t, now_utc))
    if j <= 0:
        j = 1 if len(t) > 1 else 0
    if j >= len(t):
        return tr["lat_deg"][-1], tr["lon_deg"][-1], tr["heading_deg"][-1], 0.0
    f = (now_utc - t[j - 1]) / max(1e-9, t[j] - t[j - 1])
    lat = tr["lat_deg"][j - 1] + f * (tr["lat_deg"][j] - tr["lat_deg"][j - 1])
    lon = tr["lon_deg"][j - 1] + f * (tr["lon_deg"][j] - tr["lon_deg"][j - 1])
    return lat, lon, tr["heading_deg"][j], tr["speed_mps"][j]


def run_nmea_bench(args) -> dict:
    from asv_autonomy.scenario import load_scenario
    from asv_autonomy_tools.experiments.nmea_replay import vessels_within
    sc = load_scenario(args.scenario)
    # the lines a receiver sends (blank ones would vanish at the end of a batch, as at a bridge)
    lines = [ln for ln in Path(args.nmea).read_bytes().splitlines() if ln.strip()]
    if not lines:
        raise RuntimeError(f"{args.nmea}: no lines")
    own_lat, own_lon = sc.datum.to_wgs84(sc.start.east_m, sc.start.north_m)
    port = free_port()
    tmp = Path(tempfile.mkdtemp(prefix="bench_node_nmea_"))
    cfg = tmp / "node.toml"
    extra = ["relevance = false"] if args.no_relevance else []
    extra += [kv.strip() for kv in args.set_ingest]
    _write_config(cfg, port, args.scenario, args.time_budget, args.refine_iterations, args.executor,
                  ingest_extra="\n".join(extra))
    node = subprocess.Popen([sys.executable, "-m", "asv_autonomy", "-v", "run", "--config", str(cfg)],
                            stdout=subprocess.DEVNULL, stderr=open(tmp / "node.log", "w"), env=dict(os.environ))
    stop = threading.Event()
    follow = threading.Event()
    result: dict = {"file": str(args.nmea), "lines_in_file": len(lines), "scenario": args.scenario,
                    "time_budget_s": args.time_budget, "executor": args.executor,
                    "relevance": not args.no_relevance, "ingest_settings": extra,
                    **vessels_within(lines, own_lat, own_lon)}
    ok_run = False
    try:
        with open_session(loopback_config("client", connect=[f"tcp/127.0.0.1:{port}"],
                                          extra={"connect/timeout_ms": 30000})) as s:
            mon = _Monitor(s)
            own_pub = s.declare_publisher(keys.ownship_state(VID))
            nmea = _NmeaPublisher(s, lines, args.nmea_batch)

            def feed_own():
                while not stop.is_set():
                    now = time.time()
                    st = (own_lat, own_lon, math.degrees(sc.start.heading_rad) % 360, 0.0)
                    if follow.is_set():
                        with mon.lock:
                            plan = mon.plans[-1][1] if mon.plans else None
                        p = _plan_position(plan, now) if plan else None
                        if p is not None:
                            st = p
                    own_pub.put(wire.encode_ownship_state(wire.OwnShipStateMsg(
                        VID, now, float(st[0]), float(st[1]), float(st[2]) % 360.0, max(0.0, float(st[3])))))
                    stop.wait(0.1)
            feeder = threading.Thread(target=feed_own, daemon=True)
            feeder.start()

            def status():
                with mon.lock:
                    return dict(mon.status or {}), mon.status_t

            # ---- warm-up: the traffic once at a receiver's pace, and the first plan
            with mon.cond:
                mon.cond.wait_for(lambda: mon.status is not None, timeout=90)
            nmea.send(1000.0, 1.0)
            with mon.cond:
                if not mon.cond.wait_for(lambda: mon.plans, timeout=90):
                    raise RuntimeError(f"no first plan from the node; see {tmp / 'node.log'}")

            def nmea_lines():
                return (status()[0].get("nmea") or {}).get("lines", 0)

            def settle(timeout_s=10.0):
                """Wait until the node's line count stops moving; (count, when it last moved)."""
                last, last_change = nmea_lines(), time.time()
                t_end = time.time() + timeout_s
                while time.time() < t_end:
                    time.sleep(0.05)
                    c = nmea_lines()
                    if c != last:
                        last, last_change = c, time.time()
                    elif time.time() - last_change > 1.0:
                        break
                return last, last_change
            c0, _ = settle()
            base_sent = nmea.sent
            # ---- ingest burst
            sent, secs = nmea.send(args.nmea_rate, args.nmea_passes)
            t_end = time.time()
            c1, last_change = settle()
            got = c1 - c0
            st = status()[0]
            result["ingest"] = {
                "lines_sent": sent, "seconds": round(secs, 3), "offered_lines_per_s": round(sent / secs, 1),
                "lines_counted": got, "ingested_lines_per_s": round(got / secs, 1),
                "loss_fraction": max(0.0, 1.0 - got / max(1, sent)), "drain_s": round(max(0.0, last_change - t_end), 3),
                "all_lines_sent_so_far": nmea.sent, "node_lines_total": c1, "node_lines_before_bench": c0 - base_sent}
            result["nmea_status_after_ingest"] = st.get("nmea")
            # ---- cruise along the served plans, the traffic replayed at a steady rate
            follow.set()
            with mon.lock:
                n_plans0 = len(mon.plans)
            planner0 = status()[0].get("planner", {})
            cpu0, wall0 = _proc_cpu_s(node.pid), time.monotonic()
            child0 = _children_cpu_s(node.pid)
            cruise_stop = threading.Event()
            t_cr = threading.Thread(target=lambda: nmea.send(args.cruise_rate, 1e9, cruise_stop), daemon=True)
            t_cr.start()
            traffic = []
            t_stop = time.monotonic() + args.cruise_seconds
            while time.monotonic() < t_stop:
                time.sleep(1.0)
                tr = status()[0].get("traffic")
                if tr:
                    traffic.append(tr)
            cpu1, wall1 = _proc_cpu_s(node.pid), time.monotonic()
            child1 = _children_cpu_s(node.pid)
            cruise_stop.set()
            t_cr.join(5)
            with mon.lock:
                plans = [p for _, p in mon.plans[n_plans0:]]
            st = status()[0]
            pl = st.get("planner", {})
            times = [p["planning_time_s"] for p in plans]
            # the replanner's own clock, request to result (with a child process: the pipe too),
            # mean over the cruise's runs from the status's running mean
            runs0, runs1 = planner0.get("runs", 0), pl.get("runs", 0)
            req_mean = ((pl["mean_time_s"] * runs1 - (planner0.get("mean_time_s") or 0.0) * runs0) / (runs1 - runs0)
                        if runs1 > runs0 and pl.get("mean_time_s") is not None and runs1 < 1000 else None)
            result["cruise"] = {
                "seconds": round(wall1 - wall0, 2), "plans": len(plans),
                "planning_median_ms": 1e3 * _pct(times, 50), "planning_p95_ms": 1e3 * _pct(times, 95),
                "planning_max_ms": 1e3 * max(times) if times else float("nan"),
                "planning_mean_ms": 1e3 * float(np.mean(times)) if times else float("nan"),
                "request_to_result_mean_ms": 1e3 * req_mean if req_mean is not None else None,
                "runs": pl.get("runs", 0) - planner0.get("runs", 0),
                "discarded": pl.get("discarded", 0) - planner0.get("discarded", 0),
                "node_cpu_s": round(cpu1 - cpu0, 2), "node_cpu_fraction_of_one_core": round((cpu1 - cpu0) / (wall1 - wall0), 3),
                "planner_process_cpu_s": round(child1 - child0, 2),
                "traffic_held_median": float(np.median([t["held"] for t in traffic])) if traffic else None,
                "traffic_relevant_median": float(np.median([t["relevant"] for t in traffic])) if traffic else None,
                "traffic_relevant_max": max(t["relevant"] for t in traffic) if traffic else None,
                "over_cap_max": max(t["over_cap"] for t in traffic) if traffic else None,
                "state": st.get("state"), "last_discard": pl.get("last_discard"),
                "triggers": dict(Counter(p["trigger"] for p in plans)),
                "slowed_plans": sum(1 for p in plans if p.get("speed_fraction", 1.0) < 1.0),
                "fallbacks": dict(Counter(f for p in plans for f in p.get("fallbacks", ()))),
                "min_distance_target_m_median": float(np.median([p["min_distance_target_m"] for p in plans
                                                                if p.get("min_distance_target_m") is not None]))
                if any(p.get("min_distance_target_m") is not None for p in plans) else None}
            result["nmea_status_end"] = st.get("nmea")
            result["traffic_end"] = st.get("traffic")
            stop.set()
            feeder.join(2)
        ok_run = True
    finally:
        stop.set()
        stop_process(node)
        log_text = (tmp / "node.log").read_text(errors="replace") if (tmp / "node.log").exists() else ""
        result["discarded_for_age_whole_run"] = sum(1 for ln in log_text.splitlines()
                                                    if "discarding plan" in ln and " s old" in ln)
        result["discard_lines"] = [ln[:200] for ln in log_text.splitlines() if "discarding plan" in ln][:20]
        if ok_run:
            shutil.rmtree(tmp, ignore_errors=True)
        else:
            result["node_log"] = str(tmp / "node.log")
    return result


def _ms(x) -> str:
    return "n/a" if x is None else f"{x:.0f} ms"


def nmea_main(args) -> int:
    res = run_nmea_bench(args)
    _write_result(res, args.out)
    ing, cr = res["ingest"], res["cruise"]
    sys.stdout.write(
        f"traffic: {res['lines_in_file']} lines; vessels within 1 km {res['within_1000_m']}, 5 km "
        f"{res['within_5000_m']}, 10 km {res['within_10000_m']}; held {cr['traffic_held_median']}, "
        f"to the planner {cr['traffic_relevant_median']} (max {cr['traffic_relevant_max']})\n"
        f"ingest: {ing['lines_sent']} lines at {ing['offered_lines_per_s']:.0f} lines/s offered, "
        f"{ing['ingested_lines_per_s']:.0f} lines/s counted, loss {100 * ing['loss_fraction']:.2f} %, "
        f"drain {ing['drain_s']:.2f} s\n"
        f"cruise {cr['seconds']:.0f} s: {cr['plans']} plans, planning median {cr['planning_median_ms']:.0f} ms, "
        f"p95 {cr['planning_p95_ms']:.0f} ms, max {cr['planning_max_ms']:.0f} ms (mean {cr['planning_mean_ms']:.0f} ms; "
        f"request to result {_ms(cr['request_to_result_mean_ms'])}); discarded {cr['discarded']} "
        f"(for age, whole run: {res['discarded_for_age_whole_run']}); node CPU {cr['node_cpu_s']:.1f} s "
        f"({100 * cr['node_cpu_fraction_of_one_core']:.0f} % of one core)"
        + (f" + planner process {cr['planner_process_cpu_s']:.1f} s" if cr["planner_process_cpu_s"] else "") + "\n")
    return 0


if __name__ == "__main__":
    if len(sys.argv) >= 2 and sys.argv[1] == "--flood-worker":
        a = sys.argv[2:]
        flood_worker(int(a[0]), a[1], float(a[2]), float(a[3]), float(a[4]), float(a[5]))
    else:
        p = argparse.ArgumentParser()
        configure_parser(p)
        sys.exit(main(p.parse_args()))
