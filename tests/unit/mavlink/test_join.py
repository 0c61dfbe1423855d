"""Joining a mission from where the boat is: the pure decision (mavlink.join) and the commander
acting on it against the simulated autopilot over loopback."""

import math
import time

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from asv_autonomy.geo import Datum
from asv_autonomy.mavlink.join import (JoinModel, VehiclePose, aligned, plan_join, predicted_turn,
                                       chart_join_check)
from asv_autonomy.mavlink.mission import plan_to_mission
from asv_autonomy.mavlink.synthetic import plan_from_curve
from asv_autonomy.node.mavlink_commander import create
from asv_autonomy.world.chart import Bounds, Polygon, build_chart
from asv_autonomy.world.snapshot import OwnShipState
from sim_bridge.autopilot import AutopilotConfig, SimAutopilot
from sim_bridge.clock import SimClock
from sim_bridge.vessel import VesselState

from node_fakes import densify, wait_until
from repo_paths import FIXTURES

DATUM = Datum(59.4, 10.5)
WEST = 1.5 * math.pi


def wall_check(east_min_m: float):
    """Land everywhere west of ``east_min_m`` (a straight shore), no traffic."""
    def check(pts, t):
        pts = np.asarray(pts)
        i = int(np.argmin(pts[:, 0]))
        return None if pts[i, 0] >= east_min_m else f"ashore at ({pts[i, 0]:.1f}, {pts[i, 1]:.1f})"
    return check


def north_mission(plan_id="p1", speed=2.0, start=(0.0, -10.0)):
    plan = plan_from_curve(densify([start, (start[0], 100.0)]), speed, plan_id=plan_id)
    return plan, plan_to_mission(plan, DATUM)


def test_on_the_plan_follows_without_asking_the_check():
    plan, m = north_mission()
    asked = []
    pose = VehiclePose(1.0, 0.0, math.radians(10.0), 2.0, math.radians(10.0))
    j = plan_join(m, pose, m.leg_first_seqs[0], lambda p, t: asked.append(1) or "never", JoinModel(),
                  plan.smoothed_enu_m)
    assert j.action == "follow" and "on the plan" in j.reason and not asked
    assert j.seq == m.leg_first_seqs[0]


def test_a_wide_turn_into_land_slows_and_a_tight_spot_holds():
    plan, m = north_mission()
    pose = VehiclePose(0.0, 0.0, WEST, 0.0)        # stopped, facing west, 90 degrees off the leg
    open_water = plan_join(m, pose, m.leg_first_seqs[0], wall_check(-50.0), JoinModel(), plan.smoothed_enu_m, 2.0)
    assert open_water.action == "follow" and "passes at 2.0 m/s" in open_water.reason
    # at 2 m/s the boat comes round on a 10 m circle: it would sweep 10 m west; slowly, about 2.5 m
    slow = plan_join(m, pose, m.leg_first_seqs[0], wall_check(-5.0), JoinModel(), plan.smoothed_enu_m, 2.0)
    assert slow.action == "slow" and slow.speed_mps == pytest.approx(0.5)
    assert slow.seq == m.waypoint_seqs[slow.waypoint_index]    # the waypoint itself: its speed item is skipped
    assert float(np.min(slow.path_enu_m[:, 0])) >= -5.0
    hold = plan_join(m, pose, m.leg_first_seqs[0], wall_check(-1.0), JoinModel(), plan.smoothed_enu_m, 2.0)
    assert hold.action == "hold" and "ashore" in hold.reason


def test_a_boat_under_way_brakes_before_it_turns():
    plan, m = north_mission()
    pose = VehiclePose(0.0, 0.0, WEST, 2.0, WEST)
    pts, _ = predicted_turn(pose, (0.0, 50.0), speed_mps=0.5, radius_m=2.0,
                            lead_m=2.0 + (4.0 - 0.25) / (2 * 0.5))
    assert float(np.min(pts[:, 0])) < -5.0     # 2 m of helm lag and 3.75 m of braking first
    j = plan_join(m, pose, m.leg_first_seqs[0], wall_check(-5.0), JoinModel(), plan.smoothed_enu_m, 2.0)
    assert j.action == "hold"


