"""planning.strategy - the ordered attempts (the search at cruise speed; among traffic the escape
manoeuvre and the speed ladder), the first validated plan winning; each search relaxing its
relaxable rules in order, saying which; and the one rule for choosing among candidates."""

import math
from dataclasses import replace

import numpy as np
import pytest

from asv_autonomy.planning import strategy
from asv_autonomy.planning.checks import check_plan, enters_target_domain
from asv_autonomy.planning.core.tree import Termination
from asv_autonomy.planning.pipeline import plan
from asv_autonomy.planning.settings import PlannerSettings
from asv_autonomy.planning.strategy import KEPT_MARGIN_GAIN_M, Candidate, EscapeManoeuvre, Sailed, Search, attempts, \
    choose
from asv_autonomy.planning.types import PlanningError
from asv_autonomy.world.tracks import TargetState

FAST = dict(iterations=700, time_budget_s=5.0, refine_iterations=200, max_time_s=0.5, slow_max_time_s=3.0)


def _settings(sc, **kw):
    return PlannerSettings.from_dict(sc.planner, **{**FAST, **kw})


def _bulk_carrier_in_the_narrows(sc):
    """A 25 m x 8 m ship coming down the channel's narrows: its domain (hull radius 13 m + the own
    6 m) is wider than the narrows, and at cruise speed the own ship would meet it there."""
    tgt = TargetState("bulk", 103.0, 200.0, 1.5, math.pi, 0.0, length_m=25.0, beam_m=8.0)
    return sc.snapshot(0.0).with_targets([tgt]), tgt


def test_the_attempts_are_the_search_then_among_traffic_the_escape_and_the_ladder(scenes):
    sc = scenes["channel"]
    snap, _ = _bulk_carrier_in_the_narrows(sc)
    st = PlannerSettings()
    assert attempts(snap, st) == (Search(1.0), EscapeManoeuvre(), Search(0.6), Search(0.35))
    assert attempts(snap, st.with_(escape_manoeuvre=False, speed_fractions=(0.5,))) == (Search(1.0), Search(0.5))
    assert attempts(snap.with_targets(()), st) == (Search(1.0),)


def test_the_speed_ladder_slows_down_where_cruise_speed_meets_the_target_in_the_narrows(risk, scenes):
    sc = scenes["channel"]
    snap, tgt = _bulk_carrier_in_the_narrows(sc)
    with pytest.raises(PlanningError) as exc:
        plan(snap, _settings(sc, alpha=0.5, speed_fractions=()), risk, seed=1)
    assert exc.value.code == "no_solution"
    p = plan(snap, _settings(sc, alpha=0.5), risk, seed=1)
    frac = p.speed_fraction
    assert frac < 1.0 and frac in _settings(sc).speed_fractions
    tr = p.trajectory
    assert float(np.max(tr.speed_mps)) <= frac * sc.limits.cruise_speed_mps + 1e-6
    # the slow plan is a validated plan: clear of the target's domain at every timed sample
    targets = np.array([[tgt.east_m, tgt.north_m, *tgt.velocity_mps, tgt.stamp_s,
                         tgt.radius_m + sc.limits.safety_radius_m]])
    assert not enters_target_domain(targets, tr.east_m, tr.north_m, tr.t_s)
    assert check_plan(p, snap, risk, _settings(sc)).valid
    assert p.extra["cruise_speed_mps"] == pytest.approx(frac * sc.limits.cruise_speed_mps)


def test_a_failure_at_every_speed_names_the_speeds_tried(risk, scenes):
    sc = scenes["channel"]
    tgt = TargetState("moored", 103.0, 120.0, 0.0, 0.0, 0.0, length_m=25.0, beam_m=8.0)   # parked in the narrows
    with pytest.raises(PlanningError) as exc:
        plan(sc.snapshot(0.0).with_targets([tgt]), _settings(sc, alpha=0.5, slow_max_time_s=0.2), risk, seed=1)
    assert exc.value.code == "no_solution"
    assert "0.6, 0.35 x cruise speed" in exc.value.message


def test_each_attempt_gets_its_cap_and_a_slowed_boats_cruise_search_the_short_one(risk, scenes):
    sc = scenes["channel"]
    snap, _ = _bulk_carrier_in_the_narrows(sc)
    st = _settings(sc, alpha=0.5, max_time_s=2.0, slow_max_time_s=0.4)
    seen = []

    def factory(try_settings):
        seen.append(try_settings.max_time_s)
        return Termination.from_settings(try_settings)
    plan(snap, st, risk, seed=1, termination_factory=factory)
    # the free cruise search gets the full budget; one under a rule-of-the-road side, and the
    # slower attempts, the short one
    assert seen.count(2.0) == 1 and set(seen) == {2.0, 0.4} and seen.index(2.0) <= 1
    seen.clear()
    p = plan(replace(snap, reference_speed_fraction=0.35), st, risk, seed=1, termination_factory=factory)
    assert seen and all(t == 0.4 for t in seen)
    assert p.speed_fraction < 1.0


