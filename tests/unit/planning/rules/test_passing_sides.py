"""rules.passing_sides - which way round each target a path goes, and the planner keeping it: a
plan passes each target on the followed plan's side (or, before any, the side the rules of the
road give a crosser from starboard) - or says side_released, where no path keeps it."""

import math
from dataclasses import replace

import numpy as np
import pytest

from asv_autonomy.planning.rules.passing_sides import RAY_DOMAINS, PassingSide, colreg_sides, path_sides, side_rays, still_applies
from asv_autonomy.world.tracks import TargetState

# A crosser from starboard: 40 m east of the own ship's track, heading west at 2 m/s, crossing
# the track (east 0) at north 50 at t = 20 s.  The own ship goes north at 2 m/s from (0, 0).
CROSSER = TargetState("x", 40.0, 50.0, 2.0, math.radians(270.0), 0.0, 10.0, 3.0)
SAFETY_M = 5.0


def sides_of(path, targets=(CROSSER,)):
    return {s.track_id: s.side for s in path_sides(np.array(path, float), 0.0, 2.0, targets, SAFETY_M)}


def test_ahead_and_astern_of_a_crosser_are_opposite_sides():
    track = [(0, 0), (0, 100)]
    # CROSSER reaches the own ship's track at 20 s, 5 s before the own ship gets there: astern
    astern = sides_of(track)
    # the same crosser 40 m further east reaches the track at 40 s: the own ship crosses ahead
    late = replace(CROSSER, track_id="late", east_m=80.0)
    ahead = sides_of(track, (late,))
    assert set(astern) == {"x"} and set(ahead) == {"late"}
    assert astern["x"] == -ahead["late"]
    # and the two classes are what their names say: astern is counter-clockwise round a crosser
    # from starboard (the own ship goes round its stern), ahead clockwise
    assert astern["x"] == 1


def test_head_on_port_to_port_and_starboard_to_starboard_are_opposite_sides():
    head_on = TargetState("h", 0.0, 80.0, 2.0, math.pi, 0.0, 10.0, 3.0)
    to_starboard = sides_of([(0, 0), (0, 20), (15, 40), (15, 60), (0, 100)], (head_on,))
    to_port = sides_of([(0, 0), (0, 20), (-15, 40), (-15, 60), (0, 100)], (head_on,))
    assert to_starboard["h"] == -to_port["h"]


def test_a_target_passed_far_off_has_no_side():
    far = TargetState("far", 300.0, 50.0, 2.0, math.radians(270.0), 0.0, 10.0, 3.0)
    assert sides_of([(0, 0), (0, 100)], (far,)) == {}


def test_a_path_that_stops_before_drawing_level_has_no_side():
    # the crosser is still 40 m off when this short path ends
    assert sides_of([(0, 0), (0, 6)]) == {}


def test_a_side_is_forgotten_when_the_target_changes_course_or_speed():
    kept = PassingSide("x", 1, CROSSER.course_rad, CROSSER.speed_mps)
    assert still_applies(kept, CROSSER)
    assert still_applies(kept, replace(CROSSER, course_rad=CROSSER.course_rad + math.radians(10)))
    assert not still_applies(kept, replace(CROSSER, course_rad=CROSSER.course_rad + math.radians(40)))
    assert not still_applies(kept, replace(CROSSER, speed_mps=0.5))
    # a target lying still has no meaningful course: only its speed matters
    still = PassingSide("x", 1, 0.0, 0.1)
    assert still_applies(still, replace(CROSSER, speed_mps=0.2, course_rad=2.0))


def test_the_side_ray_of_an_astern_pass_lies_off_the_crossers_bow():
    (kept,) = path_sides(np.array([(0, 0), (0, 100)], float), 0.0, 2.0, (CROSSER,), SAFETY_M)
    rays, ids = side_rays((kept,), (CROSSER,))
    assert ids == ("x",)
    ue, un, length = rays[0]
    heading = np.array([math.sin(CROSSER.course_rad), math.cos(CROSSER.course_rad)])   # west
    # within 60 degrees of the bow, pointing ahead of it, as long as the relevance range
    assert float(np.dot([ue, un], heading)) > 0.5
    assert length == pytest.approx(5.0 * CROSSER.domain_radius_m(SAFETY_M))
    # a target that has since turned keeps no side
    turned = replace(CROSSER, course_rad=0.0)
    assert side_rays((kept,), (turned,))[1] == ()


