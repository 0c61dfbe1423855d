"""rules.escape, the ramp - under the escape rule a way out need only beat holding; where the
target's track crosses the start, holding is itself a collision.  The escape ramp
(planner.escape_ramp_mps) asks a second search to get clear of the escaping target's domain as
well after the escape window, and the strategy's one rule chooses by the timed margin.  Safety
campaign 42's multi-20@0.2 (docs/decisions/213-escape-rule.md)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from asv_autonomy_tools.experiments.replay_plan import replay_point
from asv_autonomy.node.config import planner_settings
from asv_autonomy.planning import pipeline
from asv_autonomy.planning.checks import timed_target_margin_m
from asv_autonomy.planning.core.domains import targets_clear
from asv_autonomy.planning.core.problem import startup_lag_s
from asv_autonomy.planning.rules import escape
from asv_autonomy.planning.rules.escape import escape_window_for
from asv_autonomy.planning.settings import PlannerSettings
from asv_autonomy.planning.setup import with_cfg
from asv_autonomy.planning.types import PlanningError
from asv_autonomy.scenario import load_scenario
from asv_autonomy.world.snapshot import OwnShipState
from asv_autonomy.world.tracks import TargetState
from repo_paths import FIXTURES

MULTI_20 = FIXTURES / "safety/x42/multi-20-a0.2.jsonl.gz"


def _with_ramp(prep, snap, st):
    lag = startup_lag_s(snap.ownship.speed_mps, snap.limits)
    return with_cfg(prep, prep.cfg._replace(**escape.ramp(st, escape_window_for(prep.problem, st, lag), lag)))


def _crossing(settings: PlannerSettings, risk):
    """Own ship under way north at 2 m/s; a 13.5 m crosser from port at 1.73 m/s whose track runs
    over the start 8 s from now (14 m off now: outside its 11.75 m domain, inside domain + margin)."""
    sc = load_scenario("open_water")
    own = OwnShipState(100.0, 60.0, 0.0, 2.0, 0.0, 0.0)
    crosser = TargetState("crosser", 100.0 - 1.73 * 8.0, 60.0, 1.73, math.pi / 2, 0.0, length_m=13.5, beam_m=4.0)
    snap = sc.snapshot(0.0).with_ownship(own).with_targets((crosser,))
    prep = pipeline.prepare_problem(snap, settings, risk)
    return snap, prep


def test_the_ramp_asks_a_way_out_to_leave_the_domain_after_the_escape_window(risk):
    st = PlannerSettings.from_dict(load_scenario("open_water").planner)
    snap, prep = _crossing(st, risk)
    assert prep.escaping.tolist() == [True]
    ramp = _with_ramp(prep, snap, st)
    window = escape_window_for(prep.problem, st, startup_lag_s(2.0, snap.limits))
    assert ramp.cfg.escape_ramp_after_s == pytest.approx(window)
    assert ramp.cfg.escape_ramp_mps == st.escape_ramp_mps > 0.0
    t0 = prep.problem.t0_s
    start = prep.problem.start_enu_m
    # waiting at the start while the target runs over it beats holding - it is holding - so the
    # plain rule lets it be; after the window the ramp does not
    late = t0 + window + 2.0
    assert targets_clear(prep.rd, prep.cfg, start[0], start[1], late)
    assert not targets_clear(ramp.rd, ramp.cfg, start[0], start[1], late)
    # within the window the ramp asks nothing more
    assert targets_clear(ramp.rd, ramp.cfg, start[0], start[1], t0 + 0.5 * window)
    # well clear ahead of the crosser's track: both rules let it be
    assert targets_clear(prep.rd, prep.cfg, start[0], start[1] + 40.0, late)
    assert targets_clear(ramp.rd, ramp.cfg, start[0], start[1] + 40.0, late)
    # off, or with no target under the escape rule: no second search
    from asv_autonomy.planning.strategy import _escape_ramp_candidate
    assert _escape_ramp_candidate(prep, snap, st.with_(escape_ramp_mps=0.0), 0, None, None) is None
    clear = pipeline.prepare_problem(snap.with_targets(()), st, risk)
    assert _escape_ramp_candidate(clear, snap, st, 0, None, None) is None


def test_multi_20s_ways_out_keep_more_of_the_domain_than_beating_holding_did(risk):
    """Re-planned at 54.4, 55 and 56 s of campaign 42's recorded run, 4 seeds each: the plain
    escape rule's plans kept a median 0.1 m of the escaping crosser's domain (the run went 0.74 m
    into it); with the ramp and the timed margins choosing, a median 0.7 m."""
    margins, ramped = [], 0
    for at_s in (54.4, 55.0, 56.0):
        point = replay_point(MULTI_20, at_s)
        st, _ = planner_settings(point.config)
        snap = point.snapshot
        try:
            pipeline.plan(snap, st, risk, seed=99, plan_id="warm-up")      # compiled kernels, warm caches
        except PlanningError:
            pass
        prep = pipeline.prepare_problem(snap, st, risk)
        assert prep.escaping.any()
        for seed in range(4):
            p = pipeline.plan(snap, st, risk, seed=seed, plan_id=f"t{at_s:g}-{seed}")
            margins.append(timed_target_margin_m(prep, p.trajectory, st.keep_target_horizon_s))
            ramped += bool(p.extra["escape_ramp"])
    assert ramped >= 3, margins
    assert float(np.median(margins)) >= 0.4, margins
