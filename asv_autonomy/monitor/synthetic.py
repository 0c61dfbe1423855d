"""Plausible v1 node outputs without a node: for monitor tests, plots and demos.

:class:`SyntheticVessel` sails a fixed route through a scenario and produces, for
any time ``t_s`` since its start, the wire messages a node and its sensors would
publish then: own-ship state, the scenario's targets as AIS (or radar) tracks, a
plan (a new plan id every ``replan_period_s``), a risk map and a status.  The
risk map is a cheap stand-in (grounding from chart clearance, collision around
each target's track) - good enough to look at, not a risk model.
"""

from __future__ import annotations

import math

import numpy as np

from asv_autonomy.interfaces import keys, wire

# a route south of Holmen, between the islands, for the shipped harbour scene: its plans keep the
# scene's land clearance (the monitor's own safety check passes them)
HARBOUR_ROUTE_ENU_M = ((30.0, 40.0), (50.0, 42.0), (88.0, 46.0), (102.0, 75.0), (110.0, 100.0))


def _chaikin(pts: np.ndarray, rounds: int = 4) -> np.ndarray:
    for _ in range(rounds):
        q = 0.75 * pts[:-1] + 0.25 * pts[1:]
        r = 0.25 * pts[:-1] + 0.75 * pts[1:]
        mid = np.empty((2 * len(q), 2))
        mid[0::2], mid[1::2] = q, r
        pts = np.vstack([pts[:1], mid, pts[-1:]])
    return pts


