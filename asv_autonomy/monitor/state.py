"""What the monitor knows: keep-latest per-vessel state built only from wire messages.

:class:`MonitorState` takes raw Zenoh samples (key, payload, encoding, kind) and
liveliness changes, decodes them with the public decoders of the wire contract
(``asv_autonomy.interfaces.wire``), and keeps the newest of each thing per vessel:
own-ship state (plus a bounded trail), AIS/radar tracks fused into one target per ship
(targets.py), the plan (and the one before it), the risk map, the status, goal requests
and the set of live processes.  It turns them into JSON *parts* for the browser, each with
its own revision, so the server sends a part again only when it changed:

* ``chart``             land and depth areas from the scenario (the wire has no chart message),
                        the alarm limits
* ``live``              every vessel's own ship, fused targets (CPA, alarm level), alarms, the
                        data's clock; small, sent often
* ``status/{vessel}``   the node's status as received (counters, planner, vehicle, progress)
* ``trail/{vessel}``    the own ship's trail, sent to each client as the points it lacks
* ``plan/{vessel}``     the current plan, simplified to 0.2 m; the previous one only to a
                        client that did not get it as the current one
* ``risk/{vessel}``     the risk map, one byte per cell (log scale), coarsened (block maximum)
                        by 2^level for a slow link

Everything sent to the browser is in metres in one local ENU frame (the *view
datum*): the scenario datum if given, else the first risk map's datum, else the
first own-ship position.  Raw WGS84 is kept, so the view datum can still change
(provisional -> risk map) without distorting anything.

Ages are on the data's clock (clock.py): ``data now - the message's stamp``, so they mean the
same in a demo at ``--speedup`` and on a boat.  The monitor's clock (UTC seconds) is injected
so a replay can run on recorded time.
"""

from __future__ import annotations

import base64
import json
import logging
import math
import re
import threading
import time
from collections import deque
from dataclasses import dataclass, field, replace
from typing import Any, Callable

import numpy as np

from asv_autonomy.geo import Datum
from asv_autonomy.interfaces import wire
from asv_autonomy.monitor.alarms import (DEFAULT_SAFETY_RADIUS_M, OPERATOR_REFUSALS, AlarmBook, AlarmLimits,
                                         vessel_alarms)
from asv_autonomy.monitor.clock import DataClock
from asv_autonomy.monitor.targets import AIS_TIMEOUT_S, RADAR_TIMEOUT_S, TargetPicture, target_view

log = logging.getLogger(__name__)

PREFIX = "asv/@v1/"

# Risk rasters go to the browser as one byte per cell on a log10 scale:
# 0 = below RISK_LOG_MIN (drawn transparent), 1..255 = log10(p) in [RISK_LOG_MIN, 0].
RISK_LOG_MIN = -4.0
RISK_MAX_LEVEL = 4            # coarsest: 16 x 16 cells into one

TRAIL_STEP_M = 1.0            # trail points closer than this are not worth drawing
PLAN_TOLERANCE_M = 0.2        # the plan as drawn keeps within this of the plan as received
MAX_PLAN_POINTS = 800         # and has at most this many points
# A page is sent a new alarm at once, not at its next period: on every change the picture is
# looked at again, but it is rebuilt for that no more often than keeps the rebuilding under a
# tenth of a core, and at least twice a second (so a new alarm is on a page within about 0.5 s
# even with a thousand targets, where a picture costs about 0.1 s)
ALARM_CHECK_SHARE = 0.1
ALARM_CHECK_MAX_S = 0.5

__all__ = ["MonitorState", "quantise_log", "dequantise_log", "coarsen_codes", "parse_key", "chart_view",
           "AIS_TIMEOUT_S", "RADAR_TIMEOUT_S", "RISK_LOG_MIN"]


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


