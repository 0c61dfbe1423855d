"""B-spline smoothing: pinned ends, C2 continuity, validator honoured, edge cases."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from asv_autonomy.planning.post.smoothing import SmoothedPath, polyline_path, smooth_path
from asv_autonomy.planning.types import PlanningError

ZIGZAG = np.array([[0.0, 0.0], [30.0, 0.0], [30.0, 30.0], [60.0, 40.0], [60.0, 20.0]])


def accept_all(_: SmoothedPath) -> bool:
    return True


def distance_to_polyline_m(points: np.ndarray, poly: np.ndarray) -> np.ndarray:
    best = np.full(points.shape[0], np.inf)
    for a, b in zip(poly[:-1], poly[1:]):
        ab = b - a
        denom = float(ab @ ab)
        f = np.zeros(points.shape[0]) if denom == 0 else np.clip((points - a) @ ab / denom, 0.0, 1.0)
        best = np.minimum(best, np.hypot(*(points - (a + f[:, None] * ab)).T))
    return best


def check_common(path: SmoothedPath, waypoints: np.ndarray, step: float) -> None:
    assert path.method in ("bspline", "bspline-relaxed", "polyline")
    assert np.array_equal(path.points_enu_m[0], waypoints[0])
    assert np.array_equal(path.points_enu_m[-1], waypoints[-1])
    m = path.points_enu_m.shape[0]
    assert path.arc_length_m.shape == path.heading_rad.shape == path.curvature_1pm.shape == (m,)
    assert path.arc_length_m[0] == 0.0
    assert path.length_m == pytest.approx(path.arc_length_m[-1])
    ds = np.diff(path.arc_length_m)
    assert np.all(ds >= 0.0)
    assert ds.max() <= step + 1e-9
    assert np.all((path.heading_rad >= 0.0) & (path.heading_rad < 2 * np.pi))
    # The stored arc length matches the sampled geometry: a chord of an arc of length h and
    # curvature k is at least h * (1 - (k h)^2 / 24), and never longer than the arc.
    chords = np.hypot(*np.diff(path.points_enu_m, axis=0).T)
    # the curvature peak of a sharp bend can fall between two samples: bound it by the largest
    # sampled curvature in a 4-sample neighbourhood, with 50 % headroom
    ak = np.abs(path.curvature_1pm)
    pad = np.concatenate([[ak[0]], ak, [ak[-1]]])
    k = 1.5 * np.maximum.reduce([pad[:-3], pad[1:-2], pad[2:-1], pad[3:]])
    assert np.all(chords <= ds * (1 + 1e-5) + 1e-9)
    if path.method != "polyline":   # polyline vertex curvature is a convention, not geometry
        assert np.all(chords >= ds * (1 - (k * ds) ** 2 / 12) - 1e-6)
        # Heading changes are explained by the curvature (no cusps hidden from the timing).
        dpsi = (np.diff(path.heading_rad) + np.pi) % (2 * np.pi) - np.pi
        turned = 0.5 * (path.curvature_1pm[1:] + path.curvature_1pm[:-1]) * ds
        assert np.all(np.abs(dpsi - turned) <= 0.2 + 0.25 * np.abs(turned))


polylines = st.lists(
    st.tuples(st.floats(-60, 60), st.floats(-60, 60)), min_size=2, max_size=7
).map(lambda pts: np.array(pts, dtype=float)).filter(
    lambda p: float(np.sum(np.hypot(*np.diff(p, axis=0).T))) > 1.0
)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(polylines)
# a reversal within 0.25 m: the spline looped inside one 0.5 m sample (chord 0.058 m of 0.456 m)
@example(np.array([(1, 0.125), (1, 0), (1, 0.25), (1, 0), (0, 0), (0, 1)], dtype=float))
def test_random_polylines_pinned_and_uniform(wp):
    path = smooth_path(wp, accept_all, sample_step_m=0.5)
    check_common(path, wp, 0.5)


@settings(max_examples=15, deadline=None)
@given(polylines, st.sampled_from([0.1, 2.0, 7.5]))
def test_other_sample_steps(wp, step):
    for path in (smooth_path(wp, accept_all, sample_step_m=step), polyline_path(wp, step)):
        check_common(path, wp, step)


def test_zigzag_first_rung_is_smooth_and_cuts_corners():
    path = smooth_path(ZIGZAG, accept_all)
    check_common(path, ZIGZAG, 0.5)
    assert path.method == "bspline"
    poly_len = float(np.sum(np.hypot(*np.diff(ZIGZAG, axis=0).T)))
    assert path.length_m < poly_len
    # Corner cutting is bounded: stays within a few metres of the polyline.
    assert distance_to_polyline_m(path.points_enu_m, ZIGZAG).max() < 5.0


def _max_curvature_jump(path: SmoothedPath) -> float:
    return float(np.max(np.abs(np.diff(path.curvature_1pm))))


def test_bspline_rung_is_c2_by_finite_differences():
    coarse = smooth_path(ZIGZAG, accept_all, sample_step_m=0.5)
    fine = smooth_path(ZIGZAG, accept_all, sample_step_m=0.05)
    assert coarse.method == fine.method == "bspline"
    # Continuous curvature: the jump between neighbouring samples shrinks with the step.
    assert _max_curvature_jump(fine) < 0.2 * _max_curvature_jump(coarse) + 1e-6
    # Analytic heading/curvature agree with finite differences of the sampled points.
    p = fine.points_enu_m
    fd_heading = np.arctan2(np.gradient(p[:, 0]), np.gradient(p[:, 1]))
    err = np.abs((fd_heading - fine.heading_rad + np.pi) % (2 * np.pi) - np.pi)
    assert err[1:-1].max() < 1e-3
    ds = np.diff(fine.arc_length_m)
    fd_kappa = np.diff(np.unwrap(fine.heading_rad)) / ds
    mid_kappa = 0.5 * (fine.curvature_1pm[1:] + fine.curvature_1pm[:-1])
    assert np.abs(fd_kappa - mid_kappa).max() < 2e-3
    # ... whereas the polyline's curvature is a spike that grows as the step shrinks.
    assert _max_curvature_jump(polyline_path(ZIGZAG, 0.05)) > 10 * _max_curvature_jump(polyline_path(ZIGZAG, 0.5)) / 2


def test_curvature_sign_is_positive_to_starboard():
    # North then east: a turn to starboard (clockwise).
    path = smooth_path(np.array([[0.0, 0.0], [0.0, 30.0], [30.0, 30.0]]), accept_all)
    assert path.curvature_1pm.max() > 0.02
    assert path.curvature_1pm.min() > -1e-6
    # The fit starts roughly along the first leg (north) and ends roughly along the last (east).
    assert min(path.heading_rad[0], 2 * np.pi - path.heading_rad[0]) < 0.25
    assert path.heading_rad[-1] == pytest.approx(math.pi / 2, abs=0.25)
    port = smooth_path(np.array([[0.0, 0.0], [0.0, 30.0], [-30.0, 30.0]]), accept_all)
    assert port.curvature_1pm.min() < -0.02


def test_end_tangents_follow_long_end_legs():
    # A rung that cuts little (rms 1 m) on long legs starts and ends exactly along them.
    wp = np.array([[0.0, 0.0], [0.0, 30.0], [30.0, 30.0]])
    path = smooth_path(wp, lambda c: c.method == "bspline-relaxed")
    assert min(path.heading_rad[0], 2 * np.pi - path.heading_rad[0]) < 1e-6
    assert path.heading_rad[-1] == pytest.approx(math.pi / 2, abs=1e-6)


def test_corridor_validator_forces_fallback_and_is_respected():
    seen: list[SmoothedPath] = []
    accepted: list[SmoothedPath] = []

    def corridor(c: SmoothedPath) -> bool:
        seen.append(c)
        ok = distance_to_polyline_m(c.points_enu_m, ZIGZAG).max() <= 0.3
        if ok:
            accepted.append(c)
        return ok

    path = smooth_path(ZIGZAG, corridor)
    assert len(seen) >= 2
    assert seen[0].method == "bspline"            # the smoothest was tried first and rejected
    assert path.method != "bspline"
    assert any(path is a for a in accepted)       # what we got back is what the validator accepted
    assert distance_to_polyline_m(path.points_enu_m, ZIGZAG).max() <= 0.3
    check_common(path, ZIGZAG, 0.5)


def test_spline_rejecting_validator_yields_polyline_with_vertex_curvature():
    path = smooth_path(ZIGZAG, lambda c: c.method == "polyline", sample_step_m=0.5)
    assert path.method == "polyline"
    check_common(path, ZIGZAG, 0.5)
    assert path.length_m == pytest.approx(float(np.sum(np.hypot(*np.diff(ZIGZAG, axis=0).T))))
    nonzero = np.flatnonzero(path.curvature_1pm)
    assert len(nonzero) == 3                      # one per interior vertex
    # First vertex: east then north is a 90 degree turn to port.
    assert path.curvature_1pm[nonzero[0]] == pytest.approx(-(math.pi / 2) / 0.5)
    np.testing.assert_allclose(path.points_enu_m[nonzero], ZIGZAG[1:-1])


def test_reject_everything_raises_smoothing_failed():
    with pytest.raises(PlanningError) as exc:
        smooth_path(ZIGZAG, lambda c: False)
    assert exc.value.code == "smoothing_failed"
    with pytest.raises(PlanningError) as exc:
        smooth_path(np.array([[0.0, 0.0], [10.0, 0.0]]), lambda c: False)
    assert exc.value.code == "smoothing_failed"


def test_two_waypoints_is_a_straight_line():
    wp = np.array([[1.0, 2.0], [11.0, 12.0]])
    path = smooth_path(wp, accept_all, sample_step_m=0.5)
    check_common(path, wp, 0.5)
    assert path.length_m == pytest.approx(math.hypot(10, 10))
    assert np.all(path.curvature_1pm == 0.0)
    np.testing.assert_allclose(path.heading_rad, math.pi / 4)


def test_duplicates_and_collinear_points_are_harmless():
    wp = np.array([[0.0, 0.0], [0.0, 0.0], [5.0, 0.0], [10.0, 0.0], [10.0, 0.0], [10.0, 0.0 + 1e-9], [20.0, 0.0]])
    path = smooth_path(wp, accept_all)
    check_common(path, wp, 0.5)
    assert path.length_m == pytest.approx(20.0, abs=1e-6)
    assert np.abs(path.points_enu_m[:, 1]).max() < 1e-6
    assert np.abs(path.curvature_1pm).max() < 1e-6


def test_very_short_path():
    wp = np.array([[0.0, 0.0], [0.3, 0.1], [0.5, 0.6]])
    path = smooth_path(wp, accept_all, sample_step_m=0.5)
    check_common(path, wp, 0.5)
    assert 0.5 < path.length_m <= 0.3162 + 0.5386 + 1e-9


def test_zero_length_path():
    wp = np.array([[3.0, 4.0], [3.0, 4.0]])
    path = smooth_path(wp, accept_all)
    assert path.length_m == 0.0
    assert np.array_equal(path.points_enu_m[0], wp[0])
    assert np.array_equal(path.points_enu_m[-1], wp[-1])


def test_reversal_is_handled():
    wp = np.array([[0.0, 0.0], [0.0, 20.0], [0.0, 5.0]])
    path = smooth_path(wp, accept_all)
    check_common(path, wp, 0.5)
    # A spline through a reversal has a cusp (zero speed, undefined curvature): not acceptable.
    assert path.method == "polyline"
    poly = polyline_path(wp)
    assert poly.curvature_1pm.max() == pytest.approx(math.pi / 0.5)


def test_bad_input():
    for bad in (np.zeros((0, 2)), np.zeros((3, 3)), np.array([[0.0, np.nan], [1.0, 1.0]])):
        with pytest.raises(PlanningError) as exc:
            smooth_path(bad, accept_all)
        assert exc.value.code == "bad_input"


def test_curvature_bound_never_rejects_all_and_prefers_lower_peak():
    accepted: list[SmoothedPath] = []

    def record(c: SmoothedPath) -> bool:
        accepted.append(c)
        return True

    # Unattainable bound: still returns, and nothing it validated had a lower peak.
    path = smooth_path(ZIGZAG, record, max_curvature_1pm=1e-6)
    assert path.max_abs_curvature_1pm <= min(c.max_abs_curvature_1pm for c in accepted) + 1e-12
    # A bound the first rung meets returns the first rung after one validation.
    accepted.clear()
    loose = smooth_path(ZIGZAG, record, max_curvature_1pm=10.0)
    assert loose.method == "bspline" and len(accepted) == 1


def test_curvature_bound_moves_down_ladder_when_first_rung_is_invalid():
    # First rung rejected; a bound between rung peaks picks a valid rung within the bound.
    calls: list[SmoothedPath] = []

    def not_first(c: SmoothedPath) -> bool:
        calls.append(c)
        return len(calls) > 1

    path = smooth_path(ZIGZAG, not_first, max_curvature_1pm=5.0)
    assert path.method == "bspline-relaxed"
    assert path.max_abs_curvature_1pm <= 5.0
