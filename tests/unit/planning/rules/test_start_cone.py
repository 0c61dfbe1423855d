"""rules.start_cone - under way the first leg leaves within planner.max_start_turn_deg of the
course; at standstill there is no cone; it is relaxed only under the escape rule, and a plan
found without it says so."""

import math

import numpy as np
import pytest

from asv_autonomy.planning.core.validity import edge_valid
from asv_autonomy.planning.pipeline import plan, prepare_problem
from asv_autonomy.planning.settings import PlannerSettings
from asv_autonomy.world.snapshot import Goal, OwnShipState

FAST = dict(iterations=700, time_budget_s=5.0, refine_iterations=200, max_time_s=0.5, slow_max_time_s=3.0)


def _off_course_deg(path, course_rad=0.0):
    d = np.asarray(path[1]) - np.asarray(path[0])
    return abs(math.degrees(math.remainder(math.atan2(d[0], d[1]) - course_rad, 2 * math.pi)))


@pytest.mark.parametrize("heading_deg, goal_bearing_deg", [(0.0, 180.0), (90.0, 300.0), (200.0, 60.0)])
def test_under_way_the_first_leg_leaves_within_the_start_cone(risk, scenes, heading_deg, goal_bearing_deg):
    """The goal behind the boat's beam: the shortest path is a corner the boat cannot sail.  Every
    seed's first leg leaves within the cone (or the plan says the cone was released)."""
    sc = scenes["open_water"]
    base = sc.snapshot(0.0).with_targets(())
    e0, n0 = base.ownship.east_m + 100.0, base.ownship.north_m + 100.0
    h, g = math.radians(heading_deg), math.radians(goal_bearing_deg)
    snap = base.with_ownship(OwnShipState(e0, n0, h, 2.0, None, 0.0)).with_goal(
        Goal(e0 + 60.0 * math.sin(g), n0 + 60.0 * math.cos(g), 3.0))
    st = PlannerSettings.from_dict(sc.planner, **FAST, alpha=1.0)
    for seed in (1, 2):
        p = plan(snap, st, risk, seed=seed)
        assert _off_course_deg(p.extra["raw_path_enu_m"], h) <= st.max_start_turn_deg + 1e-6 \
            or "start_cone_released" in p.fallbacks
        # and the curve the boat is sent along leaves along its course
        assert abs(math.degrees(math.remainder(float(p.trajectory.heading_rad[0]) - h, 2 * math.pi))) < 15.0


def test_without_the_cone_or_at_standstill_the_first_leg_may_leave_anywhere(risk, scenes):
    sc = scenes["open_water"]
    base = sc.snapshot(0.0).with_targets(())
    e0, n0 = base.ownship.east_m + 50.0, base.ownship.north_m + 80.0
    snap = base.with_ownship(OwnShipState(e0, n0, 0.0, 2.0, None, 0.0)).with_goal(Goal(e0, n0 - 60.0, 3.0))
    st = PlannerSettings.from_dict(sc.planner, **FAST, alpha=1.0)
    assert _off_course_deg(plan(snap, st.with_(max_start_turn_deg=180.0), risk, seed=1).extra["raw_path_enu_m"]) > 120.0
    stopped = snap.with_ownship(OwnShipState(e0, n0, 0.0, 0.0, None, 0.0))
    assert prepare_problem(stopped, st, risk).cfg.start_cone_cos < -1.0
    assert _off_course_deg(plan(stopped, st, risk, seed=1).extra["raw_path_enu_m"]) > 120.0
    with pytest.raises(ValueError, match="max_start_turn_deg"):
        PlannerSettings(max_start_turn_deg=0.0)


def test_an_edge_leaving_the_start_outside_the_cone_is_invalid_in_planning_only(risk, scenes):
    sc = scenes["open_water"]
    base = sc.snapshot(0.0).with_targets(())
    e0, n0 = base.ownship.east_m + 50.0, base.ownship.north_m + 80.0
    snap = base.with_ownship(OwnShipState(e0, n0, 0.0, 2.0, None, 0.0))
    prep = prepare_problem(snap, PlannerSettings.from_dict(sc.planner, **FAST), risk)
    t0 = prep.cfg.t0_s
    for deg, inside in ((0.0, True), (55.0, True), (65.0, False), (180.0, False)):
        a = math.radians(deg)
        e1, n1 = e0 + 8.0 * math.sin(a), n0 + 8.0 * math.cos(a)
        assert edge_valid(prep.rd, prep.cfg, e0, n0, e1, n1, t0) == inside, deg
        # the same edge not from the start: no cone there
        assert edge_valid(prep.rd, prep.cfg, e0 + 1.0, n0, e1 + 1.0, n1, t0)
