"""Against the real autopilot: ArduPilot Rover SITL 4.7.0-dev (boat frame).

SITL is looked for at ``$ASV_ARDUPILOT_SITL`` and ``../shared/sitl/start-sitl.sh`` beside the
checkout (sim_bridge/ardupilot_sitl.py); without it these tests are skipped, saying where they
looked.  Each test starts its own SITL instance on free ports and stops it by its PID.
"""

from __future__ import annotations

import argparse
import io
import math
import time

import pytest

from asv_autonomy.geo import Datum
from asv_autonomy.mavlink.mission import NAV_COMMANDS
from asv_autonomy.mavlink.protocol import MissionClient
from asv_autonomy.mavlink.synthetic import plan_from_curve
from asv_autonomy_tools import demo
from asv_autonomy.node.mavlink_commander import create
from sim_bridge.ardupilot_sitl import find_sitl, sitl_skip_reason, start_sitl

from node_fakes import densify, wait_until
from sitl_probe import MavProbe

SKIP = sitl_skip_reason()
pytestmark = [pytest.mark.sitl, pytest.mark.integration, pytest.mark.slow,
              pytest.mark.skipif(SKIP is not None, reason=SKIP or "")]

AUTO, HOLD, GUIDED = 10, 4, 15


def _demo_args(*argv):
    p = argparse.ArgumentParser()
    demo.configure_parser(p)
    return p.parse_args(list(argv))


@pytest.mark.parametrize("scene, speedup", [("harbour", 5), ("open_water", 5)])
def test_closed_loop_on_ardupilot_arrives_on_time_without_stopping(scene, speedup, tmp_path):
    out = io.StringIO()
    r = demo.run_demo(_demo_args(scene, "--sitl", "--speedup", str(speedup), "--headless", "--no-monitor",
                                 "--timeout-s", "300", "--keep-logs", str(tmp_path)), out=out)
    where = f"(logs in {tmp_path}; report {r})"
    assert r["arrived"], where
    assert r["collisions"] == 0 and r["groundings"] == 0, where
    assert all(v > 0 for v in r["min_hull_margin_m"].values()), where
    # every traffic message taken: one time base (the simulator's traffic runs on SITL's clock)
    assert r["rejected"] == {}, where
    assert r["received"].get("radar", 0) > 20 and r["received"].get("ais", 0) > 10, where
    # sailed as planned: on time within 15 % of the plan it set off on, no stop on the way, engaged
    # once (GUIDED) and held at the goal
    assert r["planned_s"] and r["sailed_s"] <= 1.15 * r["planned_s"], where
    assert r["stops"] == [], where
    assert r["mode_changes"] <= 2 and r["vehicle_holds"] <= 2, where
    assert r["planner"]["not_following_alarms"] == 0, where


def test_a_boat_that_does_not_answer_its_setpoints_raises_an_alarm_and_is_held(tmp_path):
    """WP_SPEED 0.05 m/s caps every GUIDED speed: ArduPilot takes the setpoints and the boat does
    not make way - what the node must notice."""
    r = demo.run_demo(_demo_args("harbour", "--sitl", "--speedup", "8", "--headless", "--no-monitor",
                                 "--timeout-s", "30", "--sitl-param", "WP_SPEED=0.05",
                                 "--keep-logs", str(tmp_path)), out=io.StringIO())
    assert r["planner"]["not_following_alarms"] >= 1, r
    assert r["vehicle_holds"] >= 1 and r["collisions"] == 0, r


DATUM = Datum(63.4403593, 10.4006027)


def _mission_on_board(probe: MavProbe):
    return MissionClient(probe.link, timeout_s=2.0).download()


