"""Monitor benchmark: ingest cost, part build cost, put -> browser (SSE) latency, and what a page
costs the link to it.

    asv-autonomy bench monitor [--samples 200]          # costs and latency (synthetic vessel)
    asv-autonomy bench monitor --alarm [--samples 30 --far-targets 1000]  # CPA alarm latency
    asv-autonomy bench monitor --link [--scene open_water --speedup 2 --profiles default,radio,lan]

``--link`` runs ``asv-autonomy demo SCENE --speedup K`` and reads its monitor's event stream as a
browser does (one page per link profile, each asking for gzip), in windows of ``--window-s``:
bytes per second on the wire (after compression) and decompressed, per part kind, and whether
each page's picture is the monitor's own at the end (its trail rebuilt from the deltas point for
point, its plan and targets).  Goal for the shore link: <= 10 kB/s at the default settings.

Everything on 127.0.0.1.  Prints one JSON object.  Figures, not assertions:
the machine is shared and noisy, so look at medians.
"""

from __future__ import annotations

import argparse
import http.client
import json
import statistics
import sys
import threading
import time


def _pct(xs, q):
    xs = sorted(xs)
    return xs[min(len(xs) - 1, int(round(q * (len(xs) - 1))))]


def _summary(xs_s):
    return {"median_ms": round(1e3 * statistics.median(xs_s), 3), "p95_ms": round(1e3 * _pct(xs_s, 0.95), 3),
            "n": len(xs_s)}


def bench_state(n: int) -> dict:
    from asv_autonomy.interfaces import keys, wire
    from asv_autonomy.scenario import load_scenario
    from asv_autonomy.monitor.state import MonitorState
    from asv_autonomy.monitor.synthetic import SyntheticVessel

    sc = load_scenario("harbour")
    sv = SyntheticVessel(sc, risk_resolution_m=1.0)        # 160 x 160 cells
    state = MonitorState(scenario=sc)
    out = {}
    own = [wire.encode(sv.ownship(0.1 * i)) for i in range(n)]
    t = []
    for p in own:
        t0 = time.perf_counter()
        state.ingest(keys.ownship_state("asv1"), p, None)
        t.append(time.perf_counter() - t0)
    out["ingest_ownship"] = _summary(t)
    plans = [wire.encode(sv.plan(10.0 * i)) for i in range(20)]
    t = []
    for p in plans:
        t0 = time.perf_counter()
        state.ingest(keys.plan("asv1"), p, None)
        t.append(time.perf_counter() - t0)
    out["ingest_plan"] = _summary(t) | {"bytes": len(plans[0])}
    risk = wire.encode(sv.risk_map(0.0))
    t = []
    for _ in range(10):
        t0 = time.perf_counter()
        state.ingest(keys.risk_map("asv1"), risk, None)
        t.append(time.perf_counter() - t0)
    out["ingest_risk_map_160x160"] = _summary(t) | {"bytes": len(risk)}
    for part in ("live", "plan/asv1", "risk/asv1"):
        t = []
        for i in range(20):
            state.parts()
            # change only the part measured, so only it is rebuilt
            if part == "live":
                state.ingest(keys.ownship_state("asv1"), own[i], None)
            elif part == "plan/asv1":
                state.ingest(keys.plan("asv1"), plans[i % 2], None)
            else:
                state.ingest(keys.risk_map("asv1"), risk, None)
            t0 = time.perf_counter()
            js = state.parts()[part][1]
            t.append(time.perf_counter() - t0)
        out[f"build_{part.split('/')[0]}"] = _summary(t) | {"bytes": len(js)}
    return out


def _read_live_events(resp, stop: threading.Event, on_live) -> None:
    """Read an SSE response until it ends or ``stop`` is set; ``on_live(data)`` for each live event."""
    name = None
    while not stop.is_set():
        line = resp.readline().decode()
        if not line:
            return
        if line.startswith("event: "):
            name = line[7:].strip()
        elif line.startswith("data: ") and name == "live":
            on_live(json.loads(line[6:]))


