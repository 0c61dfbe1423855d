"""planning.checks - the exact checks of a timed plan (check_plan against a newer snapshot, within a
target horizon; curve_fault naming the first fault) and the margin a timed trajectory keeps round
the targets, which survives into the plan where a plan that keeps it exists
(docs/decisions/216-target-margins.md; safety campaign 39's channel-14@0.2)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from asv_autonomy_tools.experiments.replay_plan import replay_point
from asv_autonomy.node.config import planner_settings
from asv_autonomy.planning import checks, pipeline
from asv_autonomy.planning.core.problem import start_course
from asv_autonomy.planning.post.smoothing import polyline_path
from asv_autonomy.planning.post.timing import time_parameterise
from asv_autonomy.planning.rules.slow_start import slow_start
from asv_autonomy.planning.settings import PlannerSettings
from asv_autonomy.planning.types import PlanningError
from asv_autonomy.scenario import load_scenario
from asv_autonomy.world.snapshot import OwnShipState
from asv_autonomy.world.tracks import TargetState

CHANNEL_14 = Path(__file__).resolve().parents[3] / "tests/fixtures/safety/x39/channel-14-a0.2.jsonl.gz"
FAST = dict(iterations=700, time_budget_s=5.0, refine_iterations=200, max_time_s=0.5, slow_max_time_s=3.0)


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
    assert checks.timed_target_margin_m(prep, traj, 60.0) == pytest.approx(6.0 - domain_m, abs=0.05)
    # abeam of it is beyond 10 s: within the horizon the target is further off
    assert traj.t_s[np.argmin(np.abs(traj.north_m - 120.0))] - traj.t_s[0] > 12.0
    soon = checks.timed_target_margin_m(prep, traj, 10.0)
    assert soon > 6.0 - domain_m + 10.0
    # a target whose domain holds the start puts it under the escape rule, and counts all the same:
    # the exact check only asks a way out to beat holding, the margin says how much domain it keeps
    near = TargetState("near", 100.0 + domain_m - 8.0, 60.0, 0.0, 0.0, 0.0, length_m=4.0, beam_m=2.0)
    prep2 = pipeline.prepare_problem(snap.with_targets((near, far)), st, risk)
    assert prep2.escaping.tolist() == [True, False]
    assert 6.0 - domain_m > -8.0 + 0.5
    assert checks.timed_target_margin_m(prep2, traj, 60.0) == pytest.approx(-8.0, abs=0.05)
    assert checks.timed_target_margin_m(pipeline.prepare_problem(snap.with_targets(()), st, risk), traj, 60.0) == math.inf


def test_keeping_separation_asks_for_the_margin_or_as_much_as_the_alternative_keeps():
    st = PlannerSettings(target_margin_m=2.0)
    assert checks.keeps_separation(1.95, math.inf, st)          # the margin, to within the tolerance
    assert not checks.keeps_separation(1.5, math.inf, st)
    assert checks.keeps_separation(0.9, 0.95, st)               # the alternative keeps no more
    assert not checks.keeps_separation(0.4, 1.5, st)            # it spends what the alternative keeps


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
            m = checks.timed_target_margin_m(prep, p.trajectory, st.keep_target_horizon_s)
            margins.append(m)
            fresh += not p.extra["kept_reference"]
            if p.smoothing != "polyline":
                # the smoothed curve keeps what its own polyline, timed the same way, keeps
                poly = polyline_path(p.waypoints_enu_m, st.sample_step_m)
                tp = time_parameterise(poly, snap.limits, t0_s=float(snap.stamp_s),
                                       start_speed_mps=float(snap.ownship.speed_mps), dt_s=st.dt_s,
                                       slow_start=slow_start(poly, start_course(snap.ownship), st))
                if not checks.curve_fault(prep, snap, tp.east_m, tp.north_m, tp.t_s, tp.heading_rad, st):
                    assert checks.keeps_separation(m, checks.timed_target_margin_m(prep, tp, st.keep_target_horizon_s), st)
    assert all(m > 0.0 for m in margins)                     # every plan passed the exact check
    assert fresh >= 4
    assert float(np.median(margins)) >= 1.5, margins
    assert sum(m < 1.0 for m in margins) <= 4, margins


def test_a_conflict_beyond_the_target_horizon_keeps_the_plan_valid_but_says_so(risk):
    """A target parked on the far end of a plan: with the whole plan checked it is invalid; with a
    horizon shorter than the time to get there it is valid and reports the later conflict; once
    the conflict is within the horizon it is invalid again."""
    sc = load_scenario("open_water")
    snap = sc.snapshot(0.0).with_targets(())
    st = PlannerSettings.from_dict(sc.planner, **FAST, alpha=0.5)
    first = pipeline.plan(snap, st, risk, seed=2)
    tr = first.trajectory
    k = int(0.8 * len(tr.t_s))            # a point 80 % of the way along in time
    t_conflict = float(tr.t_s[k])
    blocker = TargetState("moored", float(tr.east_m[k]), float(tr.north_m[k]), 0.0, 0.0, 0.0, length_m=10.0, beam_m=4.0)
    later = snap.with_targets([blocker])
    whole = checks.check_plan(first, later, risk, st)
    assert not whole.valid and whole.reason == "target_domain"
    short = checks.check_plan(first, later, risk, st, target_horizon_s=0.5 * t_conflict)
    assert short.valid and short.later == "target_domain_later"
    long = checks.check_plan(first, later, risk, st, target_horizon_s=1.2 * t_conflict)
    assert not long.valid and long.reason == "target_domain"
    clear = checks.check_plan(first, snap, risk, st, target_horizon_s=0.5 * t_conflict)
    assert clear.valid and clear.later == ""
    assert not checks.check_plan(first, snap, risk, st, from_time_s=float(tr.t_s[-1]) + 1.0).valid   # expired


def test_an_exact_check_failure_says_what_failed_where_and_when(risk):
    """curve_fault (the timed re-check of every smoothing rung and the polyline) names the first
    fault: the target whose domain is entered and how far in, or land; "" when clean."""
    sc = load_scenario("open_water")
    base = sc.snapshot(0.0).with_targets([])
    o, g = base.ownship, base.goal
    k = np.linspace(0.0, 1.0, 200)
    e, n = o.east_m + k * (g.east_m - o.east_m), o.north_m + k * (g.north_m - o.north_m)
    length = math.hypot(g.east_m - o.east_m, g.north_m - o.north_m)
    t = k * length / 2.0                                   # 2 m/s from t = 0
    hd = np.full_like(k, math.atan2(g.east_m - o.east_m, g.north_m - o.north_m))
    st = PlannerSettings.from_dict(sc.planner, **FAST)
    assert checks.curve_fault(pipeline.prepare_problem(base, st, risk), base, e, n, t, hd, st) == ""
    i = 120                                                # an anchored boat on the line, 60 % of the way along
    boat = TargetState("anchored", float(e[i]), float(n[i]), 0.0, 0.0, 0.0, length_m=6.0, beam_m=2.0)
    snap = base.with_targets([boat])
    why = checks.curve_fault(pipeline.prepare_problem(snap, st, risk), snap, e, n, t, hd, st)
    assert why.startswith("enters anchored's domain ")
    t_in = float(why.split("domain ")[1].split(" s in")[0])
    reach = boat.radius_m + sc.limits.safety_radius_m       # its domain's edge, on the line
    assert t_in == pytest.approx((k[i] * length - reach) / 2.0, abs=0.2)
