"""The node over real Zenoh on 127.0.0.1, in separate processes (node with the fake planner).

Topology: the node listens (hub); this test process and the track publisher
connect as clients.  Multicast scouting and gossip are off.
"""

import json
import math
import signal
import subprocess
import sys
import threading
import time

import jsonschema
import pytest
import zenoh

from asv_autonomy.interfaces import keys, wire
from asv_autonomy.interfaces.zenoh_util import free_port, loopback_config, open_session

from node_fakes import DATUM, signed, write_node_files
from repo_paths import TESTS

pytestmark = pytest.mark.integration
VID = "testboat"
VALID = {n: jsonschema.Draft202012Validator(wire.json_schema(n)) for n in wire.SPECS}


def spawn(*args):
    p = subprocess.Popen([sys.executable, str(TESTS / "node_fakes.py"), *map(str, args)], stdout=subprocess.PIPE,
                         stderr=subprocess.DEVNULL, text=True)
    deadline = time.monotonic() + 20
    line = ""
    while time.monotonic() < deadline:
        line = p.stdout.readline()
        if line.strip() == "READY" or p.poll() is not None:
            break
    if line.strip() != "READY":
        stop(p)
        raise RuntimeError(f"{args[0]} process did not start")
    return p


def stop(p, sig=signal.SIGTERM):
    if p.poll() is None:
        p.send_signal(sig)
        try:
            p.wait(10)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait(5)


class Monitor:
    """A client session that records plans/status and keeps own-ship state flowing."""

    def __init__(self, port):
        self.s = open_session(loopback_config("client", connect=[f"tcp/127.0.0.1:{port}"]))
        self.plans, self.status, self.goal_replies = [], [], []
        self.lock = threading.Lock()
        self.s.declare_subscriber(keys.plan(VID), lambda smp: self._rec(self.plans, smp))
        self.s.declare_subscriber(keys.status(VID), lambda smp: self._rec(self.status, smp))
        self.s.declare_subscriber(keys.goal_reply(VID), lambda smp: self._rec(self.goal_replies, smp))
        self.own_pub = self.s.declare_publisher(keys.ownship_state(VID),
                                                encoding=wire.zenoh_encoding("asv.ownship_state/v1"))
        self.raw_enc = {}
        self._stop = threading.Event()
        self._t = threading.Thread(target=self._own_loop, daemon=True)
        self._t.start()

    def _rec(self, lst, smp):
        with self.lock:
            lst.append((str(smp.encoding), json.loads(smp.payload.to_bytes())))

    def _own_loop(self):
        lat, lon = DATUM.to_wgs84(0.0, 0.0)
        while not self._stop.is_set():
            self.own_pub.put(wire.encode_ownship_state(wire.OwnShipStateMsg(VID, time.time(), lat, lon, 0.0, 0.0)))
            self._stop.wait(0.1)

    def wait_for(self, pred, what, timeout=15.0):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            with self.lock:
                r = pred()
            if r:
                return r
            time.sleep(0.02)
        raise AssertionError(f"timed out waiting for {what}")

    def close(self):
        self._stop.set()
        self._t.join(2)
        self.s.close()


@pytest.fixture(scope="module")
def node_env(tmp_path_factory):
    port = free_port()
    cfg = write_node_files(tmp_path_factory.mktemp("node"), port)
    node = spawn("node", cfg)
    mon = None
    try:
        mon = Monitor(port)
        yield port, node, mon
    finally:
        if mon is not None:
            mon.close()
        stop(node)


def _enu(lat, lon):
    return DATUM.to_enu(lat, lon)