def bench_latency(n: int) -> dict:
    """Zenoh put of an own-ship state -> the SSE 'live' event carrying it, on loopback (no link
    period: the pipeline alone; a page on the default profile gets the picture every 0.5 s)."""
    import zenoh

    from asv_autonomy.interfaces import keys, wire
    from asv_autonomy.interfaces.zenoh_util import free_port
    from asv_autonomy.scenario import load_scenario
    from asv_autonomy.monitor import start_monitor
    from asv_autonomy.monitor.bus import make_config
    from asv_autonomy.monitor.link import profile
    from asv_autonomy.monitor.synthetic import SyntheticVessel

    port = free_port()
    sc = load_scenario("harbour")
    sv = SyntheticVessel(sc)
    lat = []
    with zenoh.open(make_config({"mode": "peer", "listen/endpoints": [f"tcp/127.0.0.1:{port}"]})) as node:
        mon = start_monitor({"mode": "client", "connect/endpoints": [f"tcp/127.0.0.1:{port}"]}, ["asv1"],
                            scenario=sc, min_interval_s=0.0, link=profile("lan", live_period_s=0.0))
        try:
            time.sleep(0.5)
            conn = http.client.HTTPConnection("127.0.0.1", mon.port, timeout=10)
            conn.request("GET", "/events")
            resp = conn.getresponse()
            sent: dict[float, float] = {}
            done = threading.Event()

            def on_live(d):
                own = d["vessels"].get("asv1", {}).get("ownship")
                if own and own["stamp_utc_s"] in sent and own["stamp_utc_s"] not in seen:
                    seen.add(own["stamp_utc_s"])
                    lat.append(time.perf_counter() - sent[own["stamp_utc_s"]])

            seen: set = set()
            th = threading.Thread(target=_read_live_events, args=(resp, done, on_live), daemon=True)
            th.start()
            for i in range(n):
                m = sv.ownship(0.5 * i)
                sent[m.stamp_utc_s] = time.perf_counter()
                node.put(keys.ownship_state("asv1"), wire.encode(m), encoding=wire.zenoh_encoding(m.schema))
                time.sleep(0.05)
            time.sleep(0.5)
            done.set()
            conn.close()
        finally:
            mon.close()
    return {"put_to_sse_live": _summary(lat) | {"sent": n}}


def bench_alarm(trials: int, far_targets: int) -> dict:
    """A target put into the CPA limits -> the SSE 'live' event that carries its alarm, for a page
    on the default link profile while a node publishes the own ship, its targets, status and
    trail at 5 Hz (so other parts are always waiting for their period) and ``far_targets`` more
    AIS tracks kilometres away (the cost of a picture)."""
    import math
    import zenoh

    from asv_autonomy.interfaces import keys, wire
    from asv_autonomy.interfaces.zenoh_util import free_port
    from asv_autonomy.scenario import load_scenario
    from asv_autonomy.monitor import start_monitor
    from asv_autonomy.monitor.bus import make_config
    from asv_autonomy.monitor.synthetic import SyntheticVessel

    port = free_port()
    sc = load_scenario("harbour")
    sv = SyntheticVessel(sc, replan_period_s=5.0)
    lat: list[float] = []
    missed = 0
    with zenoh.open(make_config({"mode": "peer", "listen/endpoints": [f"tcp/127.0.0.1:{port}"]})) as node:
        mon = start_monitor({"mode": "client", "connect/endpoints": [f"tcp/127.0.0.1:{port}"]}, ["asv1"],
                            scenario=sc)
        stop = threading.Event()
        t_start = time.monotonic()

        def now_s():
            return time.monotonic() - t_start

        def put(msg, key):
            node.put(key, wire.encode(msg), encoding=wire.zenoh_encoding(msg.schema))

        def publisher():
            k = 0
            while not stop.is_set():
                t = now_s()
                for key, p, e in sv.samples(t, plan=k % 25 == 0, risk=False):
                    node.put(key, p, encoding=e)
                for j in range(k % 5, far_targets, 5):         # each far target once a second
                    a = 2.0 * math.pi * j / max(far_targets, 1)
                    la, lo = sc.datum.to_wgs84(3000.0 * math.sin(a), 3000.0 * math.cos(a))
                    put(wire.AisTrackMsg("asv1", sv.t0_utc_s + t, 300000000 + j, la, lo, 90.0, 3.0),
                        keys.ais_track("asv1", 300000000 + j))
                k += 1
                stop.wait(0.2)

        pub = threading.Thread(target=publisher, daemon=True)
        try:
            time.sleep(0.5)
            pub.start()
            conn = http.client.HTTPConnection("127.0.0.1", mon.port, timeout=10)
            conn.request("GET", "/events")
            resp = conn.getresponse()
            seen: dict[int, float] = {}

            def on_live(d):
                for a in d["vessels"].get("asv1", {}).get("alarms", []):
                    if a["id"].startswith("cpa:ais:2579") and a["level"] == "alarm":
                        seen.setdefault(int(a["id"].rsplit(":", 1)[1]), time.perf_counter())

            th = threading.Thread(target=_read_live_events, args=(resp, stop, on_live), daemon=True)
            th.start()
            time.sleep(2.0)
            for i in range(trials):
                mmsi = 257900000 + i
                t = now_s()
                e, n, hd = sv.ownship_enu(t)
                la, lo = sc.datum.to_wgs84(e + 45.0 * math.sin(hd), n + 45.0 * math.cos(hd))
                coming = wire.AisTrackMsg("asv1", sv.t0_utc_s + t, mmsi, la, lo, (math.degrees(hd) + 180.0) % 360.0,
                                          2.0, length_m=8.0, beam_m=3.0)
                t0 = time.perf_counter()
                put(coming, keys.ais_track("asv1", mmsi))
                end = t0 + 5.0
                while mmsi not in seen and time.perf_counter() < end:
                    time.sleep(0.005)
                if mmsi in seen:
                    lat.append(seen[mmsi] - t0)
                else:
                    missed += 1
                node.delete(keys.ais_track("asv1", mmsi))
                time.sleep(1.3 + 0.1 * (i % 7))                  # not in step with the periods
            conn.close()
        finally:
            stop.set()
            mon.close()
    return {"target_to_sse_alarm": (_summary(lat) if lat else {}) | {"trials": trials, "missed": missed,
                                                                     "max_ms": round(1e3 * max(lat), 1) if lat else None,
                                                                     "far_targets": far_targets}}


