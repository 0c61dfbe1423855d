"""Plan -> MAVLink mission (pure: no I/O, no clock).

The smoothed, timed curve of a :class:`~asv_autonomy.planning.types.Plan` is
reduced to the fewest waypoints we can find such that

* every sample of the curve lies within ``xtrack_tolerance_m`` of the polyline
  through the chosen waypoints (Douglas-Peucker, which splits at the worst point),
* every stretch of curve a leg replaces heads within ``max_leg_turn_deg`` of the leg's
  bearing: a tight turn (the turning arc at the start of a plan that reverses course) is
  close to its chord, but an autopilot given the chord turns at the leg's speed instead,
  sweeping a circle the plan never checked - kept as waypoints, the turn gets the slow legs
  of the timed profile;
* and every polyline segment passes ``segment_ok(e0, n0, e1, n1)`` (land / target
  domains; a segment that fails is split further even if it is close enough).

Leg speeds come from the timed trajectory; a plan timed with a slow start
(``Plan.extra["start_turn"]``: it starts with a turn the boat cannot make at speed) gets its
first leg split where the slow stretch ends and commanded at the slow speed.

The mission layout follows ArduPilot: item 0 is home (its contents are ignored
by ArduPilot but must be present), then ``MAV_CMD_DO_CHANGE_SPEED`` items placed
*before* the waypoint whose leg they govern (ArduPilot starts the DO items that
follow a completed waypoint while it heads for the next one), then
``MAV_CMD_NAV_WAYPOINT`` items in ``MAV_FRAME_GLOBAL_RELATIVE_ALT_INT`` with
lat/lon scaled by 1e7 and an acceptance radius per item (param2).

The plan's first curve point is the own-ship position at planning time, so it is
*not* a waypoint: sending it would pull a moving boat back to where it was.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Callable, Sequence

import numpy as np

from asv_autonomy.geo import (Datum, cumulative_length_m, point_segment_distance, polyline_distance,
                   project_arc_length, wrap_angle_rad)

# MAVLink numbers used here, spelled out so this module stays import-light and pure.
MAV_CMD_NAV_WAYPOINT = 16
MAV_CMD_DO_CHANGE_SPEED = 178
MAV_FRAME_GLOBAL = 0
MAV_FRAME_MISSION = 2
MAV_FRAME_GLOBAL_RELATIVE_ALT = 3
MAV_FRAME_GLOBAL_INT = 5
MAV_FRAME_GLOBAL_RELATIVE_ALT_INT = 6
MAV_MISSION_TYPE_MISSION = 0
SPEED_TYPE_GROUND = 1

NAV_COMMANDS = frozenset({16, 17, 18, 19, 20, 21, 31, 82, 93})

SegmentCheck = Callable[[float, float, float, float], bool]


@dataclass(frozen=True)
class MissionItem:
    """One MISSION_ITEM_INT, in wire units (x, y are lat/lon * 1e7)."""

    seq: int
    command: int
    frame: int = MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
    param1: float = 0.0
    param2: float = 0.0
    param3: float = 0.0
    param4: float = 0.0
    x: int = 0
    y: int = 0
    z: float = 0.0
    current: int = 0
    autocontinue: int = 1
    mission_type: int = MAV_MISSION_TYPE_MISSION

    @property
    def is_nav(self) -> bool:
        return self.command in NAV_COMMANDS

    @property
    def lat_deg(self) -> float:
        return self.x * 1e-7

    @property
    def lon_deg(self) -> float:
        return self.y * 1e-7


# How far (m of curve) from where the trajectory is due now the resume looks for the vessel's leg:
# a boat 1-2 s behind its trajectory at a few m/s, with room to spare.
RESUME_WINDOW_M = 15.0


@dataclass(frozen=True, eq=False)
class Mission:
    """A mission ready to upload, with the geometry it came from."""

    plan_id: str
    items: tuple[MissionItem, ...]
    start_enu_m: tuple[float, float]          # curve start (own ship at plan time); not an item
    waypoints_enu_m: np.ndarray               # (K, 2) nav waypoints after the start, in order
    waypoint_seqs: tuple[int, ...]            # seq of each nav waypoint
    leg_first_seqs: tuple[int, ...]           # first seq of each leg group (its DO items, or the waypoint)
    leg_speeds_mps: tuple[float, ...]         # commanded speed per leg
    waypoint_arc_m: np.ndarray                # arc length of each waypoint along the curve
    max_xtrack_m: float                       # worst curve-to-polyline distance achieved
    curve_points: int = 0
    invalid_segments: int = 0                 # segments the guard rejected but could not split
    extra: dict = field(default_factory=dict)
    # plan-clock time (s) the trajectory is due at the start and at each waypoint; None if untimed
    start_t_s: float | None = None
    waypoint_t_s: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.items)

    @property
    def nav_count(self) -> int:
        return len(self.waypoint_seqs)

    def polyline_enu_m(self) -> np.ndarray:
        return np.vstack([np.asarray(self.start_enu_m, dtype=float)[None, :], self.waypoints_enu_m])

    def resume_seq(self, east_m: float, north_m: float, *, ahead_m: float = 1.0, now_s: float | None = None,
                   window_m: float = RESUME_WINDOW_M) -> int:
        """The seq to make current for a vessel at (east, north): the leg group of
        the first waypoint more than ``ahead_m`` beyond the vessel's projection
        onto the mission polyline.  Never the home item.

        With ``now_s`` (plan clock) and a timed mission, the projection is onto the legs within
        ``window_m`` of where the trajectory is due now: on a path that loops back round a
        target's stern, the return leg can pass nearer the vessel than the leg it is on, and
        the nearest-leg projection alone would cut the loop short."""
        poly = self.polyline_enu_m()
        s_here = project_arc_length(poly, east_m, north_m, segments=self._legs_due(now_s, window_m))
        cum = cumulative_length_m(poly)[1:]
        for k, s_wp in enumerate(cum):
            if s_wp > s_here + ahead_m:
                return self.leg_first_seqs[k]
        return self.leg_first_seqs[-1]


    def _legs_due(self, now_s: float | None, window_m: float):
        """Indices of the polyline legs whose stretch of curve lies within ``window_m`` of the
        trajectory's position due at ``now_s``; None (all legs) if untimed or none is."""
        if now_s is None or self.start_t_s is None or self.waypoint_t_s is None or not math.isfinite(now_s):
            return None
        t = np.concatenate([[self.start_t_s], self.waypoint_t_s])
        arc = np.concatenate([[0.0], self.waypoint_arc_m])
        if len(t) != len(arc) or not np.all(np.isfinite(t)) or np.any(np.diff(t) < 0):
            return None
        due = float(np.interp(now_s, t, arc))
        legs = [i for i in range(len(arc) - 1) if arc[i + 1] >= due - window_m and arc[i] <= due + window_m]
        return legs or None


