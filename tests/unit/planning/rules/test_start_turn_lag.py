"""rules.start_turn_lag - a stopped boat among traffic: each branch is scheduled as late as the
boat is after coming round onto its first leg, the further round the later, and the start must
stay clear while it comes round."""

import dataclasses
import math

import numpy as np

from asv_autonomy.planning.core.problem import startup_lag_s
from asv_autonomy.planning.core.validity import edge_valid
from asv_autonomy.planning.pipeline import plan, prepare_problem
from asv_autonomy.planning.rules.start_turn_lag import start_lag, start_turn_lags_s
from asv_autonomy.planning.settings import PlannerSettings
from asv_autonomy.world.snapshot import OwnShipLimits, OwnShipState
from asv_autonomy.world.tracks import TargetState

FAST = dict(iterations=700, time_budget_s=5.0, refine_iterations=200, max_time_s=0.5, slow_max_time_s=3.0)


def test_the_lag_grows_with_the_turn_and_is_zero_along_the_heading():
    lags = start_turn_lags_s(OwnShipLimits())
    assert len(lags) == 13 and lags[0] == 0.0
    assert all(b >= a for a, b in zip(lags, lags[1:]))
    assert lags[-1] > 5.0          # a reversal from rest costs seconds


def _snap_turning(sc, turn_deg):
    base = sc.snapshot(0.0)
    far = TargetState("far", 390.0, 390.0, 1.0, math.radians(45.0), 0.0, length_m=5.0, beam_m=2.0)
    e0, n0 = 150.0, 200.0
    t = math.radians(turn_deg)
    return (base.with_ownship(OwnShipState(e0, n0, 0.0, 0.0, None, 0.0))
            .with_goal(type(base.goal)(e0 + 50.0 * math.sin(t), n0 + 50.0 * math.cos(t), 3.0)).with_targets([far]))


def test_a_stopped_boat_that_must_come_round_is_scheduled_as_late_as_it_sails(risk, scenes):
    """The tree's arrival time at the first vertex matches the timed trajectory up to the start-up
    lag the time margin sweeps; a cruise schedule would be off by more than that margin."""
    sc = scenes["open_water"]
    st = PlannerSettings.from_dict(sc.planner, **FAST)
    for turn_deg in (135.0, 170.0):
        snap = _snap_turning(sc, turn_deg)
        p = plan(snap, st, risk, seed=1)
        raw, tr, lim = p.extra["raw_path_enu_m"], p.trajectory, snap.limits
        p1 = raw[1]
        d1 = float(np.hypot(*(p1 - raw[0])))
        off_deg = math.degrees(abs(math.atan2(p1[0] - raw[0][0], p1[1] - raw[0][1])))
        lag = float(np.interp(off_deg, np.arange(0.0, 181.0, 15.0), start_turn_lags_s(lim)))
        k = int(np.argmin(np.hypot(tr.east_m - p1[0], tr.north_m - p1[1])))
        assert math.hypot(tr.east_m[k] - p1[0], tr.north_m[k] - p1[1]) < 2.5
        sailed = float(tr.t_s[k] - snap.stamp_s)
        margin = st.time_margin_s + startup_lag_s(0.0, lim)
        assert sailed - d1 / lim.cruise_speed_mps > margin             # a cruise schedule is off by more than the sweep
        assert abs(sailed - (d1 / lim.cruise_speed_mps + lag)) < margin  # with the lag it is within it


def test_a_branch_that_leaves_after_its_turn_must_find_the_start_clear_meanwhile(risk, scenes):
    """A fast target crossing the start during the turn - clear of it at t0 and gone by the
    departure - still makes the branch invalid: the boat is at the start while it comes round."""
    sc = scenes["open_water"]
    base = sc.snapshot(0.0)
    e0, n0 = 150.0, 200.0
    tgt = TargetState("fast", e0 - 48.0, n0, 8.0, math.pi / 2, 0.0, length_m=5.0, beam_m=2.0)
    snap = dataclasses.replace(base.with_ownship(OwnShipState(e0, n0, 0.0, 0.0, None, 0.0)).with_targets([tgt]),
                               limits=OwnShipLimits())      # 2 m/s cruise, 5 m own safety radius
    prep = prepare_problem(snap, PlannerSettings.from_dict(sc.planner, **FAST, time_margin_s=1.0), risk)
    cfg, rd = prep.cfg, prep.rd
    assert prep.escaping.all() and len(cfg.start_lag_s) > 0
    astern = (e0, n0 - 8.0)                                         # 180 degrees round
    lag = float(start_lag(cfg, *astern))
    assert lag > 2.0 * cfg.time_margin_s + 2.0
    t_dep = cfg.t0_s + lag
    assert not edge_valid(rd, cfg, e0, n0, *astern, t_dep)
    assert edge_valid(rd, cfg._replace(t0_s=t_dep), e0, n0, *astern, t_dep)   # not waiting: valid
    assert start_lag(cfg, e0, n0 + 8.0) == 0.0                      # along the heading: no lag


def test_no_lag_under_way_without_traffic_or_switched_off(risk, scenes):
    sc = scenes["open_water"]
    snap = _snap_turning(sc, 170.0)
    st = PlannerSettings.from_dict(sc.planner, **FAST)
    assert len(prepare_problem(snap, st, risk).cfg.start_lag_s) > 0
    assert len(prepare_problem(snap, st.with_(start_turn_lag=False), risk).cfg.start_lag_s) == 0
    assert len(prepare_problem(snap.with_targets(()), st, risk).cfg.start_lag_s) == 0
    moving = snap.with_ownship(OwnShipState(150.0, 200.0, 0.0, 2.0, None, 0.0))
    assert len(prepare_problem(moving, st, risk).cfg.start_lag_s) == 0
