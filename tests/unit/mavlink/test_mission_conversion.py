"""Plan -> MAVLink mission conversion (pure)."""

import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from asv_autonomy.geo import Datum
from asv_autonomy.mavlink.mission import (
    MAV_CMD_DO_CHANGE_SPEED, MAV_CMD_NAV_WAYPOINT, MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, MissionItem,
    MissionSettings, chart_segment_checker, items_match, missions_match, plan_to_mission,
    polyline_distance, simplify_curve)
from asv_autonomy.mavlink.synthetic import arc_curve, plan_from_curve
from asv_autonomy.world.chart import Bounds, Polygon, build_chart

DATUM = Datum(59.4, 10.5)


def _nav_enu(mission, datum=DATUM):
    navs = [it for it in mission.items[1:] if it.command == MAV_CMD_NAV_WAYPOINT]
    e, n = datum.to_enu(np.array([it.lat_deg for it in navs]), np.array([it.lon_deg for it in navs]))
    return np.column_stack([e, n])


def test_straight_line_becomes_one_waypoint_plus_home_and_speed():
    curve = np.column_stack([np.linspace(0, 100, 201), np.zeros(201)])
    m = plan_to_mission(plan_from_curve(curve, 2.0), DATUM)
    cmds = [it.command for it in m.items]
    assert cmds == [MAV_CMD_NAV_WAYPOINT, MAV_CMD_DO_CHANGE_SPEED, MAV_CMD_NAV_WAYPOINT]
    assert m.items[1].param2 == pytest.approx(2.0)
    assert m.items[2].frame == MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
    end = _nav_enu(m)[-1]
    assert end == pytest.approx([100.0, 0.0], abs=0.02)   # 1e-7 deg ~ 1 cm
    assert [it.seq for it in m.items] == [0, 1, 2]


def test_curve_stays_within_tolerance_and_uses_few_points():
    curve = arc_curve(40.0, math.pi / 2, 400)
    for tol in (0.2, 1.0, 3.0):
        m = plan_to_mission(plan_from_curve(curve), DATUM, settings=MissionSettings(xtrack_tolerance_m=tol))
        poly = np.vstack([curve[:1], _nav_enu(m)])
        assert float(np.max(polyline_distance(curve, poly))) <= tol + 0.02
        # A chord of a circle of radius R with sagitta tol spans 2*acos(1 - tol/R) radians.
        optimum = math.ceil((math.pi / 2) / (2 * math.acos(1 - tol / 40.0)))
        assert m.nav_count <= 2 * optimum + 1
    tight = plan_to_mission(plan_from_curve(curve), DATUM, settings=MissionSettings(xtrack_tolerance_m=0.2))
    loose = plan_to_mission(plan_from_curve(curve), DATUM, settings=MissionSettings(xtrack_tolerance_m=3.0))
    assert tight.nav_count > loose.nav_count


def test_start_point_is_not_a_waypoint():
    curve = arc_curve(30.0, math.pi, 300)
    m = plan_to_mission(plan_from_curve(curve), DATUM)
    first = _nav_enu(m)[0]
    assert math.hypot(*(first - curve[0])) > 5.0


def test_validity_guard_splits_segment_that_cuts_land():
    # A U-turn around an island: the chord between the ends is within tolerance of nothing
    # but a 20 m tolerance would let DP take a shortcut over the island; the guard forbids it.
    bounds = Bounds(-60, 60, -60, 60)
    island = Polygon("island", ((-8, -8), (8, -8), (8, 8), (-8, 8)))
    chart = build_chart(bounds, (island,), resolution_m=0.5)
    curve = arc_curve(25.0, 1.6 * math.pi, 400)
    check = chart_segment_checker(chart, 2.0)
    loose = MissionSettings(xtrack_tolerance_m=20.0, max_leg_turn_deg=180.0)   # only the guard splits
    unguarded = plan_to_mission(plan_from_curve(curve), DATUM, settings=loose)
    guarded = plan_to_mission(plan_from_curve(curve), DATUM, settings=loose, segment_ok=check)
    seg_ok = lambda poly: all(check(*poly[i], *poly[i + 1]) for i in range(len(poly) - 1))
    assert not seg_ok(np.vstack([curve[:1], _nav_enu(unguarded)]))
    assert seg_ok(np.vstack([curve[:1], _nav_enu(guarded)]))
    assert guarded.invalid_segments == 0


