"""RA-RRT*: determinism, tree invariants, hard validity over many seeds/scenes, errors, modes."""

import math

import numpy as np
import pytest

from asv_autonomy.planning import rrt_kernel as K
from asv_autonomy.planning.pipeline import check_plan, plan, prepare_problem
from asv_autonomy.planning.rrt_star import RARRTStar, Termination
from asv_autonomy.planning.settings import PlannerSettings
from asv_autonomy.planning.types import PlanningError
from asv_autonomy.risk.model import load_risk_model
from asv_autonomy.scenario import load_scenario, parse_scenario
from asv_autonomy.world.snapshot import Goal
from asv_autonomy.world.tracks import TargetState

FAST = dict(iterations=700, time_budget_s=5.0, refine_iterations=200)


@pytest.fixture(scope="module")
def risk():
    return load_risk_model()


@pytest.fixture(scope="module")
def scenes():
    return {name: load_scenario(name) for name in ("harbour", "channel", "open_water")}


def _settings(sc, **kw):
    return PlannerSettings.from_dict(sc.planner, **{**FAST, **kw})


def _grow(sc, risk, alpha, seed, iterations=600):
    snap = sc.snapshot(0.0)
    st = _settings(sc, alpha=alpha)
    prep = prepare_problem(snap, st, risk)
    planner = RARRTStar(prep.problem, prep.checker, prep.objective, prep.sampler, st, seed)
    res = planner.solve(Termination(iterations, 1e9, iterations, 1e9))
    return prep, res


def test_same_seed_same_path_different_seed_different_tree(risk, scenes):
    sc = scenes["harbour"]
    a = plan(sc.snapshot(0.0), _settings(sc, alpha=0.5), risk, seed=7)
    b = plan(sc.snapshot(0.0), _settings(sc, alpha=0.5), risk, seed=7)
    c = plan(sc.snapshot(0.0), _settings(sc, alpha=0.5), risk, seed=8)
    assert np.array_equal(a.waypoints_enu_m, b.waypoints_enu_m)
    assert np.array_equal(a.trajectory.east_m, b.trajectory.east_m)
    assert not np.array_equal(a.extra["raw_path_enu_m"], c.extra["raw_path_enu_m"])


@pytest.mark.parametrize("alpha", [0.0, 0.5, 1.0])
def test_tree_invariants_cost_equals_parent_plus_edge_and_no_cycles(risk, scenes, alpha):
    sc = scenes["harbour"]
    prep, res = _grow(sc, risk, alpha, seed=3)
    cfg, rd = prep.cfg, prep.rd
    n = res.tree_size
    assert res.stats["rewires"] > 0
    assert np.any(res.tree_lag > 0)      # stopped at the start among traffic: branches that turn start late
    for v in range(1, n):
        u = int(res.tree_parent[v])
        assert 0 <= u < n
        # no cycles: walking up reaches the root in < n steps
        steps, w = 0, v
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
        b = K.edge_risk(rd, cfg, p0[0], p0[1], p1[0], p1[1], t_u)
        expected = res.tree_cost[u] + cfg.alpha * length + (1 - cfg.alpha) * cfg.beta * b
        assert abs(res.tree_cost[v] - expected) < 1e-6 * max(1.0, expected)
        assert K.edge_valid(rd, cfg, p0[0], p0[1], p1[0], p1[1], t_u)


@pytest.mark.parametrize("name", ["harbour", "channel", "open_water"])
@pytest.mark.parametrize("alpha", [0.1, 0.9])
def test_paths_never_enter_land_or_target_domains(risk, scenes, name, alpha):
    sc = scenes[name]
    snap = sc.snapshot(0.0)
    lim = sc.limits
    for seed in range(4):
        p = plan(snap, _settings(sc, alpha=alpha), risk, seed=seed)
        tr = p.trajectory
        # land / shallows: exact clearance at every timed sample (dt = 0.2 s) and every 0.25 m of the curve
        assert np.all(sc.chart.clearance_at(tr.east_m, tr.north_m) >= lim.land_clearance_m)
        dense = p.smoothed_enu_m
        assert np.all(sc.chart.clearance_at(dense[:, 0], dense[:, 1]) >= lim.land_clearance_m)
        assert not np.any(sc.chart.is_land(dense[:, 0], dense[:, 1]))
        for tg in snap.targets:
            te, tn = tg.position_at(tr.t_s)
            assert np.min(np.hypot(te - tr.east_m, tn - tr.north_m)) >= tg.radius_m + lim.safety_radius_m
        # ends where it should, starts where the ship is
        assert np.hypot(tr.east_m[0] - sc.start.east_m, tr.north_m[0] - sc.start.north_m) < 1e-6
        assert np.hypot(tr.east_m[-1] - sc.goal.east_m, tr.north_m[-1] - sc.goal.north_m) <= sc.goal.radius_m
        assert p.iterations > 0 and p.length_m > 0


