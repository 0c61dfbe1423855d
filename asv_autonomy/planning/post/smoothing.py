"""B-spline smoothing of a planner polyline, with a validity re-check and fallbacks.

The RA-RRT* path is a polyline with sharp corners.  We replace it by a cubic
B-spline (degree 3 with simple interior knots, hence C2: position, heading and
curvature are continuous) and resample it uniformly in arc length.

Smoothing cuts corners, so a smooth curve may enter land, a high-risk area or a
target's safety domain that the polyline avoided.  The caller's ``is_valid``
decides; we try a ladder of candidates from smoothest to least smooth and hand
back the first one it accepts:

1. ``"bspline"``          smoothing spline fitted to the densified polyline with
                          the largest corner-cutting tolerance;
2. ``"bspline-relaxed"``  the same with smaller tolerances, then the
                          interpolating spline through the raw waypoints, then
                          interpolating splines through ever denser samples of
                          the polyline (these hug the segments and round each
                          corner within a few sample spacings);
3. ``"polyline"``         the polyline itself.

Guarantees:

* Nothing is returned that ``is_valid`` has not accepted.  If even the polyline
  is rejected, :class:`PlanningError` ``smoothing_failed`` is raised.
* ``points_enu_m[0]`` and ``points_enu_m[-1]`` equal the first and last
  waypoint exactly (the spline's end control points are overwritten with the
  waypoints; the clamped knot vector makes the curve pass through them, and the
  heavy end weights in the fit make that overwrite a tiny local change).
* Smoothing rungs start along the first leg and end along the last when the
  leg is long against the rung's tolerance and this costs at most 10 % more
  peak curvature; otherwise the least-squares end tangent is kept (it can be a
  few degrees off the leg).  Spline candidates with a cusp (a heading turn not
  explained by the curvature, e.g. through a reversal) are skipped.
* Spline samples are uniform in arc length (spacing ``length_m / (M-1)``, at
  most ``sample_step_m``); heading and curvature come from the analytic first
  and second derivatives.  Polyline samples divide each segment evenly
  (spacing at most ``sample_step_m``) and include every vertex.
* Two waypoints (or all collinear) give the straight segment, labelled
  ``"bspline"``: it is what every spline rung yields, with no corner to cut.

Polyline curvature (a documented choice): zero along segments; at a vertex
with signed turning angle ``theta`` the sample on the vertex carries
``theta / sample_step_m``: the turn spread over one sample step (with linear
interpolation and neighbouring spacings of one step it integrates to exactly
``theta``).  The timing's curvature speed limit ``sqrt(a_lat / kappa)`` then
slows the vessel hard (not to zero) at every corner, e.g. to 0.36 m/s for a
90 degree corner at a_lat = 0.4 m/s2 and a 0.5 m step.

Curvature bound: with ``max_curvature_1pm`` given, a valid candidate whose
peak |curvature| exceeds it is kept as a fallback and the ladder continues; a
later candidate wins only if it is valid and has a lower peak.  The bound never
causes a failure on its own.

Conventions: ENU metres; heading in radians from north, clockwise; curvature
positive when turning clockwise (to starboard).  Pure: no I/O, no clock.
"""

from __future__ import annotations

import logging
import math
import warnings
from dataclasses import dataclass
from typing import Callable, Iterator

import numpy as np
from scipy.interpolate import BSpline, CubicHermiteSpline, make_interp_spline, make_splprep

from asv_autonomy.planning.types import PlanningError

log = logging.getLogger(__name__)

# Points closer than this are one point (duplicates from the planner, snapping).
_DUPLICATE_TOL_M = 1e-6
# RMS corner-cutting tolerances of the smoothing rungs, largest first.
_SMOOTHING_RMS_M = (2.0, 1.0, 0.5, 0.25, 0.1)
# Heavy weight on the end points so the fit passes (almost) through them before pinning.
_END_WEIGHT = 1e3
# Heading change between samples not explained by the curvature beyond this is a cusp.
_CUSP_TOL_RAD = 0.2
# End tangents are aligned with the end legs only if a leg is this many tolerances long.
_ALIGN_LEG_FACTOR = 5.0
_ALIGN_MAX_CURVATURE_GAIN = 1.1


