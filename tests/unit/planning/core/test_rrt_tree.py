"""core.tree - RA-RRT*: determinism, the tree's invariant (cost = parent's + the objective's edge
cost, no cycles), and the stall rule for a tree boxed in."""

import math

import numpy as np
import pytest

from asv_autonomy.planning.core.objective import combine, edge_risk
from asv_autonomy.planning.core.tree import RARRTStar, Termination
from asv_autonomy.planning.core.validity import edge_valid
from asv_autonomy.planning.pipeline import plan, prepare_problem
from asv_autonomy.planning.settings import PlannerSettings
from asv_autonomy.planning.types import PlanningError

FAST = dict(iterations=700, time_budget_s=5.0, refine_iterations=200)


def _settings(sc, **kw):
    return PlannerSettings.from_dict(sc.planner, **{**FAST, **kw})


def _grow(sc, risk, alpha, seed, iterations=600):
    st = _settings(sc, alpha=alpha)
    prep = prepare_problem(sc.snapshot(0.0), st, risk)
    planner = RARRTStar(prep.problem, prep.checker, prep.objective, prep.sampler, st, seed)
    return prep, planner.solve(Termination(iterations, 1e9, iterations, 1e9))


def test_same_seed_same_plan_another_seed_another_tree(risk, scenes):
    sc = scenes["harbour"]
    a = plan(sc.snapshot(0.0), _settings(sc, alpha=0.5), risk, seed=7)
    b = plan(sc.snapshot(0.0), _settings(sc, alpha=0.5), risk, seed=7)
    c = plan(sc.snapshot(0.0), _settings(sc, alpha=0.5), risk, seed=8)
    assert np.array_equal(a.waypoints_enu_m, b.waypoints_enu_m)
    assert np.array_equal(a.trajectory.east_m, b.trajectory.east_m)
    assert not np.array_equal(a.extra["raw_path_enu_m"], c.extra["raw_path_enu_m"])


@pytest.mark.parametrize("alpha", [0.0, 0.5, 1.0])
def test_every_node_costs_its_parents_cost_plus_the_objectives_edge_cost(risk, scenes, alpha):
    prep, res = _grow(scenes["harbour"], risk, alpha, seed=3)
    cfg, rd = prep.cfg, prep.rd
    n = res.tree_size
    assert res.stats["rewires"] > 0
    assert np.any(res.tree_lag > 0)      # stopped at the start among traffic: branches that turn start late
    for v in range(1, n):
        u = int(res.tree_parent[v])
        assert 0 <= u < n
        steps, w = 0, v              # no cycles: walking up reaches the root in < n steps
        while w != 0:
            w = int(res.tree_parent[w])
            steps += 1
            assert steps < n
        if not math.isfinite(res.tree_cost[u]):
            assert not math.isfinite(res.tree_cost[v])
            continue
        if not math.isfinite(res.tree_cost[v]):
            continue
        p0, p1 = res.tree_xy[u], res.tree_xy[v]
        length = float(np.hypot(*(p1 - p0)))
        assert abs(res.tree_dist[v] - (res.tree_dist[u] + length)) < 1e-6
        # leaving the root the boat first comes round onto the edge (its start-turn lag)
        t_u = cfg.t0_s + res.tree_dist[u] / cfg.speed_mps + (res.tree_lag[v] if u == 0 else res.tree_lag[u])
        if u != 0:
            assert res.tree_lag[v] == res.tree_lag[u]      # a branch keeps its first leg's lag
        expected = res.tree_cost[u] + combine(cfg, length, edge_risk(rd, cfg, p0[0], p0[1], p1[0], p1[1], t_u))
        assert abs(res.tree_cost[v] - expected) < 1e-6 * max(1.0, expected)
        assert edge_valid(rd, cfg, p0[0], p0[1], p1[0], p1[1], t_u)
    if res.solved:      # the solved path's cost is the objective's cost of that polyline
        assert res.cost == pytest.approx(prep.objective.path_cost(res.path_enu_m)[0])


def _boxed_in(sc):
    """Open water, the own ship stopped in a ring of anchored boats: no edge leaves the pocket."""
    from asv_autonomy_tools.experiments.bench_planner import boxed_in_snapshot
    return boxed_in_snapshot(sc)


def test_a_boxed_in_tree_stops_searching_early_with_a_reason(risk, scenes):
    """Without a solution, a tree that stopped growing ends after stall_iterations, not at
    max_iterations: a failing try must not eat the time a fresher snapshot's try needs."""
    sc = scenes["open_water"]
    snap = _boxed_in(sc)
    st = _settings(sc, alpha=0.5, max_iterations=20000, max_time_s=60.0, stall_iterations=1500)
    prep = prepare_problem(snap, st, risk)
    planner = RARRTStar(prep.problem, prep.checker, prep.objective, prep.sampler, st, 1)
    res = planner.solve(Termination(st.iterations, 1e9, st.max_iterations, 1e9))
    assert not res.solved and planner.stalled
    assert 1500 <= res.iterations < 5000 and res.tree_size < 20
    off = RARRTStar(prep.problem, prep.checker, prep.objective, prep.sampler, st.with_(stall_iterations=0), 1)
    res_off = off.solve(Termination(st.iterations, 1e9, st.max_iterations, 1e9))
    assert not res_off.solved and not off.stalled and res_off.iterations >= 20000
    with pytest.raises(PlanningError) as e:
        plan(snap, st.with_(speed_fractions=()), risk, seed=1)
    assert e.value.code == "no_solution" and "stopped growing" in e.value.message


def test_a_tree_that_grows_is_not_stopped_by_the_stall_rule(risk, scenes):
    sc = scenes["open_water"]
    st = _settings(sc, alpha=0.5, stall_iterations=200)
    prep = prepare_problem(sc.snapshot(0.0), st, risk)
    planner = RARRTStar(prep.problem, prep.checker, prep.objective, prep.sampler, st, 2)
    res = planner.solve(Termination(st.iterations, 1e9, st.max_iterations, 1e9))
    assert res.solved and not planner.stalled


def test_the_time_to_fail_benchmark_times_two_failing_arms(risk):
    """bench planner's time-to-fail section: both arms really fail on the boxed-in start (it
    raises if one plans a way out), and it reports per-arm medians and their ratio."""
    from asv_autonomy_tools.experiments.bench_planner import time_to_fail
    r = time_to_fail(risk, 1)
    assert r["runs"] == 1 and set(r["median_s"]) == {"stall rule", "no stall rule"}
    assert all(v > 0 for v in r["median_s"].values()) and r["ratio"] > 0
