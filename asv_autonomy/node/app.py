"""`asv-autonomy run --config FILE`: the online node (Zenoh adapter around the core).

Threads: Zenoh delivers samples on its own threads into the ingest handlers here
(decode, validate, write the world model, poke the replanner: no queues, so a
burst cannot build a backlog); the :class:`Replanner` worker plans; a publisher
thread sends status and the risk map on their periods.

Everything the node needs is injectable (clock, planner, checker, risk mapper,
vehicle) so tests and the demo can run it in-process.
"""

from __future__ import annotations

import argparse
import faulthandler
import logging
import math
import signal
import sys
import threading
import time
from collections import Counter
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np

from asv_autonomy.geo import Datum
from asv_autonomy.planning.types import Plan
from asv_autonomy.world.snapshot import OwnShipState, WorldSnapshot
from asv_autonomy.world.track_store import TrackStore
from asv_autonomy.interfaces import keys, wire
from asv_autonomy.feeds.ais import AisDecoder, AisPosition, AisStatic
from asv_autonomy.node.clock import MessageClock, NodeClock, ScaledClock, WallClock, make_clock
from asv_autonomy.node.source_clock import SourceClocks
from asv_autonomy.node.config import NodeConfig, load_config, planner_settings
from asv_autonomy.node.replanner import Replanner, ServedPlan, abortable_terminations
from asv_autonomy.node.vehicle import VehicleCommander, create_vehicle
from asv_autonomy.node.world_model import WorldModel

log = logging.getLogger(__name__)


# --------------------------------------------------------------------------- conversions
def _deg(rad):
    return np.mod(np.degrees(rad), 360.0)


def fast_enu(datum: Datum) -> Callable[[float, float], tuple[float, float]]:
    """Scalar WGS84 -> ENU for the ingest paths (Datum.to_enu's scalar path: one PROJ call,
    about 2 us; runs once per ingested message)."""
    return datum.to_enu


def _none_if_inf(x: float) -> float | None:
    return float(x) if x is not None and math.isfinite(x) else None


def plan_to_msg(served: ServedPlan, vessel_id: str, clock: NodeClock, datum: Datum, max_samples: int) -> wire.PlanMsg:
    plan: Plan = served.plan
    tr = plan.trajectory
    n = len(tr)
    idx = np.arange(n)
    if n > max_samples:       # decimate but always keep the final sample
        idx = np.unique(np.r_[np.linspace(0, n - 1, max_samples).round().astype(int), n - 1])
    lat, lon = datum.to_wgs84(tr.east_m[idx], tr.north_m[idx])
    wlat, wlon = datum.to_wgs84(plan.waypoints_enu_m[:, 0], plan.waypoints_enu_m[:, 1])
    t_utc = np.array([clock.to_utc(float(t)) for t in tr.t_s[idx]])
    hz = plan.hazard_along
    hz = np.full(len(idx), float(plan.hazard_max)) if hz is None or len(hz) != n else np.asarray(hz)[idx]
    traj = wire.TrajectoryMsg(
        np.round(t_utc, 3).tolist(), np.round(np.atleast_1d(lat), 8).tolist(), np.round(np.atleast_1d(lon), 8).tolist(),
        np.round(_deg(tr.heading_rad[idx]), 3).tolist(), np.round(np.clip(tr.speed_mps[idx], 0, None), 3).tolist(),
        np.round(tr.curvature_1pm[idx], 6).tolist(), np.round(np.clip(tr.arc_length_m[idx], 0, None), 3).tolist())
    wps = tuple(wire.Waypoint(round(float(a), 8), round(float(b), 8)) for a, b in zip(np.atleast_1d(wlat), np.atleast_1d(wlon)))
    return wire.PlanMsg(
        vessel_id, clock.to_utc(served.adopted_s), plan.plan_id, served.goal_id, served.trigger,
        clock.to_utc(plan.snapshot_stamp_s), float(plan.alpha), float(plan.beta), wps, traj,
        np.round(np.clip(hz, 0, None), 6).tolist(), float(plan.length_m), max(0.0, float(plan.risk_integral)),
        max(0.0, float(plan.cost)), max(0.0, float(plan.hazard_mean)), max(0.0, float(plan.hazard_max)),
        float(np.clip(plan.p_collision_max, 0, 1)), float(np.clip(plan.p_grounding_max, 0, 1)),
        _none_if_inf(plan.min_clearance_land_m), _none_if_inf(plan.min_distance_target_m),
        float(plan.planning_time_s), int(plan.iterations), str(plan.smoothing), _passing(plan.extra or {}),
        float(np.clip(plan.speed_fraction, 0.0, 1.0)), list(plan.fallbacks),
        [str(x)[:80] for x in (plan.extra or {}).get("berth_released") or ()][:50])


def _passing(extra: dict) -> list | None:
    """The plan's passing sides for the wire: hand (+1 winding = the target on our port hand)
    and basis (planner choice, kept from the followed plan, rules of the road, released)."""
    sides = extra.get("passing_sides") or ()
    if not sides:
        return None
    kept, rule = set(extra.get("side_kept") or ()), set(extra.get("side_colreg") or ())
    released = bool(extra.get("side_released"))

    def basis(track_id):
        if released:
            return "released"
        return "kept" if track_id in kept else "rule" if track_id in rule else "free"
    return [{"track_id": str(x.track_id)[:80], "hand": "port" if x.side > 0 else "starboard", "basis": basis(x.track_id)}
            for x in sides[:50]]


