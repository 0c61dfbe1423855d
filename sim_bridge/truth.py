"""Ground-truth outcome of a simulated run (pure): what the demo report shows.

Updated at the simulator's physics rate with the true own-ship and target
positions: arrival, time, path length, minimum distance to each target (hull
centre to hull centre, and the margin left after both hull radii), minimum
distance to land and to non-navigable water, closest point of approach per
encounter, and collisions (hulls overlapping) and groundings.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field


@dataclass
class Encounter:
    target: str
    start_s: float
    cpa_m: float = math.inf
    cpa_time_s: float = math.nan
    end_s: float | None = None


@dataclass
class TruthRecorder:
    chart: object
    goal_enu_m: tuple[float, float]
    goal_radius_m: float
    own_radius_m: float
    safety_radius_m: float
    encounter_range_m: float = 40.0
    stop_speed_mps: float = 0.3           # slower than this ...
    stop_min_s: float = 2.0               # ... for this long, once under way and before arriving: a stop
    under_way_mps: float = 1.0            # under way from the first time this fast (not a drift before departure)
    start_s: float | None = None
    path_length_m: float = 0.0
    arrival_s: float | None = None
    min_land_m: float = math.inf
    min_clearance_m: float = math.inf
    min_target_m: dict = field(default_factory=dict)
    min_margin_m: dict = field(default_factory=dict)
    collisions: int = 0
    groundings: int = 0
    encounters: list = field(default_factory=list)
    samples: int = 0
    _last: tuple[float, float] | None = None
    _in_collision: dict = field(default_factory=dict)
    _grounded: bool = False
    _open: dict = field(default_factory=dict)
    stops: list = field(default_factory=list)       # [start_s, duration_s] of each stop
    _last_t: float | None = None
    _under_way: bool = False
    _slow_since: float | None = None
    _speed_ref: tuple | None = None

    def update(self, t_s: float, east_m: float, north_m: float, targets) -> None:
        """``targets``: iterable of objects with track_id, east_m, north_m, radius_m."""
        if self.start_s is None:
            self.start_s = t_s
        if self._last is not None:
            self.path_length_m += math.hypot(east_m - self._last[0], north_m - self._last[1])
        self._last = (east_m, north_m)
        self._last_t = t_s
        # speed over half a second at least: a position that updates slower than we sample is no stop
        ref = self._speed_ref
        if ref is None:
            self._speed_ref = (t_s, east_m, north_m)
        elif t_s - ref[0] >= 0.5:
            self._watch_stops(ref[0], math.hypot(east_m - ref[1], north_m - ref[2]) / (t_s - ref[0]))
            self._speed_ref = (t_s, east_m, north_m)
        self.samples += 1
        land = float(self.chart.shore_distance_at(east_m, north_m))
        clear = float(self.chart.clearance_at(east_m, north_m))
        self.min_land_m = min(self.min_land_m, land)
        self.min_clearance_m = min(self.min_clearance_m, clear)
        grounded = clear <= 0.0
        if grounded and not self._grounded:
            self.groundings += 1
        self._grounded = grounded
        if self.arrival_s is None and math.hypot(east_m - self.goal_enu_m[0], north_m - self.goal_enu_m[1]) <= self.goal_radius_m:
            self.arrival_s = t_s
        for tg in targets:
            d = math.hypot(tg.east_m - east_m, tg.north_m - north_m)
            tid = tg.track_id
            self.min_target_m[tid] = min(self.min_target_m.get(tid, math.inf), d)
            margin = d - tg.radius_m - self.own_radius_m
            self.min_margin_m[tid] = min(self.min_margin_m.get(tid, math.inf), margin)
            hit = margin <= 0.0
            if hit and not self._in_collision.get(tid, False):
                self.collisions += 1
            self._in_collision[tid] = hit
            enc = self._open.get(tid)
            if d <= self.encounter_range_m:
                if enc is None:
                    enc = Encounter(tid, t_s)
                    self._open[tid] = enc
                    self.encounters.append(enc)
                if d < enc.cpa_m:
                    enc.cpa_m, enc.cpa_time_s = d, t_s
            elif enc is not None:
                enc.end_s = t_s
                del self._open[tid]

    def _watch_stops(self, t_s: float, speed_mps: float) -> None:
        """``speed_mps``: the boat's speed over a window that began at ``t_s``."""
        if self.arrival_s is not None:
            return
        if speed_mps >= self.stop_speed_mps:
            if self._slow_since is not None and self._under_way and t_s - self._slow_since >= self.stop_min_s:
                self.stops.append([round(self._slow_since - (self.start_s or 0.0), 2), round(t_s - self._slow_since, 2)])
            self._slow_since = None
            self._under_way = self._under_way or speed_mps >= self.under_way_mps
        elif self._slow_since is None:
            self._slow_since = t_s

    def _open_stop(self) -> list:
        """A stop still going on when the run ended short of the goal."""
        if self.arrival_s is None and self._under_way and self._slow_since is not None and self._last_t is not None:
            return [[round(self._slow_since - (self.start_s or 0.0), 2), round(self._last_t - self._slow_since, 2)]]
        return []

    def report(self) -> dict:
        fin = lambda x: None if x is None or not math.isfinite(x) else round(float(x), 3)
        return {
            "arrived": self.arrival_s is not None,
            "arrival_time_s": fin(self.arrival_s - self.start_s) if self.arrival_s is not None and self.start_s is not None else None,
            "path_length_m": fin(self.path_length_m),
            "min_distance_land_m": fin(self.min_land_m),
            "min_clearance_m": fin(self.min_clearance_m),
            "min_distance_target_m": {k: fin(v) for k, v in self.min_target_m.items()},
            "min_hull_margin_m": {k: fin(v) for k, v in self.min_margin_m.items()},
            "encounters": [{"target": e.target, "cpa_m": fin(e.cpa_m),
                            "cpa_time_s": fin(e.cpa_time_s - (self.start_s or 0.0))} for e in self.encounters],
            "stops": [list(x) for x in self.stops] + self._open_stop(),
            "collisions": self.collisions,
            "groundings": self.groundings,
            "safety_radius_m": self.safety_radius_m,
            "samples": self.samples,
        }