# --------------------------------------------------------------------------- geometry helpers
# (polyline distance / projection / arc length live in asv_autonomy.geo, shared with the planner)
class _LegTurn:
    """Worst heading deviation of the curve between two of its points from their chord."""

    def __init__(self, curve: np.ndarray, max_turn_deg: float | None):
        self.limit = None if max_turn_deg is None or max_turn_deg >= 180.0 else math.radians(max_turn_deg)
        if self.limit is not None:
            d = np.diff(curve, axis=0)
            self.heading = np.arctan2(d[:, 0], d[:, 1])     # of curve step k -> k+1
            self.curve = curve

    def worst(self, i: int, j: int) -> tuple[float, int]:
        """(largest |curve heading - chord bearing| over the steps i..j-1, the point after it)."""
        if self.limit is None or j - i < 2:
            return 0.0, i
        a, b = self.curve[i], self.curve[j]
        chord = math.atan2(float(b[0] - a[0]), float(b[1] - a[1]))
        off = np.abs(wrap_angle_rad(self.heading[i:j] - chord))
        k = int(np.argmax(off))
        return float(off[k]), i + k

    def ok(self, i: int, j: int) -> bool:
        return self.limit is None or self.worst(i, j)[0] <= self.limit


def simplify_curve(curve: np.ndarray, tolerance_m: float,
                   segment_ok: SegmentCheck | None = None,
                   max_leg_turn_deg: float | None = None) -> tuple[list[int], int]:
    """Douglas-Peucker with a validity guard (and, with ``max_leg_turn_deg``, a limit on how
    far the curve a leg replaces may head off the leg's bearing).  Returns (kept indices,
    number of single-step segments the guard rejected; those are kept as they are, since
    they are pieces of the validated curve itself)."""
    n = len(curve)
    if n <= 2:
        return list(range(n)), 0
    turn = _LegTurn(curve, max_leg_turn_deg)
    keep = np.zeros(n, dtype=bool)
    keep[0] = keep[-1] = True
    rejected = 0
    stack = [(0, n - 1)]
    # Iterative, so a long dense curve cannot hit the recursion limit.
    while stack:
        i, j = stack.pop()
        if j - i < 1:
            continue
        a, b = curve[i], curve[j]
        split = None
        if j - i >= 2:
            d = point_segment_distance(curve[i + 1:j], a, b)
            k = int(np.argmax(d))
            if d[k] > tolerance_m:
                split = i + 1 + k
            else:
                off, at = turn.worst(i, j)
                if turn.limit is not None and off > turn.limit:
                    # split where the curve heads furthest off (an end of the step, inside)
                    split = min(max(at if at > i else at + 1, i + 1), j - 1)
        if split is None and segment_ok is not None and not segment_ok(float(a[0]), float(a[1]), float(b[0]), float(b[1])):
            if j - i >= 2:
                d = point_segment_distance(curve[i + 1:j], a, b)
                # Split where the chord strays furthest; the middle if the chord is exact.
                split = i + 1 + int(np.argmax(d)) if float(np.max(d)) > 1e-9 else (i + j) // 2
            else:
                rejected += 1
        if split is not None:
            keep[split] = True
            stack.append((split, j))
            stack.append((i, split))
    kept = [int(k) for k in np.flatnonzero(keep)]
    return _prune(curve, kept, tolerance_m, segment_ok, turn), rejected


