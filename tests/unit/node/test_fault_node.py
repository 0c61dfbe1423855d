"""Fault injection on the node, in-process (no Zenoh unless marked integration).

* own-ship state stops (stale): the node commands HOLD and says so, and recovers;
* the planner raises, or overruns its time budget: the last validated plan is kept
  only while it stays valid, otherwise HOLD;
* goals on land, out of bounds, in shallow water, malformed, or unreachable:
  rejected with a reason (or an alarm from the planner), nothing crashes;
* clock jumps in message timestamps: rejected by reason, planning time never jumps;
* the Zenoh track publisher dies and comes back: ingest resumes;
* nothing is lost: accepted + rejected by reason = every message handled.
"""

from __future__ import annotations

import logging
import math
import threading
import time
import tomllib

import pytest

from asv_autonomy.interfaces import keys, wire
from asv_autonomy.node.app import Core, Node
from asv_autonomy.node.config import ConfigError, parse_config
from asv_autonomy.node.vehicle import NullVehicle
from asv_autonomy.planning.types import PlanningError
from asv_autonomy.scenario import parse_scenario
from node_fakes import AvoidingPlanner, DATUM, OPERATOR_KEYS_FILE, SCENE_TOML, domain_checker, signed, wait_until

VID = "faultboat"


class _Payload:
    def __init__(self, b):
        self.b = b

    def to_bytes(self):
        return self.b


class _Sample:
    def __init__(self, b):
        self.payload = _Payload(b)


class SwitchablePlanner:
    """The fake avoiding planner, with faults to switch on: raise a PlanningError, raise a
    bug (RuntimeError), or take longer than the result may age."""

    def __init__(self):
        self.inner = AvoidingPlanner()
        self.mode = "ok"
        self.delay_s = 0.0
        self.calls = 0

    def __call__(self, snapshot, plan_id, seed, should_abort=None, urgent=False):
        self.calls += 1
        if self.mode == "planning_error":
            raise PlanningError("no_solution", "injected")
        if self.mode == "bug":
            raise RuntimeError("injected planner bug")
        if self.mode == "slow":
            time.sleep(self.delay_s)
        return self.inner(snapshot, plan_id, seed, should_abort, urgent)


class OwnShipFeeder:
    """Publishes the own ship at (0, north) heading north at 20 Hz through the node's handler."""

    def __init__(self, node: Node, north_m: float = 0.0):
        self.node = node
        self.north_m = north_m
        self.run = threading.Event()
        self.stop = threading.Event()
        self.sent = 0
        self.t = threading.Thread(target=self._loop, daemon=True)
        self.t.start()

    def _loop(self):
        while not self.stop.is_set():
            if self.run.is_set():
                lat, lon = DATUM.to_wgs84(0.0, self.north_m)
                self.node._on_ownship(_Sample(wire.encode_ownship_state(
                    wire.OwnShipStateMsg(VID, time.time(), float(lat), float(lon), 0.0, 0.0))))
                self.sent += 1
            time.sleep(0.05)

    def close(self):
        self.stop.set()
        self.t.join(2)


def _node(planner=None, **sections):
    sc = parse_scenario(tomllib.loads(SCENE_TOML), "scene.toml")
    data = {"node": {"vessel_id": VID}, "ingest": {"ownship_timeout_s": 0.5},
            "replan": {"period_s": 0.3, "check_period_s": 0.05, "max_result_age_s": 0.4, "min_interval_s": 0.01,
                       "late_factor": 1.0},     # stale means stale here: no late adoption
            "publish": {"risk_map": False}, "command": {"keys_file": OPERATOR_KEYS_FILE}}
    for k, v in sections.items():
        data[k] = {**data.get(k, {}), **v}
    cfg = parse_config(data, "fault-test")
    vehicle = NullVehicle()
    planner = planner or SwitchablePlanner()
    node = Node(cfg, scenario=sc, vehicle=vehicle, core=Core(planner, domain_checker, None))
    return node, vehicle, planner


