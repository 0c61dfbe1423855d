"""OMPL RRT* / BIT* on our objective (optional extra): a tiny scene, scored by our exact evaluator."""

import argparse
import math

import numpy as np
import pytest

pytest.importorskip("ompl")

from asv_autonomy_tools.experiments import ompl_compare as oc  # noqa: E402
from asv_autonomy.planning.core.path import evaluate_path  # noqa: E402
from asv_autonomy.planning.pipeline import prepare_problem  # noqa: E402
from asv_autonomy.planning.settings import PlannerSettings  # noqa: E402
from asv_autonomy.risk.model import load_risk_model  # noqa: E402
from asv_autonomy.scenario import parse_scenario  # noqa: E402

# 60 m x 60 m basin, an island across the direct line start -> goal, one slow target.
TINY = {
    "datum": {"lat_deg": 63.4, "lon_deg": 10.4},
    "bounds": {"east_min_m": 0.0, "east_max_m": 60.0, "north_min_m": 0.0, "north_max_m": 60.0},
    "chart": {"resolution_m": 0.5, "default_depth_m": 10.0,
              "land": [{"name": "islet", "polygon": [[24, 24], [36, 24], [36, 36], [24, 36]]}]},
    "start": {"east_m": 10.0, "north_m": 10.0, "heading_deg": 45.0},
    "goal": {"east_m": 50.0, "north_m": 50.0, "radius_m": 2.0},
    "ownship": {"cruise_speed_mps": 2.0, "safety_radius_m": 3.0, "land_clearance_m": 1.0},
    "targets": [{"id": "t1", "east_m": 50.0, "north_m": 10.0, "course_deg": 0.0, "speed_mps": 0.5}],
}


@pytest.fixture(scope="module")
def problem():
    sc = parse_scenario(TINY, "tiny")
    snap = sc.snapshot(0.0)
    risk = load_risk_model()
    st = PlannerSettings(alpha=0.5, start_turn_lag=False, colreg_sides=False)   # as OMPL: lag-free, no rule sides
    return snap, st, risk, prepare_problem(snap, st, risk)


@pytest.mark.parametrize("planner", oc.PLANNERS)
def test_run_ompl_solves_tiny_scene_and_scores_with_exact_evaluator(problem, planner):
    snap, st, risk, prep = problem
    r = oc.run_ompl(snap, st, risk, planner, 0.3, seed=1, prep=prep)
    assert r["ok"], r["reason"]
    path = r["path"]
    assert np.allclose(path[0], (10.0, 10.0))
    assert math.hypot(path[-1, 0] - 50.0, path[-1, 1] - 50.0) <= 2.0 + 1e-9
    valid, j, d, b = evaluate_path(prep.rd, prep.cfg, path)
    assert valid and j == pytest.approx(r["J"]) and d == pytest.approx(r["D"])
    # the island blocks the diagonal: the path must go round it, so D exceeds the straight line
    assert d > math.hypot(40.0, 40.0) + 1.0
    assert j == pytest.approx(0.5 * d + 0.5 * st.beta * b)
    assert r["iterations"] > 0 and r["time_s"] > 0.0
    # no path vertex on the island
    assert not np.any((path[:, 0] > 24) & (path[:, 0] < 36) & (path[:, 1] > 24) & (path[:, 1] < 36))


def test_refinement_never_worsens_an_ompl_path(problem):
    snap, st, risk, prep = problem
    r = oc.run_ompl(snap, st, risk, "RRTstar", 0.2, seed=2, prep=prep)
    assert r["ok"], r["reason"]
    assert oc.refine_cost(prep, st, r["path"], seed=2) <= r["J"] + 1e-9


def test_kernels_state_validity_and_hazard_integral(problem):
    _, _, _, prep = problem
    rd, cfg = prep.rd, prep.cfg
    assert oc.state_valid(rd, cfg, 10.0, 50.0, 10.0, 10.0)
    assert not oc.state_valid(rd, cfg, 30.0, 30.0, 10.0, 10.0)          # on the island
    assert not oc.state_valid(rd, cfg, -1.0, 30.0, 10.0, 10.0)          # outside the bounds
    # The target starts at (50, 10) heading north at 0.5 m/s; its domain is 8.2 m, swept over
    # +-5.5 s.  (50, 3) is inside the domain at t = 0 but its proxy time is ~20 s (straight-line
    # distance 40.6 m at 2 m/s), when the target is near (50, 20): valid.  (50, 20) at ~20.6 s: not.
    assert prep.rd.targets.shape[0] == 1 and prep.rd.targets[0, 5] > 7.0
    assert oc.state_valid(rd, cfg, 50.0, 3.0, 10.0, 10.0)
    assert not oc.state_valid(rd, cfg, 50.0, 20.0, 10.0, 10.0)
    assert oc.state_valid(rd, cfg, 50.0, 40.0, 10.0, 10.0)
    assert not oc.motion_valid(rd, cfg, 10.0, 10.0, 50.0, 50.0, 10.0, 10.0, cfg.edge_step_m)   # crosses the island
    assert oc.motion_valid(rd, cfg, 10.0, 10.0, 10.0, 50.0, 10.0, 10.0, cfg.edge_step_m)
    assert oc.hazard_integral(rd, cfg, 5.0, 5.0, 5.0, 5.0, 10.0, 10.0, 1.0) == 0.0
    # trapezoid rule against numpy over the same samples
    e = np.linspace(10.0, 10.0, 41)
    n = np.linspace(12.0, 52.0, 41)
    h = np.array([oc.state_hazard(rd, cfg, a, b, 10.0, 10.0) for a, b in zip(e, n)])
    expect = float(np.sum(0.5 * (h[1:] + h[:-1])) * 1.0)
    assert oc.hazard_integral(rd, cfg, 10.0, 12.0, 10.0, 52.0, 10.0, 10.0, 1.0) == pytest.approx(expect, rel=1e-12)
    assert expect > 0.0


def test_unknown_planner_is_rejected(problem):
    snap, st, risk, prep = problem
    with pytest.raises(ValueError, match="planner_name"):
        oc.run_ompl(snap, st, risk, "PRM", 0.1, 0, prep=prep)


def test_bench_rows_and_markdown(problem):
    snap, st, risk, _ = problem
    calls = []
    rows = oc.bench_rows("tiny", snap, st, risk, j_star=50.0, runs=2, budgets_s=(0.1,), planners=("BITstar",),
                         on_run=lambda: calls.append(1))
    assert len(calls) == 2 and len(rows) == 1
    row = rows[0]
    assert row["planner"] == "OMPL BITstar" and row["runs"] == 2 and 0 <= row["success"] <= 2
    if row["success"]:
        assert row["J_refined_ratio_median"] <= row["J_ratio_median"] + 1e-9
    md = oc.markdown(rows)
    assert "| tiny | 0.5 | OMPL BITstar | 0.1 |" in md and f"{row['success']}/2" in md


def test_bench_planner_parser_has_ompl_flag():
    from asv_autonomy_tools.experiments.bench_planner import configure_parser
    p = argparse.ArgumentParser()
    configure_parser(p)
    assert p.parse_args(["--ompl"]).ompl is True
    assert p.parse_args([]).ompl is False
