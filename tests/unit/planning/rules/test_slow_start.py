"""rules.slow_start - a plan whose first metres head far off the boat's course (no valid lead-in)
is timed, validated and sent with the slow start: at most planner.start_turn_speed_mps over its
first planner.start_turn_leg_m, then it goes.  A plan that leaves along the course has none."""

import math

import numpy as np

from asv_autonomy.planning.pipeline import plan
from asv_autonomy.planning.post.smoothing import polyline_path
from asv_autonomy.planning.rules.slow_start import slow_start
from asv_autonomy.planning.settings import PlannerSettings
from asv_autonomy.world.snapshot import OwnShipState

FAST = dict(iterations=700, time_budget_s=5.0, refine_iterations=200, max_time_s=0.5, slow_max_time_s=3.0)


def test_a_plan_that_must_turn_first_is_timed_with_the_slow_start_it_is_sent_with(risk, scenes, facing_land):
    """Stopped facing the quay 3.5 m off, the goal behind: no lead-in is valid."""
    sc = scenes["harbour"]
    base = sc.snapshot(0.0)
    e, n, h = facing_land(base.chart)
    goal = type(base.goal)(e - 25.0 * math.sin(h), n - 25.0 * math.cos(h), 3.0)
    snap = base.with_ownship(OwnShipState(e, n, h, 0.0, None, 0.0)).with_goal(goal).with_targets(())
    st = PlannerSettings.from_dict(sc.planner, **FAST, alpha=1.0)
    for seed in (2, 3):
        p = plan(snap, st, risk, seed=seed)
        slow = p.extra["start_turn"]
        assert slow == {"leg_m": st.start_turn_leg_m, "speed_mps": st.start_turn_speed_mps}
        tr = p.trajectory
        assert np.all(tr.speed_mps[tr.arc_length_m < slow["leg_m"]] <= slow["speed_mps"] + 1e-6)
        assert np.max(tr.speed_mps) > 1.0                               # then it goes
        assert np.all(base.chart.clearance_at(tr.east_m, tr.north_m) >= sc.limits.land_clearance_m)
    assert plan(snap, st.with_(start_turn_speed_mps=0.0), risk, seed=2).extra["start_turn"] is None


def test_the_rule_on_a_straight_curve():
    st = PlannerSettings()
    along = polyline_path(np.array([[0.0, 0.0], [0.0, 20.0]]), 0.5)
    assert slow_start(along, 0.2, st) is None                       # within 30 degrees of the course
    assert slow_start(along, math.pi / 2, st) == (3.0, 0.5)
    assert slow_start(along, None, st) is None                      # no course known
    short = polyline_path(np.array([[0.0, 0.0], [0.0, 4.0]]), 0.5)
    assert slow_start(short, math.pi / 2, st) == (2.0, 0.5)         # at most half the curve
