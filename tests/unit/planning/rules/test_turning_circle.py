"""rules.turning_circle - under way, every corner of a plan near the start fits the boat's turning
circle (OwnShipLimits.min_turn_radius_m) - in the tree, its refinement and the path checks, and
the lead-in joins a path that still turns tighter on the circle further out - or the plan says
turning_circle_released.  A stopped boat may pivot."""

import math

import numpy as np
import pytest

from asv_autonomy.planning.core.path import evaluate_path
from asv_autonomy.planning.pipeline import plan, prepare_problem
from asv_autonomy.planning.post.lead_in import with_heading_lead_in
from asv_autonomy.planning.rules.turning_circle import START_CORNER_CHECK_RADII, corner_fits, start_corner_too_sharp
from asv_autonomy.planning.settings import PlannerSettings
from asv_autonomy.planning.turning import arc_aims_at, turning_arc
from asv_autonomy.planning.types import PlanningError
from asv_autonomy.scenario import ScenarioError, load_scenario, parse_scenario
from asv_autonomy.world.snapshot import Goal, OwnShipState

FAST = dict(iterations=700, time_budget_s=5.0, refine_iterations=200, max_time_s=0.5, slow_max_time_s=3.0)


def _open_water_under_way(speed_mps, goal_offset_enu_m):
    """Open water, no traffic, the boat 50 m in heading north at ``speed_mps``."""
    sc = load_scenario("open_water")
    base = sc.snapshot(0.0).with_targets(())
    e0, n0 = base.ownship.east_m + 50.0, base.ownship.north_m + 80.0
    snap = base.with_ownship(OwnShipState(e0, n0, 0.0, speed_mps, None, 0.0)).with_goal(
        Goal(e0 + goal_offset_enu_m[0], n0 + goal_offset_enu_m[1], 3.0))
    return sc, snap, np.array([e0, n0])


def _near_m(snap):
    return START_CORNER_CHECK_RADII * snap.limits.min_turn_radius_m


def test_a_corner_fits_the_circle_when_its_rounding_fits_in_the_legs_beside_it():
    r = 3.5
    # 90 degrees: the rounding starts r tan 45 = 3.5 m before the vertex; half of each leg (with
    # 20 % slack) must hold it
    assert not corner_fits(r, 0.0, -5.0, 0.0, 0.0, 5.0, 0.0)
    assert corner_fits(r, 0.0, -6.0, 0.0, 0.0, 6.0, 0.0)
    assert corner_fits(r, 0.0, -5.0, 0.0, 0.0, 0.5, 5.0)           # 6 degrees: nothing to round
    assert not corner_fits(r, 0.0, -50.0, 0.0, 0.0, 0.0, -10.0)    # a reversal never fits
    # the boat's own turning arc, drawn in 1 m steps on the circle, fits everywhere - from the
    # helm-lag lead through to the leg that heads at the aim point behind the boat
    arc = turning_arc(np.zeros(2), 0.0, np.array([-2.0, -30.0]), lead_m=0.3, radius_m=r)
    path = np.vstack([np.zeros((1, 2)), arc, [[-2.0, -30.0]]])
    assert len(arc) > 8 and not start_corner_too_sharp(path, r, 100.0)
    # the same U-turn drawn on a 1 m circle does not
    tight = turning_arc(np.zeros(2), 0.0, np.array([-2.0, -30.0]), lead_m=0.3, radius_m=1.0)
    assert start_corner_too_sharp(np.vstack([np.zeros((1, 2)), tight, [[-2.0, -30.0]]]), r, 100.0)


def test_a_short_first_leg_and_a_reversal_are_joined_on_the_turning_circle(risk):
    """The path the campaign's tree gave: half a metre along the course, then straight back.
    Under way at 0.7 m/s the plan starts along the course and comes round on the circle."""
    sc, snap, p0 = _open_water_under_way(0.7, (0.0, -40.0))
    prep = prepare_problem(snap, PlannerSettings.from_dict(sc.planner, **FAST, alpha=0.5), risk)
    pirouette = np.array([p0, p0 + [0.1, 0.5], p0 + [0.3, -12.0], p0 + [0.0, -40.0]])
    r = snap.limits.min_turn_radius_m
    assert start_corner_too_sharp(pirouette, r, _near_m(snap))
    path, direction = with_heading_lead_in(prep, snap, pirouette)
    assert np.allclose(direction, [0.0, 1.0])
    assert not start_corner_too_sharp(path, r, _near_m(snap))
    assert np.array_equal(path[0], p0) and np.array_equal(path[-1], pirouette[-1])
    # it swings out about a circle's width to come round (a turn on the spot would not)
    assert np.max(np.abs(path[:, 0] - p0[0])) > 1.5 * r
    valid, _, _, _ = evaluate_path(prep.rd, prep.cfg, np.ascontiguousarray(path))
    assert valid
    # the planner's own check refuses the pirouette under way - and a stopped boat may pivot
    assert not evaluate_path(prep.rd, prep.cfg, np.ascontiguousarray(pirouette))[0]
    stopped = snap.with_ownship(OwnShipState(p0[0], p0[1], 0.0, 0.0, None, 0.0))
    prep0 = prepare_problem(stopped, PlannerSettings.from_dict(sc.planner, **FAST, alpha=0.5), risk)
    assert prep0.cfg.corner_radius_m == 0.0 and evaluate_path(prep0.rd, prep0.cfg, np.ascontiguousarray(pirouette))[0]


