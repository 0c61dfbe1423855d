"""Time parameterisation along arc length with ruckig's offline 1-DoF profiles.

We time the path as a 1-DoF motion s(t) along its arc length.  Limits:

* speed        0 <= ds/dt <= cap(s) = min(target speed, max speed, sqrt(a_lat_max / |kappa(s)|))
* acceleration |d2s/dt2| <= limits.max_accel_mps2   (tangential)
* jerk         |d3s/dt3| <= limits.max_jerk_mps3

How (and why this respects the caps):

1. Per sample interval [s_i, s_i+1] the cap is the smaller of the caps at its two
   ends.  The output curvature is linearly interpolated between path samples, so
   its magnitude inside an interval never exceeds the larger end value; the
   interval cap is therefore a true bound for every output sample.
2. Interval caps are rounded *down* to a geometric ladder of speed levels and
   runs of equal level become segments; neighbours are merged, keeping the
   *minimum* cap, cheapest first (estimated lost time), until there are at most
   ``_MAX_SEGMENTS`` and none is tiny.  Rounding down and merging by minimum only lower caps.
3. Each segment starts and ends with zero acceleration.  Between two speeds the
   shortest jerk-limited change (a=0 at both ends) needs the distance
   ``(v_a + v_b)/2 * T(|v_b - v_a|)``; a backward pass from the end speed and a
   forward pass from the start speed pick boundary speeds that are below both
   adjacent caps and reachable within every segment.
4. One ruckig ``calculate`` per segment: from (0, v_k, 0) to (len_k, v_k+1, 0)
   with ``max_velocity = cap_k``, ``min_velocity = 0``.  Ruckig's profiles stay
   inside these limits, so the speed honours the cap, never reverses (s(t) is
   monotone), and acceleration/jerk stay within limits.  Samples are then
   evaluated in closed form from the profiles' constant-jerk phases
   (vectorised; checked against ``Trajectory.at_time`` in the tests).

Exceptions (logged at WARNING, never silent): if the start speed is above what
the caps allow (see :func:`feasible_start_speed_mps`), a first segment brakes
as hard as the limits allow from s=0 down to the fastest speed from which the
rest is feasible; only on that braking stretch may the speed exceed the cap.
An end speed above the final cap or not reachable is lowered to the best
reachable speed.

Never uses ruckig's ``intermediate_positions`` feature: it is served by a
remote (cloud) service in the Python package.  Pure: no I/O, no clock.
"""

from __future__ import annotations

import heapq
import logging
import math

import numpy as np
from ruckig import InputParameter, Result, Ruckig, RuckigError
from ruckig import Trajectory as RuckigTrajectory

from asv_autonomy.geo import Datum
from asv_autonomy.world.snapshot import OwnShipLimits
from asv_autonomy.planning.post.smoothing import SmoothedPath
from asv_autonomy.planning.types import PlanningError, Trajectory

log = logging.getLogger(__name__)  # caps met by braking are normal when replanning under way: debug level

_MAX_SEGMENTS = 40
_LEVEL_RATIO = 0.9             # cap levels: v_target * 0.9**n (rounded down)
_MIN_CURVATURE_1PM = 1e-9      # below this the curvature limit is irrelevant
_DIST_MARGIN = 2e-5            # relative slack: ruckig refuses some targets within 1e-6 of the limit


# --------------------------------------------------------------------------- kinematics


def _change_time_s(dv: np.ndarray | float, a_max: float, j_max: float):
    """Duration of the fastest jerk-limited speed change by dv, a=0 at both ends."""
    dv = np.abs(np.asarray(dv, dtype=float))
    return np.where(dv <= a_max * a_max / j_max, 2.0 * np.sqrt(dv / j_max), dv / a_max + a_max / j_max)


def change_distance_m(v_a, v_b, a_max: float, j_max: float):
    """Distance of that change: the profile is point-symmetric, so mean speed is (v_a+v_b)/2."""
    return 0.5 * (np.asarray(v_a, float) + np.asarray(v_b, float)) * _change_time_s(np.subtract(v_b, v_a), a_max, j_max)