@pytest.fixture
def running():
    made = []

    def make(**kw):
        node, vehicle, planner = _node(**kw)
        feeder = OwnShipFeeder(node)
        node.replanner.start()
        made.append((node, feeder))
        return node, vehicle, planner, feeder

    yield make
    for node, feeder in made:
        feeder.close()
        node.replanner.stop()


def _calls(vehicle, kind):
    return [c for c in list(vehicle.calls) if c[0] == kind]


def _radar_on_path(node, north_m=100.0, track_id="blocker"):
    lat, lon = DATUM.to_wgs84(0.0, north_m)
    node._on_radar(_Sample(wire.encode_radar_track(wire.RadarTrackMsg(VID, time.time(), track_id, float(lat),
                                                                      float(lon), 0.0, 0.0))))


# --------------------------------------------------------------------------- own ship stale
def test_stale_ownship_commands_hold_says_so_and_recovers(running):
    node, vehicle, _, feeder = running()
    feeder.run.set()
    wait_until(lambda: _calls(vehicle, "send_plan"), 5.0, "first plan")
    assert node.replanner.state == "tracking" and not node.replanner.alarm
    feeder.run.clear()                                  # the GNSS / telemetry feed stops
    wait_until(lambda: _calls(vehicle, "hold"), 3.0, "HOLD after own-ship timeout")
    assert _calls(vehicle, "hold")[-1][1] == "own-ship state is stale"
    st = node.status_msg()
    assert st.state == "alarm" and st.alarm and "stale" in st.reason and st.plan_id is None
    n_plans = len(_calls(vehicle, "send_plan"))
    time.sleep(0.5)
    assert len(_calls(vehicle, "send_plan")) == n_plans     # no plans from a stale world
    feeder.run.set()                                    # the feed returns
    wait_until(lambda: len(_calls(vehicle, "send_plan")) > n_plans, 5.0, "plan after the feed returns")
    kinds = [c[0] for c in vehicle.calls]
    assert kinds.index("resume", kinds.index("hold")) < len(kinds) - 1 - kinds[::-1].index("send_plan")
    assert node.replanner.state == "tracking" and not node.status_msg().alarm


# --------------------------------------------------------------------------- planner faults
@pytest.mark.parametrize("fault", ["planning_error", "bug", "slow"])
def test_planner_fault_keeps_a_valid_plan_and_holds_once_it_is_invalid(running, fault):
    node, vehicle, planner, feeder = running()
    feeder.run.set()
    wait_until(lambda: _calls(vehicle, "send_plan"), 5.0, "first plan")
    served = node.replanner.served.plan.plan_id
    planner.mode, planner.delay_s = fault, 0.6           # 0.6 s > max_result_age_s 0.4: results arrive stale
    calls0 = planner.calls
    wait_until(lambda: planner.calls >= calls0 + 3, 10.0, "replans with the faulty planner")
    # the plan in force is still valid: it is kept, no HOLD
    assert node.replanner.served is not None and node.replanner.served.plan.plan_id == served
    assert not _calls(vehicle, "hold") and not node.replanner.alarm
    # a target parks on the path: the served plan becomes invalid, nothing valid replaces it
    _radar_on_path(node)
    wait_until(lambda: _calls(vehicle, "hold"), 10.0, "HOLD once the kept plan is invalid")
    st = node.status_msg()
    assert st.alarm and st.state == "alarm" and "no validated plan" in st.reason and st.plan_id is None
    if fault == "bug":
        assert node.replanner.failures >= 1          # counted, the worker survived
    assert node.replanner._thread.is_alive()
    # the planner recovers: an avoiding plan is adopted and the vehicle resumes
    planner.mode = "ok"
    n = len(_calls(vehicle, "send_plan"))
    wait_until(lambda: len(_calls(vehicle, "send_plan")) > n, 10.0, "new plan after recovery")
    assert _calls(vehicle, "resume") and not node.status_msg().alarm