def _reversal_at_the_start():
    """A boat heading north at 0.8 m/s comes round 120 degrees to starboard on a 1 m radius
    (the timed profile keeps it slow there), then runs 20 m east-south-east at 2 m/s."""
    lead = np.column_stack([np.zeros(3), np.linspace(0.0, 0.5, 3)])
    a = np.linspace(math.pi, math.pi - math.radians(120.0), 25)      # centre (1, 0.5), from its west side
    arc = np.column_stack([1.0 + 1.0 * np.cos(a), 0.5 + 1.0 * np.sin(a)])
    u = np.array([math.sin(math.radians(120.0)), math.cos(math.radians(120.0))])
    run = arc[-1] + np.linspace(0.0, 20.0, 41)[1:, None] * u
    curve = np.vstack([lead, arc[1:], run])
    speed = np.concatenate([np.full(len(lead) + len(arc) - 1, 0.8), np.full(len(run), 2.0)])
    return curve, speed


def test_a_tight_turn_at_the_start_is_kept_as_slow_legs():
    """Within 1 m of the curve, a first leg heading 67 degrees off the boat's course would do;
    an autopilot given it swings round on its own circle.  Every leg heads within
    max_leg_turn_deg of the curve it replaces, and the turn keeps its slow speed."""
    curve, speed = _reversal_at_the_start()
    heading = np.arctan2(*np.diff(curve, axis=0).T)

    def worst_turn_deg(m):
        poly = np.vstack([curve[:1], _nav_enu(m)])
        worst = 0.0
        for a, b in zip(poly[:-1], poly[1:]):
            ia = int(np.argmin(np.hypot(*(curve - a).T)))
            ib = int(np.argmin(np.hypot(*(curve - b).T)))
            chord = math.atan2(b[0] - a[0], b[1] - a[1])
            off = np.abs((heading[ia:ib] - chord + np.pi) % (2 * np.pi) - np.pi)
            worst = max(worst, math.degrees(float(np.max(off))) if ib > ia else 0.0)
        return worst

    def first_speed(m):
        return next(it.param2 for it in m.items[1:] if it.command == MAV_CMD_DO_CHANGE_SPEED)

    old = plan_to_mission(plan_from_curve(curve, speed), DATUM, settings=MissionSettings(max_leg_turn_deg=180.0))
    assert worst_turn_deg(old) > 60.0       # within 1 m of the curve, but 67 degrees off it
    m = plan_to_mission(plan_from_curve(curve, speed), DATUM)
    assert worst_turn_deg(m) <= 30.0 + 1.0
    assert first_speed(m) <= 1.0
    assert m.nav_count <= 8
    with pytest.raises(ValueError, match="max_leg_turn_deg"):
        MissionSettings.from_dict({"max_leg_turn_deg": 0})


def test_a_plan_timed_with_a_slow_start_is_commanded_with_it():
    """The planner found no valid lead-in, so the plan starts with a turn and its trajectory was
    timed slowly over the first 3 m (Plan.extra["start_turn"]): the mission splits the first leg
    there and commands the slow speed, then the plan's speed - an autopilot told 2 m/s at once
    accelerates through the turn, away from what was validated.  No slow start, no split."""
    import dataclasses
    curve = np.column_stack([np.zeros(101), np.linspace(0.0, 50.0, 101)])      # due north
    plain = plan_from_curve(curve, 2.0)
    slow = dataclasses.replace(plain, extra={"start_turn": {"leg_m": 3.0, "speed_mps": 0.5}})
    long_slow = dataclasses.replace(plain, extra={"start_turn": {"leg_m": 80.0, "speed_mps": 0.7}})
    hostile = dataclasses.replace(plain, extra={"start_turn": {"leg_m": float("nan"), "speed_mps": 0.5}})

    def legs(m):
        out, v = [], None
        for it in m.items[1:]:
            if it.command == MAV_CMD_DO_CHANGE_SPEED:
                v = it.param2
            else:
                out.append((v, tuple(np.round(_nav_enu(m)[len(out)], 1))))
        return out

    assert legs(plan_to_mission(plain, DATUM)) == [(2.0, (0.0, 50.0))]
    assert legs(plan_to_mission(slow, DATUM)) == [(0.5, (0.0, 3.0)), (2.0, (0.0, 50.0))]
    assert legs(plan_to_mission(long_slow, DATUM)) == [(pytest.approx(0.7), (0.0, 50.0))]     # slow all the way: no split
    assert legs(plan_to_mission(hostile, DATUM)) == [(2.0, (0.0, 50.0))]
    from asv_autonomy.node.mavlink_commander import CommanderConfig
    with pytest.raises(ValueError, match="moved to planner.start_turn_speed_mps"):
        CommanderConfig.from_dict({"start_turn_speed_mps": 0.5})


