"""The simulated ArduPilot-Rover boat: vessel model (pure) and the observed
ArduPilot behaviours the uploader must handle (over loopback MAVLink)."""

import math
import time

import pytest

from asv_autonomy.geo import Datum
from asv_autonomy.mavlink.link import MavlinkLink
from asv_autonomy.mavlink.protocol import MissionClient
from asv_autonomy.mavlink.synthetic import waypoint_mission
from sim_bridge.autopilot import AutopilotConfig, SimAutopilot
from sim_bridge.clock import SimClock
from sim_bridge.vessel import VesselParams, VesselState, lookahead_heading, step

DATUM = Datum(59.4, 10.5)


# --------------------------------------------------------------------------- pure model
def test_surge_is_acceleration_limited_and_capped():
    p = VesselParams(max_speed_mps=3.0, max_accel_mps2=0.5)
    s = VesselState()
    for _ in range(20):                       # 1 s
        s = step(s, p, 10.0, 0.0, 0.05)
    assert s.surge_mps == pytest.approx(0.5, abs=1e-6)
    for _ in range(400):
        s = step(s, p, 10.0, 0.0, 0.05)
    assert s.surge_mps == pytest.approx(3.0)
    assert s.north_m > 10 and abs(s.east_m) < 1e-6


def test_turn_rate_saturates():
    p = VesselParams(max_turn_rate_rad_s=math.radians(20))
    s = VesselState(surge_mps=2.0)
    rates = []
    for _ in range(100):
        s = step(s, p, 2.0, math.pi / 2, 0.05)
        rates.append(s.yaw_rate_rad_s)
    assert max(rates) <= math.radians(20) + 1e-9
    assert s.heading_rad == pytest.approx(math.pi / 2, abs=0.05)


def test_current_drifts_the_hull_over_ground():
    p = VesselParams(current_east_mps=0.5)
    s = VesselState()
    for _ in range(200):                      # 10 s, engine stopped
        s = step(s, p, 0.0, None, 0.05)
    assert s.east_m == pytest.approx(5.0, abs=1e-6)
    assert s.course_over_ground(p) == pytest.approx(math.pi / 2)


def test_lookahead_steers_back_to_the_leg():
    # 5 m east of a northbound leg: steer west of north, toward the line.
    hd, remaining, xtrack = lookahead_heading(5.0, 0.0, (0.0, -10.0), (0.0, 50.0), 5.0)
    assert math.pi < hd < 2 * math.pi
    assert remaining == pytest.approx(50.0)
    assert xtrack == pytest.approx(5.0)


def test_clock_scales_time():
    c = SimClock(time.time() - 2.0, 5.0)
    assert c.now_s() == pytest.approx(10.0, abs=0.5)
    assert c.wall_delay_s(10.0) == pytest.approx(2.0)
    with pytest.raises(ValueError):
        SimClock(0.0, 0.0)


def test_a_wall_clock_step_does_not_move_simulated_time():
    """Safety campaign 29: the machine's clock stepped +6.1 s; read off the wall clock, that was
    12 s of simulated sailing in an instant at 2x.  The clock reads the wall once."""
    wall, mono = [1000.0], [7.0]
    c = SimClock(990.0, 2.0, wall_fn=lambda: wall[0], monotonic_fn=lambda: mono[0])
    assert c.now_s() == 20.0 and c.utc_s() == 1010.0
    assert c.wall_step_s() == 0.0
    wall[0] += 6.1
    assert c.now_s() == 20.0 and c.wall_step_s() == pytest.approx(6.1)
    mono[0] += 0.5
    assert c.now_s() == 21.0


# --------------------------------------------------------------------------- over MAVLink
def _wait(pred, timeout_s, what="condition"):
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if pred():
            return
        time.sleep(0.02)
    raise AssertionError(f"{what} not met within {timeout_s} s")


@pytest.fixture
def rig():
    ap = SimAutopilot(SimClock.start_now(16.0), DATUM, VesselState(0.0, 0.0),
                      config=AutopilotConfig(ekf_delay_s=4.0, boot_s=1.0, wp_speed_mps=3.0)).start()
    lk = MavlinkLink(ap.url(), heartbeat_timeout_s=1.5).start()
    try:
        assert lk.wait_autopilot(5.0)
        yield ap, lk, MissionClient(lk)
    finally:
        lk.close()
        ap.stop()