def test_an_edge_across_the_side_ray_is_invalid_in_planning_only():
    """The kernel's planning check rejects an edge that crosses ahead of the crosser's bow when
    the kept side is astern; the same edge is valid without the ray, and an astern edge is
    valid with it."""
    from asv_autonomy.planning.core.validity import edge_valid
    from asv_autonomy.planning.pipeline import prepare_problem
    from asv_autonomy.planning.rules.passing_sides import sides_to_keep
    from asv_autonomy.planning.settings import PlannerSettings
    from asv_autonomy.planning.setup import exact_problem, with_cfg
    from asv_autonomy.risk.model import load_risk_model
    from asv_autonomy.scenario import load_scenario
    from asv_autonomy.world.snapshot import Goal, OwnShipState
    sc = load_scenario("open_water")
    o = sc.snapshot(0.0).ownship
    tg = replace(CROSSER, east_m=o.east_m + 120.0, north_m=o.north_m + 50.0)   # in open water to its NW
    snap = (sc.snapshot(0.0).with_ownship(OwnShipState(o.east_m, o.north_m, 0.0, 2.0, None, 0.0))
            .with_goal(Goal(o.east_m, o.north_m + 100.0, 3.0)).with_targets([tg]))
    # at 0.5 m/s straight on, the own ship passes astern (the crosser is over the track at 60 s)
    (kept,) = path_sides(np.array([(o.east_m, o.north_m), (o.east_m, o.north_m + 100)], float), 0.0,
                         0.5, (tg,), snap.limits.safety_radius_m)
    assert kept.side == 1
    st = PlannerSettings.from_dict(sc.planner)
    prep = prepare_problem(snap, st, load_risk_model())
    rays, ids, rule_ids = sides_to_keep(prep.problem, prep.escaping, replace(snap, reference_sides=(kept,)), st)
    assert ids == ("x",) and rule_ids == ()
    with_ray = with_cfg(prep, prep.cfg._replace(side_rays=rays))
    ue, un, length = with_ray.cfg.side_rays[0]
    u = np.array([ue, un])
    w = np.array([-un, ue])                     # across the ray
    t0 = 10.0
    speed = with_ray.cfg.schedule_speed_mps
    te, tn = tg.position_at(t0)

    def hop(at_m, half_m):
        """An edge across the ray's line at at_m from the target (seen at t0), 2 half_m long."""
        c = np.array([te, tn]) + at_m * u
        return (*(c - half_m * w), *(c + half_m * w))

    def crosses_by_sampling(e0, n0, e1, n1):
        f = np.linspace(0.0, 1.0, 2001)
        t = t0 + f * math.hypot(e1 - e0, n1 - n0) / speed
        xe, xn = tg.position_at(t)
        r = np.column_stack([e0 + f * (e1 - e0) - xe, n0 + f * (n1 - n0) - xn])
        across = r @ w
        k = np.flatnonzero(np.diff(np.sign(across)) != 0)
        return any(0.0 <= float(r[i] @ u) <= length for i in k)

    near = hop(30.0, 10.0)       # across the ray, 30 m out
    beyond = hop(length + 10.0, 5.0)    # across its line beyond the tip
    assert crosses_by_sampling(*near) and not crosses_by_sampling(*beyond)
    assert edge_valid(prep.rd, prep.cfg, *near, t0)              # no ray: a valid hop
    assert not edge_valid(with_ray.rd, with_ray.cfg, *near, t0)
    assert edge_valid(prep.rd, prep.cfg, *beyond, t0)
    assert edge_valid(with_ray.rd, with_ray.cfg, *beyond, t0)
    # the exact checks never carry the rays
    assert exact_problem(snap, st, load_risk_model(), (o.east_m, o.north_m), 3.0).cfg.side_rays.shape == (0, 3)


# ----------------------------------------------------------------------------- rules of the road
def rule_sides(target, goal=(0.0, 100.0), speed_mps=2.0):
    return {c.track_id: c for c in colreg_sides((0.0, 0.0), goal, speed_mps, (target,), SAFETY_M, 0.0)}


def ray_bearing_deg(side, target):
    """Nautical bearing (deg) of a side's ray from its target."""
    return math.degrees(side.ray_rad + target.course_rad) % 360.0


def test_rules_of_the_road_give_way_to_a_crosser_from_starboard_astern():
    # CROSSER is on a collision course from starboard: we give way, passing astern (side +1,
    # the side path_sides gives an astern pass) - a path ahead must cross the ray off its bow
    rule = rule_sides(CROSSER)["x"]
    assert rule.side == 1 == sides_of([(0, 0), (0, 100)])["x"]
    assert 270.0 < ray_bearing_deg(rule, CROSSER) < 360.0        # ahead of it, toward our side
    # as long as a kept side's: a pass the other way round beyond its tip is no near-swap
    assert rule.ray_length_m == pytest.approx(RAY_DOMAINS * CROSSER.domain_radius_m(SAFETY_M))