# --------------------------------------------------------------------------- goals
@pytest.mark.parametrize("where, reason", [
    ((150.0, 150.0), "on land"),
    ((5000.0, 0.0), "outside the chart bounds"),
    ((float("nan"), 0.0), "non_finite"),
])
def test_bad_goals_are_rejected_with_a_reason(where, reason):
    node, _, _ = _node(goal={"source": "none"})
    e, n = where
    if math.isfinite(e):
        lat, lon = DATUM.to_wgs84(e, n)
        payload = signed(wire.GoalRequestMsg(VID, time.time(), "g-bad", (wire.Waypoint(float(lat), float(lon)),)))
    else:
        payload = b'{"schema":"asv.goal_request/v1","vessel_id":"faultboat","goal_id":"g","waypoints":[{"lat_deg":NaN}]}'
    before = sum(node.received.values()) + sum(node.rejected.values())
    r = node.handle_goal(payload)
    assert not r.accepted and reason in r.reason, r.reason
    assert node.world.route() is None
    assert sum(node.received.values()) + sum(node.rejected.values()) == before + 1


def test_goal_in_water_shallower_than_the_draught_is_rejected():
    sc_toml = SCENE_TOML + """
[[chart.depth_area]]
name = "flat"
depth_m = 0.2
polygon = [[40, 40], [80, 40], [80, 80], [40, 80]]
"""
    sc = parse_scenario(tomllib.loads(sc_toml), "scene.toml")
    node = Node(parse_config({"node": {"vessel_id": VID}, "goal": {"source": "none"},
                              "command": {"keys_file": OPERATOR_KEYS_FILE}}), scenario=sc,
                vehicle=NullVehicle(), core=Core(AvoidingPlanner(), domain_checker, None))
    lat, lon = DATUM.to_wgs84(60.0, 60.0)
    r = node.handle_goal(signed(wire.GoalRequestMsg(VID, time.time(), "g-shoal", (wire.Waypoint(float(lat), float(lon)),))))
    assert not r.accepted and "shallower than the draught" in r.reason


@pytest.mark.slow
def test_unreachable_goal_is_an_alarm_with_the_planner_reason_not_a_crash():
    """Real planner: a goal in open water inside a closed ring of rock cannot be reached."""
    from asv_autonomy.node.app import pipeline_core
    ring = """
[[chart.land]]
name = "atoll"
polygon = [[60, 160], [140, 160], [140, 240], [60, 240], [60, 230], [130, 230], [130, 170], [70, 170], [70, 230], [60, 230]]
"""
    toml_text = SCENE_TOML.replace('[[chart.land]]\nname = "rock"\npolygon = [[140, 140], [160, 140], [160, 160], [140, 160]]\n',
                                   ring)
    sc = parse_scenario(tomllib.loads(toml_text), "atoll.toml")
    cfg = parse_config({"node": {"vessel_id": VID}, "goal": {"source": "none"},
                        "command": {"keys_file": OPERATOR_KEYS_FILE},
                        "planner": {"time_budget_s": 0.05, "max_time_s": 0.3, "max_iterations": 3000},
                        "publish": {"risk_map": False}}, "atoll")
    vehicle = NullVehicle()
    node = Node(cfg, scenario=sc, vehicle=vehicle, core=pipeline_core(cfg))
    lat, lon = DATUM.to_wgs84(100.0, 200.0)              # inside the atoll: water, not land
    r = node.handle_goal(signed(wire.GoalRequestMsg(VID, time.time(), "g-atoll", (wire.Waypoint(float(lat), float(lon)),))))
    assert r.accepted                                   # locally a fine goal; only planning can tell
    feeder = OwnShipFeeder(node)
    feeder.run.set()
    node.replanner.start()
    try:
        wait_until(lambda: node.replanner.alarm, 20.0, "alarm for the unreachable goal")
        st = node.status_msg()
        assert "no validated plan" in st.reason and st.plan_id is None
        assert (node.replanner.last_error or "").startswith(("goal_unreachable", "no_solution"))
        assert _calls(vehicle, "hold") and not _calls(vehicle, "send_plan")
        assert node.replanner._thread.is_alive()
    finally:
        feeder.close()
        node.replanner.stop()