def _line_mission(points, speed=3.0, home=(0.0, 0.0)):
    return waypoint_mission(points, DATUM, speed, home_enu_m=home)


@pytest.mark.integration
def test_boot_modes_arming_refused_until_ekf_ready_and_home_drifts(rig):
    ap, lk, mc = rig
    hb = lk.last["HEARTBEAT"]
    assert (hb.type, hb.autopilot, lk.target_system, lk.target_component) == (11, 3, 1, 1)
    assert mc.arm() == "MAV_RESULT_FAILED"              # EKF not ready
    _wait(lambda: lk.last["HEARTBEAT"].custom_mode == 0, 3.0, "MANUAL after boot")
    _wait(lambda: ap.snapshot()["ekf_ready"], 3.0, "EKF ready")
    assert mc.arm() == "MAV_RESULT_ACCEPTED"
    home = mc.read_home()
    assert home is not None
    e, n = DATUM.to_enu(*home)
    assert 0.05 < math.hypot(e, n) < 2.0                # drifted before home was set: read it, never assume


@pytest.mark.integration
def test_mission_followed_to_completion_with_reached_and_current(rig):
    ap, lk, mc = rig
    _wait(lambda: ap.snapshot()["ekf_ready"], 3.0)
    m = _line_mission([(0, 0), (0, 30), (25, 30)])
    mc.upload_verified(m.items)
    assert mc.arm() == "MAV_RESULT_ACCEPTED"
    assert mc.set_mode(10) == "MAV_RESULT_ACCEPTED"
    _wait(lambda: ap.snapshot()["mission_state"] == 5, 10.0, "mission complete")
    snap = ap.snapshot()
    assert snap["reached"] == list(m.waypoint_seqs)
    assert math.hypot(snap["east_m"] - 25, snap["north_m"] - 30) <= 3.5     # WP_RADIUS 3 m
    assert lk.last["HEARTBEAT"].custom_mode == 10                          # stays in AUTO
    assert "MISSION_ITEM_REACHED" in lk.last
    assert lk.last["MISSION_CURRENT"].total == len(m.items) - 1


@pytest.mark.integration
def test_upload_in_auto_keeps_current_seq_then_set_current_moves_to_first_new(rig):
    ap, lk, mc = rig
    _wait(lambda: ap.snapshot()["ekf_ready"], 3.0)
    m1 = _line_mission([(0, 0), (0, 40), (0, 80), (0, 120)])
    mc.upload_verified(m1.items)
    mc.arm(); mc.set_mode(10)
    _wait(lambda: ap.snapshot()["current_seq"] >= m1.waypoint_seqs[1], 15.0, "second leg")
    seq_before = ap.snapshot()["current_seq"]
    m2 = _line_mission([(0, 50), (20, 70), (20, 120), (40, 140)], home=(0, 0))
    mc.upload_verified(m2.items)
    snap = ap.snapshot()
    assert snap["current_seq"] == seq_before                   # same seq of the new mission, not seq 1
    assert mc.set_current(m2.leg_first_seqs[0]) == "MAV_RESULT_ACCEPTED"
    tgt = ap.snapshot()["nav_target"]
    assert tgt == pytest.approx(tuple(m2.waypoints_enu_m[0]), abs=0.05)


@pytest.mark.integration
def test_shorter_mission_pitfall_and_complete_needs_hold_auto(rig):
    ap, lk, mc = rig
    _wait(lambda: ap.snapshot()["ekf_ready"], 3.0)
    m1 = _line_mission([(0, 0), (0, 20), (0, 40), (0, 60), (0, 80)])
    mc.upload_verified(m1.items)
    mc.arm(); mc.set_mode(10)
    _wait(lambda: ap.snapshot()["current_seq"] >= m1.waypoint_seqs[2], 20.0, "third leg")
    old_target = ap.snapshot()["nav_target"]
    short = _line_mission([(0, 30), (10, 35)])                 # fewer items than the current seq
    assert len(short.items) <= ap.snapshot()["current_seq"]
    mc.upload_verified(short.items)
    assert ap.snapshot()["nav_target"] == old_target           # keeps driving to the deleted target
    assert any("failed to restart" in t for t in ap.statustexts)
    _wait(lambda: ap.snapshot()["mission_state"] == 5, 20.0, "complete")
    # After completion an upload does not move it ...
    m3 = _line_mission([(0, 0), (-20, 0)])
    mc.upload_verified(m3.items)
    time.sleep(0.3)
    assert ap.snapshot()["mission_state"] == 5
    # ... until HOLD -> AUTO.
    mc.set_mode(4); mc.set_mode(10)
    _wait(lambda: ap.snapshot()["mission_state"] == 3, 2.0, "active again")
    assert ap.snapshot()["nav_target"] == pytest.approx(tuple(m3.waypoints_enu_m[0]), abs=0.05)