def test_where_the_plan_starts_the_planners_judgement_stands():
    curve = densify([(0.0, 0.0), (0.0, 50.0)])
    plan = plan_from_curve(curve, np.r_[0.0, np.full(len(curve) - 1, 2.0)], plan_id="p")
    m = plan_to_mission(plan, DATUM)
    pose = VehiclePose(0.2, 0.1, WEST, 0.0)        # stopped, facing west, where a plan from rest starts
    j = plan_join(m, pose, m.leg_first_seqs[0], wall_check(-1.0), JoinModel(), plan.smoothed_enu_m,
                  float(plan.trajectory.speed_mps[0]))
    assert j.action == "follow" and "at the plan's start" in j.reason
    # ... also once it gets going on that start turn
    going = VehiclePose(-0.5, 0.3, WEST + 0.5, 0.4, WEST + 0.5)
    assert plan_join(m, going, m.leg_first_seqs[0], wall_check(-1.0), JoinModel(), plan.smoothed_enu_m,
                     0.0).action == "follow"
    # under way within the planner's start cone (60 degrees) of the first leg: the planner's lead-in
    cone = VehiclePose(0.0, 0.0, math.radians(-55.0), 2.0, math.radians(-55.0))
    assert plan_join(m, cone, m.leg_first_seqs[0], wall_check(-1.0), JoinModel(), plan.smoothed_enu_m,
                     2.0).action == "follow"
    # ... but not 90 degrees off a plan made under way, moving or stopped since: that start was never judged
    for across in (VehiclePose(0.0, 0.0, WEST, 1.0, WEST), VehiclePose(0.0, 0.0, WEST, 0.0)):
        assert plan_join(m, across, m.leg_first_seqs[0], wall_check(-1.0), JoinModel(), plan.smoothed_enu_m,
                         2.0).action == "hold"


def test_no_check_or_no_state_behaves_as_before():
    plan, m = north_mission()
    pose = VehiclePose(0.0, 0.0, WEST, 0.0)
    assert plan_join(m, pose, 1, None).action == "follow"
    assert plan_join(m, VehiclePose(float("nan"), 0.0, 0.0), 1, wall_check(0.0)).action == "follow"


def test_aligned():
    assert aligned(VehiclePose(0, 0, math.radians(5.0)), (0.0, 20.0))
    assert not aligned(VehiclePose(0, 0, math.radians(40.0)), (0.0, 20.0))
    assert aligned(VehiclePose(0, 19.5, math.radians(90.0)), (0.0, 20.0))     # on top of it


def _shore_chart():
    return build_chart(Bounds(-60, 60, -40, 120), (Polygon("shore", ((-60, -40), (-6, -40), (-6, 120), (-60, 120))),),
                       resolution_m=0.5)


def test_chart_check_keeps_the_planners_land_clearance():
    check = chart_join_check(_shore_chart(), 2.0)
    pts = np.array([[0.0, 0.0], [-3.0, 2.0]])
    assert check(pts, np.array([0.0, 2.0])) is None                  # 3 m from the shore, 2 needed
    assert "from land" in check(np.array([[-4.5, 2.0]]), np.array([0.0]))
    assert "from land" in check(np.array([[500.0, 2.0]]), np.array([0.0]))     # off the chart


# --------------------------------------------------------------------------- against the simulator
def _sim(heading_rad: float, unsupported_commands: tuple[int, ...] = ()):
    return SimAutopilot(SimClock.start_now(8.0), DATUM, VesselState(0.0, 0.0, heading_rad),
                        config=AutopilotConfig(ekf_delay_s=1.0, boot_s=0.3, unsupported_commands=unsupported_commands),
                        ports=(0,)).start()


def _trace(ap, until, timeout_s):
    out = []
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        s = ap.snapshot()
        out.append((s["east_m"], s["north_m"], s["speed_mps"], s["heading_rad"], s["mode"]))
        if until(s):
            break
        time.sleep(0.02)
    return np.array(out)