def test_modes_trade_length_for_risk(risk, scenes):
    sc = scenes["harbour"]
    snap = sc.snapshot(0.0)
    res = {}
    for alpha in (0.0, 1.0):
        ps = [plan(snap, _settings(sc, alpha=alpha), risk, seed=s) for s in range(3)]
        res[alpha] = (np.mean([p.length_m for p in ps]), np.mean([p.hazard_mean for p in ps]))
    assert res[1.0][0] < res[0.0][0]                 # shortest-path mode is shorter
    assert res[0.0][1] * 10 < res[1.0][1]            # minimum-risk mode: an order of magnitude less risk


def test_moving_target_into_the_path_invalidates_and_replans_around(risk, scenes):
    sc = scenes["harbour"]
    snap = sc.snapshot(0.0).with_targets(())
    st = _settings(sc, alpha=1.0)
    p = plan(snap, st, risk, seed=1)
    assert check_plan(p, snap, risk, st).valid
    # park a target on the middle of the current path, reaching it exactly when we do
    k = len(p.trajectory) // 2
    te, tn, tt = p.trajectory.east_m[k], p.trajectory.north_m[k], p.trajectory.t_s[k]
    blocker = TargetState("blocker", float(te), float(tn), 0.0, 0.0, 0.0, length_m=10.0)
    snap2 = snap.with_targets([blocker])
    chk = check_plan(p, snap2, risk, st)
    assert not chk.valid and chk.reason == "target_domain"
    p2 = plan(snap2, st, risk, seed=1)
    assert check_plan(p2, snap2, risk, st).valid
    d = np.hypot(p2.trajectory.east_m - te, p2.trajectory.north_m - tn)
    assert d.min() >= blocker.radius_m + sc.limits.safety_radius_m
    assert tt > 0


def test_goal_on_land_out_of_bounds_and_unreachable_are_clear_errors(risk, scenes):
    sc = scenes["harbour"]
    snap = sc.snapshot(0.0)
    st = _settings(sc)
    with pytest.raises(PlanningError) as e1:
        plan(snap.with_goal(Goal(70.0, 62.0, 2.0)), st, risk)
    assert e1.value.code == "goal_on_land"
    with pytest.raises(PlanningError) as e2:
        plan(snap.with_goal(Goal(500.0, 62.0, 2.0)), st, risk)
    assert e2.value.code == "goal_out_of_bounds"
    # a lagoon enclosed by land: navigable water but no way in
    import tomllib
    from importlib import resources
    data = tomllib.loads(resources.files("asv_autonomy.scenarios").joinpath("harbour.toml").read_text())
    data["chart"]["land"].append({"name": "atoll", "polygon": [[120, 120], [150, 120], [150, 150], [120, 150]]})
    data["chart"]["depth_area"].append({"name": "lagoon", "depth_m": 5.0,
                                        "polygon": [[125, 125], [145, 125], [145, 145], [125, 145]]})
    data["chart"]["land"][-1]["polygon"] = [[118, 118], [152, 118], [152, 152], [118, 152], [118, 118],
                                            [124, 124], [124, 146], [146, 146], [146, 124], [124, 124]]
    lagoon = parse_scenario(data, "lagoon.toml")
    s3 = lagoon.snapshot(0.0).with_goal(Goal(135.0, 135.0, 2.0))
    if bool(lagoon.chart.is_land(135.0, 135.0)):
        pytest.skip("polygon-with-hole rasterised as filled on this matplotlib")
    with pytest.raises(PlanningError) as e3:
        plan(s3, st, risk)
    assert e3.value.code == "goal_unreachable"


def test_non_finite_inputs_are_rejected(risk, scenes):
    sc = scenes["harbour"]
    snap = sc.snapshot(0.0)
    bad = TargetState("nan", float("nan"), 10.0, 1.0, 0.0, 0.0)
    with pytest.raises(PlanningError) as e:
        plan(snap.with_targets([bad]), _settings(sc), risk)
    assert e.value.code == "bad_input"


def test_settings_validation_names_the_field():
    with pytest.raises(ValueError, match="planner.alpha"):
        PlannerSettings(alpha=1.5)
    with pytest.raises(ValueError, match="planner.warp"):
        PlannerSettings.from_dict({"warp": 1})
    with pytest.raises(ValueError, match="planner.iterations"):
        PlannerSettings(iterations=0)


