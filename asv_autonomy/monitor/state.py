"""What the monitor knows: keep-latest per-vessel state built only from wire messages.

:class:`MonitorState` takes raw Zenoh samples (key, payload, encoding, kind) and
liveliness changes, decodes them with the public decoders of the wire contract
(``asv_autonomy.interfaces.wire``), and keeps the newest of each thing per vessel:
own-ship state (plus a bounded trail), AIS/radar targets, the plan (and the one
before it), the risk map, the status, goal requests and the set of live
processes.  It turns them into JSON *parts* for the browser, each with its own
revision so the server sends a part again only when it changed:

* ``chart``          - land and depth areas from the scenario (the wire has no chart message)
* ``live``           - every vessel's own ship, trail, targets (with CPA), status, liveliness
* ``plan/{vessel}``  - current and previous plan, in metres
* ``risk/{vessel}``  - the risk map, quantised to bytes (log scale), base64

Everything sent to the browser is in metres in one local ENU frame (the *view
datum*): the scenario datum if given, else the first risk map's datum, else the
first own-ship position.  Raw WGS84 is kept, so the view datum can still change
(provisional -> risk map) without distorting anything.

The clock (UTC seconds) is injected so a replay can run on recorded time.
"""

from __future__ import annotations

import base64
import json
import logging
import math
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from asv_autonomy.geo import Datum
from asv_autonomy.interfaces import wire
from asv_autonomy.world.tracks import cpa

log = logging.getLogger(__name__)

PREFIX = "asv/@v1/"

# Risk rasters go to the browser as one byte per cell on a log10 scale:
# 0 = below RISK_LOG_MIN (drawn transparent), 1..255 = log10(p) in [RISK_LOG_MIN, 0].
RISK_LOG_MIN = -4.0

AIS_TIMEOUT_S = 60.0          # as the node's default ingest expiry: a target not heard is gone
RADAR_TIMEOUT_S = 10.0
STATUS_STALE_S = 5.0          # the node publishes status every 1 s by default
TRAIL_STEP_M = 0.5            # trail points closer than this are not worth drawing
MAX_PLAN_POINTS = 800         # decimate long trajectories for the browser