@pytest.mark.integration
@pytest.mark.parametrize("firmware", ["current", "without DO_SET_MISSION_CURRENT"])
def test_commander_joins_slowly_where_the_turn_at_speed_would_go_ashore(firmware):
    """Also on firmware that refuses the command form of set-current: the waypoint made current
    before AUTO goes as MISSION_SET_CURRENT there, as it does along the mission."""
    ap = _sim(WEST, () if firmware == "current" else (mavlink2.MAV_CMD_DO_SET_MISSION_CURRENT,))
    engaged_from = []          # the item AUTO is entered at (set before AUTO, or None: the first)
    enter_auto = ap._enter_auto

    def recording_enter_auto():
        engaged_from.append(ap.resume_seq)
        enter_auto()
    ap._enter_auto = recording_enter_auto
    cmd = create({"url": ap.url(), "command": "mission", "allow_arm": True, "allow_auto": True}, DATUM)
    cmd.set_join_check(wall_check(-5.0), JoinModel())
    try:
        plan, _ = north_mission()
        cmd.send_plan(plan, DATUM)
        tr = _trace(ap, lambda s: s["north_m"] > 30.0, 60.0)
        st = cmd.status()
        assert tr[-1, 1] > 30.0, "the boat never got going"
        assert st["join_slow"] == 1 and st["join_holds"] == 0, st
        # engaged at the waypoint, past its leg's speed item, not at the mission's first item
        with ap._lock:
            items = list(ap.items)
        assert len(engaged_from) == 1 and engaged_from[0] is not None, engaged_from
        assert items[engaged_from[0]].command == mavlink2.MAV_CMD_NAV_WAYPOINT
        assert items[engaged_from[0] - 1].command == mavlink2.MAV_CMD_DO_CHANGE_SPEED
        assert float(np.min(tr[:, 0])) > -5.0            # came round inside the shore
        turning = tr[np.abs(np.angle(np.exp(1j * tr[:, 3]))) > math.radians(30.0)]     # heading > 30 deg off north
        # ... slowly from the moment AUTO is engaged: the slow speed is commanded with it, not once
        # the heartbeat shows AUTO (the boat had 0.8-0.96 m/s by then, set off at WP_SPEED)
        assert len(turning) and float(np.max(turning[:, 2])) < JoinModel().slow_speed_mps + 0.1
        assert float(np.max(tr[:, 2])) > 1.5             # then at the leg's speed again
    finally:
        cmd.close()
        ap.stop()


@pytest.mark.integration
def test_commander_holds_when_the_boat_cannot_join_and_goes_on_a_plan_from_there():
    ap = _sim(WEST)
    cmd = create({"url": ap.url(), "command": "mission", "allow_arm": True, "allow_auto": True}, DATUM)
    asked = []
    cmd.set_join_check(wall_check(-1.0), JoinModel())
    cmd.set_join_hold_callback(asked.append)
    try:
        plan, _ = north_mission()
        cmd.send_plan(plan, DATUM)
        wait_until(lambda: cmd.status()["join_holds"] >= 1, 30.0, "join refused")
        time.sleep(1.0)
        s, st = ap.snapshot(), cmd.status()
        assert st["join_refused_plan_id"] == "p1" and asked and "cannot join" in asked[0]
        assert s["mode"] != 10 and math.hypot(s["east_m"], s["north_m"]) < 0.5     # never engaged: still there
        assert st["join_holds"] == 1          # refused once, not every tick
        # a plan made from where the boat is (stopped, facing west): its own start, judged by the planner
        curve = densify([(0.0, 0.0), (-0.5, 2.0), (0.0, 4.0), (0.0, 40.0)])
        here = plan_from_curve(curve, np.r_[0.0, np.full(len(curve) - 1, 1.0)], plan_id="p2")
        cmd.send_plan(here, DATUM)
        wait_until(lambda: ap.snapshot()["mode"] == 10 and ap.snapshot()["north_m"] > 10.0, 60.0, "under way on p2")
        assert cmd.status()["join_holds"] == 1
    finally:
        cmd.close()
        ap.stop()


@pytest.mark.integration
def test_commander_guard_slows_a_boat_that_left_the_plan():
    """After the upload: the boat is pushed 90 degrees off its leg (as a truncated old mission did in
    safety campaign 20): the guard notices on its next tick, not only at upload."""
    ap = _sim(0.0)
    cmd = create({"url": ap.url(), "command": "mission", "allow_arm": True, "allow_auto": True}, DATUM)
    cmd.set_join_check(wall_check(-14.0), JoinModel())
    try:
        plan, _ = north_mission(start=(0.0, 0.0))
        cmd.send_plan(plan, DATUM)
        wait_until(lambda: ap.snapshot()["speed_mps"] > 1.5, 30.0, "under way")
        assert cmd.status()["join_slow"] == 0
        with ap._lock:      # a gust of the simulator: heading west at speed, 8 m off the leg
            ap.state = VesselState(-8.0, ap.state.north_m, WEST, 0.6)
        wait_until(lambda: cmd.status()["join_slow"] + cmd.status()["join_holds"] >= 1, 10.0, "guard acted")
    finally:
        cmd.close()
        ap.stop()