def test_hard_risk_limit_is_respected(risk, scenes):
    sc = scenes["harbour"]
    snap = sc.snapshot(0.0)
    p = plan(snap, _settings(sc, alpha=1.0, hard_risk_limit=0.2), risk, seed=2)
    assert p.hazard_max <= 0.2 + 1e-12


def test_a_ship_already_too_close_to_land_is_planned_away_from_it(risk, scenes):
    """The vessel drifted to 1.2 m from Holmen (requirement 2 m): it must get a plan that leaves,
    not a 'start_invalid' that would leave it without a plan."""
    from asv_autonomy.world.snapshot import OwnShipState
    sc = scenes["harbour"]
    chart = sc.chart
    ee, nn = np.meshgrid(*chart.cell_centres())
    band = (chart.clearance_m > 1.0) & (chart.clearance_m < 1.4) & (nn > 40) & (nn < 50) & (ee > 55) & (ee < 75)
    r, c = np.argwhere(band)[0]
    start = OwnShipState(float(ee[r, c]), float(nn[r, c]), 0.0, 0.0)
    snap = sc.snapshot(0.0).with_ownship(start)
    p = plan(snap, _settings(sc, alpha=0.5), risk, seed=3)
    tr = p.trajectory
    clear = chart.clearance_at(tr.east_m, tr.north_m)
    d = np.hypot(tr.east_m - start.east_m, tr.north_m - start.north_m)
    assert clear[0] < sc.limits.land_clearance_m
    # never closer than where it started, and the full requirement once it has left
    ramp = clear[0] + K.ESCAPE_SLOPE * np.maximum(d - 1.4143 * chart.resolution_m, 0.0)
    assert np.all(clear >= np.minimum(sc.limits.land_clearance_m, ramp) - 1e-9)
    assert np.all(clear >= clear[0] - 1e-9)
    assert np.all(clear[d > 10] >= sc.limits.land_clearance_m)
    # truly aground: a clear error
    on_land = OwnShipState(70.0, 62.0, 0.0, 0.0)
    with pytest.raises(PlanningError) as e:
        plan(sc.snapshot(0.0).with_ownship(on_land), _settings(sc), risk)
    assert e.value.code == "start_invalid"


def test_sampler_thins_high_risk_water_and_keeps_goal_bias(risk, scenes):
    sc = scenes["harbour"]
    st = _settings(sc, alpha=0.2)
    prep = prepare_problem(sc.snapshot(0.0), st, risk)
    tree = K.new_tree(8, 11)
    n = 20000
    pts = np.array([K._sample(prep.rd, prep.cfg, prep.sampler.weights, tree)[:2] for _ in range(n)])
    at_goal = np.all(pts == [sc.goal.east_m, sc.goal.north_m], axis=1)
    assert abs(at_goal.mean() - st.goal_bias) < 0.01
    free = pts[~at_goal]
    assert np.all(sc.chart.clearance_at(free[:, 0], free[:, 1]) >= prep.cfg.land_clearance_m)
    h = prep.sampling_map.hazard
    cols = np.clip(((free[:, 0] - sc.chart.bounds.east_min_m) / 2.0).astype(int), 0, h.shape[1] - 1)
    rows = np.clip(((free[:, 1] - sc.chart.bounds.north_min_m) / 2.0).astype(int), 0, h.shape[0] - 1)
    hs = h[rows, cols]
    # fraction of samples in risky water is well below that water's share of the free area
    free_cells = sc.chart.clearance_at(*np.meshgrid(prep.sampling_map.east_m, prep.sampling_map.north_m)) >= prep.cfg.land_clearance_m
    risky_share = np.mean(h[free_cells] > 0.2)
    assert risky_share > 0.02
    assert np.mean(hs > 0.2) < 0.5 * risky_share
    # alpha = 1: classical RRT*, uniform over free water
    prep1 = prepare_problem(sc.snapshot(0.0), _settings(sc, alpha=1.0), risk)
    assert np.all(prep1.sampler.weights == 1.0)


from hypothesis import HealthCheck, given, settings as hsettings, strategies as hst  # noqa: E402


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
    tr = p.trajectory
    assert np.all(sc.chart.clearance_at(tr.east_m, tr.north_m) >= sc.limits.land_clearance_m)
    assert np.all(sc.chart.clearance_at(p.smoothed_enu_m[:, 0], p.smoothed_enu_m[:, 1]) >= sc.limits.land_clearance_m)
    for tg in snap.targets:
        te, tn = tg.position_at(tr.t_s)
        assert np.min(np.hypot(te - tr.east_m, tn - tr.north_m)) >= tg.radius_m + sc.limits.safety_radius_m