def _prune(curve: np.ndarray, kept: list[int], tolerance_m: float, segment_ok: SegmentCheck | None,
           turn: _LegTurn | None = None) -> list[int]:
    """Drop every kept vertex whose neighbours can be joined directly (within the
    tolerance of the curve between them, and valid).  Douglas-Peucker splits at
    the worst point, which can leave vertices that are not needed once the rest
    is fixed; this pass removes them, so the result is never longer than DP's."""
    turn = turn or _LegTurn(curve, None)
    out = list(kept)
    changed = True
    while changed and len(out) > 2:
        changed = False
        i = 1
        while i < len(out) - 1:
            a, b = out[i - 1], out[i + 1]
            d = point_segment_distance(curve[a + 1:b], curve[a], curve[b]) if b - a >= 2 else np.zeros(0)
            if (d.size == 0 or float(np.max(d)) <= tolerance_m) and turn.ok(a, b) and (
                    segment_ok is None or segment_ok(float(curve[a, 0]), float(curve[a, 1]),
                                                     float(curve[b, 0]), float(curve[b, 1]))):
                del out[i]
                changed = True
            else:
                i += 1
    return out


def _dedupe(curve: np.ndarray) -> np.ndarray:
    """Drop consecutive duplicate points (a timed curve repeats the start while accelerating)."""
    if len(curve) < 2:
        return curve
    step = np.hypot(*np.diff(curve, axis=0).T)
    keep = np.concatenate([[True], step > 1e-6])
    out = curve[keep]
    if len(out) == 1:
        out = np.vstack([out, curve[-1]])
    return out


