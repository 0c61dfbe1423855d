"""core.sampler - fewer samples where the risk is high (never none), the goal bias, uniform at alpha = 1."""

import numpy as np

from asv_autonomy.planning.core.sampler import sample
from asv_autonomy.planning.core.tree import new_tree
from asv_autonomy.planning.pipeline import prepare_problem
from asv_autonomy.planning.settings import PlannerSettings


def test_sampler_thins_high_risk_water_and_keeps_goal_bias(risk, scenes):
    sc = scenes["harbour"]
    st = PlannerSettings.from_dict(sc.planner, alpha=0.2)
    prep = prepare_problem(sc.snapshot(0.0), st, risk)
    tree = new_tree(8, 11)
    pts = np.array([sample(prep.rd, prep.cfg, prep.sampler.weights, tree)[:2] for _ in range(20000)])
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
    # no navigable water left out: the weights are floored
    assert float(np.min(prep.sampler.weights)) >= 0.05
    # alpha = 1: classical RRT*, uniform over free water
    prep1 = prepare_problem(sc.snapshot(0.0), st.with_(alpha=1.0), risk)
    assert np.all(prep1.sampler.weights == 1.0)