def quantise_log(p: np.ndarray) -> np.ndarray:
    """Probabilities (or hazard) -> uint8 codes on the log scale described above."""
    a = np.asarray(p, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        lg = np.log10(np.where(a > 0, a, 1e-300))
    code = 1.0 + np.round(254.0 * (lg - RISK_LOG_MIN) / -RISK_LOG_MIN)
    code = np.clip(code, 1, 255)
    code = np.where(a >= 10 ** RISK_LOG_MIN, code, 0)
    return code.astype(np.uint8)


def dequantise_log(code: np.ndarray) -> np.ndarray:
    """Inverse of :func:`quantise_log` (cell value at the code's bin; 0 for code 0)."""
    c = np.asarray(code, dtype=float)
    return np.where(c > 0, 10 ** (RISK_LOG_MIN + (c - 1.0) / 254.0 * -RISK_LOG_MIN), 0.0)


def parse_key(key: str) -> tuple[str, str] | None:
    """``asv/@v1/{vessel}/{rest}`` -> (vessel, rest); None for anything else."""
    if not key.startswith(PREFIX):
        return None
    parts = key[len(PREFIX):].split("/", 1)
    if len(parts) != 2 or not parts[0] or not parts[1]:
        return None
    return parts[0], parts[1]


def _r(x: float, nd: int = 2) -> float | None:
    if x is None or not math.isfinite(x):
        return None
    return round(float(x), nd)


def chart_view(scenario) -> dict:
    """Land / depth polygons of a scenario, in its local frame (metres), for drawing."""
    ch = scenario.chart
    b = ch.bounds
    return {
        "datum": {"lat_deg": scenario.datum.lat_deg, "lon_deg": scenario.datum.lon_deg},
        "name": scenario.name,
        "bounds": {"east_min_m": b.east_min_m, "east_max_m": b.east_max_m,
                   "north_min_m": b.north_min_m, "north_max_m": b.north_max_m},
        "draught_m": ch.draught_m,
        "default_depth_m": ch.default_depth_m,
        # A chart from ENC / coastline files: outlines traced from its rasters, not named areas;
        # the files (cell, edition, update) are shown instead of labels.
        "sources": list(ch.sources),
        "labels": not ch.sources,
        "land": [{"name": p.name, "polygon": [list(v) for v in p.vertices_enu_m]} for p in ch.land_polygons],
        "depth": [{"name": a.name, "depth_m": a.depth_m, "shallow": a.depth_m < ch.draught_m,
                   "polygon": [list(v) for v in a.vertices_enu_m]} for a in ch.depth_areas],
        "goal": {"east_m": scenario.goal.east_m, "north_m": scenario.goal.north_m,
                 "radius_m": scenario.goal.radius_m},
        "ownship": {"length_m": scenario.limits.length_m, "beam_m": scenario.limits.beam_m,
                    "safety_radius_m": scenario.limits.safety_radius_m},
    }


@dataclass
class _Target:
    kind: str                 # "ais" | "radar"
    msg: Any
    received_s: float


@dataclass
class _Vessel:
    vessel_id: str
    ownship: wire.OwnShipStateMsg | None = None
    ownship_received_s: float = 0.0
    trail: deque = field(default_factory=lambda: deque(maxlen=2000))    # (lat, lon)
    targets: dict = field(default_factory=dict)                          # "ais/123" -> _Target
    plan: wire.PlanMsg | None = None
    plan_received_s: float = 0.0
    previous_plan: wire.PlanMsg | None = None
    plans_seen: int = 0
    risk: wire.RiskMapMsg | None = None
    risk_received_s: float = 0.0
    status: wire.StatusMsg | None = None
    status_received_s: float = 0.0
    goal: wire.GoalRequestMsg | None = None
    goal_reply: wire.GoalReplyMsg | None = None
    processes: set = field(default_factory=set)
    node_seen: bool = False                 # a node token was ever seen (offline vs not yet started)
    node_restarts: int = 0
    rejected: dict = field(default_factory=dict)   # reason -> count, decoded here in the monitor
    received: dict = field(default_factory=dict)   # topic -> count


class MonitorState:
    """Thread-safe keep-latest store.  One writer (the ingest worker or a replayer),
    many readers (HTTP handlers), who get prebuilt JSON strings."""

    def __init__(self, *, scenario=None, datum: Datum | None = None, vessel_ids: list[str] | None = None,
                 clock: Callable[[], float] = time.time, prediction_horizon_s: float = 60.0,
                 cpa_horizon_s: float = 600.0, trail_points: int = 2000):
        self._clock = clock
        self._lock = threading.Lock()
        self._cond = threading.Condition(self._lock)
        self._vessels: dict[str, _Vessel] = {}
        self._filter = set(vessel_ids) if vessel_ids else None
        self._trail_points = int(trail_points)
        self.prediction_horizon_s = float(prediction_horizon_s)
        self.cpa_horizon_s = float(cpa_horizon_s)
        self._chart = chart_view(scenario) if scenario is not None else None
        self._scene = scenario              # its chart and limits: the plan's safety check here
        if scenario is not None:
            datum = scenario.datum
        self._datum = datum
        self._datum_fixed = datum is not None
        self.revision = 0
        # part name -> revision at which it last changed; built JSON cached per part
        self._part_rev: dict[str, int] = {"chart": 1, "live": 1}
        self._cache: dict[str, tuple[int, str]] = {}
        self._live_built_s = -math.inf
        for vid in vessel_ids or ():
            self._vessel(vid)

    # ------------------------------------------------------------------ ingest
    def _vessel(self, vid: str) -> _Vessel:
        v = self._vessels.get(vid)
        if v is None:
            v = self._vessels[vid] = _Vessel(vid, trail=deque(maxlen=self._trail_points))
        return v

    def _bump(self, *parts: str) -> None:
        self.revision += 1
        for p in parts:
            self._part_rev[p] = self.revision
        self._cond.notify_all()

    def _reject(self, v: _Vessel, reason: str, key: str, detail: str) -> None:
        v.rejected[reason] = v.rejected.get(reason, 0) + 1
        log.debug("monitor rejected %s (%s): %s", key, reason, detail)

    def ingest(self, key: str, payload: bytes | None, encoding: str | None = None, kind: str = "put") -> None:
        """One Zenoh sample (``kind`` = "put" or "delete").  Never raises on bad input."""
        parsed = parse_key(str(key))
        if parsed is None:
            return
        vid, rest = parsed
        if self._filter is not None and vid not in self._filter:
            return
        now = self._clock()
        with self._lock:
            v = self._vessel(vid)
            try:
                changed = self._apply(v, vid, rest, payload, kind, now)
            except wire.WireError as exc:
                self._reject(v, exc.reason, key, exc.detail)
                changed = ("live",)
            except Exception:   # a monitor must survive anything a network can send
                log.exception("monitor failed on %s", key)
                self._reject(v, "internal", key, "exception")
                changed = ("live",)
            if changed:
                self._bump(*changed)

    def _apply(self, v: _Vessel, vid: str, rest: str, payload, kind: str, now: float):
        topic = rest.split("/", 2)
        if rest.startswith("tracks/") and len(topic) == 3 and topic[1] in ("ais", "radar"):
            tkey = f"{topic[1]}/{topic[2]}"
            if kind == "delete":
                return ("live",) if v.targets.pop(tkey, None) else ()
            dec = wire.decode_ais_track if topic[1] == "ais" else wire.decode_radar_track
            msg = dec(payload, vessel_id=vid)
            v.targets[tkey] = _Target(topic[1], msg, now)
            self._count(v, topic[1])
            return ("live",)
        if kind == "delete":
            return ()
        if rest == "ownship/state":
            msg = wire.decode_ownship_state(payload, vessel_id=vid)
            v.ownship, v.ownship_received_s = msg, now
            self._add_trail(v, msg)
            self._count(v, "ownship")
            if self._datum is None:
                self._datum = Datum(msg.lat_deg, msg.lon_deg)   # provisional until a risk map or chart
                return ("live", "chart", *self._all_vessel_parts())
            return ("live",)
        if rest == "plan" or rest == "plan/current":
            msg = wire.decode_plan(payload)
            self._check_vessel(msg, vid)
            self._count(v, "plan")
            if v.plan is not None and v.plan.plan_id == msg.plan_id:
                return ()       # e.g. the plan/current query answered with the plan we have
            v.previous_plan, v.plan, v.plan_received_s = v.plan, msg, now
            v.plans_seen += 1
            return ("live", f"plan/{vid}")
        if rest == "risk/map":
            msg = wire.decode_risk_map(payload)
            self._check_vessel(msg, vid)
            self._check_risk_shape(msg)
            v.risk, v.risk_received_s = msg, now
            self._count(v, "risk")
            if not self._datum_fixed:
                self._datum = Datum(msg.datum.lat_deg, msg.datum.lon_deg)
                self._datum_fixed = True
                return ("live", "chart", *self._all_vessel_parts())
            return ("live", f"risk/{vid}")
        if rest == "status":
            msg = wire.decode_status(payload)
            self._check_vessel(msg, vid)
            v.status, v.status_received_s = msg, now
            self._count(v, "status")
            return ("live",)
        if rest == "goal/set":
            msg = wire.decode_goal_request(payload, vessel_id=vid)
            v.goal = msg
            self._count(v, "goal")
            return ("live",)
        if rest == "goal/reply":
            v.goal_reply = wire.decode_goal_reply(payload)
            return ("live",)
        return ()    # ais/nmea and anything newer than v1: not shown

    @staticmethod
    def _check_vessel(msg, vid: str) -> None:
        if msg.vessel_id != vid:
            raise wire.WireError("vessel_mismatch", f"message for {msg.vessel_id!r} on the key of {vid!r}")

    @staticmethod
    def _check_risk_shape(msg: wire.RiskMapMsg) -> None:
        for name in ("p_collision", "p_grounding"):
            rows = getattr(msg, name)
            if len(rows) != msg.ny or any(len(r) != msg.nx for r in rows):
                raise wire.WireError("out_of_range", f"{name} is not {msg.ny} x {msg.nx}")

    def _all_vessel_parts(self) -> list[str]:
        return [f"{p}/{vid}" for vid in self._vessels for p in ("plan", "risk")]

    @staticmethod
    def _count(v: _Vessel, what: str) -> None:
        v.received[what] = v.received.get(what, 0) + 1

    @staticmethod
    def _add_trail(v: _Vessel, msg) -> None:
        if v.trail:
            lat, lon = v.trail[-1]
            # equirectangular distance: exact enough to thin a trail at half a metre
            dn = math.radians(msg.lat_deg - lat) * 6.371e6
            de = math.radians(msg.lon_deg - lon) * 6.371e6 * math.cos(math.radians(lat))
            if math.hypot(de, dn) < TRAIL_STEP_M:
                return
        v.trail.append((msg.lat_deg, msg.lon_deg))

    def liveliness(self, key: str, alive: bool) -> None:
        """A liveliness token ``asv/@v1/{vessel}/alive/{process}`` appeared or went away."""
        parsed = parse_key(str(key))
        if parsed is None or not parsed[1].startswith("alive/"):
            return
        vid, rest = parsed
        if self._filter is not None and vid not in self._filter:
            return
        process = rest[len("alive/"):]
        with self._lock:
            v = self._vessel(vid)
            if alive:
                if process == "node" and "node" not in v.processes and v.node_seen:
                    v.node_restarts += 1
                v.processes.add(process)
                if process == "node":
                    v.node_seen = True
            else:
                v.processes.discard(process)
            self._bump("live")

    # ------------------------------------------------------------------ output
    def wait(self, revision: int, timeout_s: float) -> int:
        """Block until the state revision differs from ``revision`` (or timeout)."""
        with self._cond:
            self._cond.wait_for(lambda: self.revision != revision, timeout=timeout_s)
            return self.revision

    def notify(self) -> None:
        with self._cond:
            self._cond.notify_all()

    @property
    def datum(self) -> Datum | None:
        return self._datum

    def vessel_ids(self) -> list[str]:
        with self._lock:
            return sorted(self._vessels)

    def parts(self, live_max_age_s: float = 1.0) -> dict[str, tuple[int, str]]:
        """name -> (revision, JSON).  ``live`` is rebuilt at least every ``live_max_age_s``
        because ages and staleness change with time alone."""
        now = self._clock()
        with self._lock:
            if now - self._live_built_s >= live_max_age_s:
                self.revision += 1
                self._part_rev["live"] = self.revision
            out = {}
            for vid in self._vessels:
                for p in ("plan", "risk"):
                    self._part_rev.setdefault(f"{p}/{vid}", 1)
            for name, rev in self._part_rev.items():
                hit = self._cache.get(name)
                if hit is None or hit[0] != rev:
                    hit = (rev, json.dumps(self._build(name, now), separators=(",", ":"), allow_nan=False))
                    self._cache[name] = hit
                    if name == "live":
                        self._live_built_s = now
                out[name] = hit
            return out

    def snapshot(self) -> dict:
        """Every part decoded into one dict (for /api/state, tests and plots)."""
        return {name: json.loads(js) for name, (_, js) in self.parts().items()}

    def _build(self, name: str, now: float) -> Any:
        if name == "chart":
            return self._build_chart()
        if name == "live":
            return self._build_live(now)
        kind, vid = name.split("/", 1)
        v = self._vessels[vid]
        return self._build_plan(v) if kind == "plan" else self._build_risk(v)

    def _enu(self, lat, lon):
        if self._datum is None:
            return None
        return self._datum.to_enu(lat, lon)

    def _build_chart(self) -> dict:
        d = self._datum
        return {"chart": self._chart,
                "datum": None if d is None else {"lat_deg": d.lat_deg, "lon_deg": d.lon_deg},
                "datum_source": "scenario" if self._chart else ("risk_map" if self._datum_fixed else
                                                                ("ownship" if d else None))}

    def _build_live(self, now: float) -> dict:
        vessels = {}
        for vid, v in self._vessels.items():
            # drop expired targets here: expiry depends on time passing, not on a message
            for tkey in [k for k, t in v.targets.items()
                         if now - t.received_s > (AIS_TIMEOUT_S if t.kind == "ais" else RADAR_TIMEOUT_S)]:
                del v.targets[tkey]
            vessels[vid] = self._vessel_live(v, now)
        return {"now_utc_s": now, "vessels": vessels, "prediction_horizon_s": self.prediction_horizon_s}

    def _vessel_live(self, v: _Vessel, now: float) -> dict:
        own = None
        own_v = (0.0, 0.0)
        own_en = None
        if v.ownship is not None and self._datum is not None:
            m = v.ownship
            e, n = self._enu(m.lat_deg, m.lon_deg)
            course = math.radians(m.course_deg if m.course_deg is not None else m.heading_deg)
            own_v = (m.speed_mps * math.sin(course), m.speed_mps * math.cos(course))
            own_en = (e, n)
            own = {"east_m": _r(e), "north_m": _r(n), "heading_rad": _r(math.radians(m.heading_deg), 4),
                   "course_rad": _r(course, 4), "speed_mps": _r(m.speed_mps),
                   "stamp_utc_s": m.stamp_utc_s, "age_s": _r(now - v.ownship_received_s, 1),
                   "source": m.source}
        trail = []
        if v.trail and self._datum is not None:
            lat, lon = zip(*v.trail)
            te, tn = self._datum.to_enu(np.array(lat), np.array(lon))
            trail = [[_r(a, 1), _r(b, 1)] for a, b in zip(np.atleast_1d(te), np.atleast_1d(tn))]
        targets = []
        for tkey, t in sorted(v.targets.items()):
            if self._datum is None:
                break
            targets.append(self._target_view(tkey, t, now, own_en, own_v))
        st = v.status
        status = None
        if st is not None:
            status = {"state": st.state, "alarm": st.alarm, "reason": st.reason, "uptime_s": st.uptime_s,
                      "plan_id": st.plan_id, "plan_age_s": st.plan_age_s, "goal_id": st.goal_id,
                      "received": st.received, "rejected": st.rejected, "replans": st.replans,
                      "replan_count": int(sum(st.replans.values())), "planner": st.planner,
                      "tracks": st.tracks, "vehicle": st.vehicle, "stamp_utc_s": st.stamp_utc_s,
                      "age_s": _r(now - v.status_received_s, 1)}
        goal = None
        if v.goal is not None and self._datum is not None:
            g = v.goal
            pts = [list(map(_r, self._enu(w.lat_deg, w.lon_deg))) for w in g.waypoints]
            goal = {"goal_id": g.goal_id, "action": g.action, "radius_m": g.radius_m, "waypoints": pts,
                    "accepted": None if v.goal_reply is None or v.goal_reply.goal_id != g.goal_id
                    else v.goal_reply.accepted}
        online = "node" in v.processes
        banner = self._banner(v, online, now)
        plan_age = None
        if st is not None and st.plan_age_s is not None:
            plan_age = st.plan_age_s + max(now - v.status_received_s, 0.0)
        return {"vessel_id": v.vessel_id, "online": online, "node_seen": v.node_seen,
                "node_restarts": v.node_restarts, "processes": sorted(v.processes),
                "ownship": own, "trail": trail, "targets": targets, "status": status, "goal": goal,
                "plan_id": v.plan.plan_id if v.plan else None, "plans_seen": v.plans_seen,
                "plan_age_s": _r(plan_age, 1), "risk_age_s": _r(now - v.risk_received_s, 1) if v.risk else None,
                "monitor_rejected": dict(v.rejected), "monitor_received": dict(v.received),
                "banner": banner, "plan_check": self._plan_check(v)}

    def _plan_check(self, v: _Vessel) -> dict | None:
        """The plan as received against the tracks as received, by the independent safety check
        (asv_autonomy.safety), on the data's own clock (the newest own-ship stamp); None without a
        scene (no chart, no safety radius to check with) or without a plan."""
        if v.plan is None or v.ownship is None or self._scene is None or self._datum is None:
            return None
        from asv_autonomy.safety import check_trajectory
        from asv_autonomy.world.tracks import TargetState
        tr = v.plan.trajectory
        if not tr.t_utc_s:
            return None
        e, n = self._datum.to_enu(np.asarray(tr.lat_deg, float), np.asarray(tr.lon_deg, float))
        targets = []
        for key, t in v.targets.items():
            m = t.msg
            te, tn = self._enu(m.lat_deg, m.lon_deg)
            targets.append(TargetState(key, te, tn, m.speed_mps, math.radians(m.course_deg), m.stamp_utc_s,
                                       getattr(m, "length_m", None) or 10.0, getattr(m, "beam_m", None) or 3.0))
        lim = self._scene.limits
        verdict = check_trajectory(np.asarray(tr.t_utc_s, float), np.atleast_1d(e), np.atleast_1d(n),
                                   chart=self._scene.chart, targets=targets, safety_radius_m=lim.safety_radius_m,
                                   land_clearance_m=lim.land_clearance_m,
                                   from_s=max(float(v.ownship.stamp_utc_s), float(tr.t_utc_s[0])))
        return {"valid": verdict.valid, "reason": verdict.reason, "detail": verdict.detail,
                "min_margin_m": _r(verdict.min_margin_m) if math.isfinite(verdict.min_margin_m) else None}

    @staticmethod
    def _banner(v: _Vessel, online: bool, now: float) -> dict | None:
        st = v.status
        if not online and v.node_seen:
            return {"level": "offline", "text": "NODE OFFLINE - liveliness token gone; waiting for it to return"}
        if st is None:
            if not online:
                return {"level": "info", "text": "waiting for the node (no status, no liveliness token)"}
            return {"level": "info", "text": "node online, no status yet"}
        if now - v.status_received_s > STATUS_STALE_S:
            return {"level": "warn", "text": f"status stale ({now - v.status_received_s:.0f} s old)"}
        if st.alarm or st.state == "alarm":
            return {"level": "alarm", "text": f"ALARM - no validated plan, vessel asked to hold: {st.reason}"}
        if st.state == "holding":
            return {"level": "warn", "text": f"HOLDING - {st.reason}"}
        if st.state in ("starting", "waiting", "planning"):
            return {"level": "info", "text": f"{st.state}: {st.reason}"}
        return None

    def _target_view(self, tkey: str, t: _Target, now: float, own_en, own_v) -> dict:
        m = t.msg
        e, n = self._enu(m.lat_deg, m.lon_deg)
        course = math.radians(m.course_deg)
        ve, vn = m.speed_mps * math.sin(course), m.speed_mps * math.cos(course)
        h = self.prediction_horizon_s
        heading = getattr(m, "heading_deg", None)
        out = {"key": tkey, "kind": t.kind,
               "id": str(m.mmsi) if t.kind == "ais" else m.track_id,
               "name": getattr(m, "name", None),
               "east_m": _r(e), "north_m": _r(n), "course_rad": _r(course, 4),
               "heading_rad": _r(math.radians(heading), 4) if heading is not None else _r(course, 4),
               "speed_mps": _r(m.speed_mps), "ve_mps": _r(ve, 3), "vn_mps": _r(vn, 3),
               "length_m": m.length_m, "beam_m": m.beam_m,
               "age_s": _r(now - t.received_s, 1), "stamp_utc_s": m.stamp_utc_s,
               "predicted": [[_r(e), _r(n)], [_r(e + ve * h), _r(n + vn * h)]],
               "cpa": None}
        if own_en is not None:
            tcpa, dcpa = cpa(e - own_en[0], n - own_en[1], ve - own_v[0], vn - own_v[1])
            tcpa, dcpa = float(tcpa), float(dcpa)
            out["range_m"] = _r(math.hypot(e - own_en[0], n - own_en[1]), 1)
            if 0.0 < tcpa <= self.cpa_horizon_s:
                out["cpa"] = {"tcpa_s": _r(tcpa, 1), "dcpa_m": _r(dcpa, 1),
                              "east_m": _r(e + ve * tcpa), "north_m": _r(n + vn * tcpa),
                              "own_east_m": _r(own_en[0] + own_v[0] * tcpa),
                              "own_north_m": _r(own_en[1] + own_v[1] * tcpa)}
            else:
                out["cpa"] = None
                out["dcpa_now_m"] = _r(dcpa, 1)
        return out

    def _plan_view(self, p: wire.PlanMsg, full: bool) -> dict:
        tr = p.trajectory
        e, n = self._datum.to_enu(np.asarray(tr.lat_deg, float), np.asarray(tr.lon_deg, float))
        e, n = np.atleast_1d(e), np.atleast_1d(n)
        step = max(1, int(math.ceil(len(e) / MAX_PLAN_POINTS)))
        idx = np.r_[np.arange(0, len(e), step), len(e) - 1] if len(e) else np.arange(0)
        idx = np.unique(idx)
        smoothed = [[_r(e[i]), _r(n[i])] for i in idx]
        out = {"plan_id": p.plan_id, "smoothed": smoothed}
        if not full:
            return out
        we, wn = (self._datum.to_enu(np.array([w.lat_deg for w in p.waypoints]),
                                     np.array([w.lon_deg for w in p.waypoints])) if p.waypoints else ([], []))
        hz = np.asarray(p.hazard_along, float)
        out.update({
            "waypoints": [[_r(a), _r(b)] for a, b in zip(np.atleast_1d(we), np.atleast_1d(wn))],
            "hazard": [_r(float(hz[i]), 5) for i in idx] if len(hz) == len(e) else [],
            "goal_id": p.goal_id, "trigger": p.trigger, "alpha": p.alpha, "beta": p.beta,
            "length_m": p.length_m, "risk_integral": p.risk_integral, "cost": p.cost,
            "hazard_mean": p.hazard_mean, "hazard_max": p.hazard_max,
            "p_collision_max": p.p_collision_max, "p_grounding_max": p.p_grounding_max,
            "min_clearance_land_m": p.min_clearance_land_m, "min_distance_target_m": p.min_distance_target_m,
            "planning_time_s": p.planning_time_s, "iterations": p.iterations, "smoothing": p.smoothing,
            "stamp_utc_s": p.stamp_utc_s, "snapshot_utc_s": p.snapshot_utc_s,
            "duration_s": (tr.t_utc_s[-1] - tr.t_utc_s[0]) if tr.t_utc_s else 0.0,
        })
        return out

    def _build_plan(self, v: _Vessel) -> dict:
        if v.plan is None or self._datum is None:
            return {"vessel_id": v.vessel_id, "plan": None, "previous": None}
        return {"vessel_id": v.vessel_id, "plan": self._plan_view(v.plan, True),
                "previous": self._plan_view(v.previous_plan, False) if v.previous_plan else None}

    def _build_risk(self, v: _Vessel) -> dict:
        r = v.risk
        if r is None or self._datum is None:
            return {"vessel_id": v.vessel_id, "risk": None}
        # the node's frame may differ from the view datum: shift by its origin (tangent planes
        # a few km apart differ by far less than a cell)
        de, dn = self._datum.to_enu(r.datum.lat_deg, r.datum.lon_deg)
        pc = np.asarray(r.p_collision, float).reshape(r.ny, r.nx)
        pg = np.asarray(r.p_grounding, float).reshape(r.ny, r.nx)
        hz = pc + pg       # the hazard metric h = sum of event probabilities
        layers, maxima = {}, {}
        for name, a in (("p_collision", pc), ("p_grounding", pg), ("hazard", hz)):
            layers[name] = base64.b64encode(quantise_log(a).tobytes()).decode("ascii")
            maxima[name] = float(a.max()) if a.size else 0.0
        return {"vessel_id": v.vessel_id, "risk": {
            "east_min_m": r.east_min_m + de, "north_min_m": r.north_min_m + dn,
            "resolution_m": r.resolution_m, "nx": r.nx, "ny": r.ny, "layers": layers, "max": maxima,
            "log_min": RISK_LOG_MIN, "stamp_utc_s": r.stamp_utc_s, "snapshot_utc_s": r.snapshot_utc_s}}