def test_speed_changes_emitted_where_profile_changes():
    curve = np.column_stack([np.linspace(0, 120, 241), np.zeros(241)])
    # 2 m/s, then 1 m/s on a slow stretch, then 2 m/s again; bends make waypoints at the changes.
    curve[80:160, 1] = np.linspace(0, 30, 80)
    curve[160:, 1] = 30.0
    speed = np.full(241, 2.0)
    speed[80:160] = 1.0
    m = plan_to_mission(plan_from_curve(curve, speed), DATUM)
    speeds = [it.param2 for it in m.items if it.command == MAV_CMD_DO_CHANGE_SPEED]
    assert speeds[0] == pytest.approx(2.0)
    assert 1.0 in [pytest.approx(s) for s in speeds]
    assert speeds[-1] == pytest.approx(2.0)
    # Consecutive DO_CHANGE_SPEED values differ (no redundant items).
    assert all(abs(a - b) > 0.25 for a, b in zip(speeds, speeds[1:]))


def test_constant_speed_has_single_speed_item():
    m = plan_to_mission(plan_from_curve(arc_curve(40, math.pi, 300), 1.5), DATUM)
    assert sum(it.command == MAV_CMD_DO_CHANGE_SPEED for it in m.items) == 1


def test_acceptance_radius_shrinks_on_short_legs():
    curve = arc_curve(5.0, math.pi, 200)   # tight turn -> short legs
    m = plan_to_mission(plan_from_curve(curve), DATUM,
                        settings=MissionSettings(xtrack_tolerance_m=0.1, acceptance_radius_m=3.0))
    radii = [it.param2 for it in m.items if it.command == MAV_CMD_NAV_WAYPOINT][1:]
    assert max(radii) < 3.0
    assert min(radii) >= 0.5


def test_resume_seq_skips_passed_waypoints():
    curve = np.column_stack([np.linspace(0, 100, 101), np.zeros(101)])
    curve[50:, 1] = np.linspace(0, 50, 51)
    m = plan_to_mission(plan_from_curve(curve), DATUM)
    assert m.resume_seq(0.0, 0.0) == m.leg_first_seqs[0]
    # Beyond the first waypoint -> the second leg's group
    assert m.resume_seq(60.0, 10.0) == m.leg_first_seqs[1]
    assert m.resume_seq(60.0, 10.0) != 0


def test_items_match_accepts_ardupilot_readback_frame_and_rounding():
    sent = MissionItem(3, MAV_CMD_NAV_WAYPOINT, MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, param2=2.0, x=594000001, y=105000002)
    got = MissionItem(3, MAV_CMD_NAV_WAYPOINT, 3, param2=2.0, x=594000002, y=105000002)
    assert items_match(sent, got) is None
    assert "position" in items_match(sent, MissionItem(3, 16, 3, param2=2.0, x=594000100, y=105000002))
    assert "command" in items_match(sent, MissionItem(3, 178, 2))
    home_a, home_b = MissionItem(0, 16, x=1), MissionItem(0, 16, x=99999)
    assert missions_match([home_a, sent], [home_b, got]) is None
    assert "count" in missions_match([home_a, sent], [home_b])


def test_segment_checker_rejects_land_and_discs():
    chart = build_chart(Bounds(-50, 50, -50, 50), (Polygon("l", ((-5, -5), (5, -5), (5, 5), (-5, 5))),))
    ok = chart_segment_checker(chart, 2.0, discs_enu_m=[(0.0, 30.0, 5.0)])
    assert ok(-40, -20, 40, -20)
    assert not ok(-40, 0, 40, 0)            # through the island
    assert not ok(-40, 6, 40, 6)            # within clearance of the island
    assert not ok(-40, 30, 40, 30)          # through the disc


@settings(max_examples=40, deadline=None)
@given(st.lists(st.tuples(st.floats(-200, 200), st.floats(-200, 200)), min_size=2, max_size=40),
       st.floats(0.05, 5.0))
