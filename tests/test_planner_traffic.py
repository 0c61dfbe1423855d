"""Planner behaviour among traffic found by the safety campaign: the speed ladder (slow down
rather than stop in a target's way), plan consistency between replans (keep the followed
path), and the escape rule for a start inside a target's swept domain."""

import dataclasses
import math

import numpy as np
import pytest

from asv_autonomy.planning.pipeline import check_plan, enters_target_domain, plan
from asv_autonomy.planning.schedule import schedule_lag_s
from asv_autonomy.planning.settings import PlannerSettings
from asv_autonomy.planning.types import PlanningError
from asv_autonomy.risk.model import load_risk_model
from asv_autonomy.scenario import load_scenario
from asv_autonomy.world.snapshot import OwnShipLimits, OwnShipState
from asv_autonomy.world.tracks import TargetState

FAST = dict(iterations=700, time_budget_s=5.0, refine_iterations=200, max_time_s=0.5, slow_max_time_s=3.0)


@pytest.fixture(scope="module")
def risk():
    return load_risk_model()


def _settings(sc, **kw):
    return PlannerSettings.from_dict(sc.planner, **{**FAST, **kw})


def _facing_the_nearest_land(chart):
    """(east, north, heading) of a navigable point about 3.5 m from land, heading toward the
    nearest land cell."""
    ok = (chart.clearance_m > 3.2) & (chart.clearance_m < 3.8)
    r, c = np.argwhere(ok)[len(np.argwhere(ok)) // 2]
    e = chart.bounds.east_min_m + (c + 0.5) * chart.resolution_m
    n = chart.bounds.north_min_m + (r + 0.5) * chart.resolution_m
    land = np.argwhere(chart.land)
    le = chart.bounds.east_min_m + (land[:, 1] + 0.5) * chart.resolution_m
    ln = chart.bounds.north_min_m + (land[:, 0] + 0.5) * chart.resolution_m
    k = int(np.argmin(np.hypot(le - e, ln - n)))
    return e, n, math.atan2(le[k] - e, ln[k] - n)


def _bulk_carrier_in_the_narrows(sc):
    """A 25 m x 8 m ship coming down the channel's narrows: its domain (hull radius 13 m + the
    own 6 m) is wider than the narrows, and at cruise speed the own ship would meet it there."""
    tgt = TargetState("bulk", 103.0, 200.0, 1.5, math.pi, 0.0, length_m=25.0, beam_m=8.0)
    return sc.snapshot(0.0).with_targets([tgt]), tgt


def test_speed_ladder_slows_down_where_cruise_speed_meets_the_target_in_the_narrows(risk):
    sc = load_scenario("channel")
    snap, tgt = _bulk_carrier_in_the_narrows(sc)
    with pytest.raises(PlanningError) as exc:
        plan(snap, _settings(sc, alpha=0.5, speed_fractions=()), risk, seed=1)
    assert exc.value.code == "no_solution"

    p = plan(snap, _settings(sc, alpha=0.5), risk, seed=1)
    frac = p.extra["speed_fraction"]
    assert frac < 1.0 and frac in _settings(sc).speed_fractions
    tr = p.trajectory
    assert float(np.max(tr.speed_mps)) <= frac * sc.limits.cruise_speed_mps + 1e-6
    # the slow plan is a validated plan: clear of the target's domain at every timed sample
    targets = np.array([[tgt.east_m, tgt.north_m, *tgt.velocity_mps, tgt.stamp_s,
                         tgt.radius_m + sc.limits.safety_radius_m]])
    assert not enters_target_domain(targets, tr.east_m, tr.north_m, tr.t_s)
    assert check_plan(p, snap, risk, _settings(sc)).valid
    assert p.extra["cruise_speed_mps"] == pytest.approx(frac * sc.limits.cruise_speed_mps)


def test_a_failure_at_every_speed_names_the_speeds_tried(risk):
    sc = load_scenario("channel")
    # a target parked in the narrows: no speed gets past it
    tgt = TargetState("moored", 103.0, 120.0, 0.0, 0.0, 0.0, length_m=25.0, beam_m=8.0)
    snap = sc.snapshot(0.0).with_targets([tgt])
    with pytest.raises(PlanningError) as exc:
        plan(snap, _settings(sc, alpha=0.5, slow_max_time_s=0.2), risk, seed=1)
    assert exc.value.code == "no_solution"
    assert "0.6, 0.35 x cruise speed" in exc.value.message


def test_the_followed_path_is_kept_unless_a_new_one_is_clearly_cheaper(risk):
    sc = load_scenario("harbour")
    snap = sc.snapshot(0.0)
    st = _settings(sc, alpha=0.2)
    first = plan(snap, st, risk, seed=3)
    ref = first.waypoints_enu_m
    # replan a few seconds on, from a point on the followed trajectory, with other seeds
    k = int(np.searchsorted(first.trajectory.t_s, 5.0))
    tr = first.trajectory
    own = OwnShipState(float(tr.east_m[k]), float(tr.north_m[k]), float(tr.heading_rad[k]), float(tr.speed_mps[k]),
                       None, float(tr.t_s[k]))
    later = snap.with_ownship(own).with_targets([t for t in snap.targets])
    later = type(later)(**{**later.__dict__, "stamp_s": float(tr.t_s[k]), "reference_path_enu_m": ref})
    kept = [plan(later, st, risk, seed=s) for s in (10, 11, 12)]
    assert all(p.extra["kept_reference"] for p in kept)
    for p in kept:   # it is the old path, rejoined: every vertex after the rejoin lies on it
        assert np.allclose(p.waypoints_enu_m[-1], ref[-1])
        assert check_plan(p, later, risk, st).valid
    # hysteresis 0: the tree's own answer is taken whenever it is cheaper
    free = [plan(later, st.with_(path_hysteresis=0.0), risk, seed=s) for s in (10, 11, 12)]
    assert not any(p.extra["kept_reference"] for p in free)


def test_a_followed_path_that_became_invalid_is_not_kept(risk):
    sc = load_scenario("open_water")
    snap = sc.snapshot(0.0).with_targets(())
    st = _settings(sc, alpha=0.5)
    first = plan(snap, st, risk, seed=2)
    ref = first.waypoints_enu_m
    # a target now sits on the followed path, halfway along it
    mid = ref[len(ref) // 2] if len(ref) > 2 else 0.5 * (ref[0] + ref[-1])
    blocker = TargetState("drifter", float(mid[0]), float(mid[1]), 0.0, 0.0, 0.0, length_m=10.0, beam_m=4.0)
    later = snap.with_targets([blocker])
    later = type(later)(**{**later.__dict__, "reference_path_enu_m": ref})
    p = plan(later, st, risk, seed=2)
    assert not p.extra["kept_reference"]
    assert check_plan(p, later, risk, st).valid


def test_a_head_on_target_whose_swept_domain_holds_the_start_gets_a_way_out(risk):
    """Just outside the exact domain but inside the planner's swept one (+-time margin): every
    edge from the start used to fail ('no_solution', 1 node) and the node held in the target's way."""
    sc = load_scenario("open_water")
    base = sc.snapshot(0.0)
    h = math.radians(45.0)
    own = OwnShipState(base.ownship.east_m, base.ownship.north_m, h, 2.0, None, 0.0)
    r_dom_probe = TargetState("x", 0, 0, 0, 0, 0, length_m=8.0, beam_m=3.0).radius_m + sc.limits.safety_radius_m
    d0 = r_dom_probe + 2.0            # 2 m outside the exact domain; the target closes at 4 m/s
    tgt = TargetState("ferry", own.east_m + d0 * math.sin(h), own.north_m + d0 * math.cos(h), 2.0, h + math.pi, 0.0,
                      length_m=8.0, beam_m=3.0)
    snap = base.with_ownship(own).with_targets([tgt])
    p = plan(snap, _settings(sc, alpha=0.5, speed_fractions=()), risk, seed=5)
    tr = p.trajectory
    te, tn = tgt.position_at(tr.t_s)
    sep = np.hypot(te - tr.east_m, tn - tr.north_m)
    hold = np.hypot(te - own.east_m, tn - own.north_m)
    # never worse than staying put, and clear of the domain once the encounter is over
    assert np.all(sep >= np.minimum(hold, r_dom_probe) - 1e-6)
    assert sep[-1] >= r_dom_probe


@pytest.mark.parametrize("heading_deg", [45.0, 135.0, 300.0])
def test_the_trajectory_leaves_the_start_along_the_course_the_boat_is_on(risk, heading_deg):
    """The tree plans positions; a boat under way cannot jump to a new heading.  The timed
    trajectory starts tangent to the current course and then turns, and stays valid."""
    sc = load_scenario("open_water")
    base = sc.snapshot(0.0).with_targets(())
    h = math.radians(heading_deg)
    own = OwnShipState(base.ownship.east_m + 50.0, base.ownship.north_m + 50.0, h, 2.0, None, 0.0)
    snap = base.with_ownship(own)
    p = plan(snap, _settings(sc, alpha=0.5), risk, seed=1)
    tr = p.trajectory
    off = math.degrees(abs(math.atan2(math.sin(tr.heading_rad[0] - h), math.cos(tr.heading_rad[0] - h))))
    assert off < 3.0
    assert check_plan(p, snap, risk, _settings(sc)).valid


@pytest.mark.parametrize("turn_deg, lead_m", [(90.0, 2.5), (45.0, 1.25), (150.0, 2.5)])
def test_a_stopped_boat_runs_ahead_along_its_heading_before_it_turns(risk, turn_deg, lead_m):
    """A rudder boat at a standstill has little authority until it makes way: a plan that turns
    (toward a crossing target, say) must be judged where the boat goes, a little ahead first.
    (It once turned on the spot on paper, and passed 0.5 m inside the domain in the water.)"""
    from asv_autonomy.planning.pipeline import prepare_problem, with_heading_lead_in
    sc = load_scenario("open_water")
    base = sc.snapshot(0.0).with_targets(())
    e0, n0 = base.ownship.east_m + 50.0, base.ownship.north_m + 50.0
    snap = base.with_ownship(OwnShipState(e0, n0, 0.0, 0.0, None, 0.0))       # stopped, heading north
    prep = prepare_problem(snap, _settings(sc, alpha=0.5), risk)
    t = math.radians(turn_deg)
    away = np.array([[e0, n0], [e0 + 20.0 * math.sin(t), n0 + 20.0 * math.cos(t)]])
    path, direction = with_heading_lead_in(prep, snap, away)
    assert np.allclose(direction, [0.0, 1.0])
    assert len(path) == 3 and np.allclose(path[1], [e0, n0 + lead_m])
    # nearly on the heading already: no lead leg, but the heading is still the start tangent
    ahead = np.array([[e0, n0], [e0 + 1.0, n0 + 20.0]])
    path2, direction2 = with_heading_lead_in(prep, snap, ahead)
    assert np.array_equal(path2, ahead) and np.allclose(direction2, [0.0, 1.0])
    p = plan(snap.with_goal(type(snap.goal)(e0 + 30.0, n0, 3.0)), _settings(sc, alpha=0.5), risk, seed=1)
    assert abs(p.trajectory.heading_rad[0]) < math.radians(3.0)      # leaves along the heading, then turns


def test_no_lead_in_where_the_course_runs_into_land(risk):
    """Heading straight at the shore a metre away: the lead-in leg would be invalid, so the
    plan turns at once (and stays clear of land) rather than fail."""
    from asv_autonomy.planning.pipeline import prepare_problem, with_heading_lead_in
    sc = load_scenario("harbour")
    base = sc.snapshot(0.0).with_targets(())
    chart = base.chart
    e, n, h = _facing_the_nearest_land(chart)
    own = OwnShipState(float(e), float(n), h, 2.5, None, 0.0)
    snap = base.with_ownship(own)
    st = _settings(sc, alpha=0.5)
    prep = prepare_problem(snap, st, risk)
    away = np.array([[e, n], [e - 20.0 * math.sin(h), n - 20.0 * math.cos(h)]])
    path, direction = with_heading_lead_in(prep, snap, away)
    assert direction is None and np.array_equal(path, away)      # the lead-in would hit land


def test_while_slowed_for_traffic_the_cruise_try_gets_the_short_budget(risk):
    from dataclasses import replace
    from asv_autonomy.planning.rrt_star import Termination
    sc = load_scenario("channel")
    snap, _ = _bulk_carrier_in_the_narrows(sc)
    st = _settings(sc, alpha=0.5, max_time_s=2.0, slow_max_time_s=0.4)
    seen = []

    def factory(try_settings):
        seen.append(try_settings.max_time_s)
        return Termination.from_settings(try_settings)
    plan(snap, st, risk, seed=1, termination_factory=factory)
    # the free cruise try gets the full budget; a try under a rule-of-the-road side and the
    # slower tries the short one
    assert seen.count(2.0) == 1 and set(seen) == {2.0, 0.4} and seen.index(2.0) <= 1
    seen.clear()
    p = plan(replace(snap, reference_speed_fraction=0.35), st, risk, seed=1, termination_factory=factory)
    assert seen and all(t == 0.4 for t in seen)
    assert p.extra["speed_fraction"] < 1.0


def test_schedule_lag_counts_a_wait_on_the_plan_as_on_time():
    from asv_autonomy.planning.types import Trajectory
    t = np.arange(0.0, 20.0)
    north = np.r_[np.zeros(5), np.arange(1.0, 16.0)]            # waits at the start until t = 4 s
    zero = np.zeros_like(t)
    tr = Trajectory(t, zero, north, zero, zero, zero, north)
    assert schedule_lag_s(tr, 0.0, 0.0, 2.0) == 0.0             # inside the wait
    assert schedule_lag_s(tr, 0.0, 0.0, 6.0) == pytest.approx(2.0)
    assert schedule_lag_s(tr, 0.0, 1.5, 6.0) == pytest.approx(0.5)
    assert schedule_lag_s(tr, 0.2, 3.0, 3.0) == pytest.approx(-4.0)   # early (and a little off the path)
    assert schedule_lag_s(tr, float("nan"), 3.0, 3.0) == 0.0


def test_a_conflict_beyond_the_target_horizon_keeps_the_plan_valid_but_says_so(risk):
    """A target parked on the far end of a plan: with the whole plan checked it is invalid;
    with a horizon shorter than the time to get there it is valid and reports the later
    conflict; once the conflict is within the horizon it is invalid again."""
    sc = load_scenario("open_water")
    snap = sc.snapshot(0.0).with_targets(())
    st = _settings(sc, alpha=0.5)
    first = plan(snap, st, risk, seed=2)
    tr = first.trajectory
    k = int(0.8 * len(tr.t_s))            # a point 80 % of the way along in time
    t_conflict = float(tr.t_s[k])
    blocker = TargetState("moored", float(tr.east_m[k]), float(tr.north_m[k]), 0.0, 0.0, 0.0,
                          length_m=10.0, beam_m=4.0)
    later = snap.with_targets([blocker])
    whole = check_plan(first, later, risk, st)
    assert not whole.valid and whole.reason == "target_domain"
    short = check_plan(first, later, risk, st, target_horizon_s=0.5 * t_conflict)
    assert short.valid and short.later == "target_domain_later"
    long = check_plan(first, later, risk, st, target_horizon_s=1.2 * t_conflict)
    assert not long.valid and long.reason == "target_domain"
    # without traffic in the way there is nothing to report
    clear = check_plan(first, snap, risk, st, target_horizon_s=0.5 * t_conflict)
    assert clear.valid and clear.later == ""


def test_a_boat_under_way_comes_round_on_an_arc_of_its_turning_radius(risk):
    """At 2 m/s with 0.4 m/s^2 of lateral acceleration the boat turns on a 10 m radius: a path
    that turns 90 degrees at the start is planned (and checked) along that arc, not round a
    corner the boat would overshoot - the corner once ran it aground on a shore 5 m off."""
    from asv_autonomy.planning.pipeline import prepare_problem, with_heading_lead_in
    sc = load_scenario("open_water")
    base = sc.snapshot(0.0).with_targets(())
    e0, n0 = base.ownship.east_m + 50.0, base.ownship.north_m + 50.0
    snap = base.with_ownship(OwnShipState(e0, n0, 0.0, 2.0, None, 0.0))       # 2 m/s, heading north
    prep = prepare_problem(snap, _settings(sc, alpha=0.5), risk)
    aim = np.array([e0 + 40.0, n0])
    path, direction = with_heading_lead_in(prep, snap, np.array([[e0, n0], aim]))
    assert np.allclose(direction, [0.0, 1.0])
    assert np.allclose(path[1], [e0, n0 + 2.0])          # a second of helm lag straight on
    radius = 2.0 ** 2 / snap.limits.max_lateral_accel_mps2
    centre = np.array([e0 + radius, n0 + 2.0])           # turning to starboard
    arc = path[1:-1]
    assert len(arc) >= 5
    assert np.allclose(np.hypot(*(arc - centre).T), radius, atol=0.05)
    # it stops turning once it heads at the aim point, and ends there
    last = arc[-1] - arc[-2]
    to_aim = aim - arc[-1]
    off = math.degrees(math.acos(float(last @ to_aim) / (np.hypot(*last) * np.hypot(*to_aim))))
    assert off < 10.0 + 6.0 and np.allclose(path[-1], aim)     # (the last chord lags the tangent by half a step)
    # to port: the mirror image
    aim_w = np.array([e0 - 40.0, n0])
    path_w, _ = with_heading_lead_in(prep, snap, np.array([[e0, n0], aim_w]))
    assert np.allclose(np.hypot(*(path_w[1:-1] - [e0 - radius, n0 + 2.0]).T), radius, atol=0.05)


def test_a_boat_under_way_does_not_leave_the_start_behind_its_beam(risk):
    """Under way at 2 m/s heading north with the goal 60 m astern, the shortest path is straight
    back - a corner the boat cannot sail.  The tree's first leg leaves within max_start_turn_deg
    of the course, the plan leaves along the course and comes round; with the limit off the tree
    joins the start straight to a point astern."""
    from asv_autonomy.world.snapshot import Goal
    sc = load_scenario("open_water")
    base = sc.snapshot(0.0).with_targets(())
    e0, n0 = base.ownship.east_m + 50.0, base.ownship.north_m + 80.0
    snap = base.with_ownship(OwnShipState(e0, n0, 0.0, 2.0, None, 0.0)).with_goal(Goal(e0, n0 - 60.0, 3.0))

    def first_leg_off_course_deg(path):
        d = np.asarray(path[1]) - np.asarray(path[0])
        return abs(math.degrees(math.atan2(d[0], d[1])))

    for seed in (1, 2):
        p = plan(snap, _settings(sc, alpha=1.0), risk, seed=seed)
        assert first_leg_off_course_deg(p.extra["raw_path_enu_m"]) <= 60.0 + 1e-6
        assert abs(math.degrees(float(p.trajectory.heading_rad[0]))) < 15.0    # leaves along the course
        assert p.trajectory.north_m[-1] < n0 - 50.0                             # and does turn back
    free = plan(snap, _settings(sc, alpha=1.0, max_start_turn_deg=180.0), risk, seed=1)
    assert first_leg_off_course_deg(free.extra["raw_path_enu_m"]) > 120.0
    # at standstill the boat turns on the spot: no limit
    stopped = snap.with_ownship(OwnShipState(e0, n0, 0.0, 0.0, None, 0.0))
    assert first_leg_off_course_deg(plan(stopped, _settings(sc, alpha=1.0), risk, seed=1).extra["raw_path_enu_m"]) > 120.0
    with pytest.raises(ValueError, match="max_start_turn_deg"):
        PlannerSettings(max_start_turn_deg=0.0)


def test_a_manoeuvring_targets_domain_grows_with_the_prediction_time(risk):
    """A target that just turned (the track store gave it the manoeuvre berth) may go on
    turning: planning keeps v * sin(manoeuvre_course_deg) more clear of it per second of
    prediction, up to the cap; a steady target's domain stays as it is, exact checks too."""
    from asv_autonomy.planning.pipeline import prepare_problem
    sc = load_scenario("open_water")
    base = sc.snapshot(0.0)
    e0, n0 = base.ownship.east_m + 50.0, base.ownship.north_m + 20.0
    own = OwnShipState(e0, n0, 0.0, 0.0, None, 0.0)

    def clear_at(berth_m, deg, t_s, lateral_m):
        tgt = TargetState("t", e0, n0 + 60.0, 2.0, math.pi / 2, 0.0, length_m=10.0, beam_m=3.0, berth_extra_m=berth_m)
        snap = base.with_ownship(own).with_targets([tgt])
        prep = prepare_problem(snap, _settings(sc, manoeuvre_course_deg=deg), risk)
        req = tgt.radius_m + sc.limits.safety_radius_m + berth_m + prep.cfg.target_margin_m
        p = np.array([e0 + 2.0 * t_s, n0 + 60.0 + req + lateral_m])       # abeam of where it will be
        return prep.checker.edge_valid(p, p + [0.0, 0.1], t_s)

    assert clear_at(3.0, 0.0, 10.0, 3.0) and clear_at(0.0, 20.0, 10.0, 3.0)
    assert not clear_at(3.0, 20.0, 10.0, 3.0)          # 2 m/s * sin 20 * 10 s = 6.8 m, capped at 6
    assert clear_at(3.0, 20.0, 10.0, 6.5)              # beyond the cap
    assert clear_at(3.0, 20.0, 2.0, 3.0)               # 1.4 m of growth 2 s ahead
    with pytest.raises(ValueError, match="manoeuvre_course_deg"):
        PlannerSettings(manoeuvre_course_deg=120.0)


@pytest.mark.parametrize("turn_deg", [135.0, 170.0])
def test_a_stopped_boat_that_must_come_round_is_scheduled_as_late_as_it_sails(risk, turn_deg):
    """A stopped boat turning far round runs many seconds behind a cruise schedule (campaign 7,
    channel-8: 7-8 s, so the ferry was where the tree thought the boat had left).  The tree
    schedules the branch with the start-turn lag: its arrival time at the first vertex then
    matches the timed trajectory up to the start-up lag the time margin sweeps (and without the
    lag it would be off by more than that margin)."""
    from asv_autonomy.planning.pipeline import startup_lag_s, start_turn_lags_s
    sc = load_scenario("open_water")
    base = sc.snapshot(0.0)
    far = TargetState("far", 390.0, 390.0, 1.0, math.radians(45.0), 0.0, length_m=5.0, beam_m=2.0)
    e0, n0 = 150.0, 200.0
    t = math.radians(turn_deg)
    snap = (base.with_ownship(OwnShipState(e0, n0, 0.0, 0.0, None, 0.0))
            .with_goal(type(base.goal)(e0 + 50.0 * math.sin(t), n0 + 50.0 * math.cos(t), 3.0)).with_targets([far]))
    st = _settings(sc)
    p = plan(snap, st, risk, seed=1)
    assert p.speed_fraction == 1.0
    raw, tr, lim = p.extra["raw_path_enu_m"], p.trajectory, snap.limits
    p1 = raw[1]
    d1 = float(np.hypot(*(p1 - raw[0])))
    off_deg = math.degrees(abs(math.atan2(p1[0] - e0, p1[1] - n0)))
    lags = start_turn_lags_s(lim)
    assert lags[0] == 0.0 and all(b >= a - 0.05 for a, b in zip(lags, lags[1:]))    # later the further round
    lag = float(np.interp(off_deg, np.arange(0.0, 181.0, 15.0), lags))
    k = int(np.argmin(np.hypot(tr.east_m - p1[0], tr.north_m - p1[1])))
    assert math.hypot(tr.east_m[k] - p1[0], tr.north_m[k] - p1[1]) < 2.5
    sailed = float(tr.t_s[k] - snap.stamp_s)
    scheduled = d1 / lim.cruise_speed_mps + lag
    margin = st.time_margin_s + startup_lag_s(0.0, lim)
    assert sailed - d1 / lim.cruise_speed_mps > margin             # a cruise schedule is off by more than the sweep
    assert abs(sailed - scheduled) < margin                         # with the lag it is within it
    # what is left is the start-up lag the margin sweeps, give or take the lag model's error (the
    # smoothed curve turns wider than the model's 2 m arc)
    assert abs(sailed - scheduled - startup_lag_s(0.0, lim)) < 3.0


def test_a_branch_that_leaves_after_its_turn_must_find_the_start_clear_meanwhile(risk):
    """The start-turn lag is not free waiting: while the boat comes round it is at the start,
    so a fast target crossing the start during the turn - clear of it at t0 and gone by the
    departure - still makes the branch invalid."""
    from asv_autonomy.planning import rrt_kernel as K
    from asv_autonomy.planning.pipeline import prepare_problem
    sc = load_scenario("open_water")
    base = sc.snapshot(0.0)
    e0, n0 = 150.0, 200.0
    # 8 m/s east along the start's parallel, over the start at t = 6 s (domain 7.7 m: inside it
    # for 5.0-7.0 s - before the departure sweep from 7.6 s).  Its track crosses the start within
    # the longest turn lag, so the start is under the escape rule (rrt_star.escape_window_for) -
    # but "no worse than holding" does not let a branch wait at the start while it runs over it.
    tgt = TargetState("fast", e0 - 48.0, n0, 8.0, math.pi / 2, 0.0, length_m=5.0, beam_m=2.0)
    snap = dataclasses.replace(base.with_ownship(OwnShipState(e0, n0, 0.0, 0.0, None, 0.0)).with_targets([tgt]),
                               limits=OwnShipLimits())      # 2 m/s cruise, 5 m own safety radius
    prep = prepare_problem(snap, _settings(sc, time_margin_s=1.0), risk)
    cfg, rd = prep.cfg, prep.rd
    assert prep.escaping.all() and len(cfg.start_lag_s) > 0
    astern = (e0, n0 - 8.0)                                         # 180 degrees round
    lag = float(K.start_lag(cfg, *astern))
    assert lag > 2.0 * cfg.time_margin_s + 2.0
    t_dep = cfg.t0_s + lag
    assert not K.edge_valid(rd, cfg, e0, n0, *astern, t_dep)
    # the same edge from a start that is not waiting (the schedule begins at the departure)
    assert K.edge_valid(rd, cfg._replace(t0_s=t_dep), e0, n0, *astern, t_dep)
    # a first leg along the heading has no lag (it leaves at t0)
    assert K.start_lag(cfg, e0, n0 + 8.0) == 0.0


def test_a_plan_that_must_turn_first_is_timed_with_the_slow_start_it_is_sent_with(risk):
    """Stopped facing the quay 3.5 m off, goal behind: no lead-in is valid, the plan leaves far
    off the heading, and its trajectory - the one validated, and the one the mission commands
    (Plan.extra["start_turn"]) - keeps to the turning speed over the first 3 m.  A plan that
    leaves along the heading has no slow start."""
    from asv_autonomy.planning.pipeline import slow_start
    from asv_autonomy.planning.smoothing import polyline_path
    sc = load_scenario("harbour")
    base = sc.snapshot(0.0)
    chart = base.chart
    e, n, h = _facing_the_nearest_land(chart)
    goal = type(base.goal)(float(e - 25.0 * math.sin(h)), float(n - 25.0 * math.cos(h)), 3.0)
    snap = base.with_ownship(OwnShipState(float(e), float(n), h, 0.0, None, 0.0)).with_goal(goal).with_targets(())
    st = _settings(sc, alpha=1.0)
    p = plan(snap, st, risk, seed=2)
    assert p.extra["start_turn"] == {"leg_m": 3.0, "speed_mps": 0.5}
    tr = p.trajectory
    assert np.all(tr.speed_mps[tr.arc_length_m < 3.0] <= 0.5 + 1e-6)
    assert np.max(tr.speed_mps) > 1.0                               # then it goes
    assert np.all(chart.clearance_at(tr.east_m, tr.north_m) >= sc.limits.land_clearance_m)
    off = plan(snap, _settings(sc, alpha=1.0, start_turn_speed_mps=0.0), risk, seed=2)
    assert off.extra["start_turn"] is None
    # along the heading: none; and the rule itself, on a straight curve 90 degrees off
    along = polyline_path(np.array([[0.0, 0.0], [0.0, 20.0]]), 0.5)
    assert slow_start(along, 0.2, st) is None
    assert slow_start(along, math.pi / 2, st) == (3.0, 0.5)
    assert slow_start(along, None, st) is None


@pytest.mark.parametrize("dist_m", [30.0, 33.0])
def test_a_stopped_boat_a_target_closes_on_head_on_gets_a_way_out(risk, dist_m):
    """Stopped, heading north, a 11 m ferry 30-33 m ahead coming south at 2.1 m/s straight at it:
    the start is just outside the ferry's swept domain now, inside it within the time the boat
    needs to come round - so every turning branch was invalid (the start not clear while it
    turns), the one along the heading runs at the ferry, and there was no plan (safety campaign
    13, channel-8@0.5: stopped for 8 s in the ferry's way).  The longest turn lag is part of the
    escape window now: the boat turns away, and passes further off than holding would (1 m)."""
    sc = load_scenario("open_water")
    base = sc.snapshot(0.0)
    e0, n0 = 150.0, 200.0
    tgt = TargetState("ferry", e0 + 1.0, n0 + dist_m, 2.1, math.pi, 0.0, length_m=11.0, beam_m=2.3)
    snap = base.with_ownship(OwnShipState(e0, n0, 0.0, 0.0, None, 0.0)).with_targets([tgt]).with_goal(
        type(base.goal)(e0, n0 + 80.0, 3.0))
    for seed in (0, 1):
        p = plan(snap, _settings(sc, alpha=0.5), risk, seed=seed)
        assert p.min_distance_target_m > 8.0
        assert p.extra["escape_window_s"] > _settings(sc).time_margin_s + 5.0
        # the plan is re-validated with the window it was made with
        assert check_plan(p, snap, risk, _settings(sc, alpha=0.5)).valid


def test_an_exact_check_failure_says_what_failed_where_and_when(risk):
    """curve_fault (the timed re-check of every smoothing rung and the polyline) names the first
    fault: the target whose domain is entered and how far in, or land; "" when clean."""
    from asv_autonomy.planning.pipeline import curve_fault, prepare_problem
    sc = load_scenario("open_water")
    base = sc.snapshot(0.0).with_targets([])
    o, g = base.ownship, base.goal
    k = np.linspace(0.0, 1.0, 200)
    e, n = o.east_m + k * (g.east_m - o.east_m), o.north_m + k * (g.north_m - o.north_m)
    length = math.hypot(g.east_m - o.east_m, g.north_m - o.north_m)
    t = k * length / 2.0                                   # 2 m/s from t = 0
    hd = np.full_like(k, math.atan2(g.east_m - o.east_m, g.north_m - o.north_m))
    st = _settings(sc)
    assert curve_fault(prepare_problem(base, st, risk), base, e, n, t, hd, st) == ""
    # an anchored boat on the line, 60 % of the way along
    i = 120
    boat = TargetState("anchored", float(e[i]), float(n[i]), 0.0, 0.0, 0.0, length_m=6.0, beam_m=2.0)
    snap = base.with_targets([boat])
    why = curve_fault(prepare_problem(snap, st, risk), snap, e, n, t, hd, st)
    assert why.startswith("enters anchored's domain ")
    t_in = float(why.split("domain ")[1].split(" s in")[0])
    reach = boat.radius_m + sc.limits.safety_radius_m       # its domain's edge, on the line
    assert t_in == pytest.approx((k[i] * length - reach) / 2.0, abs=0.2)