def risk_map_to_msg(grid: Any, vessel_id: str, clock: NodeClock, datum: Datum, now_s: float) -> wire.RiskMapMsg:
    east, north = np.asarray(grid.east_m), np.asarray(grid.north_m)
    res = float(grid.resolution_m) if hasattr(grid, "resolution_m") else float(east[1] - east[0])
    lat0, lon0 = datum.to_wgs84(float(east[0]), float(north[0]))
    lat1, lon1 = datum.to_wgs84(float(east[-1]), float(north[-1]))
    pc = np.round(np.clip(grid.p_collision, 0, 1), 4)
    pg = np.round(np.clip(grid.p_grounding, 0, 1), 4)
    return wire.RiskMapMsg(
        vessel_id, clock.to_utc(now_s), clock.to_utc(float(grid.stamp_s)), wire.Waypoint(datum.lat_deg, datum.lon_deg),
        float(east[0]), float(north[0]), res, int(east.size), int(north.size),
        {"lat_min_deg": min(lat0, lat1), "lat_max_deg": max(lat0, lat1),
         "lon_min_deg": min(lon0, lon1), "lon_max_deg": max(lon0, lon1)},
        pc.tolist(), pg.tolist())


def node_datum(cfg: NodeConfig, scenario, given: Datum | None = None) -> Datum:
    """The datum the node's local frame uses: ``given`` (a resolved first own-ship fix) if any,
    else the config's ``[datum]`` (source "config"), else the scenario's."""
    if given is not None:
        return given
    d = cfg.datum
    if d.source == "config":
        return Datum(float(d.lat_deg), float(d.lon_deg))
    if d.source == "ownship":
        raise ValueError(f"{cfg.source}: datum.source = 'ownship' needs the first own-ship fix "
                         "(asv-autonomy run waits for it; in code, pass datum=)")
    return scenario.datum


def wait_for_ownship_datum(cfg: NodeConfig, timeout_s: float | None = None) -> Datum:
    """The first own-ship fix on the node's key, as a datum (rounded to 1e-7 degrees): for
    ``datum.source = "ownship"``.  Opens its own short Zenoh session on the node's config.
    Raises TimeoutError when none arrives within ``datum.wait_s``."""
    import zenoh
    from asv_autonomy.interfaces.zenoh_util import make_config
    got: list[Datum] = []
    done = threading.Event()

    def on_sample(sample):
        if done.is_set():
            return
        try:
            m = wire.decode_ownship_state(sample.payload.to_bytes(), vessel_id=cfg.vessel_id, now_utc_s=None,
                                          limits=cfg.ingest.decode_limits())
            got.append(Datum(round(m.lat_deg, 7), round(m.lon_deg, 7)))
            done.set()
        except (wire.WireError, ValueError) as exc:
            log.info("waiting for the first own-ship fix for the datum: %s", exc)

    wait = cfg.datum.wait_s if timeout_s is None else timeout_s
    log.info("datum.source = ownship: waiting up to %.0f s for the first own-ship fix on %s", wait,
             keys.ownship_state(cfg.vessel_id))
    session = zenoh.open(make_config(cfg.zenoh_json5()))
    try:
        sub = session.declare_subscriber(keys.ownship_state(cfg.vessel_id), on_sample)
        ok = done.wait(wait)
        sub.undeclare()
    finally:
        session.close()
    if not ok:
        raise TimeoutError(f"no own-ship fix on {keys.ownship_state(cfg.vessel_id)} within {wait:.0f} s "
                           "(datum.source = 'ownship')")
    log.info("datum from the first own-ship fix: %.7f, %.7f", got[0].lat_deg, got[0].lon_deg)
    return got[0]


# --------------------------------------------------------------------------- rate-limited rejection log
class RejectLog:
    def __init__(self, window_s: float, clock: Callable[[], float] = time.monotonic):
        self.window_s = window_s
        self.clock = clock
        self._last: dict[str, float] = {}
        self._suppressed: Counter = Counter()
        self._lock = threading.Lock()

    def __call__(self, source: str, reason: str, detail: str) -> None:
        now = self.clock()
        with self._lock:
            last = self._last.get(reason)
            if last is not None and now - last < self.window_s:
                self._suppressed[reason] += 1
                return
            self._last[reason] = now
            n = self._suppressed.pop(reason, 0)
        log.warning("rejected %s message: %s: %s%s", source, reason, printable(detail[:200]),
                    f" (+{n} more since last report)" if n else "")


def printable(text: str) -> str:
    """Control characters escaped: text from the wire cannot start a forged log line."""
    return "".join(c if c.isprintable() else repr(c)[1:-1] for c in str(text))


# --------------------------------------------------------------------------- the node
MAX_MAP_CELLS_PER_AXIS = 250


def _guarded(source: str):
    """Ingest callbacks never raise into Zenoh: a bug on one message is counted
    (``rejected.internal_error``) and logged, and the node carries on."""
    def wrap(fn):
        def inner(self, arg):
            try:
                fn(self, arg)
            except Exception as exc:
                self._count(source, False, "internal_error")
                self.reject_log(source, "internal_error", f"{type(exc).__name__}: {exc}")
                log.debug("ingest %s failed", source, exc_info=True)
        inner.__name__ = fn.__name__
        return inner
    return wrap
@dataclass
class Core:
    """What the node plans with: (planner, checker, risk_mapper) callables."""

    planner: Callable
    checker: Callable | None
    risk_mapper: Callable | None
    close: Callable[[], None] = lambda: None


