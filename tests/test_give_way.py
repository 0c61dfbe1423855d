"""Give way by stopping (planning.give_way): the plan against braking to a stop, and the
node holding for a plan that advises it."""

import math

import numpy as np
import pytest

from asv_autonomy.planning.give_way import WaitAdvice, advise, domain_margins_m, stopping_track
from asv_autonomy.planning.types import Trajectory
from asv_autonomy.world.snapshot import OwnShipLimits, OwnShipState

LIMITS = OwnShipLimits()          # 0.5 m/s^2 braking


def straight(start, course_deg, speed_mps, duration_s=60.0, t0=0.0, dt=0.2):
    t = np.arange(t0, t0 + duration_s + 1e-9, dt)
    c = math.radians(course_deg)
    s = speed_mps * (t - t0)
    e, n = start[0] + s * math.sin(c), start[1] + s * math.cos(c)
    return Trajectory(t, e, n, np.full_like(t, c), np.full_like(t, speed_mps), np.zeros_like(t), s)


def row(e, n, course_deg, speed_mps, radius_m, stamp_s=0.0):
    c = math.radians(course_deg)
    return [e, n, speed_mps * math.sin(c), speed_mps * math.cos(c), stamp_s, radius_m]


OWN = OwnShipState(0.0, 0.0, 0.0, 2.0, None, 0.0)     # heading north at 2 m/s


def test_stopping_track_brakes_to_rest_after_the_reaction_time():
    e, n = stopping_track(0.0, 0.0, 2.0, 0.0, [0.0, 0.5, 1.5, 4.5, 30.0], 0.5, reaction_s=0.5)
    # 1 m on course in the reaction time, then v^2 / 2a = 4 m of braking, then at rest
    assert np.allclose(e, 0.0)
    assert np.allclose(n, [0.0, 1.0, 1.0 + 2.0 - 0.25, 5.0, 5.0])
    # a boat at rest stays where it is, whatever the course
    e, n = stopping_track(3.0, 4.0, 0.0, 1.0, [0.0, 10.0], 0.5)
    assert np.allclose(e, 3.0) and np.allclose(n, 4.0)


def test_domain_margins_measure_the_closest_approach_beyond_each_domain():
    tr = straight((0.0, 0.0), 0.0, 2.0, duration_s=30.0)
    targets = np.array([row(20.0, 30.0, 270.0, 2.0, 6.0),    # crosses the track 15 s ahead of us... (30 m, t=10 s)
                        row(50.0, 0.0, 0.0, 2.0, 5.0)])       # parallel, 50 m abreast
    m = domain_margins_m(tr.east_m, tr.north_m, tr.t_s, targets)
    # target 1: relative position (20 - 2t, 30 - 2t): closest at t = 12.5, 5*sqrt(2) m
    assert m[0] == pytest.approx(5.0 * math.sqrt(2.0) - 6.0, abs=0.05)
    assert m[1] == pytest.approx(45.0, abs=1e-9)


def test_a_target_crossing_close_ahead_advises_waiting():
    """The plan sails on and passes 1 m outside the domain; stopped 5 m on, the boat lets
    the target cross 25 m ahead."""
    tr = straight((0.0, 0.0), 0.0, 2.0)
    targets = np.array([row(40.0, 30.0, 270.0, 2.0, 6.0)])
    a = advise(tr, OWN, LIMITS, targets, ["tgt-1"], horizon_s=30.0, close_m=4.0, gain_m=3.0)
    assert a.wait and a.target_id == "tgt-1"
    assert a.plan_margin_m == pytest.approx(5.0 * math.sqrt(2.0) - 6.0, abs=0.05)
    assert a.hold_margin_m == pytest.approx(25.0 - 6.0, abs=0.05)
    assert "tgt-1" in a.describe()


