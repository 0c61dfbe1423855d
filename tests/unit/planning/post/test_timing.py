"""Ruckig arc-length timing: caps (speed, curvature, accel, jerk), ends, sampling."""

from __future__ import annotations

import ast
import inspect
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import asv_autonomy.planning.post.smoothing as smoothing_mod
import asv_autonomy.planning.post.timing as timing_mod
from asv_autonomy.geo import Datum
from asv_autonomy.planning.post.smoothing import SmoothedPath, polyline_path, smooth_path
from asv_autonomy.planning.post.timing import (
    change_distance_m,
    feasible_start_speed_mps,
    speed_cap_mps,
    time_parameterise,
    trajectory_to_wgs84,
)
from asv_autonomy.planning.types import PlanningError, Trajectory
from asv_autonomy.world.snapshot import OwnShipLimits

LIMITS = OwnShipLimits()
TOL = 1e-6
ZIGZAG = np.array([[0.0, 0.0], [30.0, 0.0], [30.0, 30.0], [60.0, 40.0], [60.0, 20.0]])


def straight(length_m: float) -> SmoothedPath:
    return smooth_path(np.array([[0.0, 0.0], [0.0, length_m]]), lambda c: True)


def check_trajectory(tr: Trajectory, path: SmoothedPath, limits: OwnShipLimits, *, dt: float, v0: float, v1: float,
                     target: float | None = None, t0: float = 0.0) -> None:
    n = len(tr)
    for arr in (tr.east_m, tr.north_m, tr.heading_rad, tr.speed_mps, tr.curvature_1pm, tr.arc_length_m):
        assert arr.shape == (n,)
        assert np.all(np.isfinite(arr))
    # Time: starts at t0, uniform dt, last step no longer than dt.
    assert tr.t_s[0] == t0
    steps = np.diff(tr.t_s)
    np.testing.assert_allclose(steps[:-1], dt, rtol=0, atol=1e-9)
    assert 0.0 < steps[-1] <= dt + 1e-9
    # Arc length: monotone, from 0 to the full length; positions pinned to the path ends.
    assert tr.arc_length_m[0] == 0.0
    assert tr.arc_length_m[-1] == path.length_m
    assert np.all(np.diff(tr.arc_length_m) >= 0.0)
    np.testing.assert_array_equal([tr.east_m[0], tr.north_m[0]], path.points_enu_m[0])
    np.testing.assert_array_equal([tr.east_m[-1], tr.north_m[-1]], path.points_enu_m[-1])
    # Speeds: ends honoured, never negative, never above the curvature/target cap.
    assert tr.speed_mps[0] == pytest.approx(v0, abs=TOL)
    assert tr.speed_mps[-1] == pytest.approx(v1, abs=TOL)
    assert tr.speed_mps.min() >= 0.0
    cap = speed_cap_mps(tr.curvature_1pm, limits, target)
    assert np.all(tr.speed_mps <= cap + TOL)
    assert np.all(tr.speed_mps <= limits.max_speed_mps + TOL)
    assert np.all(tr.speed_mps**2 * np.abs(tr.curvature_1pm) <= limits.max_lateral_accel_mps2 + 1e-6)
    # Acceleration: the mean over each step is bounded by the max; jerk likewise on mean accels.
    acc = np.diff(tr.speed_mps) / steps
    assert np.abs(acc).max() <= limits.max_accel_mps2 + 1e-6
    acc_uniform = acc[:-1]
    if acc_uniform.size > 1:
        assert np.abs(np.diff(acc_uniform)).max() <= limits.max_jerk_mps3 * dt + 1e-6
    # s and v are consistent: the distance covered in each step lies between v_min*dt and v_max*dt
    # within jerk-limited curvature of v(t) (trapezoid error <= a_max*dt^2/4 is generous).
    ds = np.diff(tr.arc_length_m)
    trap = 0.5 * (tr.speed_mps[1:] + tr.speed_mps[:-1]) * steps
    assert np.abs(ds - trap).max() <= limits.max_jerk_mps3 * steps.max() ** 3 / 6 + 1e-6
    # Plausible duration: no faster than the max speed allows.
    assert tr.duration_s >= path.length_m / limits.max_speed_mps - 1e-9


polylines = st.lists(
    st.tuples(st.floats(-60, 60), st.floats(-60, 60)), min_size=2, max_size=6
).map(lambda pts: np.array(pts, dtype=float)).filter(
    lambda p: float(np.min(np.hypot(*np.diff(p, axis=0).T))) > 0.5
)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(wp=polylines, v0=st.floats(0.0, 1.0), v1=st.floats(0.0, 0.3), dt=st.sampled_from([0.05, 0.1, 0.25]),
       as_polyline=st.booleans())
