"""The MAVLink VehicleCommander against the simulated autopilot over loopback."""

import math
import time

import numpy as np
import pytest

from asv_autonomy.geo import Datum
from asv_autonomy.mavlink.signing import write_key
from asv_autonomy.mavlink.synthetic import plan_from_curve
from asv_autonomy.node.mavlink_commander import CommanderConfig, create
from asv_autonomy.node.vehicle import VehicleCommander
from sim_bridge.autopilot import AutopilotConfig, SimAutopilot
from sim_bridge.clock import SimClock
from sim_bridge.vessel import VesselState

from node_fakes import densify, wait_until
from repo_paths import REPO

DATUM = Datum(59.4, 10.5)


def _sim(port=0, key=None, speedup=16.0):
    return SimAutopilot(SimClock.start_now(speedup), DATUM, VesselState(0.0, 0.0),
                        config=AutopilotConfig(ekf_delay_s=2.0, boot_s=0.5), ports=(port,),
                        signing_key=key).start()


def test_config_errors_name_the_field():
    with pytest.raises(ValueError, match="mavlink.allow_arm"):
        CommanderConfig.from_dict({"allow_arm": "yes"})
    with pytest.raises(ValueError, match="mavlink.bogus"):
        CommanderConfig.from_dict({"bogus": 1})
    with pytest.raises(ValueError, match="mavlink.url"):
        CommanderConfig.from_dict({"url": "serial:/dev/ttyS0"})
    with pytest.raises(ValueError, match="mavlink.xtrack_tolerance_m"):
        CommanderConfig.from_dict({"xtrack_tolerance_m": -1})
    assert CommanderConfig.from_dict({"allow_auto": True, "retries": 3}).retries == 3
    assert CommanderConfig.from_dict({}).command == "guided"
    with pytest.raises(ValueError, match="mavlink.keep_schedule: removed.*decisions/006"):
        CommanderConfig.from_dict({"keep_schedule": True})
    with pytest.raises(ValueError, match="mavlink.command"):
        CommanderConfig.from_dict({"command": "teleport"})


@pytest.mark.integration
def test_never_arms_or_engages_auto_unless_allowed():
    ap = _sim()
    cmd = create({"url": ap.url(), "command": "mission"}, DATUM)
    try:
        assert isinstance(cmd, VehicleCommander)
        cmd.send_plan(plan_from_curve(densify([(0, 0), (0, 40), (30, 60)]), 2.0, plan_id="p1"), DATUM)
        wait_until(lambda: cmd.status()["plan_id"] == "p1", 10.0, "upload")
        time.sleep(1.0)
        snap = ap.snapshot()
        assert snap["armed"] is False and snap["mode"] == 0
        assert snap["items"] == cmd.status()["mission_items"]
    finally:
        cmd.close()
        ap.stop()


@pytest.mark.integration
def test_replan_mid_mission_continues_forward():
    ap = _sim()
    cmd = create({"url": ap.url(), "command": "mission", "allow_arm": True, "allow_auto": True}, DATUM)
    try:
        p1 = plan_from_curve(densify([(0, 0), (0, 60), (10, 90), (10, 160)]), 3.0, plan_id="p1")
        cmd.send_plan(p1, DATUM)
        wait_until(lambda: ap.snapshot()["north_m"] > 70.0, 30.0, "boat past the first waypoints")
        s = ap.snapshot()
        start = (s["east_m"], s["north_m"])
        # The replan starts where the boat is and swings east around a (new) obstacle.
        p2 = plan_from_curve(densify([start, (start[0] + 15, start[1] + 25), (40, start[1] + 60)]), 3.0,
                             plan_id="p2")
        cmd.send_plan(p2, DATUM)
        norths = []
        t_end = time.monotonic() + 20.0
        while time.monotonic() < t_end and ap.snapshot()["mission_state"] != 5:
            norths.append(ap.snapshot()["north_m"])
            time.sleep(0.05)
        st = cmd.status()
        assert st["plan_id"] == "p2" and st["uploads"] >= 2 and st["set_current"] >= 1
        # Forward only: the boat never turned back toward the old or new start.
        assert min(np.diff(norths)) > -0.3
        end = ap.snapshot()
        assert end["mission_state"] == 5
        assert math.hypot(end["east_m"] - 40, end["north_m"] - (start[1] + 60)) < 4.0
    finally:
        cmd.close()
        ap.stop()


@pytest.mark.integration
def test_hold_and_resume():
    ap = _sim()
    cmd = create({"url": ap.url(), "command": "mission", "allow_arm": True, "allow_auto": True}, DATUM)
    try:
        cmd.send_plan(plan_from_curve(densify([(0, 0), (0, 200)]), 3.0, plan_id="p1"), DATUM)
        wait_until(lambda: ap.snapshot()["speed_mps"] > 2.0, 20.0, "moving")
        cmd.hold("no validated plan")
        wait_until(lambda: ap.snapshot()["mode"] == 4, 5.0, "HOLD")
        st = cmd.status()
        assert st["holding"] and st["hold_reason"] == "no validated plan"
        wait_until(lambda: ap.snapshot()["speed_mps"] < 0.2, 5.0, "stopped")
        # A plan sent while holding is kept, not driven.
        cmd.send_plan(plan_from_curve(densify([(ap.snapshot()["east_m"], ap.snapshot()["north_m"]), (0, 200)]), 3.0,
                                      plan_id="p2"), DATUM)
        time.sleep(0.5)
        assert ap.snapshot()["mode"] == 4
        cmd.resume()
        wait_until(lambda: ap.snapshot()["mode"] == 10 and ap.snapshot()["speed_mps"] > 1.0, 10.0, "AUTO again")
        wait_until(lambda: cmd.status()["plan_id"] == "p2", 5.0, "p2 uploaded")
        assert not cmd.status()["holding"]
    finally:
        cmd.close()
        ap.stop()


