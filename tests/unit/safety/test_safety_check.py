"""The independent safety check (asv_autonomy/safety): land clearance and target domains in time."""

import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from asv_autonomy.safety import Relaxations, check_trajectory, densify_track
from asv_autonomy.safety.policy import SafetyPolicy, grant, swept_separation_m
from asv_autonomy.world.tracks import TargetState


@pytest.fixture(scope="module")
def scene():
    import tomllib
    from asv_autonomy.scenario import parse_scenario
    from node_fakes import SCENE_TOML
    return parse_scenario(tomllib.loads(SCENE_TOML), "scene.toml")     # open water, a rock at 140-160 m


@pytest.fixture(scope="module")
def open_chart(scene):
    return scene.chart


def straight(e0, n0, e1, n1, v=2.0, t0=0.0, dt=0.2):
    L = math.hypot(e1 - e0, n1 - n0)
    t = np.arange(0.0, L / v + 1e-9, dt)
    f = t * v / L
    return t + t0, e0 + f * (e1 - e0), n0 + f * (n1 - n0)


def test_a_track_clear_of_land_and_traffic_is_valid(open_chart):
    t, e, n = straight(0, 0, 0, 100)
    tg = TargetState("far", 200.0, 0.0, 1.0, 0.0)
    v = check_trajectory(t, e, n, chart=open_chart, targets=[tg], safety_radius_m=10.0, land_clearance_m=3.0,
                         from_s=0.0)
    assert v.valid and v.reason == "" and v.min_margin_m > 100.0


def test_a_target_crossing_the_track_when_the_boat_passes_is_a_violation_but_not_when_it_has_gone(open_chart):
    t, e, n = straight(0, 0, 0, 100)                    # the boat is at north 50 at t = 25 s
    crossing = TargetState("x", -50.0, 50.0, 2.0, math.pi / 2)        # at (0, 50) at t = 25 s
    v = check_trajectory(t, e, n, chart=open_chart, targets=[crossing], safety_radius_m=10.0,
                         land_clearance_m=3.0, from_s=0.0)
    assert not v.valid and v.reason == "target_domain" and 18.0 < v.first_violation_s < 25.0
    gone = TargetState("x", 50.0, 50.0, 2.0, math.pi / 2)             # past the track by then
    assert check_trajectory(t, e, n, chart=open_chart, targets=[gone], safety_radius_m=10.0,
                            land_clearance_m=3.0, from_s=0.0).valid


def test_a_conflict_beyond_the_horizon_is_reported_later_and_keeps_the_track_valid(open_chart):
    t, e, n = straight(0, 0, 0, 100)
    crossing = TargetState("x", -50.0, 50.0, 2.0, math.pi / 2)
    v = check_trajectory(t, e, n, chart=open_chart, targets=[crossing], safety_radius_m=10.0, land_clearance_m=3.0,
                         from_s=0.0, horizon_s=10.0)
    assert v.valid and v.later == "target_domain_later"


def test_land_is_found_between_samples(open_chart):
    # two samples 60 m apart either side of the rock: the rock lies between them
    t, e, n = np.array([0.0, 30.0]), np.array([150.0, 150.0]), np.array([120.0, 180.0])
    v = check_trajectory(t, e, n, chart=open_chart, targets=[], safety_radius_m=10.0, land_clearance_m=3.0,
                         from_s=0.0)
    assert not v.valid and v.reason == "land_clearance" and 0.0 < v.first_violation_s < 15.0
    # beside it, clear
    t, e, n = straight(120, 100, 120, 200)
    assert check_trajectory(t, e, n, chart=open_chart, targets=[], safety_radius_m=10.0, land_clearance_m=3.0,
                            from_s=0.0).valid