def test_simplify_property_tolerance_and_endpoints(points, tol):
    curve = np.asarray(points, dtype=float)
    kept, rejected = simplify_curve(curve, tol)
    assert kept[0] == 0 and kept[-1] == len(curve) - 1
    assert kept == sorted(set(kept))
    assert rejected == 0
    assert float(np.max(polyline_distance(curve, curve[kept]))) <= tol + 1e-9


def test_plan_segment_checker_uses_predicted_target_times():
    from asv_autonomy.world.snapshot import Goal, OwnShipLimits, OwnShipState, WorldSnapshot
    from asv_autonomy.world.tracks import TargetState
    chart = build_chart(Bounds(-20, 120, -60, 60))
    # Own ship goes east along n=0 at 2 m/s (t = east/2).  A target crosses n=0 at e=50
    # heading north at 2 m/s, arriving there at t=25 s -- exactly when we do.
    curve = np.column_stack([np.linspace(0, 100, 401), np.zeros(401)])
    plan = plan_from_curve(curve, 2.0)
    limits = OwnShipLimits()
    crossing = TargetState("x", 50.0, -50.0, 2.0, 0.0, stamp_s=0.0, length_m=4.0, beam_m=2.0)
    snap = WorldSnapshot(0.0, DATUM, chart, limits, OwnShipState(0, 0), Goal(100, 0), (crossing,))
    from asv_autonomy.mavlink.mission import plan_segment_checker
    ok = plan_segment_checker(plan, snap)
    assert not ok(40.0, 0.0, 60.0, 0.0)          # we meet it at e=50, t=25 s
    late = TargetState("x", 50.0, -90.0, 2.0, 0.0, stamp_s=0.0, length_m=4.0, beam_m=2.0)   # 20 s later
    ok_late = plan_segment_checker(plan, snap.with_targets([late]))
    assert ok_late(40.0, 0.0, 60.0, 0.0)         # same place, different time: clear


def test_plan_segment_checker_applies_the_planners_escape_rule():
    """A plan that starts inside a target's domain and leads away from it passes the commander's
    segment check - the node's safety policy grants the escape where the world puts the start in
    the domain, whatever the plan says about itself; a chord that closes on the target still fails,
    and a policy that grants no escape judges it plainly."""
    from dataclasses import replace

    from asv_autonomy.mavlink.mission import plan_segment_checker
    from asv_autonomy.world.snapshot import Goal, OwnShipLimits, OwnShipState, WorldSnapshot
    from asv_autonomy.world.tracks import TargetState
    chart = build_chart(Bounds(-40, 120, -60, 60))
    curve = np.column_stack([np.linspace(0, 60, 241), np.zeros(241)])       # east from the start
    plan = plan_from_curve(curve, 2.0)
    limits = OwnShipLimits()
    # a stopped target 4 m west of the start: its domain (hull radius + 5 m) holds the start
    near = TargetState("near", -4.0, 0.0, 0.0, 0.0, stamp_s=0.0, length_m=4.0, beam_m=2.0)
    assert near.domain_radius_m(limits.safety_radius_m) > 4.0
    snap = WorldSnapshot(0.0, DATUM, chart, limits, OwnShipState(0, 0), Goal(60, 0), (near,))
    from asv_autonomy.safety.policy import SafetyPolicy
    plain = plan_segment_checker(plan, snap, policy=SafetyPolicy(allow_escape=False))
    assert not plain(0.0, 0.0, 10.0, 0.0)              # no escape granted: inside at the start
    assert plan_segment_checker(plan, snap)(0.0, 0.0, 10.0, 0.0)     # granted by the world, not the plan
    escape = replace(plan, extra={"escape_window_s": 3.0, "escape_margin_m": 2.0})
    ok = plan_segment_checker(escape, snap)
    assert ok(0.0, 0.0, 10.0, 0.0)                     # moving away: never closer than at the start
    assert not ok(0.0, 0.0, -2.0, 0.0)                 # closing on it: worse than holding
    far = TargetState("far", -40.0, 30.0, 0.0, 0.0, stamp_s=0.0, length_m=4.0, beam_m=2.0)
    blocker = TargetState("ahead", 30.0, 0.0, 0.0, 0.0, stamp_s=0.0, length_m=4.0, beam_m=2.0)
    ok2 = plan_segment_checker(escape, snap.with_targets([near, far, blocker]))
    assert ok2(0.0, 0.0, 10.0, 0.0) and not ok2(20.0, 0.0, 40.0, 0.0)   # the rule is the near target's only


