"""`asv-autonomy run` with the real pipeline, in its own process, on the harbour scene."""

import json
import os
import math
import signal
import subprocess
import sys
import threading
import time

import jsonschema
import pytest

from asv_autonomy.interfaces import keys, wire
from asv_autonomy.interfaces.zenoh_util import free_port, loopback_config, open_session
from asv_autonomy.scenario import load_scenario
from sim_bridge.process import stop_process

pytestmark = [pytest.mark.integration, pytest.mark.slow]
VID = "harbourboat"


@pytest.mark.parametrize("executor", ["thread", "process"])
def test_run_command_plans_on_harbour_and_publishes_risk_map(tmp_path, executor):
    sc = load_scenario("harbour")
    port = free_port()
    cfg = tmp_path / "node.toml"
    cfg.write_text(f"""
[node]
vessel_id = "{VID}"
scenario = "harbour"
[zenoh]
listen = ["tcp/127.0.0.1:{port}"]
lease_ms = 1000
[replan]
executor = "{executor}"
[publish]
status_period_s = 0.25
risk_map_period_s = 0.5
risk_map_resolution_m = 8.0
[planner]
time_budget_s = 0.1
""")
    node = subprocess.Popen([sys.executable, "-m", "asv_autonomy", "run", "--config", str(cfg)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    got = {"plan": [], "risk": [], "status": []}
    lock = threading.Lock()
    stop = threading.Event()
    try:
        with open_session(loopback_config("client", connect=[f"tcp/127.0.0.1:{port}"],
                                          extra={"connect/timeout_ms": 20000})) as s:
            for name, key in (("plan", keys.plan(VID)), ("risk", keys.risk_map(VID)), ("status", keys.status(VID))):
                s.declare_subscriber(key, lambda smp, n=name: (lock.acquire(), got[n].append(json.loads(smp.payload.to_bytes())), lock.release()))
            own = s.declare_publisher(keys.ownship_state(VID))
            ais = s.declare_publisher(keys.ais_track(VID, 257000001))
            lat, lon = sc.datum.to_wgs84(sc.start.east_m, sc.start.north_m)
            tgt = sc.targets[0]

            def feed():
                t0 = time.time()
                while not stop.is_set():
                    now = time.time()
                    own.put(wire.encode_ownship_state(wire.OwnShipStateMsg(VID, now, lat, lon, 53.0, 0.0)))
                    te, tn = tgt.state_at(now - t0).east_m, tgt.state_at(now - t0).north_m
                    tla, tlo = sc.datum.to_wgs84(te, tn)
                    ais.put(wire.encode_ais_track(wire.AisTrackMsg(VID, now, 257000001, tla, tlo,
                                                                   math.degrees(tgt.course_rad) % 360, tgt.speed_mps)))
                    stop.wait(0.1)
            th = threading.Thread(target=feed, daemon=True)
            th.start()
            deadline = time.monotonic() + 60
            while time.monotonic() < deadline and not (got["plan"] and got["risk"]):
                assert node.poll() is None, node.stderr.read()
                time.sleep(0.05)
            stop.set()
            th.join(2)
            with lock:
                assert got["plan"], "no plan from the real planner"
                plan, rmap = got["plan"][0], got["risk"][-1] if got["risk"] else None
                statuses = list(got["status"])
    finally:
        stop.set()
        stop_process(node)
    jsonschema.validate(plan, wire.json_schema("asv.plan/v1"))
    e, n = sc.datum.to_enu(plan["trajectory"]["lat_deg"][-1], plan["trajectory"]["lon_deg"][-1])
    assert math.hypot(e - sc.goal.east_m, n - sc.goal.north_m) <= sc.goal.radius_m + 1.0
    assert 100.0 < plan["length_m"] < 250.0
    assert plan["min_distance_target_m"] is not None and plan["min_distance_target_m"] > 5.0
    assert len(plan["hazard_along"]) == len(plan["trajectory"]["t_utc_s"])
    assert rmap is not None
    jsonschema.validate(rmap, wire.json_schema("asv.risk_map/v1"))
    assert len(rmap["p_collision"]) == rmap["ny"] and len(rmap["p_collision"][0]) == rmap["nx"]
    assert max(max(r) for r in rmap["p_grounding"]) > 0.1        # the islands show up
    for st in statuses:
        jsonschema.validate(st, wire.json_schema("asv.status/v1"))
    assert statuses[-1]["planner"]["runs"] >= 1


def _children(pid):
    out = []
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                with open(f"/proc/{d}/status") as f:
                    if any(line.startswith("PPid:") and int(line.split()[1]) == pid for line in f):
                        out.append(int(d))
            except OSError:
                pass
    return out


@pytest.mark.skipif(not os.path.isdir("/proc"), reason="needs /proc to find the planner child")
def test_killed_node_leaves_no_planner_process(tmp_path):
    port = free_port()
    cfg = tmp_path / "node.toml"
    cfg.write_text(f"""
[node]
vessel_id = "{VID}"
[zenoh]
listen = ["tcp/127.0.0.1:{port}"]
[replan]
executor = "process"
""")
    node = subprocess.Popen([sys.executable, "-m", "asv_autonomy", "run", "--config", str(cfg)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    kids = []
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and not kids:
            # the liveliness token appears once start-up (including the planner child) is done
            with open_session(loopback_config("client", connect=[f"tcp/127.0.0.1:{port}"],
                                              extra={"connect/timeout_ms": 20000})) as s:
                if list(s.liveliness().get(keys.alive(VID, "node"), timeout=2.0)):
                    kids = [k for k in _children(node.pid)]
            time.sleep(0.2)
        assert kids, "planner child not found"
        node.send_signal(signal.SIGKILL)
        node.wait(5)
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline and any(os.path.exists(f"/proc/{k}") and _alive(k) for k in kids):
            time.sleep(0.1)
        assert not any(os.path.exists(f"/proc/{k}") and _alive(k) for k in kids), "orphaned planner process"
    finally:
        if node.poll() is None:
            node.kill()
            node.wait(5)


def _alive(pid):
    try:
        with open(f"/proc/{pid}/status") as f:
            return not any(line.startswith("State:") and "Z" in line.split()[1] for line in f)
    except OSError:
        return False
