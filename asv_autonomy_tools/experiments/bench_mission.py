"""`asv-autonomy bench mission`: MAVLink mission upload time on loopback.

Starts the simulated autopilot in its own process (``asv-autonomy sim --no-zenoh``,
as a real autopilot would be) unless ``--autopilot URL`` points at one (e.g.
ArduPilot SITL), then uploads missions of 10, 50 and 200 items ``--repeats``
times each and reports the median and p95 of

* upload: MISSION_COUNT sent -> MISSION_ACK received,
* verified: upload plus the full read-back and comparison.

Goal (issue 4): 50 items <= 150 ms on loopback.
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from asv_autonomy_tools.experiments.stats import median, p95


def configure_parser(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--sizes", default="10,50,200", help="mission sizes in items, comma separated")
    parser.add_argument("--repeats", type=int, default=20)
    parser.add_argument("--autopilot", default=None, metavar="URL", help="bench against this autopilot instead")
    parser.add_argument("--signing", action="store_true", help="sign the link (both ends)")
    parser.add_argument("--out", default=None, help="write results JSON here")


def _mission(n_items: int, datum):
    from asv_autonomy.mavlink.synthetic import waypoint_mission
    n_wp = max(1, n_items - 2)           # home + one DO_CHANGE_SPEED + waypoints
    pts = [(0.0, 0.0)] + [(20.0 * math.sin(0.3 * k), 5.0 * k) for k in range(1, n_wp + 1)]
    return waypoint_mission(pts, datum, 2.0)


def _start_sim(tmp: Path, port: int, key_file: str | None) -> subprocess.Popen:
    from sim_bridge.process import start_sim_process

    args = ["harbour", "--no-zenoh", "--port", str(port), "--ekf-delay-s", "0"]
    if key_file:
        args += ["--signing-key", key_file]
    return start_sim_process(args, tmp / "ready.json", timeout_s=30.0)


def run_bench(args) -> dict:
    from asv_autonomy.geo import Datum
    from asv_autonomy.mavlink.link import MavlinkLink
    from asv_autonomy.mavlink.protocol import MissionClient
    from asv_autonomy.mavlink.signing import write_key
    from asv_autonomy.interfaces.zenoh_util import free_port

    sizes = [int(s) for s in str(args.sizes).split(",") if s.strip()]
    datum = Datum(63.44, 10.40)
    proc = None
    with tempfile.TemporaryDirectory() as td:
        tmp = Path(td)
        key_file = str(tmp / "key.hex") if args.signing else None
        key = write_key(key_file) if key_file else None
        url = args.autopilot
        try:
            if url is None:
                port = free_port()
                proc = _start_sim(tmp, port, key_file)
                url = f"tcp:127.0.0.1:{port}"
            results = {"url": url, "repeats": args.repeats, "signed": bool(key), "sizes": {}}
            with MavlinkLink(url, signing_key=key) as link:
                if not link.wait_autopilot(15.0):
                    raise RuntimeError(f"no autopilot heartbeat on {url}")
                mc = MissionClient(link)
                for n in sizes:
                    m = _mission(n, datum)
                    up, ver = [], []
                    mc.upload(m.items)          # warm-up (first-use costs)
                    for _ in range(args.repeats):
                        rep = mc.upload(m.items)
                        up.append(rep.duration_s)
                        t0 = time.perf_counter()
                        mc.upload_verified(m.items, attempts=1)
                        ver.append(time.perf_counter() - t0)
                    results["sizes"][str(len(m.items))] = {
                        "items": len(m.items),
                        "upload_median_ms": round(1e3 * median(up), 3), "upload_p95_ms": round(1e3 * p95(up), 3),
                        "verified_median_ms": round(1e3 * median(ver), 3), "verified_p95_ms": round(1e3 * p95(ver), 3),
                    }
        finally:
            if proc is not None:
                from sim_bridge.process import stop_process

                stop_process(proc, timeout_s=10.0)
    s50 = results["sizes"].get("50")
    results["goal_50_items_le_150ms"] = None if s50 is None else bool(s50["upload_median_ms"] <= 150.0)
    return results


def main(args) -> int:
    try:
        res = run_bench(args)
    except RuntimeError as exc:
        sys.stderr.write(f"bench mission: {exc}\n")
        return 1
    text = json.dumps(res, indent=2)
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(text + "\n")
    lines = [f"mission upload on {res['url']} ({res['repeats']} repeats{', signed' if res['signed'] else ''})",
             f"{'items':>6} {'upload med':>11} {'p95':>9} {'verified med':>13} {'p95':>9}  (ms)"]
    for k, r in res["sizes"].items():
        lines.append(f"{r['items']:>6} {r['upload_median_ms']:>11.2f} {r['upload_p95_ms']:>9.2f} "
                     f"{r['verified_median_ms']:>13.2f} {r['verified_p95_ms']:>9.2f}")
    if res["goal_50_items_le_150ms"] is not None:
        lines.append(f"goal 50 items <= 150 ms: {'met' if res['goal_50_items_le_150ms'] else 'NOT met'}")
    sys.stdout.write("\n".join(lines) + "\n")     # CLI output
    return 0