def _max_reachable_speed(v_low: float, dist_m: float, a_max: float, j_max: float) -> float:
    """Largest v >= v_low such that changing between v_low and v within dist_m is possible."""
    if dist_m <= 0.0:
        return v_low
    dv_knee = a_max * a_max / j_max
    d_knee = (2.0 * v_low + dv_knee) * (a_max / j_max)
    if dist_m <= d_knee:
        # d = (2 v_low + x^2) x / sqrt(j), x = sqrt(dv): depressed cubic x^3 + p x - q = 0, one real root.
        p = 2.0 * v_low
        q = dist_m * math.sqrt(j_max)
        r = math.sqrt(q * q / 4.0 + p**3 / 27.0)
        x = math.copysign(abs(q / 2.0 + r) ** (1 / 3), q / 2.0 + r) + math.copysign(abs(q / 2.0 - r) ** (1 / 3), q / 2.0 - r)
        dv = max(0.0, x) ** 2
    else:
        # d = (2 v_low + dv)/2 * (dv/a + a/j): quadratic in dv.
        qa = 1.0 / a_max
        qb = a_max / j_max + 2.0 * v_low / a_max
        qc = 2.0 * v_low * a_max / j_max - 2.0 * dist_m
        dv = (-qb + math.sqrt(qb * qb - 4.0 * qa * qc)) / (2.0 * qa)
    return v_low + max(0.0, dv)


# --------------------------------------------------------------------------- caps


def speed_cap_mps(curvature_1pm, limits: OwnShipLimits, speed_mps: float | None = None) -> np.ndarray:
    """Pointwise cap min(target, max, sqrt(a_lat/|kappa|)) for curvature samples."""
    target = _target_speed(limits, speed_mps)
    k = np.maximum(np.abs(np.asarray(curvature_1pm, dtype=float)), _MIN_CURVATURE_1PM)
    return np.minimum(target, np.sqrt(limits.max_lateral_accel_mps2 / k))


def _target_speed(limits: OwnShipLimits, speed_mps: float | None) -> float:
    v = limits.cruise_speed_mps if speed_mps is None else float(speed_mps)
    if not (math.isfinite(v) and v > 0.0):
        raise PlanningError("bad_input", f"target speed must be positive, got {v!r}")
    return min(v, limits.max_speed_mps)


def _segments(s: np.ndarray, interval_cap: np.ndarray, v_target: float) -> tuple[np.ndarray, np.ndarray]:
    """Boundary indices (into s) and per-segment caps, piecewise constant, <= interval caps."""
    # Round each cap down to the level ladder v_target * ratio**n.
    n = np.ceil(np.log(np.maximum(interval_cap, 1e-9) / v_target) / math.log(_LEVEL_RATIO) - 1e-12)
    levels = v_target * _LEVEL_RATIO ** np.maximum(n, 0.0)
    levels = np.minimum(levels, interval_cap)
    change = np.flatnonzero(np.diff(levels) != 0.0) + 1
    starts = np.r_[0, change]
    ends = np.r_[change, len(levels)]
    return _merge_segments(s, starts, ends, levels[starts])