def test_plan_arrives_and_validates_against_schema(node_env):
    port, node, mon = node_env
    enc, plan = mon.wait_for(lambda: mon.plans and mon.plans[0], "first plan")
    assert enc == "application/json;asv.plan/v1"
    VALID["asv.plan/v1"].validate(plan)
    assert plan["goal_id"] == "initial" and plan["vessel_id"] == VID
    e, n = _enu(plan["trajectory"]["lat_deg"][-1], plan["trajectory"]["lon_deg"][-1])
    assert math.hypot(e - 0.0, n - 200.0) < 6.0                   # ends at the goal
    enc, st = mon.wait_for(lambda: [s for s in mon.status if s[1]["state"] == "tracking"][-1:] or None,
                           "tracking status")[0]
    VALID["asv.status/v1"].validate(st)
    assert st["received"]["ownship"] > 0 and st["plan_id"] is not None
    # the queryable returns the plan currently served
    replies = list(mon.s.get(keys.plan_current(VID), timeout=5.0))
    assert len(replies) == 1 and replies[0].ok is not None
    cur = json.loads(replies[0].ok.payload.to_bytes())
    VALID["asv.plan/v1"].validate(cur)
    # the node's liveliness token is visible
    toks = [str(r.ok.key_expr) for r in mon.s.liveliness().get(keys.alive_all(VID), timeout=5.0) if r.ok]
    assert keys.alive(VID, "node") in toks


def test_target_steered_onto_path_gives_a_new_avoiding_plan(node_env):
    port, node, mon = node_env
    mon.wait_for(lambda: mon.plans, "first plan")
    with mon.lock:
        n_before = len(mon.plans)
    lat, lon = DATUM.to_wgs84(0.0, 100.0)                        # right on the straight path
    pub = mon.s.declare_publisher(keys.radar_track(VID, "blocker"), encoding=wire.zenoh_encoding("asv.radar_track/v1"))
    try:
        def put():
            pub.put(wire.encode_radar_track(wire.RadarTrackMsg(VID, time.time(), "blocker", lat, lon, 0.0, 0.0)))
        put()

        def avoiding():
            put()
            for _, p in mon.plans[n_before:]:
                if p["trigger"] in ("new_target", "target_changed", "invalid", "risk"):
                    return p
            return None
        plan = mon.wait_for(avoiding, "avoiding plan")
        VALID["asv.plan/v1"].validate(plan)
        tr = plan["trajectory"]
        d = min(math.hypot(*(_enu(a, b)[i] - (0.0, 100.0)[i] for i in (0, 1))) for a, b in zip(tr["lat_deg"], tr["lon_deg"]))
        assert d >= 15.0, f"new plan passes {d:.1f} m from the target"
    finally:
        pub.undeclare()
        mon.s.delete(keys.radar_track(VID, "blocker"))


def test_bad_input_is_counted_and_not_fatal(node_env):
    port, node, mon = node_env
    bad = [b"{oops", b'{"schema":"asv.ownship_state/v1"}', b"[1]", b"x" * 70000,
           wire.encode_ownship_state(wire.OwnShipStateMsg(VID, time.time() + 3600, 59.9, 10.7, 0.0, 0.0)),
           wire.encode_ownship_state(wire.OwnShipStateMsg("otherboat", time.time(), 59.9, 10.7, 0.0, 0.0))]
    # BLOCK: under load the default (DROP) may shed a sample, and every one of these must arrive
    block = zenoh.CongestionControl.BLOCK
    for b in bad:
        mon.s.put(keys.ownship_state(VID), b, congestion_control=block)
    mon.s.put(keys.radar_track(VID, "x"), b'{"schema":"asv.radar_track/v1","lat_deg":NaN}', congestion_control=block)
    mon.s.put(keys.ais_nmea(VID), b"!AIVDM,garbage", congestion_control=block)
    want = {"malformed_json", "missing_field", "not_an_object", "oversized", "stamp_future", "vessel_mismatch",
            "non_finite", "bad_nmea"}

    def seen():
        if not mon.status:
            return None
        rej = mon.status[-1][1]["rejected"]
        return rej if want <= set(rej) else None
    try:
        rej = mon.wait_for(seen, "rejection counters", timeout=30.0)
    except AssertionError:
        last = mon.status[-1][1]["rejected"] if mon.status else None
        raise AssertionError(f"missing rejection reasons {sorted(want - set(last or {}))}; last counters {last}")
    assert all(v >= 1 for v in rej.values())
    assert node.poll() is None
    # still planning afterwards
    n = len(mon.plans)
    mon.wait_for(lambda: len(mon.plans) > n, "a plan after the junk")