def plan_checker(cfg: NodeConfig, risk, settings) -> Callable:
    """The node's check of a plan against a newer snapshot: ``checker(plan, snap, from_time_s)``
    (pipeline.check_plan with the replan section's horizon)."""
    from asv_autonomy.planning import pipeline

    def checker(plan, snap, from_time_s):
        return pipeline.check_plan(plan, snap, risk, settings, from_time_s=from_time_s,
                                   target_horizon_s=cfg.replan.check_horizon_s)
    return checker


def pipeline_core(cfg: NodeConfig, chart=None) -> Core:
    """The real planner (imported lazily: numba/pgmpy stay off the import path).
    With ``replan.executor = "process"`` planning runs in a child process (needs ``chart``)."""
    from asv_autonomy.planning import pipeline
    from asv_autonomy.risk.map import risk_map
    from asv_autonomy.risk.model import load_risk_model
    settings, urgent_settings = planner_settings(cfg)
    risk = load_risk_model()

    def planner(snap, plan_id, seed, should_abort=lambda: False, urgent=False):
        st = urgent_settings if urgent else settings
        return pipeline.plan(snap, st, risk, seed=seed, plan_id=plan_id,
                             termination_factory=abortable_terminations(should_abort))

    checker = plan_checker(cfg, risk, settings)

    def risk_mapper(snap):
        # monitors get a downsampled raster: at most MAX_MAP_CELLS_PER_AXIS cells a side
        bb = snap.chart.bounds
        res = max(cfg.publish.risk_map_resolution_m, max(bb.width_m, bb.height_m) / MAX_MAP_CELLS_PER_AXIS)
        return risk_map(snap, risk, resolution_m=res)

    if cfg.replan.executor == "process":
        from asv_autonomy.node.plan_worker import ProcessPlanner
        if chart is None:
            raise ValueError("replan.executor = 'process' needs the chart")
        proc = ProcessPlanner(cfg.planner, chart, urgent_overrides=cfg.replan.urgent_planner)
        return Core(proc, checker, risk_mapper if cfg.publish.risk_map else None, proc.close)
    return Core(planner, checker, risk_mapper if cfg.publish.risk_map else None)


