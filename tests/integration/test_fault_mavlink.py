"""Fault injection on the autopilot link, over loopback against the simulated
ArduPilot-like autopilot (signed MAVLink 2, as in deploy/):

* the link drops for 5 s during an upload: the upload completes after the link
  returns and the mission on board equals the plan's;
* the link drops for 5 s during a mission: the boat carries on (as ArduPilot does
  with FS_GCS_ENABLE = 0), the commander notices the new link session, re-sends the
  plan and the boat completes it;
* the autopilot restarts (mission lost) under a running node: the node's commander
  notices and re-sends the plan it is serving, without waiting for a replan.
"""

from __future__ import annotations

import math
import threading
import time
import tomllib

import pytest

from asv_autonomy.geo import Datum
from asv_autonomy.mavlink.mission import missions_match
from asv_autonomy.mavlink.protocol import MissionClient
from asv_autonomy.mavlink.signing import write_key
from asv_autonomy.mavlink.synthetic import plan_from_curve
from asv_autonomy.node.mavlink_commander import create
from sim_bridge.autopilot import AutopilotConfig, SimAutopilot
from sim_bridge.clock import SimClock
from sim_bridge.vessel import VesselState

from node_fakes import densify, wait_until

pytestmark = pytest.mark.integration
DATUM = Datum(59.9, 10.7)
CUT_S = 5.0


def _sim(key, port=0, speedup=8.0, start=(0.0, 0.0)):
    return SimAutopilot(SimClock.start_now(speedup), DATUM, VesselState(*start),
                        config=AutopilotConfig(ekf_delay_s=1.0, boot_s=0.3), ports=(port,), signing_key=key).start()


@pytest.fixture
def key(tmp_path):
    path = tmp_path / "signing.key"
    return write_key(path), str(path)


def _board_mission(ap, key_bytes):
    """Read the mission on board with a separate (signed) link, as a ground station would."""
    from asv_autonomy.mavlink.link import MavlinkLink
    with MavlinkLink(ap.url(), source_component=195, signing_key=key_bytes, signing_link_id=5, name="gcs") as lk:
        assert lk.wait_autopilot(5.0)
        return MissionClient(lk).download()


def test_link_drop_for_5_s_during_an_upload_completes_after_it_returns(key):
    key_bytes, key_file = key
    ap = _sim(key_bytes)
    cmd = create({"url": ap.url(), "command": "mission", "signing_key_file": key_file, "heartbeat_timeout_s": 1.0,
                  "upload_attempts": 5}, DATUM)
    cut = {"at": None}

    def hook(seq):
        if seq == 2 and cut["at"] is None:
            cut["at"] = time.monotonic()
            ap.cut_links(CUT_S)        # synchronously, inside the item handler: the rest cannot slip through
    try:
        wait_until(lambda: cmd.status()["link"] == "up", 10.0, "link up")
        ap.on_upload_item = hook
        # a winding plan: many mission items, so the cut lands mid-upload
        pts = [(0, 0)] + [(15.0 * ((-1) ** k), 20.0 * k) for k in range(1, 9)]
        cmd.send_plan(plan_from_curve(densify(pts), 2.0, plan_id="p-cut"), DATUM)
        wait_until(lambda: cut["at"] is not None, 10.0, "upload reached item 2")
        wait_until(lambda: cmd.status()["plan_id"] == "p-cut", 30.0, "upload completed after the link returned")
        assert time.monotonic() - cut["at"] >= CUT_S - 0.5     # it really waited the outage out
        st = cmd.status()
        assert st["link"] == "up" and st["heartbeat_losses"] >= 1 and st["mission_items"] > 3
        ap.on_upload_item = None
        assert missions_match(cmd.mission.items, _board_mission(ap, key_bytes)) is None
        assert ap.dropped_total["bad_signature"] == 0 and ap.dropped_total["unsigned"] == 0
    finally:
        cmd.close()
        ap.stop()