def test_goal_query_accepts_and_rejects_with_reason(node_env):
    port, node, mon = node_env
    lat, lon = DATUM.to_wgs84(150.0, 150.0)                      # on the rock
    req = wire.GoalRequestMsg(VID, time.time(), "g-land", (wire.Waypoint(lat, lon),))
    (r,) = list(mon.s.get(keys.goal_set(VID), payload=signed(req), timeout=5.0))
    rep = wire.decode_goal_reply(r.ok.payload.to_bytes())
    assert not rep.accepted and "land" in rep.reason and rep.goal_id == "g-land"
    lat, lon = DATUM.to_wgs84(50.0, 200.0)
    req = wire.GoalRequestMsg(VID, time.time(), "g2", (wire.Waypoint(lat, lon),))
    (r,) = list(mon.s.get(keys.goal_set(VID), payload=signed(req), timeout=5.0))
    assert wire.decode_goal_reply(r.ok.payload.to_bytes()).accepted
    plan = mon.wait_for(lambda: next((p for _, p in reversed(mon.plans) if p["goal_id"] == "g2"), None), "plan for g2")
    e, n = _enu(plan["trajectory"]["lat_deg"][-1], plan["trajectory"]["lon_deg"][-1])
    assert math.hypot(e - 50.0, n - 200.0) < 6.0
    # fire-and-forget put: reply published on goal/reply
    mon.s.put(keys.goal_set(VID), b'{"junk": 1}')
    enc, rep = mon.wait_for(lambda: mon.goal_replies and mon.goal_replies[-1], "goal reply")
    VALID["asv.goal_reply/v1"].validate(rep)
    assert rep["accepted"] is False and rep["goal_id"] == "unknown"


def test_track_publisher_killed_and_restarted_ingest_resumes(node_env):
    port, node, mon = node_env

    def radar_count():
        return mon.status[-1][1]["received"].get("radar", 0) if mon.status else 0

    base = mon.wait_for(lambda: (radar_count(),), "status")[0]
    pub = spawn("tracks", port, VID, 20.0, 250.0, 250.0)
    try:
        c1 = mon.wait_for(lambda: radar_count() >= base + 10 and radar_count(), "radar ingest")
    finally:
        stop(pub, signal.SIGKILL)
    time.sleep(1.0)                             # let in-flight samples and a status period pass
    c_dead = radar_count()
    time.sleep(0.6)
    assert radar_count() - c_dead <= 2          # nothing arrives while the publisher is dead
    pub = spawn("tracks", port, VID, 20.0, 250.0, 250.0)
    try:
        mon.wait_for(lambda: radar_count() >= c_dead + 10, "radar ingest after restart")
    finally:
        stop(pub, signal.SIGKILL)
    assert c1 > base


def test_killed_node_liveliness_token_disappears(tmp_path):
    port = free_port()
    node = spawn("node", write_node_files(tmp_path, port))
    events = []
    try:
        # the monitor must survive the node: it listens itself and the node's port is gone after the kill
        mport = free_port()
        with open_session(loopback_config("peer", listen=[f"tcp/127.0.0.1:{mport}"],
                                          connect=[f"tcp/127.0.0.1:{port}"], lease_ms=1000)) as s:
            s.liveliness().declare_subscriber(keys.alive_all(VID),
                                              lambda smp: events.append((str(smp.kind), str(smp.key_expr))),
                                              history=True)
            deadline = time.monotonic() + 10
            while not any("PUT" in k for k, _ in events) and time.monotonic() < deadline:
                time.sleep(0.02)
            assert any("PUT" in k and key == keys.alive(VID, "node") for k, key in events), events
            t_kill = time.monotonic()
            node.send_signal(signal.SIGKILL)
            node.wait(5)
            while not any("DELETE" in k for k, _ in events) and time.monotonic() < t_kill + 10:
                time.sleep(0.02)
            assert any("DELETE" in k and key == keys.alive(VID, "node") for k, key in events), events
    finally:
        stop(node, signal.SIGKILL)