def test_mission_protocol_against_ardupilot(tmp_path):
    """Upload and read-back, replan in AUTO with set-current, a shorter mission, Mission Complete
    (HOLD -> AUTO), and SITL killed and restarted mid-mission: the plan is sent again."""
    path = find_sitl()
    params = {"WP_SPEED": 3.0, "WP_RADIUS": 2.0}
    sitl = start_sitl(path, home=(DATUM.lat_deg, DATUM.lon_deg, 0.0, 0.0), speedup=10, parameters=params,
                      workdir=tmp_path / "sitl")
    probe = cmd = None
    try:
        probe = MavProbe(sitl.url(0), DATUM)            # SERIAL0: starts SITL's clock
        cmd = create({"url": sitl.url(1), "command": "mission", "allow_arm": True, "allow_auto": True,
                      "heartbeat_timeout_s": 2.0}, DATUM)
        wait_until(probe.ekf_ready, 60.0, "SITL's EKF using GPS")
        s = probe.wait(lambda s: s["east_m"] is not None, 10.0, "a position")
        e0, n0 = s["east_m"], s["north_m"]

        # 1. upload + read-back
        p1 = plan_from_curve(densify([(e0, n0), (e0, n0 + 60), (e0 + 10, n0 + 90), (e0 + 10, n0 + 200)]), 2.5,
                             plan_id="p1")
        cmd.send_plan(p1, DATUM)
        wait_until(lambda: cmd.status()["uploads"] >= 1, 20.0, "p1 uploaded")
        sent = cmd.mission.items
        on_board = _mission_on_board(probe)
        assert len(on_board) == len(sent)
        for a, b in zip(sent[1:], on_board[1:]):     # item 0 is home: ArduPilot ignores it
            assert a.command == b.command and abs(a.x - b.x) <= 1 and abs(a.y - b.y) <= 1

        # 2. armed and in AUTO, under way north
        s = probe.wait(lambda s: s["mode"] == AUTO and s["armed"] and s["north_m"] > n0 + 30, 40.0, "sailing p1")

        # 3. replan in AUTO: a new mission from where the boat is, swinging east; the boat goes on
        #    along it (DO_SET_MISSION_CURRENT), never back to its first waypoint
        e1, n1 = s["east_m"], s["north_m"]
        p2 = plan_from_curve(densify([(e1, n1), (e1 + 15, n1 + 30), (e1 + 60, n1 + 70)]), 2.5, plan_id="p2")
        cmd.send_plan(p2, DATUM)
        wait_until(lambda: cmd.status()["plan_id"] == "p2" and cmd.status()["set_current"] >= 1, 20.0, "p2 current")
        s = probe.wait(lambda s: s["east_m"] > e1 + 20, 40.0, "the boat turned onto p2")
        assert s["north_m"] > n1, "went back along the old path"

        # 4. a mission shorter than the current seq: made current from its own first leg
        e2, n2 = s["east_m"], s["north_m"]
        p3 = plan_from_curve(densify([(e2, n2), (e2 + 30, n2 + 15)]), 2.0, plan_id="p3")
        cmd.send_plan(p3, DATUM)
        wait_until(lambda: cmd.status()["plan_id"] == "p3", 20.0, "p3 uploaded")
        s = probe.wait(lambda s: s["mission_state"] == 5, 60.0, "Mission Complete at p3's end")
        assert math.hypot(s["east_m"] - (e2 + 30), s["north_m"] - (n2 + 15)) < 6.0

        # 5. after Mission Complete an upload alone does not move ArduPilot: HOLD -> AUTO does
        e3, n3 = s["east_m"], s["north_m"]
        p4 = plan_from_curve(densify([(e3, n3), (e3, n3 + 80)]), 2.5, plan_id="p4")
        modes_before = cmd.status()["mode_changes"]
        cmd.send_plan(p4, DATUM)
        s = probe.wait(lambda s: s["mission_state"] == 3 and s["speed_mps"] > 1.0, 40.0, "moving again on p4")
        assert cmd.status()["mode_changes"] >= modes_before + 2

        # 6. SITL killed mid-mission and restarted (empty mission): the plan is sent again
        resends, uploads = cmd.status()["resends"], cmd.status()["uploads"]
        sitl.stop()
        wait_until(lambda: cmd.status()["link"] == "down", 10.0, "link loss noticed")
        sitl = start_sitl(path, home=(DATUM.lat_deg, DATUM.lon_deg, 0.0, 0.0), instance=sitl.instance,
                          speedup=10, parameters=params, workdir=tmp_path / "sitl2")
        wait_until(lambda: cmd.status()["resends"] > resends and cmd.status()["uploads"] > uploads, 90.0,
                   "p4 sent again to the restarted autopilot")
        assert cmd.status()["plan_id"] == "p4"
        time.sleep(0.5)
        on_board = _mission_on_board(probe)
        assert [it.command for it in on_board[1:]] == [it.command for it in cmd.mission.items[1:]]
        assert sum(it.command in NAV_COMMANDS for it in on_board) >= 2
    finally:
        if cmd is not None:
            cmd.close()
        if probe is not None:
            probe.close()
        sitl.stop()
