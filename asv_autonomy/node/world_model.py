"""The node's ingest state: own ship, tracks, goal/route.  Thread-safe.

Ingest callbacks write here (keep-latest, O(1)); the replanner reads immutable
:class:`WorldSnapshot` objects built from it.  Times are on the plan clock and
always passed in by the caller.
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass, replace

from asv_autonomy.geo import Datum
from asv_autonomy.world.chart import Chart
from asv_autonomy.world.snapshot import Goal, OwnShipLimits, OwnShipState, WorldSnapshot
from asv_autonomy.world.track_store import TrackStore

# Own ship is projected to the snapshot time with constant velocity, but never
# further than this: an older state is reported as stale instead.
MAX_OWNSHIP_PROJECTION_S = 2.0


@dataclass(frozen=True)
class Route:
    goal_id: str
    waypoints_enu_m: tuple[tuple[float, float], ...]
    radius_m: float
    index: int = 0

    @property
    def current(self) -> tuple[float, float]:
        return self.waypoints_enu_m[self.index]

    @property
    def is_last(self) -> bool:
        return self.index >= len(self.waypoints_enu_m) - 1


class NotReady(RuntimeError):
    """No snapshot can be built yet; ``reason`` is a short token."""

    def __init__(self, reason: str):
        super().__init__(reason)
        self.reason = reason


class WorldModel:
    def __init__(self, datum: Datum, chart: Chart, limits: OwnShipLimits, store: TrackStore,
                 ownship_timeout_s: float = 5.0, default_goal_radius_m: float = 3.0):
        self.datum = datum
        self.chart = chart
        self.limits = limits
        self.store = store
        self.ownship_timeout_s = ownship_timeout_s
        self.default_goal_radius_m = default_goal_radius_m
        self._lock = threading.Lock()
        self._own: OwnShipState | None = None
        self._route: Route | None = None
        self.goal_version = 0
        self.goal_reached = False
        self.hold_reason: str | None = None    # an operator's HOLD: no snapshot (no plan) until resumed

    # ------------------------------------------------------------------ own ship
    def set_ownship(self, own: OwnShipState) -> bool:
        """Keep-latest; an older stamp than held is ignored (returns False)."""
        with self._lock:
            if self._own is not None and own.stamp_s < self._own.stamp_s:
                return False
            self._own = own
            return True

    def ownship(self) -> OwnShipState | None:
        with self._lock:
            return self._own

    # ------------------------------------------------------------------ goal
    def check_goal(self, waypoints_enu_m, radius_m: float) -> str | None:
        """Reason a route cannot be accepted, or None."""
        if not waypoints_enu_m:
            return "no waypoints"
        b = self.chart.bounds
        for i, (e, n) in enumerate(waypoints_enu_m):
            if not (math.isfinite(e) and math.isfinite(n)):
                return f"waypoint {i} is not finite"
            if not bool(b.contains(e, n)):
                return f"waypoint {i} ({e:.1f}, {n:.1f}) m is outside the chart bounds"
            if bool(self.chart.is_land(e, n)):
                return f"waypoint {i} ({e:.1f}, {n:.1f}) m is on land"
            if float(self.chart.clearance_at(e, n)) <= 0.0:
                return f"waypoint {i} ({e:.1f}, {n:.1f}) m is in water shallower than the draught"
        if not (radius_m > 0 and math.isfinite(radius_m)):
            return f"radius_m {radius_m!r} must be > 0"
        return None

    def set_route(self, goal_id: str, waypoints_enu_m, radius_m: float | None = None) -> str | None:
        """Replace the goal/route.  Returns the rejection reason, or None if accepted."""
        radius = self.default_goal_radius_m if radius_m is None else float(radius_m)
        wps = tuple((float(e), float(n)) for e, n in waypoints_enu_m)
        why = self.check_goal(wps, radius)
        if why is not None:
            return why
        with self._lock:
            self._route = Route(goal_id, wps, radius)
            self.goal_version += 1
            self.goal_reached = False
        return None

    def clear_route(self) -> None:
        with self._lock:
            self._route = None
            self.goal_version += 1
            self.goal_reached = False

    def route(self) -> Route | None:
        with self._lock:
            return self._route

    def set_hold(self, reason: str | None) -> None:
        """An operator's HOLD (``reason``) or RESUME (None); a plan in flight is discarded (goal changed)."""
        with self._lock:
            self.hold_reason = reason
            self.goal_version += 1

    def advance(self, east_m: float, north_m: float) -> str | None:
        """Move along the route when the own ship is inside the current waypoint's radius.
        Returns "next", "reached" or None."""
        with self._lock:
            r = self._route
            if r is None or self.goal_reached:
                return None
            e, n = r.current
            if math.hypot(east_m - e, north_m - n) > r.radius_m:
                return None
            if r.is_last:
                self.goal_reached = True
                return "reached"
            self._route = replace(r, index=r.index + 1)
            self.goal_version += 1
            return "next"

    # ------------------------------------------------------------------ snapshot
    def snapshot(self, now_s: float) -> tuple[WorldSnapshot, int, Route]:
        """(snapshot at now_s, goal version, route).  Raises NotReady."""
        with self._lock:
            own, route, gv, reached = self._own, self._route, self.goal_version, self.goal_reached
            held = self.hold_reason is not None
        if held:
            raise NotReady("operator_hold")
        if own is None:
            raise NotReady("no_ownship")
        age = now_s - own.stamp_s
        if age > self.ownship_timeout_s:
            raise NotReady("ownship_stale")
        if route is None:
            raise NotReady("no_goal")
        if reached:
            raise NotReady("goal_reached")
        dt = min(max(age, 0.0), MAX_OWNSHIP_PROJECTION_S)
        ve, vn = own.velocity_mps
        own_now = replace(own, east_m=own.east_m + ve * dt, north_m=own.north_m + vn * dt, stamp_s=now_s)
        e, n = route.current
        # the planner and the risk map get the targets that can matter within the planning
        # horizon, not every vessel the receiver hears (TrackStore.relevant_targets)
        snap = WorldSnapshot(now_s, self.datum, self.chart, self.limits, own_now, Goal(e, n, route.radius_m),
                             self.store.relevant_targets(own_now, now_s, self.chart.bounds,
                                                         self.limits.max_speed_mps))
        return snap, gv, route