def test_link_drop_for_5_s_during_a_mission_boat_continues_and_plan_is_resent(key):
    key_bytes, key_file = key
    ap = _sim(key_bytes, speedup=8.0)
    cmd = create({"url": ap.url(), "command": "mission", "signing_key_file": key_file, "heartbeat_timeout_s": 1.0,
                  "allow_arm": True, "allow_auto": True}, DATUM)
    try:
        cmd.send_plan(plan_from_curve(densify([(0, 0), (0, 150), (20, 200)]), 3.0, plan_id="p-mission"), DATUM)
        wait_until(lambda: ap.snapshot()["mode"] == 10 and ap.snapshot()["north_m"] > 20.0, 30.0, "underway in AUTO")
        resends0 = cmd.status()["resends"]
        n_cut = ap.snapshot()["north_m"]
        ap.cut_links(CUT_S)
        wait_until(lambda: cmd.status()["link"] != "up", 3.0, "link loss noticed")
        time.sleep(CUT_S - 1.5)
        assert ap.snapshot()["north_m"] > n_cut + 10.0      # the autopilot kept driving the mission
        wait_until(lambda: cmd.status()["link"] == "up", 10.0, "link back")
        wait_until(lambda: cmd.status()["resends"] > resends0, 10.0, "plan re-sent after the outage")
        wait_until(lambda: ap.snapshot()["mission_state"] == 5, 60.0, "mission completed")
        end = ap.snapshot()
        assert math.hypot(end["east_m"] - 20.0, end["north_m"] - 200.0) < 5.0
    finally:
        cmd.close()
        ap.stop()


def test_autopilot_restart_under_a_running_node_plan_is_resent(key, tmp_path):
    """The node (fake planner) serves a plan through the real MAVLink commander; the
    autopilot reboots with an empty mission; the same plan is uploaded again."""
    from asv_autonomy.node.app import Core, Node
    from asv_autonomy.node.config import parse_config
    from asv_autonomy.interfaces import wire
    from asv_autonomy.scenario import parse_scenario
    from node_fakes import AvoidingPlanner, SCENE_TOML, domain_checker

    key_bytes, key_file = key
    ap = _sim(key_bytes)
    port = ap.ports[0]
    sc = parse_scenario(tomllib.loads(SCENE_TOML.replace("lat_deg = 59.9", f"lat_deg = {DATUM.lat_deg}")
                                      .replace("lon_deg = 10.7", f"lon_deg = {DATUM.lon_deg}")), "scene.toml")
    cfg = parse_config({"node": {"vessel_id": "mavboat"}, "replan": {"period_s": 30.0},
                        "mavlink": {"url": ap.url(), "command": "mission", "signing_key_file": key_file, "heartbeat_timeout_s": 1.0},
                        "publish": {"risk_map": False}}, "restart-test")
    vehicle = create(cfg.mavlink, sc.datum)
    node = Node(cfg, scenario=sc, vehicle=vehicle, core=Core(AvoidingPlanner(), domain_checker, None))
    stop = threading.Event()

    class _S:
        def __init__(self, b):
            self.payload = type("P", (), {"to_bytes": lambda _self: b})()

    def feed():
        lat, lon = sc.datum.to_wgs84(0.0, 0.0)
        while not stop.is_set():
            node._on_ownship(_S(wire.encode_ownship_state(wire.OwnShipStateMsg("mavboat", time.time(), float(lat),
                                                                               float(lon), 0.0, 0.0))))
            time.sleep(0.1)

    t = threading.Thread(target=feed, daemon=True)
    node.replanner.start()
    t.start()
    try:
        wait_until(lambda: vehicle.status()["uploads"] >= 1, 20.0, "first upload")
        served = node.replanner.served.plan.plan_id
        runs = node.replanner.runs
        ap.stop()                                         # reboot: the mission is lost
        wait_until(lambda: vehicle.status()["link"] == "down", 5.0, "link loss noticed")
        ap = _sim(key_bytes, port=port)
        assert ap.snapshot()["items"] == 0
        wait_until(lambda: vehicle.status()["uploads"] >= 2, 20.0, "plan re-sent to the rebooted autopilot")
        st = node.status_msg().vehicle
        assert st["resends"] == 1 and st["plan_id"] == served
        assert node.replanner.runs - runs <= 1            # re-sent, not re-planned (period 30 s)
        assert ap.snapshot()["items"] == st["mission_items"]
    finally:
        stop.set()
        t.join(2)
        node.replanner.stop()
        vehicle.close()
        ap.stop()