def test_rules_of_the_road_give_no_side_where_we_stand_on_or_nothing_is_at_stake():
    from_port = replace(CROSSER, east_m=-40.0, course_rad=math.radians(90.0))
    we_overtake = TargetState("o", 0.0, 30.0, 0.8, 0.0, 0.0, 10.0, 3.0)
    overtaking_us = TargetState("u", 3.0, -30.0, 3.5, 0.0, 0.0, 10.0, 3.0)
    head_on = TargetState("h", -2.0, 80.0, 2.0, math.pi, 0.0, 10.0, 3.0)   # left to the planner
    # on a reciprocal course, 40 deg on our starboard bow and closing: meeting, not crossing
    abeam = TargetState("a", 8.0, 9.5, 2.0, math.radians(185.0), 0.0, 10.0, 3.0)
    far = replace(CROSSER, east_m=200.0)                       # crosses our track long after us
    past = replace(CROSSER, east_m=-20.0, north_m=-20.0)       # already astern, going away
    lying_still = replace(CROSSER, speed_mps=0.1)
    for target in (from_port, we_overtake, overtaking_us, head_on, abeam, far, past, lying_still):
        assert rule_sides(target) == {}, target.track_id
    # and a crosser that reaches our track only after we have reached the goal
    assert rule_sides(CROSSER, goal=(0.0, 20.0)) == {}


# ----------------------------------------------------------------------------- in the planner
@pytest.fixture(scope="module")
def crossing_world():
    from asv_autonomy.risk.model import load_risk_model
    from asv_autonomy.scenario import load_scenario
    sc = load_scenario("open_water")
    return sc, load_risk_model()


def test_the_planner_keeps_the_side_of_the_plan_being_followed(crossing_world):
    """Told that the plan being followed passes the crosser on the side the planner would not pick
    by itself, a replan passes it on that side (or says side_released); with keep_passing_side
    off it is free again."""
    from asv_autonomy.planning.pipeline import plan
    from asv_autonomy.planning.settings import PlannerSettings
    from asv_autonomy.world.snapshot import Goal, OwnShipState
    sc, risk = crossing_world
    # open water, a 15 m crosser from starboard that reaches the own ship's track about when the
    # own ship does: ahead and astern cost much the same
    o = sc.snapshot(0.0).ownship
    tg = TargetState("x", o.east_m + 40.0, o.north_m + 60.0, 1.5, math.radians(270.0), 0.0, 15.0, 3.5)
    snap = (sc.snapshot(0.0).with_ownship(OwnShipState(o.east_m, o.north_m, 0.0, 2.0, None, 0.0))
            .with_goal(Goal(o.east_m, o.north_m + 120.0, 3.0)).with_targets([tg]))
    # an iteration budget, not a wall-time one: the same seed grows the same tree on any machine
    st = PlannerSettings.from_dict(sc.planner, alpha=0.5, iterations=1500, max_iterations=1500,
                                   time_budget_s=60.0, max_time_s=60.0, slow_max_time_s=60.0)

    def side(p):
        return {s.track_id: s.side for s in p.extra["passing_sides"]}.get("x")

    kept_count = 0
    for seed in (0, 1, 2):
        free = plan(snap, st, risk, seed=seed)
        assert side(free) in (1, -1) and free.extra["side_kept"] == ()
        other = replace(snap, reference_sides=tuple(replace(s, side=-s.side, ray_rad=s.ray_rad + math.pi)
                                                    for s in free.extra["passing_sides"]))
        kept = plan(other, st, risk, seed=seed)
        if "side_released" in kept.fallbacks:
            continue
        kept_count += 1
        assert kept.extra["side_kept"] == ("x",) and side(kept) == -side(free), seed
        off = plan(other, st.with_(keep_passing_side=False), risk, seed=seed)
        assert off.extra["side_kept"] == ()
    assert kept_count >= 2          # both ways round are open here: the side is kept, not released


def _crosser_scene(sc, east_off_m, **own):
    from asv_autonomy.world.snapshot import Goal, OwnShipState
    o = sc.snapshot(0.0).ownship
    tg = TargetState("x", o.east_m + east_off_m, o.north_m + 60.0, 1.5, math.radians(270.0), 0.0, 15.0, 3.5)
    return (sc.snapshot(0.0).with_ownship(OwnShipState(o.east_m, o.north_m, 0.0, 2.0, None, 0.0))
            .with_goal(Goal(o.east_m, o.north_m + 120.0, 3.0)).with_targets([tg]), o)


