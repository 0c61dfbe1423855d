"""post.lead_in - the boat leaves the start the way it can: under way along its course and round
on the arc its speed allows, from a standstill a run along the heading first; only where that
lead-in is valid.  A stopped boat's lead point is kept from plan to plan while the boat is on its
way to it (docs/decisions/217-followed-path.md)."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest


from asv_autonomy.planning.checks import check_plan
from asv_autonomy.planning.pipeline import plan, prepare_problem
from asv_autonomy.planning.post.lead_in import STANDSTILL_MIN_LEAD_M, standstill_lead_point, with_heading_lead_in
from asv_autonomy.planning.settings import PlannerSettings
from asv_autonomy.planning.turning import STANDSTILL_LEAD_M
from asv_autonomy.risk.model import load_risk_model
from asv_autonomy.scenario import load_scenario
from asv_autonomy.world.snapshot import Goal, OwnShipState
from repo_paths import FIXTURES

FAST = dict(iterations=700, time_budget_s=5.0, refine_iterations=200, max_time_s=0.5, slow_max_time_s=3.0, alpha=0.5)
RECORDING = FIXTURES / "safety/x33-escape/turning-24-a0.2.jsonl.gz"


def _stopped_facing_away(speed_mps=0.1, north_offset_m=0.0, east_offset_m=0.0, heading_rad=math.pi):
    """Open water, no traffic; the boat stopped heading south, the goal 60 m north."""
    sc = load_scenario("open_water")
    base = sc.snapshot(0.0).with_targets(())
    e0, n0 = base.ownship.east_m + 50.0, base.ownship.north_m + 80.0
    own = OwnShipState(e0 + east_offset_m, n0 + north_offset_m, heading_rad, speed_mps, None, 0.0)
    snap = base.with_ownship(own).with_goal(Goal(e0, n0 + 60.0, 3.0))
    return sc, snap, np.array([e0, n0])


def _settings(sc):
    return PlannerSettings.from_dict(sc.planner, **FAST)


def test_a_stopped_boats_plan_records_its_lead_point(risk):
    sc, snap, p0 = _stopped_facing_away()
    p = plan(snap, _settings(sc), risk, seed=1)
    lead = p.extra["standstill_lead_enu_m"]
    assert lead is not None
    # the point the path runs to first: along the heading (south), the full lead for a reversal
    assert np.allclose(p.waypoints_enu_m[1], lead)
    assert np.allclose(lead, p0 + [0.0, -STANDSTILL_LEAD_M], atol=1e-9)
    # under way there is no standstill lead (the arc of the turning circle instead)
    moving = snap.with_ownship(OwnShipState(p0[0], p0[1], math.pi, 1.5, None, 0.0))
    assert plan(moving, _settings(sc), risk, seed=1).extra["standstill_lead_enu_m"] is None


def test_the_next_plan_keeps_the_lead_point_the_boat_is_crawling_to(risk):
    sc, snap, p0 = _stopped_facing_away()
    first = plan(snap, _settings(sc), risk, seed=1)
    lead = np.array(first.extra["standstill_lead_enu_m"])
    # a replan later the boat has crawled 0.8 m of the way, still heading south
    later = _stopped_facing_away(north_offset_m=-0.8)[1]
    followed = _follow(later, first)
    again = plan(followed, _settings(sc), risk, seed=2)
    assert np.allclose(again.waypoints_enu_m[1], lead, atol=1e-9)
    assert np.allclose(again.extra["standstill_lead_enu_m"], lead, atol=1e-9)
    # without the record the lead is drawn 2.5 m ahead of the boat again: the loop it breaks
    fresh = plan(later, _settings(sc), risk, seed=2)
    assert np.allclose(fresh.waypoints_enu_m[1], p0 + [0.0, -0.8 - STANDSTILL_LEAD_M], atol=1e-9)


def _follow(snap, followed):
    return replace(snap, reference_path_enu_m=followed.waypoints_enu_m,
                   reference_lead_enu_m=followed.extra["standstill_lead_enu_m"])


@pytest.mark.parametrize("where, expect_kept", [
    (dict(north_offset_m=-2.4), True),                  # nearly there: at least the half step is kept
    (dict(north_offset_m=-3.2), True),                  # just past it, still heading on
    (dict(north_offset_m=-4.0), False),                 # well past it
    (dict(north_offset_m=-1.0, east_offset_m=1.5), False),  # pushed off the line
    (dict(north_offset_m=-1.0, heading_rad=math.pi - math.radians(60.0)), False),   # come round since
])
def test_the_lead_point_is_kept_only_on_the_way_to_it(risk, where, expect_kept):
    sc, snap, p0 = _stopped_facing_away()
    lead = p0 + [0.0, -STANDSTILL_LEAD_M]
    later = replace(_stopped_facing_away(**where)[1], reference_lead_enu_m=tuple(lead))
    prep = prepare_problem(later, _settings(sc), risk)
    start = np.array([later.ownship.east_m, later.ownship.north_m])
    to_goal = np.array([start, [later.goal.east_m, later.goal.north_m]])
    path, direction = with_heading_lead_in(prep, later, to_goal)
    assert direction is not None and len(path) == 3
    h = later.ownship.heading_rad
    u = np.array([math.sin(h), math.cos(h)])
    run = float((path[1] - start) @ u)
    assert np.allclose(path[1], start + run * u)            # along the heading either way
    if expect_kept:
        ahead = float((lead - start) @ u)
        assert run == pytest.approx(max(ahead, STANDSTILL_MIN_LEAD_M), abs=1e-9)
    else:
        # drawn afresh for the turn the boat has to make from where it is
        turn = abs(math.remainder(math.atan2(*(to_goal[1] - start)) - h, 2 * math.pi))
        assert run == pytest.approx(STANDSTILL_LEAD_M * min(1.0, turn / (0.5 * math.pi)), abs=1e-9)


def test_standstill_lead_point_recognises_only_a_lead_along_the_heading():
    _, snap, p0 = _stopped_facing_away()
    lead = p0 + [0.0, -2.0]
    goal = p0 + [0.0, 60.0]
    assert standstill_lead_point(snap, np.array([p0, lead, goal])) == pytest.approx(tuple(lead))
    assert standstill_lead_point(snap, np.array([p0, p0 + [0.3, -2.0], goal])) is None    # off the heading
    assert standstill_lead_point(snap, np.array([p0, p0 + [0.0, -8.0], goal])) is None    # a tree leg
    assert standstill_lead_point(snap, np.array([p0, goal])) is None                      # no lead leg


def test_the_stuck_run_replayed_keeps_its_lead_point():
    """Campaign 33's stuck run at 70 s: the followed plan (made at 69.3 s) leads 2.5 m south of
    where the boat then was; the boat has crawled 0.09 m since.  The re-plan keeps that point."""
    from asv_autonomy_tools.experiments.replay_plan import replay_point
    from asv_autonomy.node.config import planner_settings
    pt = replay_point(RECORDING, 70.0, speedup=2)
    snap = pt.snapshot
    old_lead = np.asarray(pt.followed.waypoints_enu_m[1])
    assert snap.reference_lead_enu_m == pytest.approx(tuple(old_lead))
    settings, _ = planner_settings(pt.config)
    p = plan(snap, settings, load_risk_model(), seed=44)
    boat = np.array([snap.ownship.east_m, snap.ownship.north_m])
    assert float(np.hypot(*(p.waypoints_enu_m[1] - old_lead))) < 0.05
    assert float(np.hypot(*(p.waypoints_enu_m[1] - boat))) < STANDSTILL_LEAD_M - 0.05
    assert math.hypot(p.waypoints_enu_m[-1][0] - snap.goal.east_m, p.waypoints_enu_m[-1][1] - snap.goal.north_m) \
        <= snap.goal.radius_m


@pytest.mark.parametrize("heading_deg", [45.0, 135.0, 300.0])
def test_the_trajectory_leaves_the_start_along_the_course_the_boat_is_on(risk, heading_deg):
    """The tree plans positions; a boat under way cannot jump to a new heading.  The timed
    trajectory starts tangent to the current course and then turns, and stays valid."""
    sc = load_scenario("open_water")
    base = sc.snapshot(0.0).with_targets(())
    h = math.radians(heading_deg)
    snap = base.with_ownship(OwnShipState(base.ownship.east_m + 50.0, base.ownship.north_m + 50.0, h, 2.0, None, 0.0))
    st = _settings(sc)
    p = plan(snap, st, risk, seed=1)
    off = math.degrees(abs(math.atan2(math.sin(p.trajectory.heading_rad[0] - h), math.cos(p.trajectory.heading_rad[0] - h))))
    assert off < 3.0
    assert check_plan(p, snap, risk, st).valid


@pytest.mark.parametrize("turn_deg, lead_m", [(90.0, 2.5), (45.0, 1.25), (150.0, 2.5)])
def test_a_stopped_boat_runs_ahead_along_its_heading_before_it_turns(risk, turn_deg, lead_m):
    """A rudder boat at a standstill has little authority until it makes way: a plan that turns is
    judged where the boat goes, a little ahead first (STANDSTILL_LEAD_M for a quarter turn or more)."""
    sc = load_scenario("open_water")
    base = sc.snapshot(0.0).with_targets(())
    e0, n0 = base.ownship.east_m + 50.0, base.ownship.north_m + 50.0
    snap = base.with_ownship(OwnShipState(e0, n0, 0.0, 0.0, None, 0.0))       # stopped, heading north
    prep = prepare_problem(snap, _settings(sc), risk)
    t = math.radians(turn_deg)
    away = np.array([[e0, n0], [e0 + 20.0 * math.sin(t), n0 + 20.0 * math.cos(t)]])
    path, direction = with_heading_lead_in(prep, snap, away)
    assert np.allclose(direction, [0.0, 1.0])
    assert len(path) == 3 and np.allclose(path[1], [e0, n0 + lead_m])
    # nearly on the heading already: no lead leg, but the heading is still the start tangent
    ahead = np.array([[e0, n0], [e0 + 1.0, n0 + 20.0]])
    path2, direction2 = with_heading_lead_in(prep, snap, ahead)
    assert np.array_equal(path2, ahead) and np.allclose(direction2, [0.0, 1.0])
    p = plan(snap.with_goal(type(snap.goal)(e0 + 30.0, n0, 3.0)), _settings(sc), risk, seed=1)
    assert abs(p.trajectory.heading_rad[0]) < math.radians(3.0)      # leaves along the heading, then turns


def test_no_lead_in_where_the_course_runs_into_land(risk, facing_land):
    """Heading straight at the shore a metre away: the lead-in leg would be invalid, so the path
    turns at once (and stays clear of land) rather than fail."""
    sc = load_scenario("harbour")
    base = sc.snapshot(0.0).with_targets(())
    e, n, h = facing_land(base.chart)
    snap = base.with_ownship(OwnShipState(e, n, h, 2.5, None, 0.0))
    prep = prepare_problem(snap, _settings(sc), risk)
    away = np.array([[e, n], [e - 20.0 * math.sin(h), n - 20.0 * math.cos(h)]])
    path, direction = with_heading_lead_in(prep, snap, away)
    assert direction is None and np.array_equal(path, away)


def test_a_boat_under_way_comes_round_on_an_arc_of_its_turning_radius(risk):
    """At 2 m/s with 0.4 m/s^2 of lateral acceleration the boat turns on a 10 m radius: a path that
    turns 90 degrees at the start is drawn (and checked) along that arc, not round a corner."""
    sc = load_scenario("open_water")
    base = sc.snapshot(0.0).with_targets(())
    e0, n0 = base.ownship.east_m + 50.0, base.ownship.north_m + 50.0
    snap = base.with_ownship(OwnShipState(e0, n0, 0.0, 2.0, None, 0.0))       # 2 m/s, heading north
    prep = prepare_problem(snap, _settings(sc), risk)
    aim = np.array([e0 + 40.0, n0])
    path, direction = with_heading_lead_in(prep, snap, np.array([[e0, n0], aim]))
    assert np.allclose(direction, [0.0, 1.0])
    assert np.allclose(path[1], [e0, n0 + 2.0])          # a second of helm lag straight on
    radius = 2.0 ** 2 / snap.limits.max_lateral_accel_mps2
    arc = path[1:-1]
    assert len(arc) >= 5
    assert np.allclose(np.hypot(*(arc - [e0 + radius, n0 + 2.0]).T), radius, atol=0.05)   # to starboard
    last, to_aim = arc[-1] - arc[-2], aim - arc[-1]      # it stops turning once it heads at the aim point
    off = math.degrees(math.acos(float(last @ to_aim) / (np.hypot(*last) * np.hypot(*to_aim))))
    assert off < 10.0 + 6.0 and np.allclose(path[-1], aim)     # (the last chord lags the tangent by half a step)
    path_w, _ = with_heading_lead_in(prep, snap, np.array([[e0, n0], [e0 - 40.0, n0]]))     # to port: the mirror
    assert np.allclose(np.hypot(*(path_w[1:-1] - [e0 - radius, n0 + 2.0]).T), radius, atol=0.05)