def _leg_speed(s0: float, s1: float, arc: np.ndarray, speed: np.ndarray, min_speed_mps: float,
               final: bool = False) -> float:
    """Commanded speed for a leg: the median of the timed profile over the leg.
    The median ignores the ramps at both ends, which the autopilot makes itself.
    On the final leg the profile is mostly the stopping ramp, and the autopilot
    brakes for its last waypoint anyway: command the leg's top speed there."""
    if arc is None or len(arc) == 0:
        return float("nan")
    inside = (arc >= s0 - 1e-6) & (arc <= s1 + 1e-6)
    if inside.sum() >= 1:
        v = float(np.max(speed[inside])) if final else float(np.median(speed[inside]))
    else:
        v = float(np.interp(0.5 * (s0 + s1), arc, speed))
    return max(v, min_speed_mps)


# --------------------------------------------------------------------------- conversion
@dataclass(frozen=True)
class MissionSettings:
    xtrack_tolerance_m: float = 1.0
    max_leg_turn_deg: float = 30.0            # curve heading vs leg bearing along every leg
    acceptance_radius_m: float = 2.0          # per waypoint, shrunk on short legs
    min_acceptance_radius_m: float = 0.5
    final_acceptance_radius_m: float | None = None   # None: same rule as the others
    speed_step_mps: float = 0.25              # emit DO_CHANGE_SPEED only for changes above this
    speed_quantum_mps: float = 0.1
    min_speed_mps: float = 0.3
    fixed_speed_mps: float | None = None      # command one speed for all legs (overrides the profile)
    altitude_m: float = 0.0

    @classmethod
    def from_dict(cls, d: dict) -> "MissionSettings":
        allowed = {f for f in cls.__dataclass_fields__}
        vals = {}
        for k, v in d.items():
            if k not in allowed:
                continue
            if v is not None and (isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v)):
                raise ValueError(f"mavlink.{k}: expected a finite number, got {v!r}")
            vals[k] = None if v is None else float(v)
        s = cls(**vals)
        if s.xtrack_tolerance_m <= 0:
            raise ValueError(f"mavlink.xtrack_tolerance_m: expected > 0, got {s.xtrack_tolerance_m:g}")
        if s.acceptance_radius_m <= 0:
            raise ValueError(f"mavlink.acceptance_radius_m: expected > 0, got {s.acceptance_radius_m:g}")
        if not 0 < s.max_leg_turn_deg <= 180:
            raise ValueError(f"mavlink.max_leg_turn_deg: expected 0 < x <= 180, got {s.max_leg_turn_deg:g}")
        return s


def _schedule(traj, wp_arc: np.ndarray) -> dict:
    """start_t_s / waypoint_t_s: when the timed trajectory passes the start and each waypoint."""
    if traj is None or len(traj) < 2 or traj.arc_length_m is None:
        return {}
    arc_t, t = np.asarray(traj.arc_length_m, dtype=float), np.asarray(traj.t_s, dtype=float)
    if len(arc_t) != len(t) or not (np.all(np.isfinite(arc_t)) and np.all(np.isfinite(t))) or np.any(np.diff(arc_t) < 0):
        return {}
    at = np.interp(wp_arc, arc_t, t)
    return {"start_t_s": float(at[0]), "waypoint_t_s": at[1:].copy()}