def test_random_paths_respect_all_caps(wp, v0, v1, dt, as_polyline):
    path = polyline_path(wp) if as_polyline else smooth_path(wp, lambda c: True)
    # A start speed from which the caps can be honoured (the over-speed case is tested separately).
    v0 = min(v0, feasible_start_speed_mps(path, LIMITS, end_speed_mps=v1))
    tr = time_parameterise(path, LIMITS, start_speed_mps=v0, end_speed_mps=v1, dt_s=dt, t0_s=5.0)
    v1_expect = tr.speed_mps[-1]   # lowered if unreachable on very short paths (logged)
    assert v1_expect <= v1 + TOL
    check_trajectory(tr, path, LIMITS, dt=dt, v0=v0, v1=v1_expect, t0=5.0)


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(wp=polylines, v0=st.floats(0.5, 4.0), as_polyline=st.booleans())
def test_random_overspeed_starts_brake_first(wp, v0, as_polyline):
    path = polyline_path(wp) if as_polyline else smooth_path(wp, lambda c: True)
    tr = time_parameterise(path, LIMITS, start_speed_mps=v0, dt_s=0.1)
    assert tr.speed_mps[0] == v0
    assert np.all(np.diff(tr.arc_length_m) >= 0.0) and tr.arc_length_m[-1] == path.length_m
    assert np.abs(np.diff(tr.speed_mps) / np.diff(tr.t_s)).max() <= LIMITS.max_accel_mps2 + 1e-6
    # Any excess over the cap happens only in the initial, monotone braking.
    over = np.flatnonzero(tr.speed_mps > speed_cap_mps(tr.curvature_1pm, LIMITS) + TOL)
    if over.size:
        assert np.all(np.diff(tr.speed_mps[: over[-1] + 1]) <= 1e-9)
    if v0 <= feasible_start_speed_mps(path, LIMITS):
        assert over.size == 0


@settings(max_examples=25, deadline=None)
@given(st.floats(0.2, 2.5), st.floats(0.1, 2.0), st.floats(0.1, 3.0), st.floats(0.05, 1.0))
def test_limits_are_respected_for_other_vessels(cruise, accel, jerk, a_lat):
    limits = OwnShipLimits(cruise_speed_mps=cruise, max_speed_mps=3.0, max_accel_mps2=accel,
                           max_jerk_mps3=jerk, max_lateral_accel_mps2=a_lat)
    path = smooth_path(ZIGZAG, lambda c: True)
    tr = time_parameterise(path, limits, dt_s=0.1)
    check_trajectory(tr, path, limits, dt=0.1, v0=0.0, v1=0.0)


def test_straight_line_reaches_cruise_speed_and_end_speed():
    path = straight(100.0)
    tr = time_parameterise(path, LIMITS, end_speed_mps=0.0)
    check_trajectory(tr, path, LIMITS, dt=0.1, v0=0.0, v1=0.0)
    assert tr.speed_mps.max() == pytest.approx(LIMITS.cruise_speed_mps, abs=1e-6)
    # Cruise most of the way; the jerk-limited 0->2 m/s change takes 2/0.5 + 0.5/0.5 = 5 s each way.
    assert tr.duration_s == pytest.approx(100.0 / 2.0 + 5.0, abs=0.05)
    fly = time_parameterise(path, LIMITS, start_speed_mps=1.5, end_speed_mps=1.0)
    check_trajectory(fly, path, LIMITS, dt=0.1, v0=1.5, v1=1.0)


def test_slow_start_caps_the_first_metres_then_cruises():
    """A plan that must turn first is timed slowly over its first metres (and so commanded)."""
    path = straight(60.0)
    tr = time_parameterise(path, LIMITS, slow_start=(3.0, 0.5))
    check_trajectory(tr, path, LIMITS, dt=0.1, v0=0.0, v1=0.0)
    assert np.all(tr.speed_mps[tr.arc_length_m < 3.0] <= 0.5 + 1e-9)
    assert tr.speed_mps.max() == pytest.approx(LIMITS.cruise_speed_mps, abs=1e-6)
    assert tr.duration_s > time_parameterise(path, LIMITS).duration_s + 2.0     # 3 m at 0.5 m/s costs time
    # a boat already faster brakes as hard as it may over that stretch (the only place a cap may
    # be exceeded), as it will when commanded the slow speed there, then goes on
    fast = time_parameterise(path, LIMITS, start_speed_mps=2.0, slow_start=(3.0, 0.5))
    check_trajectory(fast, path, LIMITS, dt=0.1, v0=2.0, v1=0.0)
    first = fast.arc_length_m <= 3.0
    assert np.all(np.diff(fast.speed_mps[first]) <= 1e-9) and fast.speed_mps[first][-1] < 1.8
    assert fast.duration_s > time_parameterise(path, LIMITS, start_speed_mps=2.0).duration_s


