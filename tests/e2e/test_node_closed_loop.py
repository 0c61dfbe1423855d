"""Closed loop over Zenoh on simulated time (6x): an ideal vessel follows the node's plans
on the harbour scene, with its moving target, until the node reports the goal reached."""

import json
import math
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from asv_autonomy.interfaces import keys, wire
from asv_autonomy.interfaces.zenoh_util import free_port, loopback_config, open_session
from asv_autonomy.scenario import load_scenario
from sim_bridge.process import stop_process

pytestmark = [pytest.mark.integration, pytest.mark.slow]
VID = "loopboat"
SPEEDUP = 6.0


def test_vessel_following_plans_reaches_goal_without_alarm(tmp_path):
    sc = load_scenario("harbour")
    port = free_port()
    cfg = tmp_path / "node.toml"
    cfg.write_text(f"""
[node]
vessel_id = "{VID}"
scenario = "harbour"
time_source = "messages"
time_rate = {SPEEDUP}
[zenoh]
listen = ["tcp/127.0.0.1:{port}"]
[ingest]
ownship_timeout_s = 30.0       # simulated s: a loaded test machine may stall this loop
[replan]
max_result_age_s = 9.0
period_s = 2.0
[publish]
status_period_s = 0.2
risk_map = false
[planner]
time_budget_s = 0.05
refine_iterations = 150
""")
    node = subprocess.Popen([sys.executable, "-m", "asv_autonomy", "run", "--config", str(cfg)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    plans, states = [], []
    lock = threading.Lock()
    min_target_m = math.inf
    try:
        with open_session(loopback_config("client", connect=[f"tcp/127.0.0.1:{port}"],
                                          extra={"connect/timeout_ms": 20000})) as s:
            def on_plan(smp):
                with lock:
                    plans.append(json.loads(smp.payload.to_bytes()))

            def on_status(smp):
                st = json.loads(smp.payload.to_bytes())
                with lock:
                    states.append((st["state"], st["alarm"], st["reason"]))
            s.declare_subscriber(keys.plan(VID), on_plan)
            s.declare_subscriber(keys.status(VID), on_status)
            own_pub = s.declare_publisher(keys.ownship_state(VID))
            ais_pub = s.declare_publisher(keys.ais_track(VID, 257000001))
            tgt = sc.targets[0]
            epoch = 1.9e9
            e, n, hdg, spd = sc.start.east_m, sc.start.north_m, sc.start.heading_rad, 0.0
            sim_t, dt = 0.0, 0.05 * SPEEDUP
            deadline = time.monotonic() + 60
            reached = False
            while time.monotonic() < deadline and not reached:
                utc = epoch + sim_t
                with lock:
                    p = plans[-1] if plans else None
                    reached = any(st == "goal_reached" for st, _, _ in states)
                if p is not None:
                    tr = p["trajectory"]
                    t = np.asarray(tr["t_utc_s"])
                    if utc <= t[-1]:
                        lat = np.interp(utc, t, tr["lat_deg"])
                        lon = np.interp(utc, t, tr["lon_deg"])
                        e, n = sc.datum.to_enu(float(lat), float(lon))
                        i = int(np.searchsorted(t, utc).clip(0, len(t) - 1))
                        hdg, spd = math.radians(tr["heading_deg"][i]), tr["speed_mps"][i]
                    else:
                        spd = 0.0
                la, lo = sc.datum.to_wgs84(e, n)
                own_pub.put(wire.encode_ownship_state(wire.OwnShipStateMsg(
                    VID, utc, la, lo, math.degrees(hdg) % 360.0, max(0.0, spd))))
                ts = tgt.state_at(sim_t)
                tla, tlo = sc.datum.to_wgs84(ts.east_m, ts.north_m)
                ais_pub.put(wire.encode_ais_track(wire.AisTrackMsg(
                    VID, utc, 257000001, tla, tlo, math.degrees(tgt.course_rad) % 360.0, tgt.speed_mps, length_m=8.0)))
                min_target_m = min(min_target_m, math.hypot(ts.east_m - e, ts.north_m - n))
                assert node.poll() is None, node.stderr.read()[-2000:]
                time.sleep(dt / SPEEDUP)
                sim_t += dt
    finally:
        stop_process(node)
    assert reached, f"goal not reached; last states {states[-3:]}"
    assert not any(alarm for _, alarm, _ in states), [s for s in states if s[1]][:3]
    assert math.hypot(e - sc.goal.east_m, n - sc.goal.north_m) <= sc.goal.radius_m + 0.5
    assert min_target_m > sc.limits.safety_radius_m, min_target_m
    assert len(plans) >= 2
    triggers = {p["trigger"] for p in plans}
    assert "no_plan" in triggers and triggers <= {"no_plan", "period", "goal", "new_target", "target_changed",
                                                  "risk", "invalid", "deviation", "behind"}
    sys.stderr.write(f"closed loop: {len(plans)} plans, triggers {sorted(triggers)}, "
                     f"closest target {min_target_m:.1f} m\n")