# --------------------------------------------------------------------------- the node's side
class _JoinAwareVehicle:
    """A vehicle that takes the node's join check and hold callback, as the MAVLink commander does."""

    def __init__(self):
        from asv_autonomy.node.vehicle import NullVehicle
        self._null = NullVehicle()
        self.check = self.model = self.callback = None

    def __getattr__(self, name):
        return getattr(self._null, name)

    def set_join_check(self, check, model):
        self.check, self.model = check, model

    def set_join_hold_callback(self, callback):
        self.callback = callback


def test_node_checks_joins_on_its_chart_and_replans_when_the_vehicle_cannot_join():
    import tomllib

    from asv_autonomy.node.app import Node
    from asv_autonomy.node.config import parse_config
    from asv_autonomy.scenario import parse_scenario
    from node_fakes import SCENE_TOML, fake_core

    sc = parse_scenario(tomllib.loads(SCENE_TOML), "scene.toml")     # a rock at (140..160, 140..160)
    veh = _JoinAwareVehicle()
    node = Node(parse_config({"node": {"vessel_id": "v"}}), scenario=sc, core=fake_core(), vehicle=veh)
    rp = node.replanner
    try:
        assert veh.check is not None and veh.callback is not None
        assert veh.model.slow_speed_mps == pytest.approx(0.5)        # planner.start_turn_speed_mps
        assert veh.model.start_cone_deg == pytest.approx(60.0)       # planner.max_start_turn_deg
        assert veh.model.min_turn_radius_m == pytest.approx(sc.limits.min_turn_radius_m)
        assert "from land" in veh.check(np.array([[150.0, 138.5]]), np.array([0.0]))
        assert veh.check(np.array([[0.0, 10.0]]), np.array([0.0])) is None
        node.world.set_ownship(OwnShipState(0.0, 0.0, 0.0, 0.0, None, node.clock.now_s()))
        assert rp.step() == "no_plan"
        rp.start()
        veh.callback("plan x: the boat cannot join it from where it is")
        wait_until(lambda: rp.replans["join"] >= 1, 10.0, "a replan for the join")
        assert rp.planner.calls[-1][3] is True          # with the quick (urgent) settings
    finally:
        rp.stop()
        node.vehicle.close()


def test_campaign_20s_grounding_is_caught_where_the_boat_left_the_plan():
    """Safety campaign 20, channel-0@0.5 (tests/fixtures/safety/x20/): plan initial-8 was
    uploaded at t = 66.0 s with the boat on it; the boat, still on the old (truncated) mission,
    swung on to heading 286 beside the drying patch and then turned wide at the leg's 2 m/s into
    it.  The guard's decision on the recorded world: follow at 66 s, hold at 68 s."""
    from asv_autonomy_tools.experiments.replay_plan import replay_point

    rec = FIXTURES / "safety/x20/channel-0-a0.5.jsonl.gz"
    decisions = {}
    for at in (66.0, 68.0):
        p = replay_point(rec, at)
        s, o = p.snapshot, p.snapshot.ownship
        m = plan_to_mission(p.followed, p.scenario.datum)
        pose = VehiclePose(o.east_m, o.north_m, o.heading_rad, o.speed_mps, o.course_rad)
        j = plan_join(m, pose, m.resume_seq(o.east_m, o.north_m, now_s=s.stamp_s),
                      chart_join_check(s.chart, s.limits.land_clearance_m),
                      JoinModel.from_limits(s.limits), p.followed.smoothed_enu_m,
                      float(p.followed.trajectory.speed_mps[0]))
        decisions[at] = (p.followed.plan_id, j.action, j.reason)
    assert decisions[66.0][:2] == ("initial-8", "follow"), decisions
    assert decisions[68.0][:2] == ("initial-8", "hold") and "from land" in decisions[68.0][2], decisions
