"""rules.escape_manoeuvre - when no path to the goal is valid under way among traffic and stopping
where the boat is (what a HOLD does) would leave it in a target's domain, the plan is a way out: a
turn away that ends short of the goal, at rest, passes the exact checks of any plan and, held at
its end, keeps clear of every domain (fallback escape).  The moment: safety campaign 30's
turning-24 at 38.7 s (docs/decisions/212-escape-manoeuvre.md)."""

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest


from asv_autonomy.geo import wrap_angle_rad
from asv_autonomy.planning import strategy
from asv_autonomy.planning.pipeline import check_plan, escape_plan, plan, prepare_problem
from asv_autonomy.planning.rules.escape_manoeuvre import (ESCAPE_ABEAM_RUNS_M, ESCAPE_BACK_RUNS_M, escape_paths,
                                                          held_separation_m, stop_path)
from asv_autonomy.planning.rules.followed_path import reference_candidate
from asv_autonomy.planning.settings import PlannerSettings
from asv_autonomy.planning.turning import LEAD_IN_S, braking_distance_m
from asv_autonomy.planning.types import PlanningError
from asv_autonomy.scenario import load_scenario
from asv_autonomy.world.snapshot import OwnShipState
from asv_autonomy.world.tracks import TargetState
from repo_paths import FIXTURES

SCENE = FIXTURES / "safety/x30-repeats/turning-24-a0.5-r1.toml"


def _crossed(speed_mps=2.0, ship_east_m=21.82, ship_north_m=78.15):
    """The node's world at 38.7 s of the run: the boat at 2 m/s on 353 deg, the 14.9 m target
    on 260 deg at 1.84 m/s across its bow, carrying the manoeuvre berth (it had just turned)."""
    sc = load_scenario(SCENE)
    own = OwnShipState(-3.89, 61.50, 6.1682, speed_mps, 6.1681, 0.0)
    ship = TargetState("ais:257100000", ship_east_m, ship_north_m, 1.837, 4.5467, -0.62, length_m=14.9, beam_m=3.5,
                       berth_extra_m=3.0)
    return sc.snapshot(0.0).with_ownship(own).with_targets((ship,))


def _held_margin(snap, traj, hold_s):
    """Independent of the planner's helper: the least distance beyond the target's domain over the
    trajectory and then held at its end, every 0.25 s."""
    ship = snap.targets[0]
    t_hold = traj.t_s[-1] + np.arange(0.0, hold_s + 1e-9, 0.25)
    t = np.r_[traj.t_s, t_hold]
    e = np.r_[traj.east_m, np.full(len(t_hold), traj.east_m[-1])]
    n = np.r_[traj.north_m, np.full(len(t_hold), traj.north_m[-1])]
    se, sn = ship.position_at(t)
    return float(np.min(np.hypot(e - se, n - sn))) - ship.domain_radius_m(snap.limits.safety_radius_m)


def test_the_candidates_come_round_both_ways_at_speed_and_braking():
    snap = _crossed()
    paths = escape_paths(snap)
    assert len(paths) == 2 * 2 * (len(ESCAPE_BACK_RUNS_M) + len(ESCAPE_ABEAM_RUNS_M))
    p0 = np.array([snap.ownship.east_m, snap.ownship.north_m])
    course = snap.ownship.course_rad
    ends = []
    for p in paths:
        assert np.allclose(p[0], p0)
        first = p[1] - p0
        assert abs(float(wrap_angle_rad(math.atan2(first[0], first[1]) - course))) < math.radians(1.0)  # helm lag
        last = p[-1] - p[-2]
        ends.append(float(wrap_angle_rad(math.atan2(last[0], last[1]) - course)))
    ends = np.abs(np.array(ends))
    assert np.sum(ends > math.radians(150.0)) == 2 * 2 * len(ESCAPE_BACK_RUNS_M)        # back on the reversed course
    assert np.sum((ends > math.radians(60.0)) & (ends < math.radians(120.0))) == 2 * 2 * len(ESCAPE_ABEAM_RUNS_M)
    # to port and to starboard: the ends lie on both sides of the course line
    u = np.array([math.sin(course), math.cos(course)])
    cross = [u[0] * (p[-1] - p0)[1] - u[1] * (p[-1] - p0)[0] for p in paths]
    assert min(cross) < -5.0 and max(cross) > 5.0
    assert escape_paths(_crossed(0.0)) == [] and stop_path(_crossed(0.0)) is None   # stopped: nothing to escape
    # at a crawl the turn at speed is the braking turn: each way out once
    assert len(escape_paths(_crossed(0.7))) == 2 * (len(ESCAPE_BACK_RUNS_M) + len(ESCAPE_ABEAM_RUNS_M))