def test_no_wait_when_stopping_is_worse_the_pass_is_wide_or_it_is_off():
    # overtaken on our own line: stopping lets the target run into us, sheering off does not
    tr = straight((0.0, 0.0), 90.0, 2.0)
    astern = np.array([row(0.0, -30.0, 0.0, 3.0, 6.0)])
    a = advise(tr, OWN, LIMITS, astern, ["tgt-1"], horizon_s=30.0, close_m=4.0, gain_m=3.0)
    assert a.hold_margin_m < 0 and not a.wait
    # a crossing passed 5 m beyond its domain is not close, although stopping would keep more
    tr = straight((0.0, 0.0), 0.0, 2.0)
    wide = np.array([row(40.0, 30.0, 270.0, 2.0, 5.0 * math.sqrt(2.0) - 5.0)])
    a = advise(tr, OWN, LIMITS, wide, ["tgt-1"], horizon_s=30.0, close_m=4.0, gain_m=3.0)
    assert a.plan_margin_m == pytest.approx(5.0, abs=0.05) and not a.wait
    # switched off: no verdict, the margins are still reported
    close = np.array([row(40.0, 30.0, 270.0, 2.0, 6.0)])
    off = advise(tr, OWN, LIMITS, close, ["tgt-1"], horizon_s=30.0, close_m=0.0, gain_m=3.0)
    assert not off.wait and off.plan_margin_m == pytest.approx(5.0 * math.sqrt(2.0) - 6.0, abs=0.05)
    # the pass is beyond the horizon: nothing to wait for yet
    assert not advise(tr, OWN, LIMITS, close, ["tgt-1"], horizon_s=8.0, close_m=4.0, gain_m=3.0).wait


def test_a_slow_target_never_makes_the_boat_wait():
    tr = straight((0.0, 0.0), 0.0, 2.0)
    drifting = np.array([row(2.0, 30.0, 270.0, 0.3, 6.0)])
    a = advise(tr, OWN, LIMITS, drifting, ["buoy-tender"], horizon_s=30.0, close_m=4.0, gain_m=3.0)
    assert not a.wait and a.target_id == "" and math.isinf(a.plan_margin_m)


def test_while_waiting_a_plan_must_pass_wider_to_be_followed():
    tr = straight((0.0, 0.0), 0.0, 2.0)
    # plan margin 4.5 m: above close_m (4), below close_m + resume (5)
    tg = np.array([row(40.0, 30.0, 270.0, 2.0, 5.0 * math.sqrt(2.0) - 4.5)])
    kw = dict(horizon_s=30.0, close_m=4.0, gain_m=3.0, resume_extra_m=1.0)
    assert not advise(tr, OWN, LIMITS, tg, ["t"], waiting=False, **kw).wait
    assert advise(tr, OWN, LIMITS, tg, ["t"], waiting=True, **kw).wait


def test_the_pipeline_attaches_advice_to_plans_among_traffic():
    """A real plan: under way north, a 15 m ship crossing from starboard 25 m ahead."""
    from asv_autonomy.planning.pipeline import plan
    from asv_autonomy.planning.settings import PlannerSettings
    from asv_autonomy.risk.model import load_risk_model
    from asv_autonomy.world.chart import Bounds, build_chart
    from asv_autonomy.world.snapshot import Goal, WorldSnapshot
    from asv_autonomy.world.tracks import TargetState
    from asv_autonomy.geo import Datum

    chart = build_chart(Bounds(-80, 80, -20, 140), (), resolution_m=2.0)
    own = OwnShipState(0.0, 0.0, 0.0, 2.0, None, 0.0)
    ship = TargetState("tgt-1", 30.0, 26.0, 1.8, math.radians(270.0), 0.0, length_m=14.9, beam_m=3.5)
    snap = WorldSnapshot(0.0, Datum(63.44, 10.4), chart, LIMITS, own, Goal(0.0, 120.0), (ship,))
    risk = load_risk_model()
    settings = PlannerSettings(alpha=0.5, max_time_s=1.0, time_budget_s=0.3, give_way_close_m=4.0)
    p = plan(snap, settings, risk, seed=3)
    a = p.extra["give_way"]
    assert isinstance(a, WaitAdvice)
    # the advice is about this plan: its closest approach beyond the domain, within the horizon
    tg = risk.prepare(snap).targets
    keep = p.trajectory.t_s <= p.trajectory.t_s[0] + a.horizon_s
    m = domain_margins_m(p.trajectory.east_m[keep], p.trajectory.north_m[keep], p.trajectory.t_s[keep], tg)
    assert a.plan_margin_m == pytest.approx(float(m[0]), abs=0.3)
    assert a.plan_margin_m >= -1e-6          # a validated plan keeps the domain
    # stopped about 5 m on, the boat is ~21 m from the crossing ship's track: 8 m beyond its domain
    assert a.hold_margin_m == pytest.approx(26.0 - 5.0 - tg[0, 5], abs=0.6)
    assert a.wait == (a.plan_margin_m < settings.give_way_close_m and a.hold_margin_m >= a.plan_margin_m + 3.0)
    # no traffic, no advice; off by default
    assert plan(snap.with_targets(()), settings, risk, seed=3).extra["give_way"] is None
    assert PlannerSettings().give_way_close_m == 0.0