def test_leaving_a_shore_one_starts_close_to_is_allowed_only_away_from_it(open_chart):
    start = (137.5, 150.0)                      # 2.5 m off the rock's west face
    c0 = float(open_chart.clearance_at(*start))
    away = straight(start[0], start[1], start[0] - 40.0, start[1])
    along = straight(start[0], start[1], start[0], start[1] + 40.0)
    relax = Relaxations(start_enu_m=start, start_clearance_m=c0)
    kw = dict(chart=open_chart, targets=[], safety_radius_m=10.0, land_clearance_m=3.0, from_s=0.0)
    assert not check_trajectory(*away, **kw).valid
    assert check_trajectory(*away, relaxations=relax, **kw).valid
    assert not check_trajectory(*along, relaxations=relax, **kw).valid


def test_escaping_a_target_one_starts_inside_needs_only_to_beat_holding(open_chart):
    # a boat 8 m from a target ahead-left of it (domain 15 m) moving away from it
    tg = TargetState("near", -8.0, 0.0, 0.0, 0.0, length_m=8.0, beam_m=3.0)
    t, e, n = straight(0, 0, 40, 0)
    strict = check_trajectory(t, e, n, chart=open_chart, targets=[tg], safety_radius_m=10.0, land_clearance_m=3.0,
                              from_s=0.0)
    assert not strict.valid
    ok = check_trajectory(t, e, n, chart=open_chart, targets=[tg], safety_radius_m=10.0, land_clearance_m=3.0,
                          from_s=0.0, relaxations=Relaxations(frozenset({"near"}), (0.0, 0.0)))
    assert ok.valid
    # ... but not a way out that goes nearer than holding would
    t2, e2, n2 = straight(0, 0, -5, 40)
    worse = check_trajectory(t2, e2, n2, chart=open_chart, targets=[tg], safety_radius_m=10.0, land_clearance_m=3.0,
                             from_s=0.0, relaxations=Relaxations(frozenset({"near"}), (0.0, 0.0)))
    assert not worse.valid


def test_the_policy_grants_escape_only_where_the_boat_starts_at_a_domain(scene):
    sc = scene
    from asv_autonomy.planning.types import Trajectory
    t, e, n = straight(0, 0, 0, 50)
    z = np.zeros_like(t)
    tr = Trajectory(t, e, n, z, z + 2.0, z, n)

    class P:
        trajectory = tr
    near = TargetState("near", 10.0, 0.0, 0.0, 0.0)
    far = TargetState("far", 300.0, 0.0, 0.0, 0.0)
    from dataclasses import replace
    snap = replace(sc.snapshot(0.0), targets=(near, far))
    g = grant(P(), snap, SafetyPolicy())
    assert g.escape_targets == frozenset({"near"}) and g.start_enu_m == (0.0, 0.0)
    assert grant(P(), snap, SafetyPolicy(allow_escape=False)).escape_targets == frozenset()


@settings(max_examples=50)
@given(e=st.floats(-100, 100), n=st.floats(-100, 100), speed=st.floats(0, 8), course=st.floats(0, 6.3),
       t0=st.floats(-20, 20), w=st.floats(0, 10))
def test_swept_separation_is_the_closest_point_of_the_swept_track(e, n, speed, course, t0, w):
    tg = TargetState("t", e, n, speed, course)
    ts = np.linspace(t0 - w, t0 + w, 2001)
    te, tn = tg.position_at(ts)
    brute = float(np.min(np.hypot(te, tn)))
    assert swept_separation_m(tg, (0.0, 0.0), t0, w) == pytest.approx(brute, abs=1e-2 + 1e-3 * speed * w)


@settings(max_examples=50)
@given(pts=st.lists(st.tuples(st.floats(-50, 50), st.floats(-50, 50)), min_size=2, max_size=8),
       step=st.floats(0.2, 3.0))
def test_densify_keeps_the_points_and_bounds_the_step(pts, step):
    a = np.array(pts)
    t = np.arange(len(a), dtype=float)
    td, ed, nd = densify_track(t, a[:, 0], a[:, 1], step)
    assert np.all(np.hypot(np.diff(ed), np.diff(nd)) <= step + 1e-9)
    assert np.all(np.diff(td) >= -1e-12)
    for i in range(len(a)):
        assert np.any((np.abs(ed - a[i, 0]) < 1e-9) & (np.abs(nd - a[i, 1]) < 1e-9))