def test_the_stop_runs_on_for_the_helm_lag_and_the_braking_distance():
    snap = _crossed()
    p = stop_path(snap)
    lim = snap.limits
    assert len(p) == 2
    assert math.hypot(*(p[1] - p[0])) == pytest.approx(2.0 * LEAD_IN_S + braking_distance_m(
        2.0, 0.0, lim.max_accel_mps2, lim.max_jerk_mps3))


def test_held_separation_counts_the_wait_at_the_end():
    # a target 50 m north closing at 1 m/s; domain radius 10 m; the boat sits at the origin
    tg = np.array([[0.0, 50.0, 0.0, -1.0, 0.0, 10.0]])
    e, n, t = np.zeros(3), np.zeros(3), np.array([0.0, 1.0, 2.0])
    assert held_separation_m(tg, e, n, t, 0.0) == pytest.approx(50.0 - 2.0 - 10.0)
    assert held_separation_m(tg, e, n, t, 10.0) == pytest.approx(50.0 - 12.0 - 10.0)
    assert held_separation_m(tg, e, n, t, 60.0) == pytest.approx(-10.0)           # it runs over the held boat
    assert held_separation_m(np.zeros((0, 6)), e, n, t, 30.0) == math.inf


def test_where_holding_meets_the_crosser_the_escape_turns_away_and_keeps_clear(risk):
    snap = _crossed()
    st = PlannerSettings(escape_manoeuvre=True)
    p = escape_plan(snap, st, risk, plan_id="esc")
    assert p is not None and p.plan_id == "esc"
    assert p.fallbacks == ("escape",)
    # stopping here leaves the boat inside the domain; the escape, held 30 s at its end, does not
    assert p.extra["stop_held_margin_m"] < 0.0 <= p.extra["escape_held_margin_m"]
    traj = p.trajectory
    assert _held_margin(snap, traj, st.escape_hold_s) >= -0.05
    assert _held_margin(snap, traj, st.escape_hold_s) == pytest.approx(p.extra["escape_held_margin_m"], abs=0.3)
    # it leaves along the heading (no turn on the spot) and ends at rest, short of the goal
    heads = np.asarray(traj.heading_rad)
    assert abs(float(wrap_angle_rad(heads[0] - snap.ownship.course_rad))) < math.radians(20.0)
    assert float(traj.speed_mps[-1]) == pytest.approx(0.0, abs=1e-6)
    goal = np.array([snap.goal.east_m, snap.goal.north_m])
    assert math.hypot(traj.east_m[-1] - goal[0], traj.north_m[-1] - goal[1]) > 3.0 * snap.goal.radius_m
    # away from the crosser: the boat ends further from the target's track than it starts
    ship = snap.targets[0]
    e_end, n_end = ship.position_at(float(traj.t_s[-1]))
    assert math.hypot(traj.east_m[-1] - e_end, traj.north_m[-1] - n_end) > \
        math.hypot(snap.ownship.east_m - ship.east_m, snap.ownship.north_m - ship.north_m)
    assert check_plan(p, snap, risk, st).valid