def test_raw_ais_nmea_becomes_a_track(node_env):
    from asv_autonomy.feeds.ais import encode_position_nmea, encode_static_nmea
    port, node, mon = node_env
    lat, lon = DATUM.to_wgs84(250.0, -80.0)
    a, b = encode_static_nmea(244000123, "NMEATEST", 25, 6, seq_id=4)
    mon.s.put(keys.ais_nmea(VID), a)                    # fragments in separate samples
    mon.s.put(keys.ais_nmea(VID), b)
    mon.s.put(keys.ais_nmea(VID), "\n".join(encode_position_nmea(244000123, lat, lon, 2.0, 45.0)))

    def seen():
        if not mon.status:
            return None
        st = mon.status[-1][1]
        return st if st["received"].get("nmea", 0) >= 2 and st["tracks"]["ais"] >= 1 else None
    st = mon.wait_for(seen, "NMEA track in status")
    assert node.poll() is None
    VALID["asv.status/v1"].validate(st)
    enc = {e["track_id"]: e for e in st["encounters"]}
    assert "ais:244000123" in enc
    own_e, own_n = 0.0, 0.0
    assert enc["ais:244000123"]["range_m"] == pytest.approx(math.hypot(250.0 - own_e, -80.0 - own_n), abs=15.0)
    # the new target shows up in the next plan's snapshot: a replan was triggered by it
    mon.wait_for(lambda: any(p["trigger"] == "new_target" for _, p in mon.plans), "new_target replan")


def test_message_time_source_follows_simulated_stamps(tmp_path):
    """A simulation 5x faster than real time, 30 years in the past: with time_source =
    "messages" the node accepts its stamps and plans on its time line."""
    port = free_port()
    cfg = write_node_files(tmp_path, port, extra="")
    text = cfg.read_text().replace('vessel_id = "testboat"', 'vessel_id = "testboat"\ntime_source = "messages"\ntime_rate = 5.0')
    text = text.replace("[replan]", "[replan]\nmax_result_age_s = 5.0")
    cfg.write_text(text)
    node = spawn("node", cfg)
    plans = []
    try:
        with open_session(loopback_config("client", connect=[f"tcp/127.0.0.1:{port}"])) as s:
            s.declare_subscriber(keys.plan(VID), lambda smp: plans.append(json.loads(smp.payload.to_bytes())))
            pub = s.declare_publisher(keys.ownship_state(VID))
            lat, lon = DATUM.to_wgs84(0.0, 0.0)
            epoch, w0 = 1.0e9, time.time()
            deadline = time.monotonic() + 15
            while not plans and time.monotonic() < deadline:
                sim_utc = epoch + (time.time() - w0) * 5.0
                pub.put(wire.encode_ownship_state(wire.OwnShipStateMsg(VID, sim_utc, lat, lon, 0.0, 0.0)))
                time.sleep(0.05)
            assert plans, "no plan on simulated time"
            p = plans[0]
            sim_now = epoch + (time.time() - w0) * 5.0
            assert epoch <= p["snapshot_utc_s"] <= sim_now + 1.0
            assert abs(p["trajectory"]["t_utc_s"][0] - p["snapshot_utc_s"]) < 1e-3
            # 200 m at 2 m/s = 100 simulated seconds of trajectory
            assert p["trajectory"]["t_utc_s"][-1] - p["trajectory"]["t_utc_s"][0] == pytest.approx(100.0, rel=0.05)
    finally:
        stop(node)