class Node:
    def __init__(self, config: NodeConfig, *, scenario=None, clock: NodeClock | None = None,
                 vehicle: VehicleCommander | None = None, core: Core | None = None, datum: Datum | None = None):
        from asv_autonomy.scenario import load_scenario
        self.config = config
        # where the publish loop's stall report writes every thread's stack (a file with a
        # fileno; None: stderr - journald under systemd); the demo sets it beside its node log
        self.stall_dump = None
        self.stalls = 0
        self.vid = config.vessel_id
        sc = scenario if scenario is not None else load_scenario(config.scenario, config.chart)
        # the local frame's origin ([datum] of the node config; "ownship": resolved by main())
        self.scenario = sc.on_datum(node_datum(config, sc, datum))
        self.datum: Datum = self.scenario.datum
        self._to_enu = fast_enu(self.datum)
        self.clock: NodeClock = clock or make_clock(config.time_source, config.time_rate)
        self.core = core or pipeline_core(config, self.scenario.chart)
        self.limits = config.ingest.decode_limits()
        self.store = TrackStore(config.ingest.track_store())
        self.world = WorldModel(self.datum, self.scenario.chart, self.scenario.limits, self.store,
                                config.ingest.ownship_timeout_s,
                                config.goal.radius_m or self.scenario.goal.radius_m)
        self._initial_goal()
        self.verifier = self._make_verifier()
        # the vehicle link last: it may start threads/sockets that a failed start-up would leak
        if vehicle is None and config.mavlink is not None:
            from asv_autonomy.mavlink.mission import chart_segment_checker

            # static fallback for mission segments (land only) when no plan-specific check applies
            vehicle = create_vehicle(config.mavlink, self.datum, segment_ok=chart_segment_checker(
                self.scenario.chart, self.scenario.limits.land_clearance_m), plan_clock=self.clock.now_s)
        self.vehicle = vehicle if vehicle is not None else create_vehicle(config.mavlink, self.datum)
        wait_scale = 1.0
        if isinstance(self.clock, MessageClock):
            wait_scale = 1.0 / self.clock.rate
        elif isinstance(self.clock, ScaledClock):
            wait_scale = 1.0 / self.clock.speedup
        if wait_scale < 1.0 and config.replan.max_result_age_s * wait_scale < 0.3:
            # results are judged in simulated seconds: at K x speed a 0.1 s plan ages 0.1*K s
            log.warning("replan.max_result_age_s = %.2f simulated s is only %.2f real s at this speed-up: "
                        "plans may be discarded as stale; raise it", config.replan.max_result_age_s,
                        config.replan.max_result_age_s * wait_scale)
        self.replanner = Replanner(self.world, self.core.planner, self.core.checker, self.clock.now_s,
                                   config.replan, self.vehicle, self, wait_scale=wait_scale, datum=self.datum)
        if hasattr(self.vehicle, "set_segment_checker_factory"):
            # mission waypoints are checked against the snapshot the plan was made from (land and
            # every target's domain at the predicted passing time), not just the static chart
            self.vehicle.set_segment_checker_factory(self._segment_checker_for)
        if hasattr(self.vehicle, "set_join_check"):
            # the path from where the boat is onto the leg it is sent along keeps the planner's land
            # clearance (mavlink.join); a boat that cannot join is held and planned for from there
            from asv_autonomy.mavlink.join import JoinModel, chart_join_check
            ps = planner_settings(config)[0]
            self.vehicle.set_join_check(
                chart_join_check(self.scenario.chart, self.scenario.limits.land_clearance_m),
                JoinModel.from_limits(self.scenario.limits, slow_speed_mps=float(ps.start_turn_speed_mps),
                                      start_cone_deg=float(ps.max_start_turn_deg)))
            self.vehicle.set_join_hold_callback(lambda why: self.replanner.poke("join"))
        if hasattr(self.vehicle, "set_plan_clock"):
            # a vehicle made before the node (the demo, the soak) learns the plans' time base here:
            # resuming a mission where the boat is due, and keeping to the schedule, need it
            self.vehicle.set_plan_clock(self.clock.now_s)
        self.received: Counter = Counter()
        self.rejected: Counter = Counter()
        self._count_lock = threading.Lock()
        self._nmea = AisDecoder(config.ingest.nmea_fragment_timeout_s, max_speed_kn=config.ingest.ais_max_speed_kn)
        self._nmea_lock = threading.Lock()
        self._nmea_stamps = Counter()       # which time stamped each NMEA report: tag (c:) or receipt
        self.reject_log = RejectLog(config.ingest.log_window_s)
        # each source's clock against ours: stamps judged and corrected per source (source_clock.py)
        ing = config.ingest
        self.source_clocks = SourceClocks(jitter_s=ing.stamp_jitter_s, max_age_s=ing.max_age_s,
                                          on_receipt=tuple(ing.stamp_on_receipt))
        self._started_mono = time.monotonic()
        self._plan_bytes: bytes | None = None
        self._latest_snapshot: WorldSnapshot | None = None
        self._stop = threading.Event()
        self._status_now = threading.Event()
        self._session = None
        self._decl: list = []
        self._pubs: dict[str, Any] = {}
        self._threads: list[threading.Thread] = []

    # ------------------------------------------------------------------ goal from config
    def _initial_goal(self) -> None:
        g = self.config.goal
        if g.source == "none":
            return
        if g.source == "scenario":
            wps = [(self.scenario.goal.east_m, self.scenario.goal.north_m)]
        elif g.waypoints_enu_m:
            wps = list(g.waypoints_enu_m)
        else:
            wps = [self.datum.to_enu(lat, lon) for lat, lon in g.waypoints_wgs84]
        why = self.world.set_route(g.goal_id, wps, g.radius_m)
        if why is not None:
            raise ValueError(f"{self.config.source}: goal: {why}")

    # ------------------------------------------------------------------ lifecycle
    def start(self) -> "Node":
        import zenoh
        from asv_autonomy.interfaces.zenoh_util import make_config
        self._session = zenoh.open(make_config(self.config.zenoh_json5()))
        s, v = self._session, self.vid
        self._decl += [
            s.declare_subscriber(keys.ownship_state(v), self._on_ownship),
            s.declare_subscriber(keys.ais_tracks_all(v), self._on_ais),
            s.declare_subscriber(keys.radar_tracks_all(v), self._on_radar),
            s.declare_subscriber(keys.ais_nmea(v), self._on_nmea),
            s.declare_subscriber(keys.goal_set(v), self._on_goal_put),
            s.declare_queryable(keys.goal_set(v), self._on_goal_query),
            s.declare_subscriber(keys.hold_set(v), self._on_hold_put),
            s.declare_queryable(keys.hold_set(v), self._on_hold_query),
            s.declare_queryable(keys.plan_current(v), self._on_plan_query),
        ]
        for name, key in (("plan", keys.plan(v)), ("status", keys.status(v)), ("risk_map", keys.risk_map(v)),
                          ("goal_reply", keys.goal_reply(v))):
            self._pubs[name] = s.declare_publisher(key, encoding=zenoh.Encoding(wire.zenoh_encoding(wire.NAMES[name])))
        self._token = s.liveliness().declare_token(keys.alive(v, "node"))
        self.replanner.start()
        t = threading.Thread(target=self._publish_loop, name="node-publish", daemon=True)
        t.start()
        self._threads.append(t)
        log.info("node %s up: listen=%s connect=%s", v, self.config.zenoh.listen, self.config.zenoh.connect)
        return self

    def healthy(self) -> bool:
        """Every worker of the node (ingest/publish threads, the replanner) is alive: what a
        watchdog should check before it says so (asv-autonomy service node)."""
        rp = self.replanner._thread
        return bool(self._threads) and all(t.is_alive() for t in self._threads) and rp is not None and rp.is_alive()

    def stop(self) -> None:
        self._stop.set()
        self._status_now.set()
        self.replanner.stop()
        for t in self._threads:
            t.join(5.0)
        if self.config.publish.stall_report_s > 0:
            faulthandler.cancel_dump_traceback_later()
        try:
            self._publish_status(state_override="stopping")
        except Exception:   # session may already be unusable; stopping must not fail
            log.debug("final status not sent", exc_info=True)
        for d in self._decl:
            try:
                d.undeclare()
            except Exception:
                log.debug("undeclare failed", exc_info=True)
        self._decl.clear()
        if self._session is not None:
            self._session.close()
            self._session = None
        try:
            self.vehicle.close()
        except Exception:
            log.exception("vehicle close failed")
        try:
            self.core.close()
        except Exception:
            log.exception("planner close failed")

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        self.stop()

    # ------------------------------------------------------------------ ingest
    def _count(self, source: str, ok: bool, reason: str = "") -> None:
        with self._count_lock:
            if ok:
                self.received[source] += 1
            else:
                self.rejected[reason] += 1

    def _reject(self, source: str, exc: wire.WireError) -> None:
        self._count(source, False, exc.reason)
        self.reject_log(source, exc.reason, exc.detail)

    def _now_utc(self) -> float | None:
        return self.clock.now_utc_s()

    def _judge_stamp(self, source: str, stamp_utc_s: float) -> float | None:
        """The stamp to use for a message of ``source`` (its clock judged against ours), or None
        when it is rejected (counted and logged here)."""
        v = self.source_clocks.judge(source, stamp_utc_s, self._now_utc())
        if v.stepped:
            log.warning("%s", v.detail)
        note = self.source_clocks.notable(source)
        if note:
            log.warning("%s", note)
        if not v.accepted:
            self._reject(source, wire.WireError(v.reason, v.detail, stamp_utc_s))
            return None
        return v.stamp_utc_s

    @_guarded("ownship")
    def _on_ownship(self, sample) -> None:
        # On a message clock the own-ship stamps are the node's time base: judged against it
        # directly (an offset learned against itself would feed back into it); otherwise against
        # the sender's own clock (source_clock.py), like every other source.
        follows = isinstance(self.clock, MessageClock)
        try:
            m = wire.decode_ownship_state(sample.payload.to_bytes(), vessel_id=self.vid,
                                          now_utc_s=self._now_utc() if follows else None, limits=self.limits)
        except wire.WireError as exc:
            self._reject("ownship", exc)
            if exc.stamp_utc_s is not None:      # out of range against the clock: it may be the clock
                self.clock.observe_rejected_ownship_utc(exc.stamp_utc_s)
            return
        stamp = m.stamp_utc_s if follows else self._judge_stamp("ownship", m.stamp_utc_s)
        if stamp is None:
            return
        self.clock.observe_ownship_utc(stamp)
        e, n = self._to_enu(m.lat_deg, m.lon_deg)
        own = OwnShipState(e, n, math.radians(m.heading_deg), m.speed_mps,
                           None if m.course_deg is None else math.radians(m.course_deg),
                           self.clock.from_utc(stamp))
        if not self.world.set_ownship(own):
            self._reject("ownship", wire.WireError("out_of_order", "older than the own-ship state held", stamp))
            return
        self._count("ownship", True)
        self.replanner.poke()

    @_guarded("ais")
    def _on_ais(self, sample) -> None:
        try:
            m = wire.decode_ais_track(sample.payload.to_bytes(), vessel_id=self.vid, limits=self.limits)
        except wire.WireError as exc:
            self._reject("ais", exc)
            return
        stamp = self._judge_stamp("ais", m.stamp_utc_s)
        if stamp is None:
            return
        e, n = self._to_enu(m.lat_deg, m.lon_deg)
        course = self.datum.true_to_grid_rad(m.lat_deg, m.lon_deg, math.radians(m.course_deg))
        self.store.update_ais(m.mmsi, e, n, m.speed_mps, course, self.clock.from_utc(stamp),
                              length_m=m.length_m, beam_m=m.beam_m, name=m.name)
        self._count("ais", True)
        if self.store.matters(f"ais:{m.mmsi}"):      # a far-off vessel's report changes no plan
            self.replanner.poke()

    @_guarded("radar")
    def _on_radar(self, sample) -> None:
        try:
            m = wire.decode_radar_track(sample.payload.to_bytes(), vessel_id=self.vid, limits=self.limits)
        except wire.WireError as exc:
            self._reject("radar", exc)
            return
        stamp = self._judge_stamp("radar", m.stamp_utc_s)
        if stamp is None:
            return
        e, n = self._to_enu(m.lat_deg, m.lon_deg)
        self.store.update_radar(m.track_id, e, n, m.speed_mps,
                                self.datum.true_to_grid_rad(m.lat_deg, m.lon_deg, math.radians(m.course_deg)),
                                self.clock.from_utc(stamp), length_m=m.length_m, beam_m=m.beam_m)
        self._count("radar", True)
        if self.store.matters(f"radar:{m.track_id}"):
            self.replanner.poke()

    @_guarded("nmea")
    def _on_nmea(self, sample) -> None:
        raw = sample.payload.to_bytes()
        if len(raw) > self.config.ingest.max_nmea_payload_bytes:
            with self._nmea_lock:
                self._nmea.ledger.lines += 1
                self._nmea.ledger.rejected["oversized"] += 1
            self._reject("nmea", wire.WireError("oversized", f"{len(raw)} bytes"))
            return
        now = self.clock.now_s()
        now_utc = self._now_utc()
        poke = False
        with self._nmea_lock:
            dec = self._nmea
            rejected0 = sum(dec.ledger.rejected.values())
            for d in dec.feed(raw, now):
                outcome = self._nmea_update(d, now, now_utc)
                dec.done(d, None if outcome != "stale" else "stale")
                poke = poke or (isinstance(d.update, AisPosition) and self.store.matters(f"ais:{d.update.mmsi}"))
            bad = sum(dec.ledger.rejected.values()) - rejected0
            accepted = dec.ledger.accepted
            last = dec.last_reject
        if bad:
            with self._count_lock:
                self.rejected["bad_nmea"] += bad
            if last is not None:
                self.reject_log("nmea", "bad_nmea", f"{last[0]}: {last[1]}")
        with self._count_lock:
            self.received["nmea"] = accepted
        if poke:
            self.replanner.poke()

    def _nmea_update(self, d, now_s: float, now_utc: float | None) -> str:
        """One decoded AIS message into the store; returns the store's event."""
        u = d.update
        if isinstance(u, AisStatic):
            self.store.update_ais_static(u.mmsi, length_m=u.length_m, beam_m=u.beam_m, name=u.name)
            return "static"
        # the receiver's tag-block time where it is plausible against ours, else the receipt time
        stamp = now_s
        c = d.tag.time_utc_s if d.tag is not None else None
        lim = self.limits
        if c is not None and now_utc is not None and now_utc - lim.max_age_s <= c <= now_utc + lim.max_future_s:
            stamp = min(now_s, self.clock.from_utc(c))
            self._nmea_stamps["tag"] += 1
        else:
            self._nmea_stamps["receipt"] += 1
        course = u.course_or_heading_deg
        speed = u.speed_mps if u.speed_mps is not None and course is not None else 0.0   # no direction: hold it
        course_grid = self.datum.true_to_grid_rad(u.lat_deg, u.lon_deg, math.radians(course or 0.0))
        e, n = self._to_enu(u.lat_deg, u.lon_deg)
        event = self.store.update_ais(u.mmsi, e, n, speed, course_grid, stamp, sar=u.sar)
        if u.sar is not None and event == "new":
            log.warning("search-and-rescue device heard: %s MMSI %09d at %.5f, %.5f", u.sar, u.mmsi, u.lat_deg,
                        u.lon_deg)
        return event

    def nmea_status(self) -> dict:
        with self._nmea_lock:
            st = self._nmea.status()
            st["tag_time_used"] = self._nmea_stamps["tag"]
            st["receipt_time_used"] = self._nmea_stamps["receipt"]
        return st

    def traffic_status(self) -> dict:
        rs, rc = self.store.relevance_stats, self.store.config.relevance
        return {"held": len(self.store), "relevant": int(rs["relevant"]), "over_cap": int(rs["over_cap"]),
                "evicted": int(self.store.evicted), "sar": list(rs["sar"]), "horizon_s": float(rc.horizon_s),
                "reach_m": float(rc.reach_m), "max_targets": int(rc.max_targets)}

    # ------------------------------------------------------------------ operator requests
    def _make_verifier(self):
        """The operator keyring's verifier, or None (every request refused) without ``[command] keys_file``."""
        c = self.config.command
        if not c.keys_file:
            log.warning("no [command] keys_file: every goal, route, hold and resume request over Zenoh will be "
                        "refused (unsigned requests are never accepted)")
            return None
        from asv_autonomy.interfaces.command_auth import Verifier, load_keyring
        keyring = load_keyring(c.keys_file)     # KeyFileError (a ValueError): the caller reports it, no traceback
        return Verifier(keyring, self.vid, max_validity_s=c.max_validity_s, max_skew_s=c.max_skew_s,
                        max_nonces=c.max_nonces)

    def _operator_request(self, source: str, payload: bytes, expect_schema: str, decode):
        """((key id, decoded inner request, reply stamp), None) for a request that verifies and decodes,
        else (None, the refusal reply): counted, logged once per window, nothing changed."""
        now_utc = self._now_utc()
        stamp = now_utc if now_utc is not None else time.time()
        try:
            if self.verifier is None:
                raise wire.WireError("unknown_key", "this node has no operator keyring ([command] keys_file)")
            verified = self.verifier.verify(payload, expect_schema, self.limits)
            # On simulated time an operator's wall-clock stamp is legitimately "off": only a
            # wall-clock node range-checks request stamps.
            check_utc = now_utc if isinstance(self.clock, WallClock) else None
            msg = decode(verified.body, vessel_id=self.vid, now_utc_s=check_utc, limits=self.limits)
        except wire.WireError as exc:
            self._reject(source, exc)
            return None, wire.GoalReplyMsg(self.vid, stamp, "unknown", False, f"{exc.reason}: {exc.detail}"[:500])
        return (verified.key_id, msg, stamp), None

    def handle_goal(self, payload: bytes) -> wire.GoalReplyMsg:
        """A signed goal / route / clear request -> the reply.  Nothing changes unless it verifies."""
        ok, refusal = self._operator_request("goal", payload, "asv.goal_request/v1", wire.decode_goal_request)
        if refusal is not None:
            return refusal
        key_id, m, stamp = ok
        if m.action == "clear":
            self.world.clear_route()
            self._count("goal", True)
            log.info("goal cleared (key %s)", key_id)
            self.replanner.poke()
            return wire.GoalReplyMsg(self.vid, stamp, m.goal_id, True, "goal cleared")
        wps = [self.datum.to_enu(w.lat_deg, w.lon_deg) for w in m.waypoints]
        why = self.world.set_route(m.goal_id, wps, m.radius_m)
        if why is not None:
            self._count("goal", False, "goal_rejected")
            log.info("goal %s rejected: %s", m.goal_id, why)
            return wire.GoalReplyMsg(self.vid, stamp, m.goal_id, False, why[:500])
        self._count("goal", True)
        log.info("goal %s accepted (%d waypoints, key %s)", m.goal_id, len(wps), key_id)
        self.replanner.poke()
        return wire.GoalReplyMsg(self.vid, stamp, m.goal_id, True, "ok")

    def handle_hold(self, payload: bytes) -> wire.GoalReplyMsg:
        """A signed HOLD / RESUME request -> the reply."""
        ok, refusal = self._operator_request("hold", payload, "asv.hold_request/v1", wire.decode_hold_request)
        if refusal is not None:
            return refusal
        key_id, m, stamp = ok
        if m.action == "hold":
            why = f"{m.reason or 'no reason given'} (request {m.request_id}, key {key_id})"
            self.world.set_hold(why)
            log.warning("operator HOLD: %s", why)
        else:
            self.world.set_hold(None)
            log.info("operator RESUME (request %s, key %s)", m.request_id, key_id)
        self._count("hold", True)
        self.replanner.poke()
        return wire.GoalReplyMsg(self.vid, stamp, m.request_id, True, "holding" if m.action == "hold" else "resumed")

    def _reply_query(self, query, handler) -> None:
        try:
            payload = query.payload.to_bytes() if query.payload is not None else b""
            reply = handler(payload)
            query.reply(query.key_expr, wire.encode_goal_reply(reply), encoding=wire.zenoh_encoding("asv.goal_reply/v1"))
        finally:
            # answered: finish the query now, whatever still refers to it (a traceback's frames, say);
            # else it stays open until the garbage collector runs and the asker waits for its timeout
            query.drop()

    @_guarded("goal")
    def _on_goal_query(self, query) -> None:
        self._reply_query(query, self.handle_goal)

    @_guarded("goal")
    def _on_goal_put(self, sample) -> None:
        self._pubs["goal_reply"].put(wire.encode_goal_reply(self.handle_goal(sample.payload.to_bytes())))

    @_guarded("hold")
    def _on_hold_query(self, query) -> None:
        self._reply_query(query, self.handle_hold)

    @_guarded("hold")
    def _on_hold_put(self, sample) -> None:
        self._pubs["goal_reply"].put(wire.encode_goal_reply(self.handle_hold(sample.payload.to_bytes())))

    @_guarded("plan_query")
    def _on_plan_query(self, query) -> None:
        try:
            b = self._plan_bytes
            if b is None or self.replanner.served is None:
                query.reply_err(b'{"error":"no plan"}', encoding="application/json")
            else:
                query.reply(query.key_expr, b, encoding=wire.zenoh_encoding("asv.plan/v1"))
        finally:
            query.drop()

    # ------------------------------------------------------------------ replanner events
    def _segment_checker_for(self, plan: Plan):
        from asv_autonomy.mavlink.mission import plan_segment_checker

        served = self.replanner.served
        if served is None or served.plan.plan_id != plan.plan_id:
            return None
        return plan_segment_checker(plan, served.snapshot)

    def on_plan(self, served: ServedPlan) -> None:
        msg = plan_to_msg(served, self.vid, self.clock, self.datum, self.config.publish.plan_max_samples)
        b = wire.encode_plan(msg)
        self._plan_bytes = b
        pub = self._pubs.get("plan")
        if pub is not None:
            pub.put(b)
        relaxed = served.plan.fallbacks
        log.info("plan %s adopted (%s): D=%.1f m, hazard max %.3f, %.0f ms%s", served.plan.plan_id, served.trigger,
                 served.plan.length_m, served.plan.hazard_max, 1e3 * served.plan.planning_time_s,
                 f", found without: {', '.join(relaxed)}" if relaxed else "")

    def on_state(self, state: str, reason: str, alarm: bool) -> None:
        (log.warning if alarm else log.info)("state %s: %s", state, reason)
        self._status_now.set()

    def on_snapshot(self, snapshot: WorldSnapshot) -> None:
        self._latest_snapshot = snapshot

    # ------------------------------------------------------------------ publishing
    def status_msg(self, state_override: str | None = None) -> wire.StatusMsg:
        rp = self.replanner
        served = rp.served
        now = self.clock.now_s()
        with self._count_lock:
            received, rejected = dict(self.received), dict(self.rejected)
        route = self.world.route()
        try:
            vehicle = dict(self.vehicle.status())
        except Exception as exc:     # a broken link must not take status down
            vehicle = {"error": str(exc)[:200]}
        now_utc = self._now_utc()
        own = self.world.ownship()
        enc = None
        if own is not None:
            enc = [{"track_id": e.track_id, "range_m": round(e.range_m, 2), "tcpa_s": round(e.tcpa_s, 2),
                    "dcpa_m": round(e.dcpa_m, 2)} for e in self.store.encounters(own, now, self.scenario.chart.bounds,
                                                                   self.scenario.limits.max_speed_mps)[:10]]
        alarm, reason = bool(rp.alarm), str(rp.reason)
        if vehicle.get("alarm"):       # e.g. a signing key mismatch: the autopilot does not hear us
            alarm, reason = True, f"vehicle link: {vehicle['alarm']}; {reason}"
        return wire.StatusMsg(
            self.vid, now_utc if now_utc is not None else time.time(), state_override or rp.state, alarm,
            reason[:500], time.monotonic() - self._started_mono,
            served.plan.plan_id if served else None,
            max(0.0, now - served.adopted_s) if served else None,
            route.goal_id if route else None, received, rejected, dict(rp.replans), rp.planner_stats(),
            self.store.counts(), vehicle, enc, rp.progress.as_dict() if rp.progress is not None else None,
            self.source_clocks.status() or None, self.nmea_status(), self.traffic_status())

    def _publish_status(self, state_override: str | None = None) -> None:
        pub = self._pubs.get("status")
        if pub is not None:
            pub.put(wire.encode_status(self.status_msg(state_override)))

    def _publish_risk_map(self) -> None:
        snap = self._latest_snapshot
        if snap is None or self.core.risk_mapper is None:
            return
        grid = self.core.risk_mapper(snap)
        self._pubs["risk_map"].put(wire.encode_risk_map(
            risk_map_to_msg(grid, self.vid, self.clock, self.datum, self.clock.now_s())))

    def _watch_stall(self, last_s: float, now_s: float) -> None:
        """Re-arm the stall report (faulthandler's timer thread needs no GIL: when a C call holds
        it, or the process is starved, the stacks still come out); say so when the loop was late."""
        stall_s = self.config.publish.stall_report_s
        if stall_s <= 0:
            return
        f = self.stall_dump if self.stall_dump is not None else sys.__stderr__
        if now_s - last_s > stall_s:
            self.stalls += 1
            log.warning("node stalled: the publish loop came round %.1f s late (every %.1f s expected); "
                        "every thread's stack was written to %s", now_s - last_s,
                        self.config.publish.status_period_s, getattr(f, "name", "stderr"))
        if f is not None:
            try:
                faulthandler.dump_traceback_later(stall_s, repeat=False, file=f, exit=False)
            except (ValueError, OSError, AttributeError):   # no usable fileno (e.g. captured stderr)
                pass

    def _publish_loop(self) -> None:
        p = self.config.publish
        next_status = 0.0
        next_map = time.monotonic() + p.risk_map_period_s
        last = time.monotonic()
        while not self._stop.is_set():
            now = time.monotonic()
            self._watch_stall(last, now)
            last = now
            if now >= next_status or self._status_now.is_set():
                self._status_now.clear()
                try:
                    self._publish_status()
                except Exception:
                    log.exception("status publish failed")
                next_status = now + p.status_period_s
            if p.risk_map and now >= next_map:
                try:
                    self._publish_risk_map()
                except Exception:
                    log.exception("risk map publish failed")
                next_map = now + p.risk_map_period_s
            self._status_now.wait(max(0.01, min(next_status, next_map if p.risk_map else next_status) - time.monotonic()))
            self.store.expire(self.clock.now_s())