class SyntheticVessel:
    def __init__(self, scenario, vessel_id: str = "asv1", *, route_enu_m=None, t0_utc_s: float = 1.7e9,
                 speed_mps: float = 2.0, replan_period_s: float = 10.0, radar_targets: bool = False,
                 risk_resolution_m: float = 5.0):
        self.sc = scenario
        self.vessel_id = vessel_id
        self.t0_utc_s = float(t0_utc_s)
        self.speed_mps = float(speed_mps)
        self.replan_period_s = float(replan_period_s)
        self.radar_targets = radar_targets
        self.risk_resolution_m = float(risk_resolution_m)
        route = np.asarray(route_enu_m or HARBOUR_ROUTE_ENU_M, dtype=float)
        self.route = route
        self.path = _chaikin(route)
        seg = np.hypot(*np.diff(self.path, axis=0).T)
        self.s = np.r_[0.0, np.cumsum(seg)]

    # ---------------------------------------------------------------- geometry
    def ownship_enu(self, t_s: float) -> tuple[float, float, float]:
        """(east, north, heading_rad) along the route at time t_s (stops at the end)."""
        s = min(max(t_s, 0.0) * self.speed_mps, self.s[-1])
        e = float(np.interp(s, self.s, self.path[:, 0]))
        n = float(np.interp(s, self.s, self.path[:, 1]))
        i = int(np.clip(np.searchsorted(self.s, s, side="right") - 1, 0, len(self.path) - 2))
        d = self.path[i + 1] - self.path[i]
        return e, n, float(math.atan2(d[0], d[1]) % (2 * math.pi))

    def target_enu(self, spec, t_s: float) -> tuple[float, float]:
        e, n = spec.state_at(t_s).position_at(t_s)
        return float(e), float(n)

    # ---------------------------------------------------------------- messages
    def _stamp(self, t_s: float) -> float:
        return self.t0_utc_s + t_s

    def ownship(self, t_s: float) -> wire.OwnShipStateMsg:
        e, n, hd = self.ownship_enu(t_s)
        lat, lon = self.sc.datum.to_wgs84(e, n)
        moving = t_s * self.speed_mps < self.s[-1]
        return wire.OwnShipStateMsg(self.vessel_id, self._stamp(t_s), lat, lon, math.degrees(hd),
                                    self.speed_mps if moving else 0.0, source="sim")

    def targets(self, t_s: float) -> list:
        out = []
        for k, spec in enumerate(self.sc.targets):
            e, n = self.target_enu(spec, t_s)
            lat, lon = self.sc.datum.to_wgs84(e, n)
            course = math.degrees(spec.course_rad) % 360.0
            if self.radar_targets or spec.mmsi is None:
                out.append(wire.RadarTrackMsg(self.vessel_id, self._stamp(t_s), f"r{k + 1}", lat, lon, course,
                                              spec.speed_mps, length_m=spec.length_m, beam_m=spec.beam_m))
            else:
                out.append(wire.AisTrackMsg(self.vessel_id, self._stamp(t_s), spec.mmsi, lat, lon, course,
                                            spec.speed_mps, heading_deg=course, length_m=spec.length_m,
                                            beam_m=spec.beam_m, name=spec.track_id.upper()))
        return out

    def plan_index(self, t_s: float) -> int:
        return int(max(t_s, 0.0) // self.replan_period_s)

    def plan(self, t_s: float) -> wire.PlanMsg:
        k = self.plan_index(t_s)
        tp = k * self.replan_period_s
        e0, n0, _ = self.ownship_enu(tp)
        s0 = min(tp * self.speed_mps, self.s[-1])
        keep = self.s > s0
        pts = np.vstack([[e0, n0], self.path[keep]])
        # each replan bends a little differently, so the previous plan is visible
        bend = 2.0 * math.sin(k)
        w = np.sin(np.linspace(0, math.pi, len(pts)))
        pts = pts + np.column_stack([bend * w, -bend * w])
        seg = np.hypot(*np.diff(pts, axis=0).T)
        s = np.r_[0.0, np.cumsum(seg)]
        hd = np.degrees(np.arctan2(np.diff(pts[:, 0]), np.diff(pts[:, 1]))) % 360.0
        hd = np.r_[hd, hd[-1:]] if len(hd) else np.zeros(len(pts))
        lat, lon = self.sc.datum.to_wgs84(pts[:, 0], pts[:, 1])
        t = self._stamp(tp) + s / self.speed_mps
        hz = self._hazard_at(pts[:, 0], pts[:, 1], tp + s / self.speed_mps)
        ds = np.diff(s)
        b = float(np.sum(0.5 * (hz[1:] + hz[:-1]) * ds))
        d = float(s[-1])
        wlat, wlon = self.sc.datum.to_wgs84(self.route[:, 0], self.route[:, 1])
        traj = wire.TrajectoryMsg(list(map(float, t)), list(map(float, lat)), list(map(float, lon)),
                                  list(map(float, hd)), [self.speed_mps] * len(pts), [0.0] * len(pts),
                                  list(map(float, s)))
        return wire.PlanMsg(self.vessel_id, self._stamp(tp) + 0.1, f"plan-{k:04d}", "initial",
                            "period" if k else "goal", self._stamp(tp), 0.5, 10.0,
                            tuple(wire.Waypoint(float(a), float(o)) for a, o in zip(wlat, wlon)),
                            traj, list(map(float, hz)), d, b, 0.5 * d + 0.5 * 10.0 * b,
                            float(np.mean(hz)), float(np.max(hz)), float(min(np.max(hz), 1.0)), 0.01,
                            4.0, 20.0 if self.sc.targets else None, 0.045, 1500, "bspline")

    def _p_collision(self, e, n, t_s):
        p = np.zeros(np.shape(e))
        for spec in self.sc.targets:
            te, tn = spec.state_at(0.0).position_at(t_s)
            p = np.maximum(p, 0.45 * np.exp(-((e - te) ** 2 + (n - tn) ** 2) / (2 * 12.0 ** 2)))
        return p

    def _p_grounding(self, e, n):
        clear = self.sc.chart.clearance_at(e, n)
        return 0.5 * np.exp(-np.asarray(clear) / 1.2)

    def _hazard_at(self, e, n, t_s):
        return self._p_collision(e, n, t_s) + 0.05 * self._p_grounding(e, n)

    def risk_map(self, t_s: float) -> wire.RiskMapMsg:
        b = self.sc.chart.bounds
        r = self.risk_resolution_m
        east = np.arange(b.east_min_m + r / 2, b.east_max_m, r)
        north = np.arange(b.north_min_m + r / 2, b.north_max_m, r)
        ee, nn = np.meshgrid(east, north)
        own_e, own_n, _ = self.ownship_enu(t_s)
        arrival = t_s + np.hypot(ee - own_e, nn - own_n) / self.speed_mps
        pc = np.clip(self._p_collision(ee, nn, arrival), 0, 1)
        pg = np.clip(self._p_grounding(ee, nn), 0, 1)
        lat0, lon0 = self.sc.datum.to_wgs84(east[0], north[0])
        lat1, lon1 = self.sc.datum.to_wgs84(east[-1], north[-1])
        return wire.RiskMapMsg(self.vessel_id, self._stamp(t_s), self._stamp(t_s),
                               wire.Waypoint(self.sc.datum.lat_deg, self.sc.datum.lon_deg),
                               float(east[0]), float(north[0]), r, len(east), len(north),
                               {"lat_min_deg": lat0, "lat_max_deg": lat1, "lon_min_deg": lon0, "lon_max_deg": lon1},
                               np.round(pc, 6).tolist(), np.round(pg, 6).tolist())

    def status(self, t_s: float, state: str = "tracking", alarm: bool = False, reason: str = "plan served",
               uptime_s: float | None = None) -> wire.StatusMsg:
        k = self.plan_index(t_s)
        return wire.StatusMsg(self.vessel_id, self._stamp(t_s), state, alarm, reason,
                              t_s if uptime_s is None else uptime_s,
                              None if alarm else f"plan-{k:04d}", None if alarm else t_s - k * self.replan_period_s,
                              "initial", {"ownship": int(t_s * 10), "ais": int(t_s)}, {"stamp_past": 2},
                              {"goal": 1, "period": k}, {"runs": k + 1, "failures": 0, "discarded": 0,
                                                         "last_time_s": 0.045, "mean_time_s": 0.05,
                                                         "max_time_s": 0.09, "last_error": None},
                              {"ais": len(self.sc.targets), "radar": 0, "fused": len(self.sc.targets)},
                              {"link": "up", "mode": "HOLD" if alarm else "AUTO", "armed": True,
                               "holding": alarm, "hold_reason": reason if alarm else None,
                               "mission_state": "ACTIVE", "mission_seq": 2, "mission_total": 6,
                               "plan_id": None if alarm else f"plan-{k:04d}", "uploads": k + 1,
                               "join_slow": 0, "join_holds": 0, "last_join": None, "last_error": None})

    def samples(self, t_s: float, *, plan: bool = True, risk: bool = True, status: bool = True):
        """[(key, payload, encoding)] a node + sensors would publish at t_s."""
        vid = self.vessel_id
        out = [(keys.ownship_state(vid), self.ownship(t_s))]
        for m in self.targets(t_s):
            key = keys.ais_track(vid, m.mmsi) if isinstance(m, wire.AisTrackMsg) else keys.radar_track(vid, m.track_id)
            out.append((key, m))
        if plan:
            out.append((keys.plan(vid), self.plan(t_s)))
        if risk:
            out.append((keys.risk_map(vid), self.risk_map(t_s)))
        if status:
            out.append((keys.status(vid), self.status(t_s)))
        return [(k, wire.encode(m), wire.zenoh_encoding(m.schema)) for k, m in out]