def _start_turn(plan, poly: np.ndarray, settings: MissionSettings):
    """(point or None, fraction of the first leg, speed) of the slow start the plan's trajectory
    was timed with (Plan.extra["start_turn"], set by the planner when the plan starts with a turn
    the boat cannot make at speed: no valid lead-in); None when it has none.  The first leg is
    split where the slow stretch ends (not when it is too short to split) and commanded at the
    slow speed: the autopilot must sail what was validated, not accelerate through the turn."""
    st = (getattr(plan, "extra", None) or {}).get("start_turn")
    if not isinstance(st, dict) or len(poly) < 2:
        return None
    try:
        leg_m, speed = float(st["leg_m"]), float(st["speed_mps"])
    except (KeyError, TypeError, ValueError):
        return None
    if not (math.isfinite(leg_m) and math.isfinite(speed) and leg_m > 0.0 and speed > 0.0):
        return None
    d = poly[1] - poly[0]
    length = float(math.hypot(d[0], d[1]))
    if length < 2.0 * settings.min_acceptance_radius_m or leg_m >= length:
        return None if length <= 0.0 else (None, 1.0, speed)
    f = min(leg_m, 0.5 * length) / length
    return poly[0] + f * d, f, speed


def plan_to_mission(plan, datum: Datum, home_lat_lon_deg: tuple[float, float] | None = None, *,
                    segment_ok: SegmentCheck | None = None,
                    settings: MissionSettings = MissionSettings()) -> Mission:
    """Convert a validated Plan into a Mission (see the module docstring).

    ``home_lat_lon_deg`` fills item 0; ArduPilot ignores its contents, but a
    faithful home (read from HOME_POSITION) keeps a read-back honest.
    """
    curve = np.asarray(plan.smoothed_enu_m, dtype=float).reshape(-1, 2)
    traj = plan.trajectory
    if len(curve) < 2 and traj is not None and len(traj) >= 2:
        curve = np.column_stack([traj.east_m, traj.north_m])
    curve = _dedupe(curve)
    if len(curve) < 2:
        raise ValueError(f"plan {plan.plan_id}: needs at least two distinct curve points for a mission")

    kept, rejected = simplify_curve(curve, settings.xtrack_tolerance_m, segment_ok, settings.max_leg_turn_deg)
    poly = curve[kept]
    arc_curve = cumulative_length_m(curve)
    wp_arc = arc_curve[kept]
    max_xtrack = float(np.max(polyline_distance(curve, poly))) if len(curve) > 2 else 0.0

    # Speed profile against arc length.  The trajectory's own arc length is along the
    # same curve; fall back to projecting its samples if it is missing.
    arc_t = speed_t = None
    if traj is not None and len(traj) >= 2 and settings.fixed_speed_mps is None:
        speed_t = np.asarray(traj.speed_mps, dtype=float)
        arc_t = np.asarray(traj.arc_length_m, dtype=float) if traj.arc_length_m is not None else None
        if arc_t is None or len(arc_t) != len(speed_t) or not np.all(np.isfinite(arc_t)):
            tpts = np.column_stack([traj.east_m, traj.north_m])
            arc_t = cumulative_length_m(tpts)

    turn_first = _start_turn(plan, poly, settings)
    if turn_first is not None and turn_first[0] is not None:
        poly = np.vstack([poly[:1], turn_first[0][None, :], poly[1:]])
        wp_arc = np.concatenate([wp_arc[:1], [wp_arc[0] + turn_first[1] * (wp_arc[1] - wp_arc[0])], wp_arc[1:]])
    wps = poly[1:]
    n_wp = len(wps)
    leg_len = np.diff(wp_arc)
    items: list[MissionItem] = []
    if home_lat_lon_deg is None:
        home_lat_lon_deg = datum.to_wgs84(float(curve[0, 0]), float(curve[0, 1]))
    items.append(MissionItem(0, MAV_CMD_NAV_WAYPOINT, MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                             x=_deg_e7(home_lat_lon_deg[0]), y=_deg_e7(home_lat_lon_deg[1]), z=0.0))
    lats, lons = datum.to_wgs84(wps[:, 0], wps[:, 1])
    lats, lons = np.atleast_1d(lats), np.atleast_1d(lons)

    wp_seqs, leg_firsts, leg_speeds = [], [], []
    commanded = None
    for k in range(n_wp):
        first = len(items)
        if settings.fixed_speed_mps is not None:
            v = max(float(settings.fixed_speed_mps), settings.min_speed_mps)
        elif arc_t is not None:
            v = _leg_speed(wp_arc[k], wp_arc[k + 1], arc_t, speed_t, settings.min_speed_mps, final=(k == n_wp - 1))
        else:
            v = float("nan")
        if turn_first is not None and k == 0:
            v = min(v, turn_first[2]) if math.isfinite(v) else turn_first[2]
        if math.isfinite(v):
            v = round(v / settings.speed_quantum_mps) * settings.speed_quantum_mps
            if commanded is None or abs(v - commanded) > settings.speed_step_mps:
                items.append(MissionItem(len(items), MAV_CMD_DO_CHANGE_SPEED, MAV_FRAME_MISSION,
                                         param1=SPEED_TYPE_GROUND, param2=float(v), param3=-1.0))
                commanded = v
        leg_speeds.append(commanded if commanded is not None else float("nan"))
        # A radius larger than half a leg would let the autopilot skip the waypoint.
        neighbours = [leg_len[k]] + ([leg_len[k + 1]] if k + 1 < len(leg_len) else [])
        radius = min(settings.acceptance_radius_m, 0.5 * min(neighbours))
        if k == n_wp - 1 and settings.final_acceptance_radius_m is not None:
            radius = settings.final_acceptance_radius_m
        radius = max(radius, settings.min_acceptance_radius_m)
        wp_seqs.append(len(items))
        leg_firsts.append(first)
        items.append(MissionItem(len(items), MAV_CMD_NAV_WAYPOINT, MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                                 param1=0.0, param2=float(round(radius, 2)),
                                 x=_deg_e7(lats[k]), y=_deg_e7(lons[k]), z=settings.altitude_m))

    return Mission(plan_id=str(plan.plan_id), items=tuple(items),
                   start_enu_m=(float(curve[0, 0]), float(curve[0, 1])),
                   waypoints_enu_m=wps.copy(), waypoint_seqs=tuple(wp_seqs),
                   leg_first_seqs=tuple(leg_firsts), leg_speeds_mps=tuple(leg_speeds),
                   waypoint_arc_m=wp_arc[1:].copy(), max_xtrack_m=max_xtrack,
                   curve_points=len(curve), invalid_segments=rejected, **_schedule(traj, wp_arc))