@pytest.mark.integration
def test_autopilot_restart_plan_is_resent(tmp_path):
    key = write_key(tmp_path / "k.hex")
    ap = _sim(key=key)
    port = ap.ports[0]
    cmd = create({"url": ap.url(), "command": "mission", "signing_key_file": str(tmp_path / "k.hex"), "heartbeat_timeout_s": 1.0}, DATUM)
    try:
        cmd.send_plan(plan_from_curve(densify([(0, 0), (0, 50), (20, 80)]), 2.0, plan_id="p1"), DATUM)
        wait_until(lambda: cmd.status()["uploads"] == 1, 10.0, "first upload")
        ap.stop()
        wait_until(lambda: cmd.status()["link"] == "down", 5.0, "link down noticed")
        ap = _sim(port=port, key=key)             # a fresh autopilot: empty mission
        assert ap.snapshot()["items"] == 0
        wait_until(lambda: cmd.status()["uploads"] == 2, 15.0, "re-sent after restart")
        assert cmd.status()["resends"] == 1
        assert ap.snapshot()["items"] == cmd.status()["mission_items"]
        assert cmd.status()["signed"] and ap.dropped_total["bad_signature"] == 0
    finally:
        cmd.close()
        ap.stop()


@pytest.mark.integration
@pytest.mark.slow
def test_autopilot_process_killed_and_restarted_plan_is_resent(tmp_path):
    import subprocess
    import sys
    from asv_autonomy.interfaces.zenoh_util import free_port

    repo = REPO
    port = free_port()

    def start():
        ready = tmp_path / f"ready-{time.monotonic_ns()}.json"
        p = subprocess.Popen([sys.executable, "-m", "asv_autonomy_tools", "sim", "harbour", "--no-zenoh", "--port", str(port),
                              "--ekf-delay-s", "0.5", "--ready-file", str(ready)], cwd=repo,
                             stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        wait_until(lambda: ready.exists() or p.poll() is not None, 20.0, "sim process up")
        assert p.poll() is None
        return p

    proc = start()
    cmd = None
    try:
        cmd = create({"url": f"tcp:127.0.0.1:{port}", "command": "mission", "heartbeat_timeout_s": 1.0}, DATUM)
        plan = plan_from_curve(densify([(30, 40), (60, 40), (90, 45)]), 2.0, plan_id="p1")
        cmd.send_plan(plan, DATUM)
        wait_until(lambda: cmd.status()["uploads"] == 1, 15.0, "first upload")
        proc.kill()                                  # a crash, not a clean exit
        proc.wait(5)
        wait_until(lambda: cmd.status()["link"] == "down", 5.0, "link loss noticed")
        proc = start()
        wait_until(lambda: cmd.status()["uploads"] == 2, 20.0, "plan re-sent to the new autopilot process")
        st = cmd.status()
        assert st["resends"] == 1 and st["plan_id"] == "p1"
    finally:
        if cmd is not None:
            cmd.close()
        if proc.poll() is None:
            proc.terminate()
            proc.wait(10)


@pytest.mark.integration
def test_equivalent_replan_is_not_reuploaded_but_a_different_one_is():
    ap = _sim()
    cmd = create({"url": ap.url(), "command": "mission", "allow_arm": True, "allow_auto": True}, DATUM)
    try:
        pts = [(0, 0), (0, 60), (30, 100), (30, 200)]
        cmd.send_plan(plan_from_curve(densify(pts), 3.0, plan_id="p1"), DATUM)
        wait_until(lambda: ap.snapshot()["north_m"] > 20.0 and cmd.status()["mission_state"] == "ACTIVE", 20.0, "driving")
        s = ap.snapshot()
        here = (s["east_m"], s["north_m"])
        # The periodic replan finds the same path (from where the boat is now, 0.2 m off): nothing to send.
        same = [here] + [(e + 0.2, n) for e, n in pts[1:]]
        cmd.send_plan(plan_from_curve(densify(same), 3.0, plan_id="p2"), DATUM)
        wait_until(lambda: cmd.status()["last_plan_id"] == "p2", 5.0, "p2 handled")
        st = cmd.status()
        assert st["uploads"] == 1 and st["uploads_skipped"] == 1 and st["plan_id"] == "p1"
        # A real change (swing west) is uploaded.
        other = [here, (here[0] - 20, here[1] + 30), (-20, 200)]
        cmd.send_plan(plan_from_curve(densify(other), 3.0, plan_id="p3"), DATUM)
        wait_until(lambda: cmd.status()["plan_id"] == "p3", 5.0, "p3 uploaded")
        assert cmd.status()["uploads"] == 2
    finally:
        cmd.close()
        ap.stop()