def _merge_segments(s, starts, ends, level_caps) -> tuple[np.ndarray, np.ndarray]:
    """Greedy merging on a linked list with a lazy heap: O(K log K) for K runs."""
    k = len(level_caps)
    cap = [float(c) for c in level_caps]
    lo = [int(a) for a in starts]
    hi = [int(b) for b in ends]
    nxt = list(range(1, k)) + [-1]
    prv = [-1] + list(range(k - 1))
    alive = [True] * k
    version = [0] * k
    count = k
    min_len = max(1e-9, (s[-1] - s[0]) / (4 * _MAX_SEGMENTS))

    def seg_len(i: int) -> float:
        return float(s[hi[i]] - s[lo[i]])

    def merge_cost(a: int) -> float:
        # Extra travel time if a and its successor share the lower cap (cap-speed estimate).
        b = nxt[a]
        m = min(cap[a], cap[b])
        return seg_len(a) * (1.0 / m - 1.0 / cap[a]) + seg_len(b) * (1.0 / m - 1.0 / cap[b])

    def merge(a: int) -> None:
        nonlocal count
        b = nxt[a]
        cap[a] = min(cap[a], cap[b])   # the merged cap is the minimum: merging only lowers caps
        hi[a] = hi[b]
        alive[b] = False
        nxt[a] = nxt[b]
        if nxt[b] >= 0:
            prv[nxt[b]] = a
        version[a] += 1
        count -= 1

    heap = [(merge_cost(a), a, 0, 0) for a in range(k - 1)]
    heapq.heapify(heap)
    while count > _MAX_SEGMENTS and heap:
        _, a, va, vb = heapq.heappop(heap)
        b = nxt[a] if alive[a] else -1
        if b < 0 or version[a] != va or version[b] != vb:
            continue                      # stale entry
        merge(a)
        for x in (prv[a], a):
            if x >= 0 and nxt[x] >= 0:
                heapq.heappush(heap, (merge_cost(x), x, version[x], version[nxt[x]]))
    # Tiny segments each cost an a=0 stop: fold them into the cheaper neighbour.
    cur = 0
    while cur >= 0 and count > 1:
        if seg_len(cur) < min_len:
            opts = [x for x in (prv[cur], cur) if x >= 0 and nxt[x] >= 0]
            a = min(opts, key=merge_cost)
            merge(a)
            cur = a
            continue
        cur = nxt[cur]
    order = []
    i = 0
    while i >= 0:
        order.append(i)
        i = nxt[i]
    bounds = np.array([lo[i] for i in order] + [hi[order[-1]]])
    return bounds, np.array([cap[i] for i in order])


# --------------------------------------------------------------------------- main


def _upper_speeds(lengths, caps, v_end, a_max, j_max, warn: bool = False) -> np.ndarray:
    """Backward pass: the fastest speed at each boundary from which the rest is feasible."""
    k = len(caps)
    bound = np.empty(k + 1)
    bound[0] = caps[0]
    bound[-1] = caps[-1]
    bound[1:-1] = np.minimum(caps[:-1], caps[1:])
    if warn and v_end > bound[-1] + 1e-12:
        log.debug("end speed %.3f m/s above the final cap %.3f m/s; lowered", v_end, bound[-1])
    upper = np.empty(k + 1)
    upper[-1] = min(v_end, bound[-1])
    for i in range(k - 1, -1, -1):
        d = lengths[i] * (1.0 - _DIST_MARGIN)
        upper[i] = min(bound[i], _max_reachable_speed(upper[i + 1], d, a_max, j_max))
    return upper


def _plan_speeds(s_bound, caps, v_start, v_end, a_max, j_max):
    """Boundary speeds for the segments; inserts a braking segment if the start is over speed.

    Returns (s_bound, caps, v_b): possibly re-split boundaries, per-segment caps (a braking
    segment's cap is the start speed) and boundary speeds.
    """
    upper = _upper_speeds(np.diff(s_bound), caps, v_end, a_max, j_max, warn=True)
    length = float(s_bound[-1])
    first = 0
    v_first = v_start
    if v_start > upper[0] * (1.0 + 1e-9) + 1e-12:
        d_b, w = _braking_target(s_bound, caps, upper, v_start, a_max, j_max)
        log.debug("start speed %.3f m/s above the feasible %.3f m/s; braking from s=0 to %.3f m/s over %.2f m",
                    v_start, upper[0], w, d_b)
        # Segment 0 is the brake (d_b, w); then the rest of the segment it ends in, then the others.
        k = int(np.clip(np.searchsorted(s_bound, d_b, side="right") - 1, 0, len(caps) - 1))
        new_s, new_caps, new_upper = [0.0, d_b], [v_start], [v_start, w]
        if d_b < length - 1e-9:
            if s_bound[k + 1] - d_b > 1e-9:
                new_s.append(float(s_bound[k + 1]))
                new_caps.append(float(caps[k]))
                new_upper.append(float(upper[k + 1]))
            new_s.extend(float(x) for x in s_bound[k + 2:])
            new_caps.extend(float(c) for c in caps[k + 1:])
            new_upper.extend(float(u) for u in upper[k + 2:])
        s_bound, caps, upper = np.array(new_s), np.array(new_caps), np.array(new_upper)
        s_bound[-1] = length
        first, v_first = 1, w
    lengths = np.diff(s_bound)
    v = np.empty(len(caps) + 1)
    v[0] = v_start
    v[first] = v_first
    for i in range(first, len(caps)):
        d = lengths[i] * (1.0 - _DIST_MARGIN)
        v[i + 1] = min(upper[i + 1], _max_reachable_speed(v[i], d, a_max, j_max))
    if abs(v[-1] - v_end) > 1e-6:
        log.debug("end speed %.3f m/s not reachable; trajectory ends at %.3f m/s", v_end, v[-1])
    return s_bound, np.asarray(caps, dtype=float), v