def test_under_way_every_corner_near_the_start_fits_the_circle_or_the_plan_says_it_was_released(risk):
    """Slow, heading north, the goal 40 m astern: the tree's branches, the refined path and the
    plan turn no tighter than the boat can near the start, and the boat is not told to crawl."""
    sc, snap, p0 = _open_water_under_way(0.7, (0.0, -40.0))
    r = snap.limits.min_turn_radius_m
    kept = 0
    for seed in (1, 2, 3):
        p = plan(snap, PlannerSettings.from_dict(sc.planner, **FAST, alpha=0.5), risk, seed=seed)
        assert p.trajectory.north_m[-1] < p0[1] - 35.0
        if "turning_circle_released" in p.fallbacks:
            continue
        kept += 1
        assert not start_corner_too_sharp(p.extra["raw_path_enu_m"], r, _near_m(snap))
        assert not start_corner_too_sharp(p.waypoints_enu_m, r, _near_m(snap))
        tr = p.trajectory
        first = tr.arc_length_m <= 0.5 * _near_m(snap)
        # the spline may round the arc a little tighter than its polyline; not into a pirouette
        assert np.max(np.abs(tr.curvature_1pm[first])) < 1.5 / r
        assert p.extra["start_turn"] is None
    assert kept >= 2        # open water: the circle is kept


def test_where_no_path_fits_the_circle_it_is_released_rather_than_no_plan(risk):
    """A boat under way 3-4.5 m from the harbour's shores, heading at them, the goal back the way
    it came: at some of these spots no path whose corners round the circle keeps the shore's
    clearance.  There the plan turns tighter (as it did before the circle was modelled) and
    says so; where there is none either way it fails as it did before."""
    sc = load_scenario("harbour")
    base = sc.snapshot(0.0).with_targets(())
    chart = base.chart
    ok = (chart.clearance_m > 3.2) & (chart.clearance_m < 4.4)
    cells = np.argwhere(ok)
    land = np.argwhere(chart.land)
    le = chart.bounds.east_min_m + (land[:, 1] + 0.5) * chart.resolution_m
    ln = chart.bounds.north_min_m + (land[:, 0] + 0.5) * chart.resolution_m
    st = PlannerSettings.from_dict(sc.planner, **FAST, alpha=1.0)
    released = 0
    for r_, c_ in cells[:: max(1, len(cells) // 24)][:24]:
        e = chart.bounds.east_min_m + (c_ + 0.5) * chart.resolution_m
        n = chart.bounds.north_min_m + (r_ + 0.5) * chart.resolution_m
        k = int(np.argmin(np.hypot(le - e, ln - n)))
        h = math.atan2(le[k] - e, ln[k] - n)
        goal = Goal(e - 30.0 * math.sin(h), n - 30.0 * math.cos(h), 3.0)
        if chart.clearance_at(goal.east_m, goal.north_m) < 6.0:
            continue
        snap = base.with_ownship(OwnShipState(float(e), float(n), h, 0.7, None, 0.0)).with_goal(goal)
        try:
            p = plan(snap, st, risk, seed=1)
        except PlanningError as exc:
            assert exc.code == "no_solution"
            continue
        assert p.min_clearance_land_m >= snap.limits.land_clearance_m - 1e-6
        released += "turning_circle_released" in p.fallbacks
        if "turning_circle_released" not in p.fallbacks:
            assert not start_corner_too_sharp(p.waypoints_enu_m, snap.limits.min_turn_radius_m, _near_m(snap))
    assert released >= 1


def test_the_turning_circle_is_read_from_the_scenario_and_must_be_positive():
    sc = load_scenario("harbour")
    assert sc.limits.min_turn_radius_m == 3.5
    import tomllib
    from importlib import resources
    data = tomllib.loads(resources.files("asv_autonomy.scenarios").joinpath("harbour.toml").read_text())
    data["ownship"]["min_turn_radius_m"] = 6.0
    assert parse_scenario(data).limits.min_turn_radius_m == 6.0
    data["ownship"]["min_turn_radius_m"] = 0.0
    with pytest.raises(ScenarioError, match="ownship.min_turn_radius_m"):
        parse_scenario(data)


def test_under_way_a_first_vertex_inside_the_turning_circle_is_not_looped_round(risk):
    """Campaign 34's multi-20@0.2: the followed path's first vertex lay 7.5 m off, 38 degrees off
    the course, inside the boat's circle; the lead-in arc came round half a circle without ever
    heading at it and the plan looped 36 m round it - and the next plan dropped the loop again.
    The path is joined on the circle further along instead."""
    sc, snap, p0 = _open_water_under_way(2.0, (3.0, 60.0))
    st = PlannerSettings.from_dict(sc.planner, **FAST, alpha=0.5)
    prep = prepare_problem(snap, st, risk)
    radius = 4.0 / snap.limits.max_lateral_accel_mps2
    path = np.array([p0, p0 + [4.0, 2.0], p0 + [3.0, 60.0]])      # (4, 2) inside the starboard circle
    assert not arc_aims_at(turning_arc(p0, 0.0, path[1], lead_m=2.0, radius_m=radius), path[1], radius)
    out, direction = with_heading_lead_in(prep, snap, path)
    assert np.allclose(direction, [0.0, 1.0])
    length = float(np.sum(np.hypot(*np.diff(out, axis=0).T)))
    assert length < 62.0                       # no loop (the loop runs about a circle's width out and back)
    assert float(np.max(out[:, 0])) < p0[0] + 5.0
    assert np.allclose(out[-1], path[-1])
    assert evaluate_path(prep.rd, prep.cfg, np.ascontiguousarray(out))[0]