def test_a_target_that_closed_in_is_escaped_not_a_no_solution(risk, scenes):
    """The own ship finds itself inside a target's domain (a faster boat came up from astern):
    the planner must give a way out — separation never below the start's, and the full domain
    once clear — instead of 'no_solution' (which would leave the boat stopped in its way)."""
    sc = scenes["harbour"]
    from asv_autonomy.world.snapshot import OwnShipState
    base = sc.snapshot(0.0)
    own = OwnShipState(base.ownship.east_m, base.ownship.north_m, base.ownship.heading_rad, 2.0)  # under way
    snap = base.with_ownship(own).with_targets(())
    # overtaking target 6 m astern (domain = hull radius ~3.3 m + 5 m), 3 m/s on our heading
    tgt = TargetState("overtaker", own.east_m - 6.0 * math.sin(own.heading_rad), own.north_m - 6.0 * math.cos(own.heading_rad),
                      3.0, own.heading_rad, 0.0, length_m=6.0, beam_m=2.5)
    snap = snap.with_targets([tgt])
    r_dom = tgt.radius_m + sc.limits.safety_radius_m
    assert 6.0 < r_dom
    p = plan(snap, _settings(sc, alpha=0.5), risk, seed=4)
    tr = p.trajectory
    te, tn = tgt.position_at(tr.t_s)
    sep = np.hypot(te - tr.east_m, tn - tr.north_m)
    hold = np.hypot(te - own.east_m, tn - own.north_m)          # where a stopped boat would be
    assert sep[0] == pytest.approx(6.0, abs=1e-6)
    assert np.all(sep >= np.minimum(r_dom, hold) - 1e-6)           # never worse than holding
    assert np.all(sep[tr.t_s > 15.0] >= r_dom)                     # and out of the domain soon
    assert check_plan(p, snap, risk, _settings(sc, alpha=0.5)).valid


def _boxed_in(sc):
    """Open water, the own ship stopped in a ring of anchored boats: no edge leaves the pocket."""
    from asv_autonomy_tools.experiments.bench_planner import boxed_in_snapshot
    return boxed_in_snapshot(sc)


def test_a_boxed_in_tree_stops_searching_early_with_a_reason(risk, scenes):
    """Without a solution the tree that stopped growing ends after stall_iterations, not at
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
    with pytest.raises(ValueError, match="planner.stall_iterations"):
        PlannerSettings(stall_iterations=-1)


def test_a_tree_that_grows_is_not_stopped_by_the_stall_rule(risk, scenes):
    """Open water, nothing in the way: the stall rule never fires while nodes keep being added."""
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


def test_integer_inputs_reach_the_kernels_typed_as_declared(risk, scenes):
    """numba compiles a kernel once per typing of its arguments: chart bounds, a goal or a setting
    given as integers (a library user's Bounds(-60, 60, ...), a TOML ``escape_ramp_mps = 1``) must
    not make every kernel that takes a Cfg compile again inside a planning call."""
    import dataclasses

    import numba

    from asv_autonomy.planning.pipeline import with_cfg
    from asv_autonomy.world.chart import Bounds

    sc = scenes["harbour"]
    snap = sc.snapshot(0.0)
    b, g = snap.chart.bounds, snap.goal
    assert all(float(v).is_integer() for v in (b.east_min_m, b.east_max_m, b.north_min_m, b.north_max_m,
                                               g.east_m, g.north_m, g.radius_m))
    as_int = dataclasses.replace(
        snap, chart=dataclasses.replace(snap.chart, bounds=Bounds(*(int(v) for v in dataclasses.astuple(b)))),
        goal=dataclasses.replace(g, east_m=int(g.east_m), north_m=int(g.north_m), radius_m=int(g.radius_m)))
    st = _settings(sc, alpha=0.5)
    p_float, p_int = prepare_problem(snap, st, risk), prepare_problem(as_int, st, risk)
    assert p_int.cfg.east_max_m == p_float.cfg.east_max_m and p_int.cfg.goal_east_m == p_float.cfg.goal_east_m
    assert numba.typeof(p_int.cfg) == numba.typeof(p_float.cfg)
    # a field replaced by a value of another type (an int, an int array) is typed back
    replaced = with_cfg(p_float, p_float.cfg._replace(escape_ramp_mps=1, start_lag_s=np.array([2, 2])))
    assert numba.typeof(replaced.cfg) == numba.typeof(p_float.cfg)
    assert replaced.cfg.escape_ramp_mps == 1.0 and list(replaced.cfg.start_lag_s) == [2.0, 2.0]