def _verdict_walking_every_target(t, e, n, targets, safety_radius_m, horizon_s, relax):
    """The target part of the check walked target by target with no bound (the reference the
    check's nearest-first walk must equal)."""
    t, e, n = densify_track(t, e, n, 0.5)
    soon = np.ones(len(t), dtype=bool) if horizon_s is None else t <= t[0] + horizon_s
    first_soon = first_later = None
    least = math.inf
    for tg in targets:
        te, tn = tg.position_at(t)
        dist = np.hypot(te - e, tn - n)
        dom = float(tg.domain_radius_m(safety_radius_m))
        req = np.full_like(dist, dom)
        if tg.track_id in relax.escape_targets:
            req = np.minimum(req, np.hypot(te - relax.start_enu_m[0], tn - relax.start_enu_m[1]))
        least = min(least, float(np.min(dist - dom)))
        inside = dist * dist < req * req - 1e-9
        for mask, which in ((inside & soon, "soon"), (inside & ~soon, "later")):
            hit = np.flatnonzero(mask)
            if len(hit):
                k = int(hit[0])
                cand = (float(t[k]), f"{tg.track_id}: {dist[k]:.2f} m at t = {t[k]:.1f} s, domain {req[k]:.2f} m")
                if which == "soon" and (first_soon is None or cand[0] < first_soon[0]):
                    first_soon = cand
                if which == "later" and (first_later is None or cand[0] < first_later[0]):
                    first_later = cand
    return first_soon, first_later, least


def test_walking_the_nearest_targets_first_gives_the_verdict_of_walking_them_all(open_chart):
    """A busy harbour: hundreds of targets, most far away, some crossing; the check walks the
    nearest first and stops where no other can matter - the verdict, its detail and the least
    margin are those of walking every target in the caller's order."""
    rng = np.random.default_rng(5)
    checked = 0
    for trial in range(150):
        t, e, n = straight(0, 0, float(rng.uniform(-40, 40)), float(rng.uniform(60, 120)), t0=float(rng.uniform(0, 5)))
        k = int(rng.integers(0, 300))
        targets = [TargetState(f"t{j}", float(rng.uniform(-2000, 2000)), float(rng.uniform(-2000, 2000)),
                               float(rng.uniform(0, 8)), float(rng.uniform(0, 2 * math.pi)),
                               length_m=float(rng.uniform(2, 30)), beam_m=3.0, stamp_s=float(rng.uniform(0, 5)))
                   for j in range(k)]
        targets += [TargetState(f"near{j}", float(rng.uniform(-80, 80)), float(rng.uniform(-20, 140)),
                                float(rng.uniform(0, 3)), float(rng.uniform(0, 2 * math.pi)))
                    for j in range(int(rng.integers(0, 4)))]
        rng.shuffle(targets)
        escape = frozenset(tg.track_id for tg in targets if tg.track_id.startswith("near") and rng.random() < 0.5)
        relax = Relaxations(escape_targets=escape, start_enu_m=(0.0, 0.0))
        horizon = None if rng.random() < 0.5 else float(rng.uniform(5, 40))
        v = check_trajectory(t, e, n, chart=open_chart, targets=targets, safety_radius_m=5.0, land_clearance_m=0.0,
                             from_s=float(t[0]), horizon_s=horizon, relaxations=relax)
        soon, later, least = _verdict_walking_every_target(t, e, n, targets, 5.0, horizon, relax)
        if v.reason == "land_clearance":
            continue
        checked += 1
        assert v.min_margin_m == least
        assert (v.valid, v.detail, v.first_violation_s) == ((False, soon[1], soon[0]) if soon else
                                                            (True, later[1] if later else "", None))
    assert checked > 100