def _braking_target(s_bound, caps, upper, v0, a_max, j_max) -> tuple[float, float]:
    """Hardest braking from v0 at s=0: the fastest speed w, reached after d(v0, w), from which
    the rest of the path is feasible (w = 0 qualifies whenever the vessel can stop on the path).
    If it cannot, brake across the whole path to the lowest speed reachable at its end."""
    length = float(s_bound[-1])
    ws = np.linspace(v0, 0.0, 513)[1:]
    dist = change_distance_m(v0, ws, a_max, j_max) * (1.0 + _DIST_MARGIN)
    for w, d in zip(ws, dist):
        if d > length:
            continue
        k = int(np.clip(np.searchsorted(s_bound, d, side="right") - 1, 0, len(caps) - 1))
        u = min(caps[k], _max_reachable_speed(upper[k + 1], (s_bound[k + 1] - d) * (1.0 - _DIST_MARGIN),
                                              a_max, j_max))
        if w <= u:
            return float(d), float(w)
    # Cannot stop on the path.  d(v0, w) rises from 0 as w falls from v0 (and may fall again
    # near 0), so the lowest reachable speed is the first crossing d(v0, w) = length.
    hi = v0
    lo = float(ws[int(np.flatnonzero(dist > length)[0])])
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        if change_distance_m(v0, mid, a_max, j_max) > length:
            lo = mid
        else:
            hi = mid
    return length, hi


def feasible_start_speed_mps(path: SmoothedPath, limits: OwnShipLimits, *, end_speed_mps: float = 0.0,
                             speed_mps: float | None = None) -> float:
    """Fastest start speed from which every cap along ``path`` can be honoured.

    Above it :func:`time_parameterise` still returns a trajectory, but it brakes
    from s=0 and may exceed the curvature cap while it does (and says so in the log).
    """
    v_target = _target_speed(limits, speed_mps)
    s_path = np.asarray(path.arc_length_m, dtype=float)
    if s_path.size < 2 or s_path[-1] <= 1e-9:
        return 0.0
    cap_pt = speed_cap_mps(path.curvature_1pm, limits, v_target)
    bounds, caps = _segments(s_path, np.minimum(cap_pt[:-1], cap_pt[1:]), v_target)
    upper = _upper_speeds(np.diff(s_path[bounds]), caps, min(end_speed_mps, v_target),
                          limits.max_accel_mps2, limits.max_jerk_mps3)
    return float(upper[0])


