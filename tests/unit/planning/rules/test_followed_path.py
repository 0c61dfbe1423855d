"""rules.followed_path - plan consistency: the path being followed is kept (re-joined from the boat)
unless a new one is cheaper by more than planner.path_hysteresis - and it is not thrown away for
an artefact of the re-join or for a planning-margin conflict beyond planner.keep_target_horizon_s."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from asv_autonomy.node.config import load_config, parse_config, planner_settings
from asv_autonomy.planning import strategy
from asv_autonomy.planning.core.domains import targets_clear
from asv_autonomy.planning.core.path import evaluate_path
from asv_autonomy.planning.pipeline import check_plan, plan, prepare_problem
from asv_autonomy.planning.rules.followed_path import reference_candidate as _reference_candidate
from asv_autonomy.planning.rules.followed_path import rejoin_candidates as _rejoin_candidates
from asv_autonomy.planning.settings import PlannerSettings
from asv_autonomy.planning.types import PlanningError
from asv_autonomy.scenario import load_scenario
from asv_autonomy.world.snapshot import Goal, OwnShipState
from asv_autonomy.world.tracks import TargetState

FAST = dict(iterations=700, time_budget_s=5.0, refine_iterations=200, max_time_s=0.5, slow_max_time_s=3.0, alpha=0.5)


def _rng():
    return np.array([7], dtype=np.uint64)      # the kernel's xorshift state (as pipeline seeds it)


def _settings(sc, **kw):
    return PlannerSettings.from_dict(sc.planner, **{**FAST, **kw})


def _under_way_north(speed_mps=2.0, targets=(), goal_north_m=200.0):
    """Open water, the boat at (100, 60) heading north at ``speed_mps``, the goal due north."""
    sc = load_scenario("open_water")
    base = sc.snapshot(0.0).with_targets(tuple(targets))
    own = OwnShipState(100.0, 60.0, 0.0, speed_mps, 0.0, 0.0)
    return sc, base.with_ownship(own).with_goal(Goal(100.0, 60.0 + goal_north_m, 5.0))


def test_a_rejoin_that_leaves_a_sliver_before_a_corner_aims_at_the_vertices_beyond():
    ref = np.array([[0.0, 0.0], [0.0, 8.2], [3.0, 14.0], [3.0, 40.0]])
    cands = list(_rejoin_candidates(ref, np.array([0.0, 0.0]), 8.0))
    # a step (8 m) ahead: a point 0.2 m short of the corner, then the corner itself, then beyond
    assert np.allclose(cands[0], [[0, 0], [0, 8.0], [0, 8.2], [3, 14], [3, 40]])
    assert np.allclose(cands[1], [[0, 0], [0, 8.2], [3, 14], [3, 40]])
    assert np.allclose(cands[2], [[0, 0], [3, 14], [3, 40]])
    assert all(np.array_equal(c[-1], ref[-1]) for c in cands)
    # past the last vertex but one: straight for the end
    assert [c.tolist() for c in _rejoin_candidates(ref, np.array([3.0, 35.0]), 8.0)] == [[[3, 35], [3, 40]]]


def test_the_followed_path_is_kept_where_the_rejoin_point_falls_just_short_of_a_corner(risk):
    sc, snap = _under_way_north(speed_mps=2.0)
    st = _settings(sc, step_m=8.0)      # the corner then lies where corners must fit the circle
    p0 = np.array([100.0, 60.0])
    # the followed path: on north, then a 35-degree bend a step (planner.step_m) and 0.15 m ahead
    ahead = st.step_m + 0.15
    ref = np.array([p0 - [0.0, 4.0], p0 + [0.0, ahead], p0 + [8.0 * math.sin(0.61), ahead + 8.0 * math.cos(0.61)],
                    [100.0 + 8.0 * math.sin(0.61), 260.0]])
    followed = replace(snap, reference_path_enu_m=ref)
    prep = prepare_problem(followed, st, risk)
    assert st.step_m + 0.15 < prep.cfg.corner_near_m
    first = next(_rejoin_candidates(ref, p0, st.step_m))
    assert np.hypot(*(first[2] - first[1])) < 0.2
    assert not evaluate_path(prep.rd, prep.cfg, first)[0]           # the sliver's corner does not fit
    kept = _reference_candidate(followed, prep, st, _rng())
    assert kept is not None
    path, j = kept
    assert np.array_equal(path[0], p0) and np.allclose(path[-1], ref[-1])
    assert evaluate_path(prep.rd, prep.cfg, np.ascontiguousarray(path))[0]


def _beside_the_track(snap, north_m, gap_m):
    """A moored boat beside the followed track at ``north_m``, its exact domain (hull radius + own
    safety radius) ``gap_m`` east of the track."""
    tgt = TargetState("moored", 0.0, north_m, 0.0, 0.0, 0.0, length_m=8.0, beam_m=3.0)
    east = 100.0 + tgt.radius_m + snap.limits.safety_radius_m + gap_m
    return replace(tgt, east_m=east)


@pytest.mark.parametrize("north_m, gap_m, kept_at_20s, kept_whole", [
    (220.0, 1.0, True, False),      # in the planning margin 40 s out: kept (the margin is for the near term)
    (100.0, 1.0, False, False),     # in the planning margin 10 s out: dropped
    (220.0, -1.0, False, False),    # in the exact domain 40 s out: dropped all the same
    (220.0, 4.0, True, True),       # clear of the margin: kept either way
])
def test_the_followed_path_carries_the_planning_margins_only_as_far_ahead_as_the_nodes_check(
        risk, north_m, gap_m, kept_at_20s, kept_whole):
    sc, snap = _under_way_north(speed_mps=4.0, goal_north_m=300.0)
    tgt = _beside_the_track(snap, north_m, gap_m)
    snap = snap.with_targets([tgt])
    ref = np.array([[100.0, 56.0], [100.0, 360.0]])
    followed = replace(snap, reference_path_enu_m=ref)
    for horizon_s, expect in ((20.0, kept_at_20s), (1e6, kept_whole)):
        st = _settings(sc, keep_target_horizon_s=horizon_s)
        prep = prepare_problem(followed, st, risk)
        assert prep.cfg.target_margin_m >= 1.5      # the planning margin the 1 m gap sits in
        kept = _reference_candidate(followed, prep, st, _rng())
        assert (kept is not None) == expect, (horizon_s, north_m, gap_m)


def test_the_kernel_drops_only_the_margins_beyond_the_horizon(risk):
    sc, snap = _under_way_north(speed_mps=4.0)
    tgt = _beside_the_track(snap, 200.0, 1.0)
    prep = prepare_problem(snap.with_targets([tgt]), _settings(sc), risk)
    cfg = prep.cfg._replace(target_horizon_s=20.0)
    t0 = cfg.t0_s
    assert cfg.target_margin_m > 1.0
    in_margin, in_domain = (100.0, 200.0), (tgt.east_m - tgt.radius_m - snap.limits.safety_radius_m + 0.5, 200.0)
    assert not targets_clear(prep.rd, cfg, *in_margin, t0 + 10.0)
    assert targets_clear(prep.rd, cfg, *in_margin, t0 + 30.0)
    assert not targets_clear(prep.rd, cfg, *in_domain, t0 + 30.0)
    assert not targets_clear(prep.rd, prep.cfg, *in_margin, t0 + 30.0)     # the tree: the whole prediction


def test_a_kept_path_the_exact_check_refuses_gives_way_to_the_trees_path(risk, monkeypatch):
    sc, snap = _under_way_north(speed_mps=2.0)
    st = _settings(sc)
    ref = np.array([[100.0, 56.0], [100.0, 260.0]])
    followed = replace(snap, reference_path_enu_m=ref)
    assert plan(followed, st, risk, seed=1).extra["kept_reference"]
    real = strategy.smooth_and_time
    calls = []

    def refuse_first(prep, snapshot, settings, path, start_direction=None):
        calls.append(np.array(path))
        if len(calls) == 1:
            raise PlanningError("smoothing_failed", "refused (test)")
        return real(prep, snapshot, settings, path, start_direction)

    monkeypatch.setattr(strategy, "smooth_and_time", refuse_first)
    p = plan(followed, st, risk, seed=1)
    assert not p.extra["kept_reference"] and len(calls) >= 2
    assert np.allclose(p.waypoints_enu_m[-1], calls[1][-1])
    # no tree path to fall back on: the failure is reported, not hidden
    calls.clear()
    monkeypatch.setattr(strategy, "smooth_and_time", lambda *a, **k: (_ for _ in ()).throw(
        PlanningError("smoothing_failed", "refused (test)")))
    with pytest.raises(PlanningError):
        plan(followed, st.with_(speed_fractions=()), risk, seed=1)


def test_the_node_keeps_the_followed_path_as_far_ahead_as_its_check_looks():
    cfg = load_config(None)
    normal, urgent = planner_settings(cfg)
    assert normal.keep_target_horizon_s == cfg.replan.check_horizon_s == urgent.keep_target_horizon_s
    own = parse_config({"replan": {"check_horizon_s": 12.0}, "planner": {}}, "t.toml")
    assert planner_settings(own)[0].keep_target_horizon_s == 12.0
    given = parse_config({"planner": {"keep_target_horizon_s": 45.0}}, "t.toml")
    assert planner_settings(given)[0].keep_target_horizon_s == 45.0
    with pytest.raises(ValueError):
        PlannerSettings(keep_target_horizon_s=0.0)


def test_a_plan_ends_at_the_goal_not_on_the_edge_of_its_circle(risk):
    """The tree's cheapest goal node lies on the near edge of the goal circle; a mission ending
    there stops the boat its acceptance radius short, outside the circle, and the kept path
    ends there again at every replan (campaign 35's multi-20@0.2#3: 66 s 3.5 m from the goal)."""
    sc, snap = _under_way_north(speed_mps=2.0, goal_north_m=80.0)
    st = _settings(sc)
    goal = np.array([snap.goal.east_m, snap.goal.north_m])
    for seed in (1, 2, 3):
        p = plan(snap, st, risk, seed=seed)
        assert np.allclose(p.waypoints_enu_m[-1], goal)
        assert float(np.hypot(*(p.smoothed_enu_m[-1] - goal))) < 0.05
    # a followed path that ends on the circle's edge, the boat stopped half a metre short of it
    edge = goal - [0.0, snap.goal.radius_m - 0.01]
    stopped = replace(snap.with_ownship(OwnShipState(100.0, edge[1] - 0.5, 0.0, 0.0, None, 0.0)),
                      reference_path_enu_m=np.array([[100.0, 60.0], edge]))
    p = plan(stopped, st, risk, seed=1)
    assert np.allclose(p.waypoints_enu_m[-1], goal)
    assert p.length_m > snap.goal.radius_m            # on into the circle, not 0.5 m to its edge


def test_the_followed_path_is_kept_unless_a_new_one_is_clearly_cheaper(risk, scenes):
    """Replanned a few seconds on along the followed trajectory, with other seeds: no fresh path is
    cheaper by the hysteresis here, so every plan is the followed path re-joined (every vertex after
    the rejoin on it, valid); with the hysteresis 0 the tree's own answer is taken."""
    sc = scenes["harbour"]
    snap = sc.snapshot(0.0)
    st = _settings(sc, alpha=0.2)
    first = plan(snap, st, risk, seed=3)
    ref = first.waypoints_enu_m
    tr = first.trajectory
    k = int(np.searchsorted(tr.t_s, 5.0))
    own = OwnShipState(float(tr.east_m[k]), float(tr.north_m[k]), float(tr.heading_rad[k]), float(tr.speed_mps[k]),
                       None, float(tr.t_s[k]))
    later = replace(snap.with_ownship(own), stamp_s=float(tr.t_s[k]), reference_path_enu_m=ref)
    for s in (10, 11, 12):
        p = plan(later, st, risk, seed=s)
        assert p.extra["kept_reference"]
        assert np.allclose(p.waypoints_enu_m[-1], ref[-1])
        assert check_plan(p, later, risk, st).valid
    free = [plan(later, st.with_(path_hysteresis=0.0), risk, seed=s) for s in (10, 11, 12)]
    assert not any(p.extra["kept_reference"] for p in free)


def test_a_followed_path_that_became_invalid_is_not_kept(risk, scenes):
    sc = scenes["open_water"]
    snap = sc.snapshot(0.0).with_targets(())
    st = _settings(sc, alpha=0.5)
    first = plan(snap, st, risk, seed=2)
    ref = first.waypoints_enu_m
    mid = ref[len(ref) // 2] if len(ref) > 2 else 0.5 * (ref[0] + ref[-1])     # a target now sits on it
    blocker = TargetState("drifter", float(mid[0]), float(mid[1]), 0.0, 0.0, 0.0, length_m=10.0, beam_m=4.0)
    later = replace(snap.with_targets([blocker]), reference_path_enu_m=ref)
    p = plan(later, st, risk, seed=2)
    assert not p.extra["kept_reference"]
    assert check_plan(p, later, risk, st).valid