@dataclass(frozen=True, eq=False)
class SmoothedPath:
    points_enu_m: np.ndarray   # (M, 2) samples; first/last == waypoints[0]/[-1] exactly
    arc_length_m: np.ndarray   # (M,) cumulative, starts at 0
    heading_rad: np.ndarray    # (M,) from north, clockwise, in [0, 2pi)
    curvature_1pm: np.ndarray  # (M,) signed, + = turning clockwise (starboard)
    method: str                # "bspline" | "bspline-relaxed" | "polyline"
    length_m: float

    @property
    def max_abs_curvature_1pm(self) -> float:
        return float(np.max(np.abs(self.curvature_1pm))) if self.curvature_1pm.size else 0.0


# --------------------------------------------------------------------------- helpers


def _clean_waypoints(waypoints_enu_m) -> np.ndarray:
    """Drop consecutive duplicates and interior points on a straight continuation.

    Keeps the original first and last points bit-for-bit.
    """
    pts = np.asarray(waypoints_enu_m, dtype=float)
    if pts.ndim != 2 or pts.shape[1] != 2 or pts.shape[0] < 1:
        raise PlanningError("bad_input", f"waypoints must have shape (K, 2), got {pts.shape}")
    if not np.all(np.isfinite(pts)):
        raise PlanningError("bad_input", "waypoints contain non-finite values")
    kept = [pts[0]]
    for p in pts[1:]:
        if np.hypot(*(p - kept[-1])) > _DUPLICATE_TOL_M:
            kept.append(p)
    last = pts[-1]
    if len(kept) == 1:
        return np.array([pts[0], last])            # degenerate: (near-)zero length
    kept[-1] = last                                 # a near-duplicate tail collapses onto the true end
    # Collinear interior points in the same direction add knots but no shape.
    out = [kept[0]]
    for i in range(1, len(kept) - 1):
        a = kept[i] - out[-1]
        b = kept[i + 1] - kept[i]
        cross = a[0] * b[1] - a[1] * b[0]
        if abs(cross) <= 1e-12 * np.hypot(*a) * np.hypot(*b) and float(a @ b) > 0.0:
            continue
        out.append(kept[i])
    out.append(kept[-1])
    return np.array(out)


def _densify(pts: np.ndarray, spacing_m: float) -> np.ndarray:
    """Polyline vertices plus evenly spaced points on each segment (spacing <= spacing_m)."""
    chunks = [pts[:1]]
    for a, b in zip(pts[:-1], pts[1:]):
        n = max(1, int(math.ceil(np.hypot(*(b - a)) / spacing_m)))
        f = (np.arange(1, n + 1) / n)[:, None]
        chunks.append(a + (b - a) * f)
    out = np.concatenate(chunks)
    out[-1] = pts[-1]
    return out


def _wrap_2pi(a):
    h = np.mod(a, 2.0 * np.pi)
    return np.where(h >= 2.0 * np.pi, 0.0, h)   # mod of a tiny negative rounds to 2pi


def _heading_from(d: np.ndarray) -> np.ndarray:
    return _wrap_2pi(np.arctan2(d[:, 0], d[:, 1]))


def _chord_parameter(pts: np.ndarray) -> np.ndarray:
    d = np.r_[0.0, np.cumsum(np.hypot(*np.diff(pts, axis=0).T))]
    return d / d[-1]