def test_prune_never_adds_and_removes_redundant_vertices():
    from asv_autonomy.mavlink.mission import _prune, point_segment_distance
    rng = np.random.default_rng(4)
    for _ in range(20):
        curve = np.cumsum(rng.normal(0, 1, (200, 2)), axis=0)
        kept, _ = simplify_curve(curve, 1.0)
        # Re-pruning a pruned result changes nothing, and every kept interior vertex is needed.
        assert _prune(curve, kept, 1.0, None) == kept
        for i in range(1, len(kept) - 1):
            a, b = kept[i - 1], kept[i + 1]
            assert float(np.max(point_segment_distance(curve[a + 1:b], curve[a], curve[b]))) > 1.0


def test_equivalent_remaining_both_ways_end_and_speed():
    from asv_autonomy.mavlink.mission import equivalent_remaining
    base = np.column_stack([np.linspace(0, 100, 201), np.zeros(201)])
    base[100:, 1] = np.linspace(0, 40, 101)                       # a bend at e=50
    m1 = plan_to_mission(plan_from_curve(base, 2.0), DATUM)
    shifted = plan_to_mission(plan_from_curve(base + [0.0, 0.2], 2.0), DATUM)
    assert equivalent_remaining(m1, shifted, 10.0, 0.0, 0.5)
    # Already past the part where they differ: only the rest counts.
    detour = base.copy()
    detour[20:60, 1] += np.sin(np.linspace(0, np.pi, 40)) * 8.0   # bulge between e=10 and e=30
    m_detour = plan_to_mission(plan_from_curve(detour, 2.0), DATUM)
    assert not equivalent_remaining(m1, m_detour, 0.0, 0.0, 0.5)
    assert not equivalent_remaining(m_detour, m1, 0.0, 0.0, 0.5)  # detour in the old one counts too
    assert equivalent_remaining(m1, m_detour, 45.0, 0.0, 0.5)
    # Different end point or speed: not equivalent.
    longer = np.vstack([base, [[100.0, 45.0]]])
    assert not equivalent_remaining(m1, plan_to_mission(plan_from_curve(longer, 2.0), DATUM), 10.0, 0.0, 0.5)
    assert not equivalent_remaining(m1, plan_to_mission(plan_from_curve(base, 1.0), DATUM), 10.0, 0.0, 0.5)


def test_resume_on_a_loop_takes_the_leg_the_trajectory_is_due_on():
    """A path that loops back round a target's stern: south 20 m, east 8 m, back north past the
    start.  A boat on the outbound leg that has been pushed 5 m off it toward the return leg is
    nearer the return leg: by position alone the resume skips the loop; with the plan clock it
    stays on the leg the trajectory is due on."""
    out = np.column_stack([np.zeros(41), np.linspace(0, -20, 41)])
    across = np.column_stack([np.linspace(0, 8, 17)[1:], np.full(16, -20.0)])
    back = np.column_stack([np.full(61, 8.0)[1:], np.linspace(-20, 40, 61)[1:]])
    curve = np.vstack([out, across, back])
    m = plan_from_curve(curve, 2.0, stamp_s=100.0)
    mission = plan_to_mission(m, DATUM)
    assert mission.start_t_s == pytest.approx(100.0) and mission.waypoint_t_s[-1] == pytest.approx(100.0 + 88.0 / 2.0)
    # 5 s in the boat is due 10 m down the outbound leg; it is 5 m east of it (blown toward the
    # return leg, which is 3 m further east)
    boat = (5.0, -10.0)
    by_position = mission.resume_seq(*boat)
    by_time = mission.resume_seq(*boat, now_s=105.0)
    first_leg = mission.leg_first_seqs[0]
    assert by_time == first_leg                 # head for the end of the outbound leg first
    assert by_position != first_leg             # the old rule would have cut the loop
    # long after, on the return leg, both agree
    assert mission.resume_seq(8.0, 20.0, now_s=100.0 + 68.0 / 2.0) == mission.resume_seq(8.0, 20.0)
    # untimed (no clock, a clock before the plan started, or NaN): position alone, no error
    assert mission.resume_seq(*boat, now_s=float("nan")) == by_position
