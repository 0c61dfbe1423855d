"""A stopped boat's lead-in is kept from plan to plan while the boat is on its way to it.

A plan for a boat at a standstill first runs a few metres along its heading (it has no rudder
authority until it makes way).  In safety campaign 33 (turning-24 at alpha 0.2) every period
replan drew that lead point again 2.5 m ahead of the crawling boat, so it never reached it and
crawled on away from the goal for 180 s while the node said it was tracking.  The plan now
records the point and the next plan keeps it."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from asv_autonomy.planning.pipeline import (STANDSTILL_MIN_LEAD_M, plan, prepare_problem, standstill_lead_point,
                                            with_heading_lead_in)
from asv_autonomy.planning.settings import PlannerSettings
from asv_autonomy.planning.turning import STANDSTILL_LEAD_M
from asv_autonomy.risk.model import load_risk_model
from asv_autonomy.scenario import load_scenario
from asv_autonomy.world.snapshot import Goal, OwnShipState
from repo_paths import FIXTURES

FAST = dict(iterations=700, time_budget_s=5.0, refine_iterations=200, max_time_s=0.5, slow_max_time_s=3.0, alpha=0.5)
RECORDING = FIXTURES / "safety/x33-escape/turning-24-a0.2.jsonl.gz"


@pytest.fixture(scope="module")
def risk():
    return load_risk_model()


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