def test_speed_override_and_max_speed():
    path = straight(150.0)
    fast = time_parameterise(path, LIMITS, speed_mps=2.5)
    check_trajectory(fast, path, LIMITS, dt=0.1, v0=0.0, v1=0.0, target=2.5)
    assert fast.speed_mps.max() == pytest.approx(2.5, abs=1e-6)
    capped = time_parameterise(path, LIMITS, speed_mps=10.0)
    assert capped.speed_mps.max() == pytest.approx(LIMITS.max_speed_mps, abs=1e-6)
    with pytest.raises(PlanningError) as exc:
        time_parameterise(path, LIMITS, speed_mps=0.0)
    assert exc.value.code == "bad_input"


def test_sharp_turn_slows_down():
    wp = np.array([[0.0, 0.0], [0.0, 40.0], [40.0, 40.0]])
    poly = polyline_path(wp, 0.5)
    tr = time_parameterise(poly, LIMITS)
    check_trajectory(tr, poly, LIMITS, dt=0.1, v0=0.0, v1=0.0)
    near = np.abs(tr.arc_length_m - 40.0) <= 0.5
    assert near.any()
    corner_cap = math.sqrt(LIMITS.max_lateral_accel_mps2 * 0.5 / (math.pi / 2))
    assert tr.speed_mps[near].max() <= corner_cap + TOL
    assert tr.speed_mps.max() == pytest.approx(LIMITS.cruise_speed_mps, abs=1e-6)
    # The smoothed corner is faster overall than the polyline corner but still slows in the bend
    # when the lateral limit bites (radius ~ 10 m: a_lat 0.1 m/s2 caps the speed near 1 m/s).
    gentle = OwnShipLimits(max_lateral_accel_mps2=0.1)
    smooth = smooth_path(wp, lambda c: True)
    ts = time_parameterise(smooth, gentle)
    check_trajectory(ts, smooth, gentle, dt=0.1, v0=0.0, v1=0.0)
    bend = np.abs(ts.curvature_1pm) > 0.5 * np.abs(ts.curvature_1pm).max()
    assert ts.speed_mps[bend].max() < gentle.cruise_speed_mps - 0.5
    assert ts.duration_s < time_parameterise(poly, gentle).duration_s


def test_overspeed_start_brakes_then_honours_caps():
    wp = np.array([[0.0, 0.0], [0.0, 6.0], [20.0, 6.0]])
    poly = polyline_path(wp, 0.5)
    assert feasible_start_speed_mps(poly, LIMITS) < 3.0
    tr = time_parameterise(poly, LIMITS, start_speed_mps=3.0)
    assert tr.speed_mps[0] == pytest.approx(3.0)
    assert np.abs(np.diff(tr.speed_mps) / np.diff(tr.t_s)).max() <= LIMITS.max_accel_mps2 + 1e-6
    assert np.all(np.diff(tr.arc_length_m) >= 0)
    assert tr.arc_length_m[-1] == poly.length_m
    # Braking starts at once: speed never rises before it has dropped below the cap.
    cap = speed_cap_mps(tr.curvature_1pm, LIMITS)
    over = tr.speed_mps > cap + TOL
    if over.any():
        last_over = np.flatnonzero(over)[-1]
        assert np.all(np.diff(tr.speed_mps[: last_over + 1]) <= 1e-9)
    assert tr.speed_mps[-1] == pytest.approx(0.0, abs=TOL)
    # Even above max speed the real start speed is kept and shed at the acceleration limit.
    hot = time_parameterise(straight(30.0), LIMITS, start_speed_mps=4.0)
    assert hot.speed_mps[0] == 4.0 and hot.speed_mps[-1] == pytest.approx(0.0, abs=TOL)
    assert np.all(np.diff(hot.speed_mps[hot.speed_mps > LIMITS.cruise_speed_mps]) <= 1e-9)
    assert np.abs(np.diff(hot.speed_mps) / np.diff(hot.t_s)).max() <= LIMITS.max_accel_mps2 + 1e-6


def test_unreachable_end_speed_is_lowered_not_faked():
    path = straight(2.0)
    tr = time_parameterise(path, LIMITS, end_speed_mps=2.0)
    # 0 -> 2 m/s needs 5 m at these limits: the end speed is the best reachable one.
    assert 0.0 < tr.speed_mps[-1] < 2.0
    need = change_distance_m(0.0, tr.speed_mps[-1], LIMITS.max_accel_mps2, LIMITS.max_jerk_mps3)
    assert float(need) <= 2.0 + 1e-6
    check_trajectory(tr, path, LIMITS, dt=0.1, v0=0.0, v1=float(tr.speed_mps[-1]))


