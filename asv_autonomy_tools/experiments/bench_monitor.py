"""Monitor benchmark: ingest cost, part build cost, and put -> browser (SSE) latency.

    python -m asv_autonomy_tools.experiments.bench_monitor [--samples 200]

Everything on 127.0.0.1.  Prints one JSON object.  Figures, not assertions:
the machine is shared and noisy, so look at medians.
"""

from __future__ import annotations

import argparse
import http.client
import json
import socket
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


def bench_latency(n: int) -> dict:
    """Zenoh put of an own-ship state -> the SSE 'live' event carrying it, on loopback."""
    import zenoh

    from asv_autonomy.interfaces import keys, wire
    from asv_autonomy.scenario import load_scenario
    from asv_autonomy.monitor import start_monitor
    from asv_autonomy.monitor.bus import make_config
    from asv_autonomy.monitor.synthetic import SyntheticVessel

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    sc = load_scenario("harbour")
    sv = SyntheticVessel(sc)
    lat = []
    with zenoh.open(make_config({"mode": "peer", "listen/endpoints": [f"tcp/127.0.0.1:{port}"]})) as node:
        mon = start_monitor({"mode": "client", "connect/endpoints": [f"tcp/127.0.0.1:{port}"]}, ["asv1"],
                            scenario=sc, min_interval_s=0.0)
        try:
            time.sleep(0.5)
            conn = http.client.HTTPConnection("127.0.0.1", mon.port, timeout=10)
            conn.request("GET", "/events")
            resp = conn.getresponse()
            sent: dict[float, float] = {}
            done = threading.Event()

            def reader():
                name = None
                while not done.is_set():
                    line = resp.readline().decode()
                    if not line:
                        return
                    if line.startswith("event: "):
                        name = line[7:].strip()
                    elif line.startswith("data: ") and name == "live":
                        own = json.loads(line[6:])["vessels"].get("asv1", {}).get("ownship")
                        if own and own["stamp_utc_s"] in sent and own["stamp_utc_s"] not in seen:
                            seen.add(own["stamp_utc_s"])
                            lat.append(time.perf_counter() - sent[own["stamp_utc_s"]])

            seen: set = set()
            th = threading.Thread(target=reader, daemon=True)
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


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m asv_autonomy_tools.experiments.bench_monitor", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--samples", type=int, default=200)
    a = ap.parse_args(argv)
    res = {"state": bench_state(a.samples), "latency": bench_latency(min(a.samples, 200))}
    sys.stdout.write(json.dumps(res, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