def _sample_spline(spl: BSpline, first: np.ndarray, last: np.ndarray, step_m: float, method: str) -> SmoothedPath:
    """Resample a planar spline uniformly in arc length with analytic heading/curvature."""
    u0, u1 = float(spl.t[spl.k]), float(spl.t[-spl.k - 1])
    d1_spl = spl.derivative(1)
    # Arc length s(u) by trapezoidal quadrature of |r'(u)| on a fine grid.
    rough_len = float(np.sum(np.hypot(*np.diff(spl(np.linspace(u0, u1, 64)), axis=0).T)))
    n_fine = int(min(200_000, max(512, 8.0 * rough_len / step_m)))
    u_f = np.linspace(u0, u1, n_fine)
    speed_f = np.hypot(*d1_spl(u_f).T)
    # 3-point Gauss-Legendre per fine interval: |r'| is smooth there, so this is ~exact.
    h = np.diff(u_f)
    mid = 0.5 * (u_f[1:] + u_f[:-1])
    g = math.sqrt(0.6) * 0.5 * h
    quad = (5.0 * np.hypot(*d1_spl(mid - g).T) + 8.0 * np.hypot(*d1_spl(mid).T)
            + 5.0 * np.hypot(*d1_spl(mid + g).T)) * h / 18.0
    s_f = np.r_[0.0, np.cumsum(quad)]
    length = float(s_f[-1])
    m = max(2, int(math.ceil(length / step_m)) + 1)
    s = np.linspace(0.0, length, m)
    if speed_f.min() > 1e-6 * max(speed_f.max(), 1e-12):
        # u(s) has derivative 1/|r'|: Hermite inversion keeps sample spacing uniform to ~1e-9.
        u = CubicHermiteSpline(s_f, u_f, 1.0 / speed_f)(s)
        u[0], u[-1] = u0, u1
    else:
        u = np.interp(s, s_f, u_f)
    pts = spl(u)
    d1 = d1_spl(u)
    d2 = spl(u, 2)
    norm = np.hypot(d1[:, 0], d1[:, 1])
    # Cusps (|r'| = 0) are possible for wild interpolants; fall back to chord direction there.
    bad = norm < 1e-9 * max(1.0, length)
    if np.any(bad):
        chord = np.gradient(pts, axis=0)
        d1 = np.where(bad[:, None], chord, d1)
        norm = np.maximum(np.hypot(d1[:, 0], d1[:, 1]), 1e-12)
    heading = _heading_from(d1)
    # Clockwise-positive curvature in (east, north): (n' e'' - e' n'') / |r'|^3.
    curvature = (d1[:, 1] * d2[:, 0] - d1[:, 0] * d2[:, 1]) / norm**3
    pts[0] = first
    pts[-1] = last
    return SmoothedPath(pts, s, heading, curvature, method, length)


def _smoothing_rung(dense: np.ndarray, rms_m: float, end_dirs, first, last, step: float, method: str,
                    force_aligned: bool = False) -> SmoothedPath:
    """Least-squares smoothing spline; end tangents aligned with the end legs when that is cheap.

    A few-knot fit tends to leave the start at an angle to the first leg (seen:
    12 degrees).  Rotating the end tangent onto the leg sometimes forces a tight
    turn instead, so the aligned variant is used only if its peak curvature is
    at most ``_ALIGN_MAX_CURVATURE_GAIN`` times the plain fit's.
    """
    m = dense.shape[0]
    w = np.ones(m)
    w[0] = w[-1] = _END_WEIGHT
    with warnings.catch_warnings():
        # FITPACK warns when it cannot meet s exactly; the approximation it returns is still a
        # valid C2 spline and the validator judges it like any other candidate.
        warnings.simplefilter("ignore", RuntimeWarning)
        spl, _ = make_splprep(dense.T, w=w, u=_chord_parameter(dense), k=3, s=m * rms_m**2)
    plain = _sample_spline(_pinned(spl.t, spl.c, spl.k, first, last), first, last, step, method)
    if all(d is None for d in end_dirs):
        return plain
    aligned = _sample_spline(_pinned(spl.t, spl.c, spl.k, first, last, align_tangents=end_dirs),
                             first, last, step, method)
    if force_aligned or aligned.max_abs_curvature_1pm <= _ALIGN_MAX_CURVATURE_GAIN * plain.max_abs_curvature_1pm:
        return aligned
    return plain


def _fit_interpolating(pts: np.ndarray) -> BSpline:
    spl = make_interp_spline(_chord_parameter(pts), pts, k=3)
    return _pinned(spl.t, spl.c, spl.k, pts[0], pts[-1])


def _pinned(t, c, k, first, last, align_tangents=None) -> BSpline:
    """Clamped spline with end control points set to the end waypoints.

    With ``align_tangents`` (a direction or None per end) the second (and
    second-to-last) control point is projected onto that direction through the
    end point: the end tangent keeps its length but points along the leg.
    """
    c = np.array(c, dtype=float, copy=True)
    if c.shape[0] == 2 and c.shape[1] != 2:   # some scipy versions store (ndim, n)
        c = c.T
    c[0] = first
    c[-1] = last
    if align_tangents is not None and c.shape[0] >= 4:
        for end, nxt, direction in ((0, 1, align_tangents[0]), (-1, -2, align_tangents[1])):
            if direction is None:
                continue
            u = np.asarray(direction, dtype=float)
            u = u / np.hypot(*u)
            along = float((c[nxt] - c[end]) @ u)
            c[nxt] = c[end] + u * max(along, 1e-3 * float(np.hypot(*(c[nxt] - c[end]))) + 1e-9)
    return BSpline(np.asarray(t, dtype=float), c, k)