@pytest.mark.integration
def test_hold_stops_the_boat_and_keeps_position(rig):
    ap, lk, mc = rig
    _wait(lambda: ap.snapshot()["ekf_ready"], 3.0)
    mc.upload_verified(_line_mission([(0, 0), (0, 200)]).items)
    mc.arm(); mc.set_mode(10)
    _wait(lambda: ap.snapshot()["speed_mps"] > 2.5, 10.0, "up to speed")
    assert mc.set_mode(4) == "MAV_RESULT_ACCEPTED"
    t_hold = ap.snapshot()["sim_t"]
    _wait(lambda: ap.snapshot()["speed_mps"] < 0.2, 3.0, "stopped")
    assert ap.snapshot()["sim_t"] - t_hold <= 8.0
    p0 = ap.snapshot()
    time.sleep(1.0)                                            # 16 s simulated
    p1 = ap.snapshot()
    assert math.hypot(p1["east_m"] - p0["east_m"], p1["north_m"] - p0["north_m"]) < 1.5


@pytest.mark.integration
def test_auto_refused_without_mission(rig):
    ap, lk, mc = rig
    _wait(lambda: ap.snapshot()["ekf_ready"], 3.0)
    assert mc.set_mode(10) == "MAV_RESULT_FAILED"


@pytest.mark.integration
def test_guided_goes_to_position_target(rig):
    ap, lk, mc = rig
    _wait(lambda: ap.snapshot()["ekf_ready"], 3.0)
    assert mc.arm() == "MAV_RESULT_ACCEPTED"
    assert mc.set_mode(15) == "MAV_RESULT_ACCEPTED"
    lat, lon = DATUM.to_wgs84(20.0, 25.0)
    ts, tc = lk.targets()
    lk.send(lk.mav.set_position_target_global_int_encode(0, ts, tc, 6, 0b110111111000, int(lat * 1e7),
                                                          int(lon * 1e7), 0.0, 0, 0, 0, 0, 0, 0, 0, 0))
    _wait(lambda: math.hypot(ap.snapshot()["east_m"] - 20, ap.snapshot()["north_m"] - 25) < 3.5, 10.0, "at target")
    time.sleep(0.5)
    s = ap.snapshot()
    assert math.hypot(s["east_m"] - 20, s["north_m"] - 25) < 3.5 and s["speed_mps"] < 1.0


def test_the_simulator_reports_a_wall_clock_step():
    """A step of the machine's clock does not move simulated time, but the run's report says
    it happened (bench safety lists such runs)."""
    import threading
    from asv_autonomy.scenario import load_scenario
    from sim_bridge import runner as sim_runner
    wall_step = [0.0]
    clock = SimClock(time.time(), 4.0, wall_fn=lambda: time.time() + wall_step[0])
    sim = sim_runner.SimRunner(load_scenario("harbour"), clock, sim_runner.SimOptions(traffic=False, bridge=False))
    t = threading.Thread(target=sim._loop, daemon=True)
    t.start()
    try:
        time.sleep(0.3)
        assert sim.report()["wall_clock_steps"] == []
        wall_step[0] = 6.1
        _wait(lambda: sim.report()["wall_clock_steps"], 3.0, "step reported")
    finally:
        sim._stop.set()
        t.join(2.0)
    (step,) = sim.report()["wall_clock_steps"]
    assert step["step_s"] == pytest.approx(6.1, abs=0.05) and step["sim_t_s"] >= 0.0
