"""The planning margin round targets survives into the timed plan where a plan that keeps it
exists (pipeline.timed_target_margin_m, keeps_separation).  The tree keeps
planner.target_margin_m on its constant-cruise schedule, the exact check of the timed curve only
the domain: in safety campaign 39's channel-14@0.2 the followed paths, re-joined and timed from
where the boat was, kept 0.3-1.2 m of predicted margin from 38 s on, while a fresh search's kept
2-7 m; estimate and following errors of about 1 m took the rest (4.05 m against the 5 m domain)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from asv_autonomy_tools.experiments.replay_plan import replay_point
from asv_autonomy.node.config import planner_settings
from asv_autonomy.planning import pipeline
from asv_autonomy.planning.settings import PlannerSettings
from asv_autonomy.planning.smoothing import polyline_path
from asv_autonomy.planning.timing import time_parameterise
from asv_autonomy.planning.types import PlanningError
from asv_autonomy.risk.model import load_risk_model
from asv_autonomy.scenario import load_scenario
from asv_autonomy.world.snapshot import OwnShipState
from asv_autonomy.world.tracks import TargetState
from repo_paths import FIXTURES

CHANNEL_14 = FIXTURES / "safety/x39/channel-14-a0.2.jsonl.gz"


@pytest.fixture(scope="module")
def risk():
    return load_risk_model()


def _timed_straight_north(snap, settings, length_m=100.0):
    o = snap.ownship
    path = np.array([[o.east_m, o.north_m], [o.east_m, o.north_m + length_m]])
    curve = polyline_path(path, settings.sample_step_m)
    return time_parameterise(curve, snap.limits, t0_s=float(snap.stamp_s), start_speed_mps=o.speed_mps, dt_s=settings.dt_s)


def test_the_timed_margin_is_to_the_exact_domain_within_the_horizon_and_counts_escaping_targets(risk):
    sc = load_scenario("open_water")
    st = PlannerSettings.from_dict(sc.planner, keep_target_horizon_s=10.0)
    base = sc.snapshot(0.0)
    own = OwnShipState(100.0, 60.0, 0.0, 2.0, 0.0, 0.0)
    # a stopped target 6 m east of the line the boat sails north, 60 m up it
    far = TargetState("far", 106.0, 120.0, 0.0, 0.0, 0.0, length_m=4.0, beam_m=2.0)
    snap = base.with_ownship(own).with_targets((far,))
    prep = pipeline.prepare_problem(snap, st, risk)
    traj = _timed_straight_north(snap, st)
    domain_m = float(prep.rd.targets[0, 5])
    assert not prep.escaping.any()
    assert pipeline.timed_target_margin_m(prep, traj, 60.0) == pytest.approx(6.0 - domain_m, abs=0.05)
    # abeam of it is beyond 10 s: within the horizon the target is further off
    assert traj.t_s[np.argmin(np.abs(traj.north_m - 120.0))] - traj.t_s[0] > 12.0
    soon = pipeline.timed_target_margin_m(prep, traj, 10.0)
    assert soon > 6.0 - domain_m + 10.0
    # a target whose domain holds the start puts it under the escape rule, and counts all the same:
    # the exact check only asks a way out to beat holding, the margin says how much domain it keeps
    near = TargetState("near", 100.0 + domain_m - 8.0, 60.0, 0.0, 0.0, 0.0, length_m=4.0, beam_m=2.0)
    prep2 = pipeline.prepare_problem(snap.with_targets((near, far)), st, risk)
    assert prep2.escaping.tolist() == [True, False]
    assert 6.0 - domain_m > -8.0 + 0.5
    assert pipeline.timed_target_margin_m(prep2, traj, 60.0) == pytest.approx(-8.0, abs=0.05)
    assert pipeline.timed_target_margin_m(pipeline.prepare_problem(snap.with_targets(()), st, risk), traj, 60.0) == math.inf


def test_keeping_separation_asks_for_the_margin_or_as_much_as_the_alternative_keeps():
    st = PlannerSettings(target_margin_m=2.0)
    assert pipeline.keeps_separation(1.95, math.inf, st)          # the margin, to within the tolerance
    assert not pipeline.keeps_separation(1.5, math.inf, st)
    assert pipeline.keeps_separation(0.9, 0.95, st)               # the alternative keeps no more
    assert not pipeline.keeps_separation(0.4, 1.5, st)            # it spends what the alternative keeps


def test_channel_14s_plans_keep_the_margin_the_followed_ones_spent(risk):
    """Re-planned at 40 s and 42 s of the recorded run, 8 seeds each: before this rule 10 of the
    16 plans kept less than 1 m of predicted margin (median 0.7 m), the followed path kept each
    time; now the fresh search's path is taken where it keeps more."""
    margins, fresh = [], 0
    for at_s in (40.0, 42.0):
        point = replay_point(CHANNEL_14, at_s)
        st, _ = planner_settings(point.config)
        snap = point.snapshot
        assert snap.reference_path_enu_m is not None        # a followed path to keep
        try:
            pipeline.plan(snap, st, risk, seed=99, plan_id="warm-up")      # compiled kernels, warm caches
        except PlanningError:
            pass
        prep = pipeline.prepare_problem(snap, st, risk)
        for seed in range(8):
            p = pipeline.plan(snap, st, risk, seed=seed, plan_id=f"t{at_s:g}-{seed}")
            m = pipeline.timed_target_margin_m(prep, p.trajectory, st.keep_target_horizon_s)
            margins.append(m)
            fresh += not p.extra["kept_reference"]
            if p.smoothing != "polyline":
                # the smoothed curve keeps what its own polyline, timed the same way, keeps
                poly = polyline_path(p.waypoints_enu_m, st.sample_step_m)
                tp = time_parameterise(poly, snap.limits, t0_s=float(snap.stamp_s),
                                       start_speed_mps=float(snap.ownship.speed_mps), dt_s=st.dt_s,
                                       slow_start=pipeline.slow_start(poly, pipeline.start_course(snap.ownship), st))
                if not pipeline.curve_fault(prep, snap, tp.east_m, tp.north_m, tp.t_s, tp.heading_rad, st):
                    assert pipeline.keeps_separation(m, pipeline.timed_target_margin_m(prep, tp, st.keep_target_horizon_s), st)
    assert all(m > 0.0 for m in margins)                     # every plan passed the exact check
    assert fresh >= 4
    assert float(np.median(margins)) >= 1.5, margins
    assert sum(m < 1.0 for m in margins) <= 4, margins