def test_no_escape_where_holding_keeps_clear_or_the_boat_is_stopped(risk):
    st = PlannerSettings(escape_manoeuvre=True)
    far = _crossed(ship_east_m=121.82, ship_north_m=178.15)        # the same crosser 140 m off
    assert escape_plan(far, st, risk) is None
    assert escape_plan(_crossed(0.0), st, risk) is None
    assert escape_plan(_crossed().with_targets(()), st, risk) is None


def test_a_search_that_fails_escapes_only_when_asked(risk, monkeypatch):
    """The strategy's order among traffic: the search at cruise speed, the escape manoeuvre, the
    speed ladder - the escape only where stopping would leave the boat in a target's domain, and
    no attempt after an error no attempt can cure."""
    snap = _crossed()
    tries = []

    def boxed_in(self, ctx):
        tries.append(self.fraction)
        raise PlanningError("no_solution", "no valid path to the goal (boxed in for this test)")

    monkeypatch.setattr(strategy.Search, "run", boxed_in)
    assert PlannerSettings().escape_manoeuvre is True           # on by default (decision 212)
    with pytest.raises(PlanningError) as exc:
        plan(snap, PlannerSettings(escape_manoeuvre=False), risk, seed=0)
    assert exc.value.code == "no_solution"
    assert tries == [1.0, 0.6, 0.35]            # cruise speed, then the ladder
    tries.clear()
    p = plan(snap, PlannerSettings(escape_manoeuvre=True), risk, seed=0, plan_id="p1")
    assert p.plan_id == "p1" and p.fallbacks == ("escape",)
    assert tries == [1.0]                       # escaped before the ladder: stopping is no answer here
    tries.clear()                               # ... and without a ladder configured at all
    assert plan(snap, PlannerSettings(escape_manoeuvre=True, speed_fractions=()), risk, seed=0).fallbacks == ("escape",)
    with pytest.raises(PlanningError):
        plan(snap, PlannerSettings(escape_manoeuvre=False, speed_fractions=()), risk, seed=0)
    assert tries == [1.0, 1.0]
    # where stopping keeps clear there is no escape: the ladder is tried and the search fails
    tries.clear()
    far = _crossed(ship_east_m=121.82, ship_north_m=178.15)
    with pytest.raises(PlanningError):
        plan(far, PlannerSettings(escape_manoeuvre=True), risk, seed=0)
    assert tries == [1.0, 0.6, 0.35]
    # a goal the planner rejects outright is no reason to escape
    monkeypatch.setattr(strategy.Search, "run",
                        lambda self, ctx: (_ for _ in ()).throw(PlanningError("goal_on_land", "goal on land")))
    with pytest.raises(PlanningError) as exc:
        plan(snap, PlannerSettings(escape_manoeuvre=True), risk, seed=0)
    assert exc.value.code == "goal_on_land"


def test_a_followed_escape_is_not_kept_as_the_path_to_the_goal(risk):
    quiet = _crossed().with_targets(())
    st = PlannerSettings()
    prep = prepare_problem(quiet, st, risk)
    rng = np.array([np.uint64(7)], dtype=np.uint64)
    own = np.array([quiet.ownship.east_m, quiet.ownship.north_m])
    goal = np.array([quiet.goal.east_m, quiet.goal.north_m])
    to_goal = np.vstack([own, own + 0.5 * (goal - own), goal])
    assert reference_candidate(replace(quiet, reference_path_enu_m=to_goal), prep, st, rng) is not None
    short = np.vstack([own, own + 0.5 * (goal - own)])
    assert reference_candidate(replace(quiet, reference_path_enu_m=short), prep, st, rng) is None


@pytest.mark.parametrize("bad", [{"escape_hold_s": -1.0}, {"escape_hold_s": math.nan}, {"escape_manoeuvre": "yes"},
                                 {"escape_ramp_mps": -1.0}, {"escape_ramp_mps": math.inf}])
def test_escape_settings_are_validated(bad):
    with pytest.raises(ValueError, match=f"planner.{next(iter(bad))}"):
        PlannerSettings(**bad)