def polyline_path(waypoints_enu_m, sample_step_m: float = 0.5) -> SmoothedPath:
    """The polyline itself, sampled at <= sample_step_m with every vertex as a sample."""
    pts = _clean_waypoints(waypoints_enu_m)
    first, last = np.asarray(waypoints_enu_m, dtype=float)[[0, -1]]
    seg = np.diff(pts, axis=0)
    seg_len = np.hypot(seg[:, 0], seg[:, 1])
    seg_head = np.arctan2(seg[:, 0], seg[:, 1])
    counts = np.maximum(1, np.ceil(seg_len / sample_step_m).astype(int))
    chunks, heads, curv = [pts[:1]], [np.array([seg_head[0]])], [np.zeros(1)]
    for i, n in enumerate(counts):
        f = (np.arange(1, n + 1) / n)[:, None]
        chunks.append(pts[i] + seg[i] * f)
        h = np.full(n, seg_head[i])
        c = np.zeros(n)
        if i + 1 < len(counts):
            turn = float((seg_head[i + 1] - seg_head[i] + np.pi) % (2 * np.pi) - np.pi)
            if abs(abs(turn) - np.pi) < 1e-12:
                turn = np.pi                        # reversal: either way round; pick starboard
            h[-1] = seg_head[i] + 0.5 * turn       # vertex heading: the bisector
            c[-1] = turn / sample_step_m
        heads.append(h)
        curv.append(c)
    p = np.concatenate(chunks)
    p[0], p[-1] = first, last
    s = np.r_[0.0, np.cumsum(np.hypot(*np.diff(p, axis=0).T))]
    heading = _wrap_2pi(np.concatenate(heads))
    return SmoothedPath(p, s, heading, np.concatenate(curv), "polyline", float(s[-1]))


def _straight_path(first: np.ndarray, last: np.ndarray, sample_step_m: float) -> SmoothedPath:
    d = last - first
    length = float(np.hypot(*d))
    m = max(2, int(math.ceil(length / sample_step_m)) + 1)
    f = np.linspace(0.0, 1.0, m)[:, None]
    p = first + d * f
    p[0], p[-1] = first, last
    heading = float(_wrap_2pi(np.arctan2(d[0], d[1]))) if length > 0 else 0.0
    return SmoothedPath(p, np.linspace(0.0, length, m), np.full(m, heading), np.zeros(m), "bspline", length)


def _has_cusp(path: SmoothedPath) -> bool:
    """Heading turns that the curvature does not account for: a cusp (|r'| = 0, e.g. at a
    reversal), where the analytic curvature is meaningless and timing would not slow down."""
    if path.arc_length_m.size < 2:
        return False
    dpsi = (np.diff(path.heading_rad) + np.pi) % (2.0 * np.pi) - np.pi
    turned = 0.5 * (path.curvature_1pm[1:] + path.curvature_1pm[:-1]) * np.diff(path.arc_length_m)
    return bool(np.any(np.abs(dpsi - turned) > _CUSP_TOL_RAD + 0.25 * np.abs(turned)))


def _hides_a_turn(path: SmoothedPath) -> bool:
    """A turn tighter than the samples show: a sample whose chord is shorter than an arc of its
    length could be at the largest curvature sampled around it (x 1.5) - a loop or hairpin inside
    one sample, which no heading difference sees (a full loop turns 2 pi).  The timing, the exact
    check and the autopilot see only the samples, so such a rung is not the curve it claims."""
    if path.arc_length_m.size < 2:
        return False
    ds = np.diff(path.arc_length_m)
    chords = np.hypot(*np.diff(path.points_enu_m, axis=0).T)
    ak = np.abs(path.curvature_1pm)
    pad = np.concatenate([[ak[0]], ak, [ak[-1]]])
    k = 1.5 * np.maximum.reduce([pad[:-3], pad[1:-2], pad[2:-1], pad[3:]])
    return bool(np.any(chords < ds * (1.0 - (k * ds) ** 2 / 12.0) - 1e-6))