def _remaining_samples(poly: np.ndarray, east_m: float, north_m: float, step_m: float) -> np.ndarray:
    """Points every ``step_m`` along ``poly`` from the projection of (east, north) to its end."""
    cum = cumulative_length_m(poly)
    s0 = project_arc_length(poly, east_m, north_m)
    if cum[-1] - s0 <= 1e-9:
        return poly[-1:].copy()
    s = np.append(np.arange(s0, cum[-1], step_m), cum[-1])
    return np.column_stack([np.interp(s, cum, poly[:, 0]), np.interp(s, cum, poly[:, 1])])


def _remaining_speeds(m: Mission, east_m: float, north_m: float) -> list[float]:
    poly = m.polyline_enu_m()
    s0 = project_arc_length(poly, east_m, north_m)
    out = []
    for arc, v in zip(m.waypoint_arc_m, m.leg_speeds_mps):
        if arc > s0 + 1e-6 and (not out or abs(out[-1] - v) > 1e-6):
            out.append(float(v))
    return out


def equivalent_remaining(old: Mission, new: Mission, east_m: float, north_m: float, tolerance_m: float, *,
                         speed_tol_mps: float = 0.25, step_m: float = 0.5) -> bool:
    """True if, from the vessel at (east, north) on, the old mission already does
    what the new one would: both remaining polylines lie within ``tolerance_m`` of
    each other (both ways: a detour in either counts), they end at the same point,
    and they command the same speeds.  Re-uploading then changes nothing but costs
    link time (a radio link needs ~0.5 s for ten items)."""
    a = _remaining_samples(old.polyline_enu_m(), east_m, north_m, step_m)
    b = _remaining_samples(new.polyline_enu_m(), east_m, north_m, step_m)
    if float(np.hypot(*(a[-1] - b[-1]))) > min(0.5, tolerance_m):
        return False
    if float(np.max(polyline_distance(a, b if len(b) > 1 else np.vstack([b, b])))) > tolerance_m:
        return False
    if float(np.max(polyline_distance(b, a if len(a) > 1 else np.vstack([a, a])))) > tolerance_m:
        return False
    va, vb = _remaining_speeds(old, east_m, north_m), _remaining_speeds(new, east_m, north_m)
    return len(va) == len(vb) and all(abs(x - y) <= speed_tol_mps for x, y in zip(va, vb))