class _Page:
    """One browser page on the monitor's event stream: counts bytes per window and per part kind,
    and rebuilds the picture from the deltas as app.js does."""

    def __init__(self, host: str, port: int, link: str, window_s: float):
        import zlib
        self.link, self.window_s = link, window_s
        self.conn = http.client.HTTPConnection(host, port, timeout=30)
        self.conn.request("GET", f"/events?link={link}", headers={"Accept-Encoding": "gzip"})
        self.resp = self.conn.getresponse()
        self.gz = self.resp.getheader("Content-Encoding") == "gzip"
        self.z = zlib.decompressobj(16 + zlib.MAX_WBITS)
        self.windows: list[tuple[int, int]] = []       # (wire bytes, raw bytes) per full window
        self.by_kind: dict[str, int] = {}
        self.events: dict[str, int] = {}
        self.trail: list = []
        self.plan_id = None
        self.targets: list = []
        self.wire = self.raw = 0
        self.t0 = None
        self._stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _event(self, raw: bytes) -> None:
        name, data = None, None
        for line in raw.decode().split("\n"):
            if line.startswith("event: "):
                name = line[7:]
            elif line.startswith("data: "):
                data = line[6:]
        if name is None:
            return
        self.by_kind[name] = self.by_kind.get(name, 0) + len(raw) + 2
        self.events[name] = self.events.get(name, 0) + 1
        d = json.loads(data)
        if name == "trail":
            self.trail = (d["points"] if d["reset"] else self.trail + d["points"])
        elif name == "plan" and d["plan"]:
            self.plan_id = d["plan"]["plan_id"]
        elif name == "live":
            v = next(iter(d["vessels"].values()), None)
            if v is not None:
                self.targets = sorted(t["key"] for t in v["targets"])

    def _run(self) -> None:
        buf = b""
        w_wire = w_raw = 0
        w_start = None
        try:
            while not self._stop.is_set():
                chunk = self.resp.fp.read1(65536)
                if not chunk:
                    return
                now = time.monotonic()
                data = self.z.decompress(chunk) if self.gz else chunk
                if w_start is None:
                    w_start = self.t0 = now
                while now - w_start >= self.window_s:
                    self.windows.append((w_wire, w_raw))
                    w_wire = w_raw = 0
                    w_start += self.window_s
                w_wire += len(chunk)
                w_raw += len(data)
                self.wire += len(chunk)
                self.raw += len(data)
                buf += data
                while b"\n\n" in buf:
                    ev, buf = buf.split(b"\n\n", 1)
                    self._event(ev)
        except (OSError, ValueError):
            return

    def close(self) -> None:
        self._stop.set()
        self.conn.close()