def _candidates(pts: np.ndarray, first, last, step: float,
                start_direction=None) -> Iterator[tuple[str, Callable[[], SmoothedPath]]]:
    """Lazily built ladder, smoothest first.  Each item: (label, builder)."""
    length = float(np.sum(np.hypot(*np.diff(pts, axis=0).T)))
    shortest = float(np.min(np.hypot(*np.diff(pts, axis=0).T)))
    # Enough densified points to pin the shape; a fraction of the path length on short paths.
    spacing = min(1.0, max(length / 400.0, 1e-3))
    dense = _densify(pts, spacing)
    # Start tangent along the first leg, end tangent along the last (pointing backwards) -- but
    # only for legs long against the tolerance: forcing the tangent of a short leg makes a hairpin.
    legs = (pts[1] - pts[0], pts[-2] - pts[-1])
    first_rung = True
    for rms in _SMOOTHING_RMS_M:
        tol = min(rms, 0.05 * length)   # short paths: cut corners in proportion
        end_dirs = tuple(leg if np.hypot(*leg) >= _ALIGN_LEG_FACTOR * tol else None for leg in legs)
        if start_direction is not None:     # the vessel's course: a hard start tangent
            end_dirs = (np.asarray(start_direction, dtype=float), end_dirs[1])
        name = "bspline" if first_rung else "bspline-relaxed"
        first_rung = False
        yield f"smoothing rms={tol:.3g} m", lambda tol=tol, name=name, end_dirs=end_dirs: _smoothing_rung(
            dense, tol, end_dirs, first, last, step, name, force_aligned=start_direction is not None)
    if pts.shape[0] >= 4:
        yield "interpolating waypoints", lambda: _sample_spline(
            _fit_interpolating(pts), first, last, step, "bspline-relaxed")
    # Interpolants through densified segments: denser = tighter to the polyline.
    for frac in (0.25, 0.1):
        sp = max(frac * shortest, 1e-3, length / 2000.0)
        yield f"interpolating densified spacing={sp:.3g} m", lambda sp=sp: _sample_spline(
            _fit_interpolating(_densify(pts, sp)), first, last, step, "bspline-relaxed")


def smooth_path(
    waypoints_enu_m: np.ndarray,
    is_valid: Callable[[SmoothedPath], bool],
    *,
    sample_step_m: float = 0.5,
    max_curvature_1pm: float | None = None,
    start_direction=None,
) -> SmoothedPath:
    """Smoothest candidate that ``is_valid`` accepts (see module docstring).  ``start_direction``
    (an ENU vector), if given, is the start tangent of every smoothing rung: the course the
    vessel is on, so the curve leaves the start the way the boat does."""
    if not (sample_step_m > 0 and math.isfinite(sample_step_m)):
        raise PlanningError("bad_input", f"sample_step_m must be positive, got {sample_step_m!r}")
    raw = np.asarray(waypoints_enu_m, dtype=float)
    pts = _clean_waypoints(raw)
    first, last = raw[0].copy(), raw[-1].copy()

    if pts.shape[0] == 2:
        # A straight segment is every spline rung's exact result: nothing to smooth.
        cand = _straight_path(first, last, sample_step_m)
        if is_valid(cand):
            return cand
        raise PlanningError("smoothing_failed", "the straight segment between the waypoints is invalid")

    k_max = math.inf if max_curvature_1pm is None else float(max_curvature_1pm)
    best: SmoothedPath | None = None   # valid but over the curvature bound
    rejected = 0
    ladder = list(_candidates(pts, first, last, sample_step_m, start_direction))
    ladder.append(("polyline", lambda: polyline_path(raw, sample_step_m)))
    for label, build in ladder:
        try:
            cand = build()
        except (ValueError, np.linalg.LinAlgError) as exc:   # FITPACK / collocation refusals
            log.debug("smoothing rung %s could not be built: %s", label, exc)
            continue
        if not (np.all(np.isfinite(cand.points_enu_m)) and np.all(np.isfinite(cand.curvature_1pm))):
            continue
        if cand.method != "polyline" and (_has_cusp(cand) or _hides_a_turn(cand)):
            log.debug("smoothing rung %s has a cusp or a turn inside a sample; skipped", label)
            continue
        peak = cand.max_abs_curvature_1pm
        if best is not None and peak >= best.max_abs_curvature_1pm:
            continue    # cannot beat the fallback we already hold; spare the validator
        if not is_valid(cand):
            rejected += 1
            log.debug("smoothing rung %s rejected by validator", label)
            continue
        if peak <= k_max:
            log.debug("smoothing rung %s accepted (%s, %.1f m)", label, cand.method, cand.length_m)
            return cand
        best = cand
    if best is not None:
        log.debug("no rung within curvature bound %.3g 1/m; using peak %.3g", k_max, best.max_abs_curvature_1pm)
        return best
    raise PlanningError("smoothing_failed", f"all {rejected} candidates, including the polyline, were rejected")