def test_the_planner_gives_way_to_a_crosser_from_starboard_astern(crossing_world):
    """On its own the tree crosses ahead of this crosser (the shorter way); under the rules of
    the road every seed passes astern, and the side is reported as the rule's."""
    from asv_autonomy.planning.pipeline import plan
    from asv_autonomy.planning.settings import PlannerSettings
    sc, risk = crossing_world
    snap, _ = _crosser_scene(sc, 40.0)
    st = PlannerSettings.from_dict(sc.planner, alpha=0.5, iterations=1500, max_iterations=1500,
                                   time_budget_s=60.0, max_time_s=60.0, slow_max_time_s=60.0)

    def side(p):
        return {s.track_id: s.side for s in p.extra["passing_sides"]}.get("x")

    free_sides = {side(plan(snap, st.with_(colreg_sides=False), risk, seed=seed)) for seed in (0, 1, 2)}
    assert -1 in free_sides                                    # the rule has something to change
    for seed in (0, 1, 2):
        p = plan(snap, st, risk, seed=seed)
        assert "side_released" not in p.fallbacks       # astern is open here
        assert side(p) == 1 and p.extra["side_colreg"] == ("x",), seed


def test_a_side_is_released_when_no_path_keeps_it():
    """Met head-on in the channel's narrows by a boat hugging the east bank, with a followed
    plan passing it east of it (on land now): the planner releases the side and passes west
    rather than fail."""
    from asv_autonomy.planning.pipeline import plan
    from asv_autonomy.planning.settings import PlannerSettings
    from asv_autonomy.risk.model import load_risk_model
    sc, snap, east = _head_on_in_the_narrows_with_a_closed_side()
    assert [s.side for s in east] == [1]
    st = PlannerSettings.from_dict(sc.planner, alpha=0.5, iterations=1500, max_iterations=1500,
                                   time_budget_s=60.0, max_time_s=60.0, slow_max_time_s=60.0)
    p = plan(replace(snap, reference_sides=east), st, load_risk_model(), seed=0)
    assert "side_released" in p.fallbacks and p.extra["side_kept"] == ()
    assert {s.track_id: s.side for s in p.extra["passing_sides"]}.get("h") == -1


def test_a_try_held_to_a_side_is_not_cut_by_the_stall_rule(monkeypatch):
    """The stall rule (planner.stall_iterations) ends a tree that stopped growing - for a start no
    edge leaves.  A try held to a kept side that stalls would release the side and the boat turn
    the other way, so that try runs without it; the free try after a release keeps it."""
    from asv_autonomy.planning import pipeline
    from asv_autonomy.planning.core.tree import RARRTStar
    from asv_autonomy.planning.settings import PlannerSettings
    from asv_autonomy.risk.model import load_risk_model
    sc, snap, east = _head_on_in_the_narrows_with_a_closed_side()
    seen = []
    real_init = RARRTStar.__init__

    def recording(self, problem, checker, objective, sampler, settings, seed):
        seen.append(settings.stall_iterations)
        real_init(self, problem, checker, objective, sampler, settings, seed)
    monkeypatch.setattr(RARRTStar, "__init__", recording)
    st = PlannerSettings.from_dict(sc.planner, alpha=0.5, iterations=1500, max_iterations=1500,
                                   time_budget_s=60.0, max_time_s=60.0, slow_max_time_s=60.0, stall_iterations=500)
    p = pipeline.plan(replace(snap, reference_sides=east), st, load_risk_model(), seed=0)
    assert "side_released" in p.fallbacks               # the kept side is on land now (the test above)
    assert seen[0] == 0 and seen[1] == 500              # held try: no stall rule; the free try: the rule
    seen.clear()
    pipeline.plan(snap, st, load_risk_model(), seed=0)  # no side to hold: the rule from the first try
    assert seen[0] == 500


def _head_on_in_the_narrows_with_a_closed_side():
    """The channel, a boat met head-on in the narrows, and a followed plan's side (passing it east
    of it) that is on land now: (scenario, snapshot, the side)."""
    from asv_autonomy.scenario import load_scenario
    from asv_autonomy.world.snapshot import OwnShipState
    sc = load_scenario("channel")
    head_on = TargetState("h", 108.0, 170.0, 1.0, math.pi, 0.0, 6.0, 2.0)
    snap = sc.snapshot(0.0).with_ownship(OwnShipState(100.0, 20.0, 0.0, 2.0, None, 0.0)).with_targets([head_on])
    east = path_sides(np.array([(100.0, 20.0), (100.0, 60.0), (125.0, 100.0), (125.0, 180.0), (100.0, 220.0)]),
                      0.0, 2.5, (head_on,), 6.0)
    return sc, snap, east