def test_change_distance_matches_ruckig():
    from ruckig import InputParameter, Result, Ruckig
    from ruckig import Trajectory as RT

    for v_a, v_b in ((0.0, 2.0), (0.5, 0.6), (2.0, 0.1), (1.0, 3.0)):
        d = float(change_distance_m(v_a, v_b, 0.5, 0.5))
        inp = InputParameter(1)
        inp.current_position, inp.current_velocity, inp.current_acceleration = [0.0], [v_a], [0.0]
        inp.target_position, inp.target_velocity, inp.target_acceleration = [d], [v_b], [0.0]
        inp.max_velocity, inp.min_velocity = [3.0], [0.0]
        inp.max_acceleration, inp.max_jerk = [0.5], [0.5]
        traj = RT(1)
        assert Ruckig(1).calculate(inp, traj) in (Result.Working, Result.Finished)
        # At exactly that distance ruckig can only do the pure speed change.
        p, v, a = traj.at_time(traj.duration / 2)
        assert v[0] == pytest.approx(0.5 * (v_a + v_b), abs=1e-6)


def test_zero_length_and_tiny_paths():
    still = smooth_path(np.array([[1.0, 2.0], [1.0, 2.0]]), lambda c: True)
    tr = time_parameterise(still, LIMITS, t0_s=3.0)
    assert len(tr) == 1 and tr.t_s[0] == 3.0 and tr.speed_mps[0] == 0.0
    tiny = smooth_path(np.array([[0.0, 0.0], [0.3, 0.1], [0.5, 0.6]]), lambda c: True)
    tt = time_parameterise(tiny, LIMITS)
    check_trajectory(tt, tiny, LIMITS, dt=0.1, v0=0.0, v1=0.0)


def test_bad_arguments():
    path = straight(10.0)
    for kwargs in ({"dt_s": 0.0}, {"start_speed_mps": -1.0}, {"end_speed_mps": float("nan")},
                   {"slow_start": (3.0, 0.0)}, {"slow_start": (float("nan"), 0.5)}):
        with pytest.raises(PlanningError) as exc:
            time_parameterise(path, LIMITS, **kwargs)
        assert exc.value.code == "bad_input"


def test_wgs84_helper_round_trips():
    datum = Datum(63.44, 10.40)
    path = smooth_path(ZIGZAG, lambda c: True)
    tr = time_parameterise(path, LIMITS)
    out = trajectory_to_wgs84(tr, datum)
    assert set(out) >= {"t_s", "lat_deg", "lon_deg", "heading_rad", "speed_mps", "curvature_1pm", "arc_length_m"}
    assert out["lat_deg"].shape == tr.t_s.shape
    e, n = datum.to_enu(out["lat_deg"], out["lon_deg"])
    np.testing.assert_allclose(e, tr.east_m, atol=1e-6)
    np.testing.assert_allclose(n, tr.north_m, atol=1e-6)


def test_heading_follows_the_path():
    path = smooth_path(ZIGZAG, lambda c: True)
    tr = time_parameterise(path, LIMITS, dt_s=0.05)
    moving = np.flatnonzero(np.diff(tr.arc_length_m) > 0.02)
    d_e = np.diff(tr.east_m)[moving]
    d_n = np.diff(tr.north_m)[moving]
    fd = np.arctan2(d_e, d_n)
    mid = tr.heading_rad[moving]
    err = np.abs((fd - mid + np.pi) % (2 * np.pi) - np.pi)
    assert err.max() < 0.1


def test_never_uses_intermediate_positions():
    # The feature calls a remote service; no code path may touch it (docstrings may name it).
    for mod in (timing_mod, smoothing_mod):
        tree = ast.parse(inspect.getsource(mod))
        for node in ast.walk(tree):
            if isinstance(node, ast.Attribute):
                assert node.attr != "intermediate_positions", mod.__name__
            if isinstance(node, ast.Name):
                assert node.id != "intermediate_positions", mod.__name__
            if isinstance(node, ast.Call) and getattr(node.func, "id", "") in ("getattr", "setattr"):
                for arg in node.args:
                    assert not (isinstance(arg, ast.Constant) and arg.value == "intermediate_positions")


def test_vectorised_sampling_matches_ruckig_at_time(monkeypatch):
    for path in (polyline_path(ZIGZAG), smooth_path(ZIGZAG, lambda c: True)):
        fast = time_parameterise(path, LIMITS, start_speed_mps=0.5, dt_s=0.05)
        monkeypatch.setattr(timing_mod, "_phase_table", lambda *a: None)   # force Trajectory.at_time
        slow = time_parameterise(path, LIMITS, start_speed_mps=0.5, dt_s=0.05)
        monkeypatch.undo()
        np.testing.assert_array_equal(fast.t_s, slow.t_s)
        np.testing.assert_allclose(fast.arc_length_m, slow.arc_length_m, atol=1e-9)
        np.testing.assert_allclose(fast.speed_mps, slow.speed_mps, atol=1e-9)