def bench_link(scene: str, speedup: float, profiles: list[str], window_s: float, duration_s: float) -> dict:
    """The demo's monitor read by one page per link profile (see the module docstring)."""
    import os
    import subprocess
    import urllib.request

    cmd = [sys.executable, "-m", "asv_autonomy_tools", "demo", scene, "--speedup", str(speedup), "--headless",
           "--monitor-port", "0", "--timeout-s", "600"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            env={**os.environ, "PYTHONUNBUFFERED": "1"})
    pages: list[_Page] = []
    try:
        url = None
        for line in proc.stdout:
            if line.startswith("monitor: "):
                url = line.split()[1]
                break
        if url is None:
            raise RuntimeError("the demo printed no monitor address")
        host, port = url.split("//")[1].rstrip("/").split(":")
        pages = [_Page(host, int(port), p, window_s) for p in profiles]
        threading.Thread(target=lambda: [None for _ in proc.stdout], daemon=True).start()
        end = time.monotonic() + duration_s
        while time.monotonic() < end and proc.poll() is None:
            time.sleep(0.5)
        with urllib.request.urlopen(f"{url}api/state", timeout=10) as r:
            snap = json.loads(r.read())
        live = next(iter(snap["live"]["vessels"].values()))
        server_trail = live["trail"]
        plan_now = next((v["plan"]["plan_id"] for k, v in snap.items() if k.startswith("plan/") and v["plan"]), None)
        out = {"scene": scene, "speedup": speedup, "window_s": window_s, "profiles": {}}
        for pg in pages:
            w = pg.windows[1:] or pg.windows          # the first window holds the chart and the first picture
            wire = [a / window_s for a, _ in w]
            raw = [b / window_s for _, b in w]
            el = max(time.monotonic() - (pg.t0 or time.monotonic()), 1e-9)
            out["profiles"][pg.link] = {
                "compressed": pg.gz, "windows": len(w),
                "wire_Bps": {"median": round(statistics.median(wire)) if wire else None,
                             "p90": round(_pct(wire, 0.9)) if wire else None, "max": round(max(wire)) if wire else None},
                "raw_Bps": {"median": round(statistics.median(raw)) if raw else None},
                "raw_Bps_by_kind": {k: round(v / el) for k, v in sorted(pg.by_kind.items())},
                "events_per_s": {k: round(v / el, 2) for k, v in sorted(pg.events.items())},
                # the page's picture is the monitor's: the trail point for point (the monitor may have
                # a point or two more by now), the same targets, the plan of now or the one before
                "picture": {"trail_points": len(pg.trail),
                            "trail_same": len(pg.trail) > 0 and server_trail[:len(pg.trail)] == pg.trail
                            and len(server_trail) - len(pg.trail) <= 10,
                            "targets_same": pg.targets == sorted(t["key"] for t in live["targets"]),
                            "plan_id": pg.plan_id, "plan_now": plan_now},
            }
        return out
    finally:
        for pg in pages:
            pg.close()
        if proc.poll() is None:
            import signal
            proc.send_signal(signal.SIGINT)
            try:
                proc.wait(30)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()


def configure_parser(ap: argparse.ArgumentParser) -> None:
    ap.description = __doc__
    ap.formatter_class = argparse.RawDescriptionHelpFormatter
    ap.add_argument("--samples", type=int, default=200, help="samples for the cost and latency figures")
    ap.add_argument("--link", action="store_true",
                    help="bytes per second of a page's event stream during the demo (instead of costs and latency)")
    ap.add_argument("--alarm", action="store_true",
                    help="how soon a target put into the CPA limits is an alarm on a page (default link profile, "
                         "a node publishing at 5 Hz meanwhile)")
    ap.add_argument("--far-targets", type=int, default=0,
                    help="with --alarm: this many more AIS tracks 3 km away, each sent once a second")
    ap.add_argument("--scene", default="open_water", help="the demo's scene for --link (default open_water)")
    ap.add_argument("--speedup", type=float, default=2.0, help="the demo's speed-up for --link (default 2)")
    ap.add_argument("--profiles", default="default,radio,lan",
                    help="link profiles, one page each, comma-separated (default default,radio,lan)")
    ap.add_argument("--window-s", type=float, default=10.0, help="window for the bytes/s figures (default 10 s)")
    ap.add_argument("--duration-s", type=float, default=55.0,
                    help="read this long (wall seconds; the open_water demo at speed-up 2 arrives after about 60)")


def main(args=None) -> int:
    if not isinstance(args, argparse.Namespace):
        ap = argparse.ArgumentParser(prog="python -m asv_autonomy_tools.experiments.bench_monitor")
        configure_parser(ap)
        args = ap.parse_args(args)
    if args.link:
        res = {"link": bench_link(args.scene, args.speedup, [p for p in args.profiles.split(",") if p],
                                  args.window_s, args.duration_s)}
    elif args.alarm:
        res = {"alarm": bench_alarm(min(args.samples, 200), args.far_targets)}
    else:
        res = {"state": bench_state(args.samples), "latency": bench_latency(min(args.samples, 200))}
    sys.stdout.write(json.dumps(res, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