def time_parameterise(
    path: SmoothedPath,
    limits: OwnShipLimits,
    *,
    t0_s: float = 0.0,
    start_speed_mps: float = 0.0,
    end_speed_mps: float = 0.0,
    dt_s: float = 0.1,
    speed_mps: float | None = None,
    slow_start: tuple[float, float] | None = None,
) -> Trajectory:
    """Jerk-limited s(t) along ``path`` sampled every ``dt_s`` (plus the exact end).

    ``slow_start`` = (length_m, speed_mps) caps the speed over the first ``length_m`` (a boat
    that must come round first: the mission commands that leg that slowly, so the timing the
    plan is validated on must too).  See the module docstring for the guarantees.  Raises PlanningError
    ``bad_input`` for nonsensical arguments and ``timing_failed`` if ruckig
    refuses a segment (not expected for inputs that pass the checks).
    """
    a_max, j_max, a_lat = limits.max_accel_mps2, limits.max_jerk_mps3, limits.max_lateral_accel_mps2
    if not (dt_s > 0 and math.isfinite(dt_s)):
        raise PlanningError("bad_input", f"dt_s must be positive, got {dt_s!r}")
    if not (a_max > 0 and j_max > 0 and a_lat > 0 and limits.max_speed_mps > 0):
        raise PlanningError("bad_input", "speed, acceleration, jerk and lateral acceleration limits must be positive")
    for name, val in (("start_speed_mps", start_speed_mps), ("end_speed_mps", end_speed_mps)):
        if not (math.isfinite(val) and val >= 0.0):
            raise PlanningError("bad_input", f"{name} must be finite and >= 0, got {val!r}")
    v_target = _target_speed(limits, speed_mps)
    v_start = float(start_speed_mps)   # above the caps (even max speed): brake from s=0, logged
    v_end = min(float(end_speed_mps), v_target)

    s_path = np.asarray(path.arc_length_m, dtype=float)
    pts = np.asarray(path.points_enu_m, dtype=float)
    heading_unwrapped = np.unwrap(np.asarray(path.heading_rad, dtype=float))
    kappa = np.asarray(path.curvature_1pm, dtype=float)
    length = float(s_path[-1]) if s_path.size else 0.0

    if s_path.size < 2 or length <= 1e-9:
        one = np.ones(1)
        return Trajectory(one * t0_s, one * pts[0, 0], one * pts[0, 1], one * float(path.heading_rad[0]),
                          np.zeros(1), one * float(kappa[0]), np.zeros(1))

    cap_pt = speed_cap_mps(kappa, limits, v_target)
    interval_cap = np.minimum(cap_pt[:-1], cap_pt[1:])
    if slow_start is not None:
        slow_m, slow_mps = float(slow_start[0]), float(slow_start[1])
        if not (math.isfinite(slow_m) and math.isfinite(slow_mps) and slow_m >= 0.0 and slow_mps > 0.0):
            raise PlanningError("bad_input", f"slow_start must be (length >= 0, speed > 0), got {slow_start!r}")
        interval_cap = np.where(s_path[:-1] < slow_m, np.minimum(interval_cap, slow_mps), interval_cap)
    bounds, caps = _segments(s_path, interval_cap, v_target)
    s_bound = s_path[bounds]
    s_bound[-1] = length
    s_bound, caps, v_b = _plan_speeds(s_bound, caps, v_start, v_end, a_max, j_max)
    lengths = np.diff(s_bound)

    otg = Ruckig(1)
    pieces: list[RuckigTrajectory] = []
    durations = np.empty(len(caps))
    for i, cap in enumerate(caps):
        inp = InputParameter(1)
        inp.current_position = [0.0]
        inp.current_velocity = [float(v_b[i])]
        inp.current_acceleration = [0.0]
        inp.target_position = [float(lengths[i])]
        inp.target_velocity = [float(v_b[i + 1])]
        inp.target_acceleration = [0.0]
        inp.max_velocity = [float(max(cap, v_b[i + 1]))]   # cap of a braking segment == start speed
        inp.min_velocity = [0.0]
        inp.max_acceleration = [a_max]
        inp.max_jerk = [j_max]
        traj = RuckigTrajectory(1)
        try:
            result = otg.calculate(inp, traj)
        except RuckigError as exc:   # the Python binding raises for invalid/infeasible input
            result = exc
        if result not in (Result.Working, Result.Finished):
            raise PlanningError(
                "timing_failed",
                f"ruckig refused segment {i} ({lengths[i]:.3f} m, {v_b[i]:.3f}->{v_b[i + 1]:.3f} m/s, cap {cap:.3f}): {result}",
            )
        pieces.append(traj)
        durations[i] = traj.duration

    t_start = np.r_[0.0, np.cumsum(durations)]
    total = float(t_start[-1])
    n = int(math.floor(total / dt_s + 1e-9))
    t_rel = np.arange(n + 1) * dt_s
    if total - t_rel[-1] > 1e-9 * max(1.0, total):
        t_rel = np.r_[t_rel, total]
    else:
        t_rel[-1] = total
    s_out, v_out = _evaluate(pieces, t_start, s_bound, t_rel)
    s_out = np.maximum.accumulate(np.clip(s_out, 0.0, length))   # guard float noise at segment joins
    s_out[-1] = length
    v_out = np.maximum(v_out, 0.0)
    v_out[-1] = v_b[-1]

    east = np.interp(s_out, s_path, pts[:, 0])
    north = np.interp(s_out, s_path, pts[:, 1])
    heading = np.mod(np.interp(s_out, s_path, heading_unwrapped), 2.0 * np.pi)
    curvature = np.interp(s_out, s_path, kappa)
    east[0], north[0] = pts[0]
    east[-1], north[-1] = pts[-1]
    return Trajectory(t0_s + t_rel, east, north, heading, v_out, curvature, s_out)