def _deg_e7(deg: float) -> int:
    return int(round(float(deg) * 1e7))


def with_home(mission: Mission, lat_deg: float, lon_deg: float) -> Mission:
    """The same mission with item 0 replaced by a (newly read) home position."""
    items = list(mission.items)
    items[0] = replace(items[0], x=_deg_e7(lat_deg), y=_deg_e7(lon_deg))
    return replace(mission, items=tuple(items))


def chart_segment_checker(chart, clearance_m: float, *, step_m: float | None = None,
                          discs_enu_m: Sequence[tuple[float, float, float]] = ()) -> SegmentCheck:
    """A segment check from a Chart: sampled clearance >= ``clearance_m`` plus the
    lookup margin, and outside every static disc (east, north, radius).  Used in
    tests and offline; online the planner's own checker (which predicts targets in
    time) should be passed instead."""
    step = float(step_m if step_m is not None else max(chart.resolution_m * 0.5, 0.1))
    need = float(clearance_m)
    discs = [(float(e), float(n), float(r)) for e, n, r in discs_enu_m]

    def ok(e0: float, n0: float, e1: float, n1: float) -> bool:
        L = math.hypot(e1 - e0, n1 - n0)
        k = max(2, int(math.ceil(L / step)) + 1)
        t = np.linspace(0.0, 1.0, k)
        e = e0 + t * (e1 - e0)
        n = n0 + t * (n1 - n0)
        if float(np.min(chart.clearance_at(e, n))) < need:
            return False
        for de, dn, r in discs:
            if float(np.min(np.hypot(e - de, n - dn))) < r:
                return False
        return True

    return ok


def plan_segment_checker(plan, snapshot, *, land_clearance_m: float | None = None,
                         step_m: float = 0.5, policy=None) -> SegmentCheck:
    """A time-aware segment check for one plan: the independent safety check
    (asv_autonomy.safety: land clearance, every target's domain at the time the boat is predicted
    to pass each point, relaxations as the node's policy grants them - a target the plan escapes
    from needs only the separation of holding at its start).  Times come from the plan's timed
    trajectory: a segment's endpoints are matched to the nearest curve samples and the time is
    interpolated along it (a segment stays within the cross-track tolerance of that stretch)."""
    from asv_autonomy.safety import check_trajectory
    from asv_autonomy.safety.policy import SafetyPolicy, grant

    traj = plan.trajectory
    curve = np.asarray(plan.smoothed_enu_m, dtype=float).reshape(-1, 2)
    arc_curve = cumulative_length_m(curve)
    t_arc = np.asarray(traj.arc_length_m, dtype=float)
    t_t = np.asarray(traj.t_s, dtype=float)
    chart = snapshot.chart
    need = float(snapshot.limits.land_clearance_m if land_clearance_m is None else land_clearance_m)
    granted = grant(plan, snapshot, policy or SafetyPolicy(),
                    declared_window_s=(plan.extra or {}).get("escape_window_s"))

    def arc_of(e: float, n: float) -> float:
        return float(arc_curve[int(np.argmin(np.hypot(curve[:, 0] - e, curve[:, 1] - n)))])

    def ok(e0: float, n0: float, e1: float, n1: float) -> bool:
        L = math.hypot(e1 - e0, n1 - n0)
        k = max(2, int(math.ceil(L / step_m)) + 1)
        f = np.linspace(0.0, 1.0, k)
        e = e0 + f * (e1 - e0)
        n = n0 + f * (n1 - n0)
        s = arc_of(e0, n0) + f * (arc_of(e1, n1) - arc_of(e0, n0))
        t = np.maximum.accumulate(np.interp(s, t_arc, t_t))
        return check_trajectory(t, e, n, chart=chart, targets=snapshot.targets,
                                safety_radius_m=float(snapshot.limits.safety_radius_m), land_clearance_m=need,
                                from_s=float(t[0]), relaxations=granted, max_step_m=step_m).valid

    return ok