# --------------------------------------------------------------------------- clock jumps
def test_clock_jumps_in_stamps_are_rejected_by_reason_and_plan_time_never_jumps():
    node, _, _ = _node()
    lat, lon = DATUM.to_wgs84(0.0, 0.0)
    sent = {"ownship": 0, "radar": 0}

    def own(stamp):
        node._on_ownship(_Sample(wire.encode_ownship_state(wire.OwnShipStateMsg(VID, stamp, float(lat), float(lon),
                                                                                0.0, 1.0))))
        sent["ownship"] += 1

    def radar(stamp, tid="r1"):
        node._on_radar(_Sample(wire.encode_radar_track(wire.RadarTrackMsg(VID, stamp, tid, float(lat), float(lon),
                                                                          0.0, 1.0))))
        sent["radar"] += 1

    t0 = node.clock.now_s()
    now = time.time()
    own(now)
    own(now + 3600.0)          # GNSS glitch: an hour ahead
    own(now - 86400.0)         # a day behind (week rollover, RTC reset)
    own(now + 2.0)             # small skew within ingest.stamp_jitter_s: accepted
    own(now + 0.5)             # older than the last accepted: counted out_of_order, the world model keeps the newer
    radar(now + 3600.0)
    radar(now - 3600.0)
    radar(now)
    assert node.rejected["stamp_future"] == 2 and node.rejected["stamp_past"] == 2
    assert node.rejected["out_of_order"] == 1
    assert node.received["ownship"] == 2 and node.received["radar"] == 1
    # every message counted exactly once
    assert sum(node.received.values()) + sum(node.rejected.values()) == sum(sent.values())
    own_state = node.world.ownship()
    assert own_state.stamp_s == pytest.approx(node.clock.from_utc(now + 2.0), abs=1e-6)
    # plan time follows the monotonic clock, not the stamps
    assert 0.0 <= node.clock.now_s() - t0 < 1.0
    assert {t.track_id for t in node.store.targets()} == {"radar:r1"}


def test_message_clock_recovers_from_a_bogus_first_stamp():
    node, _, _ = _node(node={"time_source": "messages"})
    lat, lon = DATUM.to_wgs84(0.0, 0.0)
    now = time.time()
    for k, stamp in enumerate([now + 3600.0] + [now + 0.1 * i for i in range(1, 60)]):
        node._on_ownship(_Sample(wire.encode_ownship_state(wire.OwnShipStateMsg(VID, stamp, float(lat), float(lon),
                                                                                0.0, 1.0))))
    # genuine stamps after the glitch must eventually be accepted again
    assert node.received["ownship"] > 10, dict(node.rejected)


