"""The pipeline end to end (pipeline.plan): what every plan guarantees on the shipped scenes and on
random ones - clear of land and of every target's domain at every timed sample, from the own ship
to the goal region; the three modes keep their meaning; a plan is re-checked against a newer
snapshot and re-planned round what came into its way."""

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings as hsettings, strategies as hst

from asv_autonomy.planning.pipeline import check_plan, plan
from asv_autonomy.planning.settings import PlannerSettings
from asv_autonomy.planning.types import FALLBACKS, Plan, PlanningError
from asv_autonomy.scenario import parse_scenario
from asv_autonomy.world.tracks import TargetState

FAST = dict(iterations=700, time_budget_s=5.0, refine_iterations=200)


def _settings(sc, **kw):
    return PlannerSettings.from_dict(sc.planner, **{**FAST, **kw})


def assert_clear(p, snap, limits, chart):
    """Clear of land at every timed sample and every curve sample, and of every target's exact domain."""
    tr = p.trajectory
    assert np.all(chart.clearance_at(tr.east_m, tr.north_m) >= limits.land_clearance_m)
    dense = p.smoothed_enu_m
    assert np.all(chart.clearance_at(dense[:, 0], dense[:, 1]) >= limits.land_clearance_m)
    assert not np.any(chart.is_land(dense[:, 0], dense[:, 1]))
    for tg in snap.targets:
        te, tn = tg.position_at(tr.t_s)
        assert np.min(np.hypot(te - tr.east_m, tn - tr.north_m)) >= tg.radius_m + limits.safety_radius_m


@pytest.mark.parametrize("name", ["harbour", "channel", "open_water"])
@pytest.mark.parametrize("alpha", [0.1, 0.9])
def test_paths_never_enter_land_or_target_domains(risk, scenes, name, alpha):
    sc = scenes[name]
    snap = sc.snapshot(0.0)
    for seed in range(4):
        p = plan(snap, _settings(sc, alpha=alpha), risk, seed=seed)
        assert_clear(p, snap, sc.limits, sc.chart)
        tr = p.trajectory        # starts where the ship is, ends in the goal region
        assert np.hypot(tr.east_m[0] - sc.start.east_m, tr.north_m[0] - sc.start.north_m) < 1e-6
        assert np.hypot(tr.east_m[-1] - sc.goal.east_m, tr.north_m[-1] - sc.goal.north_m) <= sc.goal.radius_m
        assert p.iterations > 0 and p.length_m > 0
        # the plan's figures are the objective's, along the curve it reports
        assert p.cost == pytest.approx(p.alpha * p.length_m + (1 - p.alpha) * p.beta * p.risk_integral)
        assert set(p.fallbacks) <= set(FALLBACKS)


def test_modes_trade_length_for_risk(risk, scenes):
    sc = scenes["harbour"]
    snap = sc.snapshot(0.0)
    res = {}
    for alpha in (0.0, 1.0):
        ps = [plan(snap, _settings(sc, alpha=alpha), risk, seed=s) for s in range(3)]
        res[alpha] = (np.mean([p.length_m for p in ps]), np.mean([p.hazard_mean for p in ps]))
    assert res[1.0][0] < res[0.0][0]                 # shortest-path mode is shorter
    assert res[0.0][1] * 10 < res[1.0][1]            # minimum-risk mode: an order of magnitude less risk


def test_a_target_moved_into_the_path_invalidates_it_and_the_replan_goes_round(risk, scenes):
    sc = scenes["harbour"]
    snap = sc.snapshot(0.0).with_targets(())
    st = _settings(sc, alpha=1.0)
    p = plan(snap, st, risk, seed=1)
    assert check_plan(p, snap, risk, st).valid
    k = len(p.trajectory) // 2        # a target parked on the path, reaching it exactly when we do
    te, tn = p.trajectory.east_m[k], p.trajectory.north_m[k]
    blocker = TargetState("blocker", float(te), float(tn), 0.0, 0.0, 0.0, length_m=10.0)
    snap2 = snap.with_targets([blocker])
    chk = check_plan(p, snap2, risk, st)
    assert not chk.valid and chk.reason == "target_domain"
    p2 = plan(snap2, st, risk, seed=1)
    assert check_plan(p2, snap2, risk, st).valid
    assert_clear(p2, snap2, sc.limits, sc.chart)


@hsettings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=hst.integers(0, 10_000), n_islands=hst.integers(1, 4), alpha=hst.sampled_from([0.0, 0.3, 0.7, 1.0]),
       target=hst.booleans())
def test_random_scenes_never_yield_a_path_into_land_or_a_target(risk, seed, n_islands, alpha, target):
    rng = np.random.default_rng(seed)
    land = []
    for i in range(n_islands):
        c = rng.uniform(30, 90, 2)
        r = rng.uniform(4, 12)
        ang = np.sort(rng.uniform(0, 2 * np.pi, 7))
        land.append({"name": f"i{i}", "polygon": [[float(c[0] + r * np.cos(a)), float(c[1] + r * np.sin(a))] for a in ang]})
    data = {"datum": {"lat_deg": 60.0, "lon_deg": 5.0},
            "bounds": {"east_min_m": 0, "east_max_m": 120, "north_min_m": 0, "north_max_m": 120},
            "chart": {"resolution_m": 1.0, "land": land,
                      "depth_area": [{"name": "shoal", "depth_m": 0.8,
                                      "polygon": [[50, 10], [70, 10], [70, 25], [50, 25]]}]},
            "start": {"east_m": 8.0, "north_m": 8.0}, "goal": {"east_m": 112.0, "north_m": 112.0, "radius_m": 3.0},
            "targets": ([{"id": "t", "east_m": 110.0, "north_m": 20.0, "course_deg": 315.0, "speed_mps": 1.5}]
                        if target else [])}
    sc = parse_scenario(data, "random.toml")
    snap = sc.snapshot(0.0)
    try:
        p = plan(snap, PlannerSettings(alpha=alpha, iterations=500, refine_iterations=150), risk, seed=seed)
    except PlanningError as exc:
        assert exc.code in ("goal_unreachable", "no_solution")
        return
    assert_clear(p, snap, sc.limits, sc.chart)


def test_a_plans_relaxations_are_typed_names_of_the_rules_in_their_order(risk, scenes):
    sc = scenes["open_water"]
    p = plan(sc.snapshot(0.0), _settings(sc), risk, seed=1)
    assert p.relaxations == p.fallbacks and isinstance(p.relaxations, tuple)
    from dataclasses import replace
    assert replace(p, relaxations=["start_cone_released", "escape"]).fallbacks == ("start_cone_released", "escape")
    for bad in (("escape", "side_released"), ("turn_back",)):       # out of order; a rule since removed
        with pytest.raises(ValueError, match="Plan.relaxations"):
            replace(p, relaxations=bad)
    assert isinstance(p, Plan)