def items_match(sent: MissionItem, got: MissionItem, *, latlon_tol_e7: int = 1, float_tol: float = 1e-3) -> str | None:
    """None if ``got`` (read back) equals ``sent`` within the autopilot's rounding,
    else a short description of the first difference.  ArduPilot returns
    GLOBAL_RELATIVE_ALT (3) for items sent as GLOBAL_RELATIVE_ALT_INT (6), and
    stores DO items without a frame; both are accepted."""
    if sent.command != got.command:
        return f"seq {sent.seq}: command {got.command} != {sent.command}"
    if sent.is_nav:
        fa, fb = _frame_family(sent.frame), _frame_family(got.frame)
        if fa != fb:
            return f"seq {sent.seq}: frame {got.frame} != {sent.frame}"
        if abs(sent.x - got.x) > latlon_tol_e7 or abs(sent.y - got.y) > latlon_tol_e7:
            return f"seq {sent.seq}: position ({got.x}, {got.y}) != ({sent.x}, {sent.y})"
        if abs(sent.z - got.z) > 0.01:
            return f"seq {sent.seq}: altitude {got.z} != {sent.z}"
    if sent.command == MAV_CMD_NAV_WAYPOINT:
        # ArduPilot Rover stores only the delay (whole seconds) and drops the acceptance
        # and pass-by radii (WP_RADIUS applies): a zero read-back for those is no mismatch.
        if int(sent.param1) != int(got.param1):
            return f"seq {sent.seq}: param1 {got.param1} != {sent.param1}"
        for p in ("param2", "param3"):
            a, b = getattr(sent, p), getattr(got, p)
            if b != 0.0 and not abs(a - b) <= float_tol * max(1.0, abs(a)):
                return f"seq {sent.seq}: {p} {b} != {a}"
        return None
    params = ("param1", "param2") if sent.command == MAV_CMD_DO_CHANGE_SPEED else ("param1", "param2", "param3")
    for p in params:
        a, b = getattr(sent, p), getattr(got, p)
        if not (abs(a - b) <= float_tol * max(1.0, abs(a))):
            return f"seq {sent.seq}: {p} {b} != {a}"
    return None


def _frame_family(frame: int) -> int:
    return {MAV_FRAME_GLOBAL_RELATIVE_ALT_INT: MAV_FRAME_GLOBAL_RELATIVE_ALT,
            MAV_FRAME_GLOBAL_INT: MAV_FRAME_GLOBAL}.get(int(frame), int(frame))


def missions_match(sent: Sequence[MissionItem], got: Sequence[MissionItem]) -> str | None:
    """Compare a read-back with what was sent; item 0 (home) is skipped because
    ArduPilot ignores what we send there."""
    if len(sent) != len(got):
        return f"count {len(got)} != {len(sent)}"
    for a, b in zip(sent[1:], got[1:]):
        diff = items_match(a, b)
        if diff:
            return diff
    return None