def test_a_search_relaxes_its_rules_in_order(risk, scenes, monkeypatch):
    """Under way, a crosser whose track runs over the start (its swept domain holds it: the escape
    rule) and a followed plan's side for it, and a solve that never finds a path: the side goes
    first, then the start cone together with the turning circle, then there is no plan."""
    from asv_autonomy.planning.core import tree
    from asv_autonomy.planning.rules.passing_sides import path_sides
    from asv_autonomy.world.snapshot import OwnShipState
    sc = scenes["open_water"]
    own = OwnShipState(100.0, 60.0, 0.0, 2.0, 0.0, 0.0)
    crosser = TargetState("crosser", 100.0 - 1.73 * 8.0, 60.0, 1.73, math.pi / 2, 0.0, length_m=13.5, beam_m=4.0)
    kept = path_sides(np.array([(100.0, 60.0), (100.0, 160.0)]), 0.0, 0.5, (crosser,), sc.limits.safety_radius_m)
    assert len(kept) == 1
    snap = replace(sc.snapshot(0.0).with_ownship(own).with_targets((crosser,)), reference_sides=kept)
    tried = []
    real_solve = tree.RARRTStar.solve

    def never(self, termination):
        c = self.cfg
        tried.append((c.side_rays.shape[0] > 0, c.start_cone_cos >= -1.0, c.corner_radius_m > 0.0))
        return replace(real_solve(self, Termination(1, 1e9, 1, 1e9)), path_enu_m=None)
    monkeypatch.setattr(tree.RARRTStar, "solve", never)
    st = _settings(sc, speed_fractions=(), escape_manoeuvre=False)
    assert strategy.prepare_problem(snap, st, risk).escaping.all()
    with pytest.raises(PlanningError) as exc:
        plan(snap, st, risk, seed=1)
    assert exc.value.code == "no_solution"
    assert tried == [(True, True, True), (False, True, True), (False, False, False)]


def _sailed(kind, margin_m):
    c = Candidate(kind, np.zeros((2, 2)), np.zeros((2, 2)), 1.0)
    return Sailed(c, c.path, None, None, 1.0, margin_m)


def test_the_one_rule_for_choosing_among_candidates():
    """The preferred candidate stays while it keeps the planning margin (to within the tolerance);
    where it spends it, a challenger keeping KEPT_MARGIN_GAIN_M more replaces it - challengers are
    made only then, in order, each against the winner so far."""
    st = PlannerSettings(target_margin_m=2.0)
    made = []

    def make(s):
        return lambda: made.append(s.candidate.kind) or s
    keeps = _sailed("followed", 1.95)
    assert choose(keeps, [make(_sailed("tree", 9.0))], st) is keeps and made == []
    spends = _sailed("followed", 0.5)
    assert choose(spends, [make(_sailed("tree", 0.5 + KEPT_MARGIN_GAIN_M - 0.01))], st) is spends
    made.clear()
    ramp = _sailed("escape_ramp", 3.0)
    chosen = choose(spends, [make(_sailed("tree", 1.2)), make(ramp)], st)
    assert chosen is ramp and made == ["tree", "escape_ramp"]
    made.clear()
    tree_ok = _sailed("tree", 2.5)      # keeps the margin: the next challenger is not even made
    assert choose(spends, [make(tree_ok), make(ramp)], st) is tree_ok and made == ["tree"]
    assert choose(spends, [lambda: None], st) is spends          # a challenger that fails its checks


def test_the_followed_path_worked_on_beside_the_search_gives_the_plan_worked_on_in_turn(risk, monkeypatch):
    """A replan with a followed path: its refinement runs beside the search and its sailing beside
    the tree path's refinement (strategy._Background).  Run in turn instead, the same plan comes
    out, point for point (an iteration-bounded search: the same draws either way)."""
    from pathlib import Path

    from asv_autonomy.node.config import planner_settings
    from asv_autonomy_tools.experiments.replay_plan import replay_point
    fixture = Path(__file__).resolve().parents[3] / "tests/fixtures/safety/x39/channel-14-a0.2.jsonl.gz"

    class InTurn:
        def __init__(self, fn, *args):
            self.value = fn(*args)

        def result(self):
            return self.value

    kept = set()
    for at_s in (40.0, 42.0):           # the followed path taken, then the fresh one
        point = replay_point(fixture, at_s)
        st, _ = planner_settings(point.config)
        st = st.with_(time_budget_s=1e3, max_time_s=1e3, slow_max_time_s=1e3)     # bounded by iterations only
        snap = point.snapshot
        assert snap.reference_path_enu_m is not None
        plans = []
        for background in (strategy._Background, InTurn, strategy._Background):
            monkeypatch.setattr(strategy, "_Background", background)
            plans.append(plan(snap, st, risk, seed=3, plan_id="same"))
        for p in plans[1:]:
            assert p.extra["kept_reference"] == plans[0].extra["kept_reference"]
            assert np.array_equal(p.waypoints_enu_m, plans[0].waypoints_enu_m)
            assert np.array_equal(p.trajectory.east_m, plans[0].trajectory.east_m) and p.cost == plans[0].cost
        kept.add(plans[0].extra["kept_reference"])
    assert kept == {True, False}


def test_an_error_in_the_background_is_raised_where_its_result_is_asked_for():
    def boom(x):
        raise ValueError(f"bad {x}")

    job = strategy._Background(boom, 7)
    with pytest.raises(ValueError, match="bad 7"):
        job.result()
    assert strategy._Background(lambda a, b: a + b, 2, 3).result() == 5