# --------------------------------------------------------------------------- the track publisher dies and returns
@pytest.mark.integration
def test_track_publisher_session_dies_and_returns_ingest_resumes(tmp_path):
    from asv_autonomy.interfaces.zenoh_util import free_port, loopback_config, open_session
    port = free_port()
    node, _, _ = _node(zenoh={"listen": [f"tcp/127.0.0.1:{port}"], "lease_ms": 500},
                       ingest={"radar_timeout_s": 1.0})
    node.start()
    lat, lon = DATUM.to_wgs84(50.0, 50.0)

    def publish_for(seconds):
        n = 0
        with open_session(loopback_config("client", connect=[f"tcp/127.0.0.1:{port}"])) as s:
            pub = s.declare_publisher(keys.radar_track(VID, "rt1"), encoding=wire.zenoh_encoding("asv.radar_track/v1"))
            end = time.monotonic() + seconds
            while time.monotonic() < end:
                pub.put(wire.encode_radar_track(wire.RadarTrackMsg(VID, time.time(), "rt1", float(lat), float(lon),
                                                                   0.0, 0.0)))
                n += 1
                time.sleep(0.05)
        return n

    try:
        sent = publish_for(1.0)
        wait_until(lambda: node.received["radar"] >= sent - 2, 3.0, "first publisher's tracks")
        assert any(t.track_id == "radar:rt1" for t in node.store.targets())
        # the publisher is gone: the track expires (the store is swept by the publish loop)
        wait_until(lambda: not any(t.track_id == "radar:rt1" for t in node.store.targets(node.clock.now_s())), 5.0,
              "track expiry after the publisher died")
        got_before = node.received["radar"]
        sent2 = publish_for(1.0)                     # it comes back (a new session)
        wait_until(lambda: node.received["radar"] - got_before >= sent2 - 2, 3.0, "tracks after the publisher returned")
        assert any(t.track_id == "radar:rt1" for t in node.store.targets())
        assert sum(node.rejected.values()) == 0
    finally:
        node.stop()


# --------------------------------------------------------------------------- the status message stays encodable
def test_status_message_encodes_after_planning_holds_and_failures():
    """Every counter the replanner reports must be in the status contract: a field the
    schema does not know makes every status publish fail (seen once: planner.holds)."""
    node, vehicle, planner = _node()
    lat, lon = DATUM.to_wgs84(0.0, 0.0)
    node._on_ownship(_Sample(wire.encode_ownship_state(wire.OwnShipStateMsg(VID, time.time(), float(lat),
                                                                            float(lon), 0.0, 1.0))))
    node.replanner.step()               # plans (or fails) once, whatever the fake planner does
    node.replanner._hold("test")        # and one HOLD
    raw = wire.encode_status(node.status_msg())
    msg = wire.decode_status(raw)
    assert msg.planner["holds"] >= 1 and "slow_plans" in msg.planner


# --------------------------------------------------------------------------- node stalls
def test_a_stalled_node_writes_every_threads_stack_and_says_so(tmp_path, caplog):
    """publish.stall_report_s: a publish loop that does not come round in time gets every
    thread's stack written out (faulthandler, which needs no GIL) and a warning when it resumes;
    a punctual loop writes nothing."""
    node, _, _ = _node(publish={"status_period_s": 0.1, "stall_report_s": 0.6})
    stall = {"s": 0.0}
    sent = []

    def status(**kw):
        sent.append(time.monotonic())
        s, stall["s"] = stall["s"], 0.0
        time.sleep(s)
    node._publish_status = status
    stacks = tmp_path / "stacks.txt"
    with open(stacks, "w") as f:
        node.stall_dump = f
        t = threading.Thread(target=node._publish_loop, name="node-publish", daemon=True)
        with caplog.at_level(logging.WARNING, logger="asv_autonomy.node.app"):
            t.start()
            try:
                wait_until(lambda: len(sent) >= 5, 5.0, "status published")
                assert node.stalls == 0 and stacks.stat().st_size == 0     # punctual: nothing
                stall["s"] = 1.2
                wait_until(lambda: node.stalls == 1, 5.0, "stall reported")
            finally:
                node._stop.set()
                node._status_now.set()
                t.join(5.0)
                import faulthandler
                faulthandler.cancel_dump_traceback_later()
    text = stacks.read_text()
    assert "Thread" in text and "_publish_loop" in text and "status" in text, text
    assert any("node stalled" in r.getMessage() and "stacks.txt" in r.getMessage() for r in caplog.records)


def test_stall_report_must_outlast_the_status_period():
    with pytest.raises(ConfigError, match="stall_report_s"):
        parse_config({"publish": {"status_period_s": 1.0, "stall_report_s": 0.5}})
    assert parse_config({"publish": {"stall_report_s": 0}}).publish.stall_report_s == 0