def _phase_table(pieces, t_start, s_bound):
    """Constant-jerk phases of all segments: (start time, s0, v0, a0, jerk) arrays.

    Ruckig's profiles are piecewise cubic in time; reading the phases lets us
    evaluate thousands of samples in numpy instead of one ``at_time`` call each.
    Returns None if any segment carries a brake/accel sub-profile (not expected
    with our inputs); the caller then falls back to ``at_time``.
    """
    t0, p0, v0, a0, jk = [], [], [], [], []
    for traj, ts, sb in zip(pieces, t_start, s_bound):
        prof = traj.profiles[0][0]
        if prof.brake.duration > 0.0 or prof.accel.duration > 0.0:
            return None
        tt = ts + np.r_[0.0, np.cumsum(prof.t)[:-1]]
        t0.append(tt)
        p0.append(sb + np.asarray(prof.p[:7]))
        v0.append(np.asarray(prof.v[:7]))
        a0.append(np.asarray(prof.a[:7]))
        jk.append(np.asarray(prof.j))
    return tuple(np.concatenate(x) for x in (t0, p0, v0, a0, jk))


def _evaluate(pieces, t_start, s_bound, t_rel) -> tuple[np.ndarray, np.ndarray]:
    """s(t) and v(t) at the sample times, in plan-relative seconds."""
    table = _phase_table(pieces, t_start, s_bound)
    if table is None:
        seg_idx = np.clip(np.searchsorted(t_start, t_rel, side="right") - 1, 0, len(pieces) - 1)
        s_out = np.empty_like(t_rel)
        v_out = np.empty_like(t_rel)
        for j, (t, k) in enumerate(zip(t_rel, seg_idx)):
            p, v, _ = pieces[k].at_time(float(t - t_start[k]))
            s_out[j] = s_bound[k] + p[0]
            v_out[j] = v[0]
        return s_out, v_out
    t0, p0, v0, a0, jk = table
    i = np.clip(np.searchsorted(t0, t_rel, side="right") - 1, 0, len(t0) - 1)
    tau = t_rel - t0[i]
    s_out = p0[i] + tau * (v0[i] + tau * (a0[i] / 2.0 + tau * jk[i] / 6.0))
    v_out = v0[i] + tau * (a0[i] + tau * jk[i] / 2.0)
    return s_out, v_out


def trajectory_to_wgs84(traj: Trajectory, datum: Datum) -> dict[str, np.ndarray]:
    """Trajectory samples with positions as WGS84 degrees (for the wire and MAVLink)."""
    lat, lon = traj.wgs84(datum)
    return {
        "t_s": traj.t_s,
        "lat_deg": np.atleast_1d(lat),
        "lon_deg": np.atleast_1d(lon),
        "heading_rad": traj.heading_rad,
        "speed_mps": traj.speed_mps,
        "curvature_1pm": traj.curvature_1pm,
        "arc_length_m": traj.arc_length_m,
    }
