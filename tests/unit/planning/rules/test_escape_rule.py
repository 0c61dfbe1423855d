"""rules.escape - a start already inside a target's swept domain gets a way out, never worse than
holding at the start and clear of the domain once the encounter is over, instead of
'no_solution' (which would leave the boat stopped in the target's way).  The exact checks use
the planner's own window and margin for the rule."""

import math

import numpy as np
import pytest

from asv_autonomy.planning.pipeline import check_plan, plan, prepare_problem
from asv_autonomy.planning.rules.escape import escape_mask, escape_window_for
from asv_autonomy.planning.settings import PlannerSettings
from asv_autonomy.world.snapshot import OwnShipState
from asv_autonomy.world.tracks import TargetState

FAST = dict(iterations=700, time_budget_s=5.0, refine_iterations=200, max_time_s=0.5, slow_max_time_s=3.0)


def _settings(sc, **kw):
    return PlannerSettings.from_dict(sc.planner, **{**FAST, **kw})


def _never_worse_than_holding(p, tgt, own, r_dom):
    tr = p.trajectory
    te, tn = tgt.position_at(tr.t_s)
    sep = np.hypot(te - tr.east_m, tn - tr.north_m)
    hold = np.hypot(te - own.east_m, tn - own.north_m)          # where a stopped boat would be
    assert np.all(sep >= np.minimum(r_dom, hold) - 1e-6)
    return tr, sep


def test_a_target_that_closed_in_is_escaped_not_a_no_solution(risk, scenes):
    """A faster boat came up from astern to 6 m (its domain ~8.3 m): a way out."""
    sc = scenes["harbour"]
    base = sc.snapshot(0.0)
    own = OwnShipState(base.ownship.east_m, base.ownship.north_m, base.ownship.heading_rad, 2.0)  # under way
    tgt = TargetState("overtaker", own.east_m - 6.0 * math.sin(own.heading_rad), own.north_m - 6.0 * math.cos(own.heading_rad),
                      3.0, own.heading_rad, 0.0, length_m=6.0, beam_m=2.5)
    snap = base.with_ownship(own).with_targets([tgt])
    r_dom = tgt.radius_m + sc.limits.safety_radius_m
    assert 6.0 < r_dom
    st = _settings(sc, alpha=0.5)
    assert prepare_problem(snap, st, risk).escaping.tolist() == [True]
    p = plan(snap, st, risk, seed=4)
    tr, sep = _never_worse_than_holding(p, tgt, own, r_dom)
    assert sep[0] == pytest.approx(6.0, abs=1e-6)
    assert np.all(sep[tr.t_s > 15.0] >= r_dom)                     # and out of the domain soon
    assert check_plan(p, snap, risk, st).valid


def test_a_head_on_target_whose_swept_domain_holds_the_start_gets_a_way_out(risk, scenes):
    """Just outside the exact domain but inside the planner's swept one (+-time margin): every
    edge from the start would fail without the rule."""
    sc = scenes["open_water"]
    base = sc.snapshot(0.0)
    h = math.radians(45.0)
    own = OwnShipState(base.ownship.east_m, base.ownship.north_m, h, 2.0, None, 0.0)
    r_dom = TargetState("x", 0, 0, 0, 0, 0, length_m=8.0, beam_m=3.0).radius_m + sc.limits.safety_radius_m
    d0 = r_dom + 2.0            # 2 m outside the exact domain; the target closes at 4 m/s
    tgt = TargetState("ferry", own.east_m + d0 * math.sin(h), own.north_m + d0 * math.cos(h), 2.0, h + math.pi, 0.0,
                      length_m=8.0, beam_m=3.0)
    snap = base.with_ownship(own).with_targets([tgt])
    p = plan(snap, _settings(sc, alpha=0.5, speed_fractions=()), risk, seed=5)
    _, sep = _never_worse_than_holding(p, tgt, own, r_dom)
    assert sep[-1] >= r_dom


@pytest.mark.parametrize("dist_m", [30.0, 33.0])
def test_a_stopped_boat_a_target_closes_on_head_on_gets_a_way_out(risk, scenes, dist_m):
    """Stopped, heading north, an 11 m ferry 30-33 m ahead coming south at 2.1 m/s: inside its
    swept domain within the time the boat needs to come round - the longest start-turn lag is part
    of the escape window, so the boat turns away and passes further off than holding would."""
    sc = scenes["open_water"]
    base = sc.snapshot(0.0)
    e0, n0 = 150.0, 200.0
    tgt = TargetState("ferry", e0 + 1.0, n0 + dist_m, 2.1, math.pi, 0.0, length_m=11.0, beam_m=2.3)
    snap = base.with_ownship(OwnShipState(e0, n0, 0.0, 0.0, None, 0.0)).with_targets([tgt]).with_goal(
        type(base.goal)(e0, n0 + 80.0, 3.0))
    st = _settings(sc, alpha=0.5)
    prep = prepare_problem(snap, st, risk)
    assert escape_window_for(prep.problem, st, 0.0) > st.time_margin_s + 5.0
    for seed in (0, 1):
        p = plan(snap, st, risk, seed=seed)
        assert p.min_distance_target_m > 8.0
        assert p.extra["escape_window_s"] > st.time_margin_s + 5.0
        assert check_plan(p, snap, risk, st).valid      # re-validated with the window it was made with


def test_the_escape_mask_is_the_swept_domain_plus_the_margin():
    # a target 10 m north of the start, closing at 1 m/s, domain 8 m
    tg = np.array([[0.0, 10.0, 0.0, -1.0, 0.0, 8.0]])
    assert not escape_mask(tg, (0.0, 0.0), 0.0, 0.0)[0]
    assert escape_mask(tg, (0.0, 0.0), 0.0, 0.0, margin_m=2.5)[0]
    assert escape_mask(tg, (0.0, 0.0), 0.0, 3.0)[0]          # within the window it comes to 7 m
    assert len(escape_mask(np.zeros((0, 6)), (0.0, 0.0), 0.0, 3.0)) == 0