# --------------------------------------------------------------------------- CLI
def configure_parser(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--config", default=None, help="node TOML (default: the shipped loopback config)")
    parser.add_argument("--listen", action="append", default=None, help="override zenoh listen endpoint(s)")
    parser.add_argument("--connect", action="append", default=None, help="override zenoh connect endpoint(s)")
    parser.add_argument("--vessel-id", default=None, help="override node.vessel_id")
    parser.add_argument("--check-config", action="store_true", help="validate the config (and planner settings) and exit")


def _overrides(cfg: NodeConfig, args) -> NodeConfig:
    from dataclasses import replace
    z = cfg.zenoh
    if args.listen is not None:
        z = replace(z, listen=tuple(args.listen))
    if args.connect is not None:
        z = replace(z, connect=tuple(args.connect))
    cfg = replace(cfg, zenoh=z)
    if args.vessel_id:
        keys.check_id(args.vessel_id, "vessel_id")
        cfg = replace(cfg, vessel_id=args.vessel_id)
    return cfg


def _check_signing_config(cfg: NodeConfig) -> None:
    """`run` refuses a signing key it cannot trust and says loudly when the link is unsigned."""
    from asv_autonomy.node.config import ConfigError
    if cfg.mavlink is None:
        return
    from asv_autonomy.mavlink.signing import mavlink_key_problem
    why = mavlink_key_problem(cfg.mavlink)
    if why:
        raise ConfigError(f"{cfg.source}: {why}")
    if cfg.mavlink.get("signing_key_file"):
        from asv_autonomy.mavlink.signing import load_key
        try:
            load_key(cfg.mavlink["signing_key_file"])
        except (OSError, ValueError) as exc:        # unreadable, not UTF-8, empty
            raise ConfigError(f"{cfg.source}: mavlink.signing_key_file: {exc}") from None
    else:
        log.warning("MAVLINK SIGNING IS OFF (%s has no [mavlink] signing_key_file): anyone who reaches %s can "
                    "command the autopilot; `asv-autonomy service node` refuses this on a boat",
                    cfg.source, cfg.mavlink.get("url"))


def main(args) -> int:
    from asv_autonomy.node.config import ConfigError
    from asv_autonomy.scenario import ScenarioError
    try:
        cfg = _overrides(load_config(args.config), args)
        planner_settings(cfg)
        from asv_autonomy.node.config import tls_file_problems
        missing = tls_file_problems(cfg)
        if missing:     # TLS configured but its files absent: refuse, never fall back or retry forever
            raise ConfigError(f"{cfg.source}: " + "; ".join(missing))
        _check_signing_config(cfg)
        if args.check_config:
            from asv_autonomy.scenario import load_scenario
            load_scenario(cfg.scenario, cfg.chart)
            print(f"{cfg.source}: ok")      # CLI output, not library code
            return 0
        datum = wait_for_ownship_datum(cfg) if cfg.datum.source == "ownship" else None
        node = Node(cfg, datum=datum)
    except (ConfigError, ScenarioError, ValueError, OSError) as exc:
        log.error("%s", exc)
        return 2
    except TimeoutError as exc:
        log.error("%s", exc)
        return 1
    stop = threading.Event()

    def _sig(signum, frame):
        stop.set()

    signal.signal(signal.SIGTERM, _sig)
    signal.signal(signal.SIGINT, _sig)
    try:
        node.start()
    except Exception as exc:       # e.g. the listen port is taken
        log.error("node failed to start: %s", exc)
        node.stop()
        return 1
    try:
        while not stop.wait(0.5):
            pass
    finally:
        node.stop()
    return 0