def coarsen_codes(codes: np.ndarray, level: int) -> np.ndarray:
    """Blocks of 2^level x 2^level cells -> one cell holding their maximum (the codes are monotone
    in the probability, so this is the block's highest risk: a coarse map never hides one)."""
    k = 1 << int(level)
    if k == 1:
        return codes
    ny, nx = codes.shape
    py, px = -ny % k, -nx % k
    a = np.pad(codes, ((0, py), (0, px)))
    return a.reshape((ny + py) // k, k, (nx + px) // k, k).max(axis=(1, 3))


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
class _Vessel:
    vessel_id: str
    trail_points: int = 2000
    ownship: wire.OwnShipStateMsg | None = None
    ownship_received_s: float = 0.0
    trail: deque = field(default_factory=deque)      # (lat, lon)
    trail_total: int = 0                              # points ever appended (the index clients count in)
    trail_enu: list | None = None                     # the trail in the view frame, built on demand
    picture: TargetPicture = field(default_factory=TargetPicture)
    expired_s: float = -math.inf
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
    clock: DataClock = field(default_factory=DataClock)
    alarms: AlarmBook = field(default_factory=AlarmBook)
    refused_total: dict = field(default_factory=dict)       # the node's operator refusals, by reason
    refused_events: deque = field(default_factory=lambda: deque(maxlen=256))   # (data time, reason, n)

    def __post_init__(self):
        self.trail = deque(maxlen=self.trail_points)


class MonitorState:
    """Thread-safe keep-latest store.  One writer (the ingest worker or a replayer),
    many readers (HTTP handlers), who get prebuilt JSON strings."""

    def __init__(self, *, scenario=None, datum: Datum | None = None, vessel_ids: list[str] | None = None,
                 clock: Callable[[], float] = time.time, prediction_horizon_s: float = 60.0,
                 cpa_horizon_s: float = 600.0, trail_points: int = 2000, limits: AlarmLimits | None = None,
                 clock_rate: float = 1.0, sim_epoch_utc_s: float | None = None):
        self._clock = clock
        self._lock = threading.Lock()
        self._cond = threading.Condition(self._lock)
        self._vessels: dict[str, _Vessel] = {}
        self._filter = set(vessel_ids) if vessel_ids else None
        self._trail_points = int(trail_points)
        self.prediction_horizon_s = float(prediction_horizon_s)
        if limits is None:
            limits = AlarmLimits(cpa_horizon_s=float(cpa_horizon_s))
        if limits.safety_radius_m is None:
            # the own ship's safety radius is the scene's (the one the node plans with)
            limits = replace(limits, safety_radius_m=scenario.limits.safety_radius_m if scenario is not None
                             else DEFAULT_SAFETY_RADIUS_M)
        self.limits = limits
        # how fast the monitor's clock runs against real time (a replay at --speed 4: 4), so a
        # page can count ages up between events
        self.clock_rate = float(clock_rate)
        self.sim_epoch_utc_s = sim_epoch_utc_s
        self._chart = chart_view(scenario) if scenario is not None else None
        self._scene = scenario              # its chart and limits: the plan's safety check here
        if scenario is not None:
            datum = scenario.datum
        self._datum = datum
        self._datum_fixed = datum is not None
        self.revision = 0
        # part name -> revision at which it last changed; built JSON cached per (part, variant)
        self._part_rev: dict[str, int] = {"chart": 1, "live": 1}
        self._cache: dict[tuple, tuple[int, str]] = {}
        self._live_built_s = -math.inf
        self._live_alarms: frozenset = frozenset()
        self._live_built_mono_s = -math.inf      # when the live picture was last built, and its cost
        self._live_cost_s = 0.0
        self.trail_epoch = 0            # a new view frame: every client's trail starts again
        for vid in vessel_ids or ():
            self._vessel(vid)

    # ------------------------------------------------------------------ ingest
    def _vessel(self, vid: str) -> _Vessel:
        v = self._vessels.get(vid)
        if v is None:
            v = self._vessels[vid] = _Vessel(vid, trail_points=self._trail_points)
            for p in ("plan", "risk", "status", "trail"):
                self._part_rev[f"{p}/{vid}"] = self.revision + 1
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
                changed = ("live", f"status/{vid}")
            except Exception:   # a monitor must survive anything a network can send
                log.exception("monitor failed on %s", key)
                self._reject(v, "internal", key, "exception")
                changed = ("live", f"status/{vid}")
            if changed:
                self._bump(*changed)

    def _apply(self, v: _Vessel, vid: str, rest: str, payload, kind: str, now: float):
        topic = rest.split("/", 2)
        if rest.startswith("tracks/") and len(topic) == 3 and topic[1] in ("ais", "radar"):
            tkey = f"{topic[1]}/{topic[2]}"
            if kind == "delete":
                return ("live",) if v.picture.remove(tkey) else ()
            dec = wire.decode_ais_track if topic[1] == "ais" else wire.decode_radar_track
            msg = dec(payload, vessel_id=vid)
            v.picture.update(tkey, topic[1], msg, now, self._datum)
            if now - v.expired_s > 5.0:          # a monitor nobody looks at forgets old tracks too
                v.picture.expire(v.clock.now(now))
                v.expired_s = now
            self._count(v, topic[1])
            return ("live",)
        if kind == "delete":
            return ()
        if rest == "ownship/state":
            msg = wire.decode_ownship_state(payload, vessel_id=vid)
            v.ownship, v.ownship_received_s = msg, now
            v.clock.observe(now, msg.stamp_utc_s)
            self._count(v, "ownship")
            if self._datum is None:
                self._datum = Datum(msg.lat_deg, msg.lon_deg)   # provisional until a risk map or chart
                self._add_trail(v, msg)
                self._datum_changed()
                return ("live", "chart", *self._all_vessel_parts())
            return ("live", f"trail/{vid}") if self._add_trail(v, msg) else ("live",)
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
                self._datum_changed()
                return ("live", "chart", *self._all_vessel_parts())
            return ("live", f"risk/{vid}")
        if rest == "status":
            msg = wire.decode_status(payload)
            self._check_vessel(msg, vid)
            v.status, v.status_received_s = msg, now
            if not v.clock.known or v.ownship is None:
                v.clock.observe(now, msg.stamp_utc_s)
            self._note_refusals(v, msg)
            self._count(v, "status")
            return ("live", f"status/{vid}")
        if rest == "goal/set":
            # a request as sent (signed, or an old bare one): shown, never acted on here
            msg = self._decode_goal_set(payload, vid)
            if msg is None:
                self._count(v, "goal_other")
                return ("live",)
            v.goal = msg
            self._count(v, "goal")
            return ("live",)
        if rest == "goal/reply":
            v.goal_reply = wire.decode_goal_reply(payload)
            return ("live",)
        return ()    # ais/nmea and anything newer than v1: not shown

    @staticmethod
    def _decode_goal_set(payload, vid: str):
        try:
            obj = json.loads(payload)
        except (TypeError, ValueError):
            raise wire.WireError("malformed_json", "goal/set is not JSON") from None
        if isinstance(obj, dict) and obj.get("schema") == "asv.signed_request/v1":
            env = wire.decode_signed_request(payload)
            if env.body_schema != "asv.goal_request/v1":
                return None
            return wire.decode_goal_request(base64.b64decode(env.body), vessel_id=vid)
        return wire.decode_goal_request(payload, vessel_id=vid)

    def _note_refusals(self, v: _Vessel, st: wire.StatusMsg) -> None:
        """Operator requests the node refused: counted in its status; the increases are events."""
        t = float(st.stamp_utc_s)
        for reason in OPERATOR_REFUSALS:
            n = int(st.rejected.get(reason, 0))
            before = v.refused_total.get(reason)
            if before is not None and n > before:
                v.refused_events.append((t, reason, n - before))
            v.refused_total[reason] = n

    def _refused_recent(self, v: _Vessel, data_now: float) -> dict:
        out: dict[str, int] = {}
        for t, reason, n in v.refused_events:
            if data_now - t <= self.limits.refused_window_s:
                out[reason] = out.get(reason, 0) + n
        return out

    def _datum_changed(self) -> None:
        self.trail_epoch += 1
        for v in self._vessels.values():
            v.trail_enu = None
            v.picture.rebuild(self._datum)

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
        return [f"{p}/{vid}" for vid in self._vessels for p in ("plan", "risk", "trail")]

    @staticmethod
    def _count(v: _Vessel, what: str) -> None:
        v.received[what] = v.received.get(what, 0) + 1

    def _add_trail(self, v: _Vessel, msg) -> bool:
        if v.trail:
            lat, lon = v.trail[-1]
            # equirectangular distance: exact enough to thin a trail at a metre
            dn = math.radians(msg.lat_deg - lat) * 6.371e6
            de = math.radians(msg.lon_deg - lon) * 6.371e6 * math.cos(math.radians(lat))
            if math.hypot(de, dn) < TRAIL_STEP_M:
                return False
        v.trail.append((msg.lat_deg, msg.lon_deg))
        v.trail_total += 1
        if v.trail_enu is not None and self._datum is not None:
            e, n = self._datum.to_enu(msg.lat_deg, msg.lon_deg)
            v.trail_enu.append([_r(e, 1), _r(n, 1)])
            if len(v.trail_enu) > len(v.trail):
                del v.trail_enu[0]
        return True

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
            self._bump("live", f"status/{vid}")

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

    def revisions(self, live_max_age_s: float = 1.0) -> dict[str, int]:
        """Part name -> revision.  ``live`` gets a new revision at least every ``live_max_age_s``:
        ages and alarms change with time alone."""
        now = self._clock()
        with self._lock:
            if now - self._live_built_s >= live_max_age_s:
                self.revision += 1
                self._part_rev["live"] = self.revision
                self._live_built_s = now
            return dict(self._part_rev)

    def part(self, name: str, variant: Any = None) -> tuple[int, str] | None:
        """(revision, JSON) of one part; None for an unknown name.  ``variant``: for ``plan/*``
        whether to include the previous plan (default yes), for ``risk/*`` the coarsening level
        (default 0)."""
        now = self._clock()
        with self._lock:
            rev = self._part_rev.get(name)
            if rev is None:
                return None
            key = (name, variant)
            hit = self._cache.get(key)
            if hit is None or hit[0] != rev:
                t0 = time.monotonic()
                body = self._build(name, now, variant)
                hit = (rev, json.dumps(body, separators=(",", ":"), allow_nan=False))
                self._cache[key] = hit
                if name == "live":
                    self._live_built_s = now
                    self._live_built_mono_s = time.monotonic()
                    self._live_cost_s = self._live_built_mono_s - t0
                    self._live_alarms = frozenset(
                        (vid, a["id"]) for vid, vv in body["vessels"].items() for a in vv["alarms"]
                        if a.get("level") in ("alarm", "warning"))
            return hit

    def live_alarms(self) -> frozenset:
        """(vessel, alarm id) of every alarm and warning in the live picture, rebuilt now if it is
        older than the alarm check allows (ALARM_CHECK_SHARE, ALARM_CHECK_MAX_S): a client that has
        not been sent one of them gets the picture at once."""
        with self._lock:
            fresh = self._alarm_wait_s() > 0.0
        if not fresh:
            self.part("live")
        with self._lock:
            return self._live_alarms

    def alarm_recheck_s(self) -> float:
        """Seconds until :meth:`live_alarms` would rebuild a live picture that has changed since it
        was built (inf when it has not changed): how long a client holding back a picture may wait."""
        with self._lock:
            hit = self._cache.get(("live", None))
            if hit is not None and hit[0] == self._part_rev.get("live"):
                return math.inf
            return self._alarm_wait_s()

    def _alarm_wait_s(self) -> float:
        """(Lock held.) Seconds until the live picture may be rebuilt to look for new alarms."""
        fresh_s = min(ALARM_CHECK_MAX_S, self._live_cost_s / ALARM_CHECK_SHARE)
        return max(0.0, fresh_s - (time.monotonic() - self._live_built_mono_s))

    def parts(self, live_max_age_s: float = 1.0) -> dict[str, tuple[int, str]]:
        """name -> (revision, JSON) of every part, default variants (``trail`` in full)."""
        out = {}
        for name in self.revisions(live_max_age_s):
            if name.startswith("trail/"):
                continue
            hit = self.part(name)
            if hit is not None:
                out[name] = hit
        return out

    def trail_delta(self, vid: str, since: tuple[int, int] | None) -> tuple[tuple[int, int], str] | None:
        """((epoch, index), JSON) of the trail points a client lacks: it has every point before
        ``since`` = (epoch, index) it was last given; the whole trail when it has none, missed
        points that are gone, or has them in another view frame (epoch)."""
        with self._lock:
            v = self._vessels.get(vid)
            if v is None or self._datum is None:
                return None
            enu = self._trail_enu(v)
            first = v.trail_total - len(enu)
            reset = since is None or since[0] != self.trail_epoch or not first <= since[1] <= v.trail_total
            pts = enu if reset else enu[since[1] - first:]
            body = {"vessel_id": vid, "reset": reset, "upto": v.trail_total, "points": pts}
            return (self.trail_epoch, v.trail_total), json.dumps(body, separators=(",", ":"))

    def plan_ids(self, vid: str) -> tuple[str | None, str | None]:
        """(current, previous) plan ids of a vessel."""
        with self._lock:
            v = self._vessels.get(vid)
            if v is None or v.plan is None:
                return None, None
            return v.plan.plan_id, (v.previous_plan.plan_id if v.previous_plan else None)

    def risk_shape(self, vid: str) -> tuple[int, int] | None:
        with self._lock:
            v = self._vessels.get(vid)
            return None if v is None or v.risk is None else (v.risk.nx, v.risk.ny)

    def snapshot(self) -> dict:
        """Every part decoded into one dict, in full (for /api/state, tests and plots): ``live``
        with each vessel's trail, status and target predictions, plans with their previous plan,
        risk maps at full resolution with the hazard layer too."""
        now = self._clock()
        out: dict[str, Any] = {}
        with self._lock:
            out["chart"] = self._build_chart()
            live = self._build_live(now)
            for vid, lv in live["vessels"].items():
                v = self._vessels[vid]
                lv["trail"] = list(self._trail_enu(v)) if self._datum is not None else []
                lv.update(self._build_status(v))
                h = self.prediction_horizon_s
                for t in lv["targets"]:
                    t["predicted"] = [[t["east_m"], t["north_m"]],
                                      [_r(t["east_m"] + t["ve_mps"] * h), _r(t["north_m"] + t["vn_mps"] * h)]]
            out["live"] = live
            for vid, v in self._vessels.items():
                out[f"plan/{vid}"] = self._build_plan(v, True)
                out[f"risk/{vid}"] = self._build_risk(v, 0, full=True)
        return json.loads(json.dumps(out, allow_nan=False))

    def _trail_enu(self, v: _Vessel) -> list:
        if v.trail_enu is None:
            if v.trail:
                lat, lon = zip(*v.trail)
                te, tn = self._datum.to_enu(np.array(lat), np.array(lon))
                v.trail_enu = [[_r(a, 1), _r(b, 1)] for a, b in zip(np.atleast_1d(te), np.atleast_1d(tn))]
            else:
                v.trail_enu = []
        return v.trail_enu

    def _build(self, name: str, now: float, variant) -> Any:
        if name == "chart":
            return self._build_chart()
        if name == "live":
            return self._build_live(now)
        kind, vid = name.split("/", 1)
        v = self._vessels[vid]
        if kind == "plan":
            return self._build_plan(v, variant is None or bool(variant))
        if kind == "risk":
            return self._build_risk(v, int(variant or 0))
        if kind == "status":
            return {"vessel_id": vid, **self._build_status(v)}
        raise KeyError(name)

    def _build_chart(self) -> dict:
        d = self._datum
        return {"chart": self._chart,
                "datum": None if d is None else {"lat_deg": d.lat_deg, "lon_deg": d.lon_deg},
                "datum_source": "scenario" if self._chart else ("risk_map" if self._datum_fixed else
                                                                ("ownship" if d else None)),
                "limits": self.limits.view(), "prediction_horizon_s": self.prediction_horizon_s}

    def _build_live(self, now: float) -> dict:
        vessels = {vid: self._vessel_live(v, now) for vid, v in self._vessels.items()}
        clock = None
        for v in self._vessels.values():        # the data's clock of the first vessel that has one
            if v.clock.known:
                clock = v.clock
                break
        cv = (clock or DataClock()).view(now)
        cv.update({"monitor_utc_s": round(now, 3), "monitor_rate": self.clock_rate,
                   "sim_epoch_utc_s": self.sim_epoch_utc_s})
        return {"now_utc_s": now, "clock": cv, "vessels": vessels}

    def _vessel_live(self, v: _Vessel, now: float) -> dict:
        data_now = v.clock.now(now)
        own = None
        own_kin = None
        if v.ownship is not None and self._datum is not None:
            m = v.ownship
            e, n = self._enu(m.lat_deg, m.lon_deg)
            course = math.radians(m.course_deg if m.course_deg is not None else m.heading_deg)
            own_kin = {"east_m": e, "north_m": n, "ve_mps": m.speed_mps * math.sin(course),
                       "vn_mps": m.speed_mps * math.cos(course)}
            own = {"east_m": _r(e), "north_m": _r(n), "lat_deg": round(m.lat_deg, 7), "lon_deg": round(m.lon_deg, 7),
                   "heading_rad": _r(math.radians(m.heading_deg), 4), "course_rad": _r(course, 4),
                   "heading_deg": _r(m.heading_deg, 1), "course_deg": _r(math.degrees(course) % 360.0, 1),
                   "speed_mps": _r(m.speed_mps), "stamp_utc_s": m.stamp_utc_s,
                   "age_s": _r(data_now - m.stamp_utc_s, 1), "source": m.source}
        v.picture.expire(data_now)
        fused = v.picture.fused(data_now)
        # targets at the own ship's fix (while it is fresh): range and CPA of one instant
        ref = v.ownship.stamp_utc_s if own is not None and own["age_s"] <= self.limits.own_stale_s else data_now
        targets = [target_view(st, members, data_now, self._datum, own_kin, self.limits, ref) for st, members in fused]
        st = v.status
        goal = None
        if v.goal is not None and self._datum is not None:
            g = v.goal
            pts = [list(map(_r, self._enu(w.lat_deg, w.lon_deg))) for w in g.waypoints]
            goal = {"goal_id": g.goal_id, "action": g.action, "radius_m": g.radius_m, "waypoints": pts,
                    "accepted": None if v.goal_reply is None or v.goal_reply.goal_id != g.goal_id
                    else v.goal_reply.accepted}
        online = "node" in v.processes
        plan_check = self._plan_check(v, fused)
        status_age = _r(data_now - st.stamp_utc_s, 1) if st is not None else None
        alarms = vessel_alarms(online=online, node_seen=v.node_seen, status=st, status_age_s=status_age,
                               own_age_s=own["age_s"] if own else None, targets=targets,
                               plan_check=plan_check if plan_check and plan_check["reason"] != "expired" else None,
                               refused_recent=self._refused_recent(v, data_now), limits=self.limits)
        if st is None:
            alarms.append({"id": "node_waiting", "level": "caution",
                           "text": "node online, no status yet" if online else
                           "waiting for the node (no status, no liveliness token)"})
        alarms = v.alarms.stamp(alarms, data_now)
        targets.sort(key=lambda t: ({"alarm": 0, "warning": 1}.get(t["danger"], 2),
                                    t["cpa"]["tcpa_s"] if t["cpa"] else math.inf, t["range_m"] or math.inf))
        return {"vessel_id": v.vessel_id, "online": online, "node_seen": v.node_seen,
                "data_utc_s": round(data_now, 3), "rate": v.clock.rate,
                "ownship": own, "targets": targets, "targets_placed_age_s": _r(data_now - ref, 2),
                "alarms": alarms, "goal": goal,
                "state": (st.state if st is not None else None), "status_age_s": status_age,
                "progress": st.progress if st is not None else None,
                "vehicle": self._vehicle_brief(st), "plan_id": v.plan.plan_id if v.plan else None,
                "plans_seen": v.plans_seen,
                "plan_age_s": _r(data_now - v.plan.stamp_utc_s, 1) if v.plan else None,
                "risk_age_s": _r(data_now - v.risk.stamp_utc_s, 1) if v.risk else None,
                "scheduled": self._scheduled(v, data_now, own_kin), "plan_check": plan_check,
                "tracks": {"ais": sum(1 for k in v.picture.keys() if k.startswith("ais/")),
                           "radar": sum(1 for k in v.picture.keys() if k.startswith("radar/")),
                           "targets": len(targets)},
                "monitor_rejected": dict(v.rejected)}

    @staticmethod
    def _vehicle_brief(st) -> dict | None:
        vh = st.vehicle if st is not None and isinstance(st.vehicle, dict) else None
        if not vh:
            return None
        return {k: vh.get(k) for k in ("link", "mode", "armed", "holding") if k in vh}

    def _scheduled(self, v: _Vessel, data_now: float, own_kin) -> dict | None:
        """Where the followed plan has the boat now (the boat against its plan's schedule)."""
        if v.plan is None or self._datum is None or own_kin is None:
            return None
        tr = v.plan.trajectory
        if len(tr.t_utc_s) < 2 or not tr.t_utc_s[0] <= data_now <= tr.t_utc_s[-1]:
            return None
        lat = float(np.interp(data_now, tr.t_utc_s, tr.lat_deg))
        lon = float(np.interp(data_now, tr.t_utc_s, tr.lon_deg))
        e, n = self._enu(lat, lon)
        return {"east_m": _r(e), "north_m": _r(n), "off_m": _r(math.hypot(e - own_kin["east_m"],
                                                                           n - own_kin["north_m"]), 1)}

    def _plan_check(self, v: _Vessel, fused) -> dict | None:
        """The plan as received against the targets as received, by the independent safety check
        (asv_autonomy.safety), on the data's own clock (the newest own-ship stamp); None without a
        scene (no chart, no safety radius to check with) or without a plan."""
        if v.plan is None or v.ownship is None or self._scene is None or self._datum is None:
            return None
        from asv_autonomy.safety import check_trajectory
        tr = v.plan.trajectory
        if not tr.t_utc_s:
            return None
        e, n = self._datum.to_enu(np.asarray(tr.lat_deg, float), np.asarray(tr.lon_deg, float))
        lim = self._scene.limits
        from_s = max(float(v.ownship.stamp_utc_s), float(tr.t_utc_s[0]))
        verdict = check_trajectory(np.asarray(tr.t_utc_s, float), np.atleast_1d(e), np.atleast_1d(n),
                                   chart=self._scene.chart, targets=[st for st, _ in fused],
                                   safety_radius_m=lim.safety_radius_m, land_clearance_m=lim.land_clearance_m,
                                   from_s=from_s)
        at = verdict.first_violation_s
        # the check speaks in absolute stamps and track ids; the page in seconds from now and names
        detail = re.sub(r"at t = (-?[\d.]+) s", lambda m: f"in {float(m.group(1)) - from_s:.0f} s", verdict.detail)
        for st, members in fused:
            if st.track_id in detail:
                am = members.get("ais")
                name = (am.msg.name if am is not None and am.msg.name else None)
                if name:
                    detail = detail.replace(st.track_id, f"{name} ({st.track_id})")
        return {"valid": verdict.valid, "reason": verdict.reason, "detail": detail,
                "in_s": _r(at - from_s, 1) if at is not None else None,
                "min_margin_m": _r(verdict.min_margin_m) if math.isfinite(verdict.min_margin_m) else None}

    def _build_status(self, v: _Vessel) -> dict:
        st = v.status
        status = None
        if st is not None:
            status = {"state": st.state, "alarm": st.alarm, "reason": st.reason, "uptime_s": st.uptime_s,
                      "plan_id": st.plan_id, "plan_age_s": st.plan_age_s, "goal_id": st.goal_id,
                      "received": st.received, "rejected": st.rejected, "replans": st.replans,
                      "replan_count": int(sum(st.replans.values())), "planner": st.planner,
                      "tracks": st.tracks, "vehicle": st.vehicle, "encounters": st.encounters,
                      "progress": st.progress, "clocks": st.clocks, "traffic": st.traffic,
                      "stamp_utc_s": st.stamp_utc_s}
        return {"status": status, "processes": sorted(v.processes), "node_restarts": v.node_restarts,
                "operator_refused": {k: n for k, n in v.refused_total.items() if n},
                "monitor_received": dict(v.received), "monitor_rejected": dict(v.rejected)}

    def _enu(self, lat, lon):
        if self._datum is None:
            return None
        return self._datum.to_enu(lat, lon)

    def _plan_view(self, p: wire.PlanMsg, full: bool) -> dict:
        from asv_autonomy.mavlink.mission import simplify_curve
        tr = p.trajectory
        e, n = self._datum.to_enu(np.asarray(tr.lat_deg, float), np.asarray(tr.lon_deg, float))
        e, n = np.atleast_1d(e), np.atleast_1d(n)
        curve = np.column_stack([e, n])
        idx, _ = simplify_curve(curve, PLAN_TOLERANCE_M) if len(curve) > 2 else (list(range(len(curve))), 0)
        if len(idx) > MAX_PLAN_POINTS:
            idx = sorted(set(idx[:: int(math.ceil(len(idx) / MAX_PLAN_POINTS))]) | {idx[-1]})
        smoothed = [[_r(e[i], 1), _r(n[i], 1)] for i in idx]
        out = {"plan_id": p.plan_id, "smoothed": smoothed}
        t = tr.t_utc_s
        if t:
            out["t0_utc_s"] = t[0]
            out["t_s"] = [_r(t[i] - t[0], 1) for i in idx]
        if not full:
            return out
        we, wn = (self._datum.to_enu(np.array([w.lat_deg for w in p.waypoints]),
                                     np.array([w.lon_deg for w in p.waypoints])) if p.waypoints else ([], []))
        hz = np.asarray(p.hazard_along, float)
        out.update({
            "waypoints": [[_r(a, 1), _r(b, 1)] for a, b in zip(np.atleast_1d(we), np.atleast_1d(wn))],
            # the largest hazard of the stretch from each kept point to the next: no peak hidden
            "hazard": ([float(f"{h:.3g}") for h in np.maximum.reduceat(hz, idx)]
                       if len(hz) == len(e) and len(idx) else []),
            "goal_id": p.goal_id, "trigger": p.trigger, "alpha": p.alpha, "beta": p.beta,
            "length_m": p.length_m, "risk_integral": p.risk_integral, "cost": p.cost,
            "hazard_mean": p.hazard_mean, "hazard_max": p.hazard_max,
            "p_collision_max": p.p_collision_max, "p_grounding_max": p.p_grounding_max,
            "min_clearance_land_m": p.min_clearance_land_m, "min_distance_target_m": p.min_distance_target_m,
            "planning_time_s": p.planning_time_s, "iterations": p.iterations, "smoothing": p.smoothing,
            "stamp_utc_s": p.stamp_utc_s, "snapshot_utc_s": p.snapshot_utc_s,
            "speed_fraction": p.speed_fraction, "fallbacks": p.fallbacks or [], "passing": p.passing or [],
            "duration_s": (tr.t_utc_s[-1] - tr.t_utc_s[0]) if tr.t_utc_s else 0.0,
        })
        return out

    def _build_plan(self, v: _Vessel, with_previous: bool) -> dict:
        if v.plan is None or self._datum is None:
            return {"vessel_id": v.vessel_id, "plan": None, "previous": None, "previous_plan_id": None}
        prev = v.previous_plan
        out = {"vessel_id": v.vessel_id, "plan": self._plan_view(v.plan, True),
               "previous_plan_id": prev.plan_id if prev else None}
        if with_previous:
            out["previous"] = self._plan_view(prev, False) if prev else None
        return out

    def _build_risk(self, v: _Vessel, level: int, full: bool = False) -> dict:
        r = v.risk
        if r is None or self._datum is None:
            return {"vessel_id": v.vessel_id, "risk": None}
        level = max(0, min(int(level), RISK_MAX_LEVEL))
        # the node's frame may differ from the view datum: shift by its origin (tangent planes
        # a few km apart differ by far less than a cell)
        de, dn = self._datum.to_enu(r.datum.lat_deg, r.datum.lon_deg)
        pc = np.asarray(r.p_collision, float).reshape(r.ny, r.nx)
        pg = np.asarray(r.p_grounding, float).reshape(r.ny, r.nx)
        arrays = {"p_collision": pc, "p_grounding": pg}
        if full:
            arrays["hazard"] = pc + pg     # the hazard metric h = sum of event probabilities
        layers, maxima = {}, {}
        shape = None
        for name, a in arrays.items():
            codes = coarsen_codes(quantise_log(a), level)
            shape = codes.shape
            layers[name] = base64.b64encode(np.ascontiguousarray(codes).tobytes()).decode("ascii")
            maxima[name] = float(a.max()) if a.size else 0.0
        maxima.setdefault("hazard", float((pc + pg).max()) if pc.size else 0.0)
        k = 1 << level
        res = r.resolution_m * k
        # a block's centre: the first cell's centre moved by half the block less half a cell
        off = (k - 1) * r.resolution_m / 2.0
        return {"vessel_id": v.vessel_id, "risk": {
            "east_min_m": r.east_min_m + de + off, "north_min_m": r.north_min_m + dn + off,
            "resolution_m": res, "nx": int(shape[1]), "ny": int(shape[0]), "level": level,
            "source_resolution_m": r.resolution_m, "source_nx": r.nx, "source_ny": r.ny,
            "layers": layers, "max": maxima, "log_min": RISK_LOG_MIN,
            "stamp_utc_s": r.stamp_utc_s, "snapshot_utc_s": r.snapshot_utc_s}}
