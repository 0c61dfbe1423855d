"""Re-plan one moment of a recorded demo run: `asv-autonomy plan RUN.jsonl.gz --at T`.

A failing seed of `bench safety` leaves a recording (and the node's log) behind.  The log
says *that* a plan was discarded or a search failed at simulated time T; this rebuilds the
node's world at T from the recorded messages and plans there again, so *why* can be looked
at - with the node's settings, or with some changed (``--set planner.KEY=VALUE``).

The world is rebuilt the way the node built it: every own-ship, AIS, radar and NMEA sample
recorded up to T goes through the node's own ingest handlers (the same decoders, range
checks, track store and message clock) in recorded order, with the clock driven by the
recorded arrival times.  The plan the node was following at T is rebuilt from the newest plan
message before T (its decimated trajectory, waypoints, speed fraction; its passing sides are
recomputed from its trajectory against the tracks held when it arrived) and re-checked with
the node's plan check, then handed to the planner as the reference path, as the replanner
does.  Not reproduced: the replanner's give-way state and the planner's wall-clock budgets
(a search cut by time on the boat may get further here, or less far).
"""

from __future__ import annotations

import argparse
import json
import math
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from asv_autonomy.monitor.record import RecordingError, payload_of, read_recording
from asv_autonomy.interfaces import keys, wire

RECORDING_SUFFIXES = (".jsonl", ".jsonl.gz")


class ReplayError(ValueError):
    """The recording cannot be replayed at that time (a clear message for the user)."""


def is_recording(ref: str) -> bool:
    return str(ref).endswith(RECORDING_SUFFIXES)


@dataclass(frozen=True)
class ReplayPoint:
    """The node's world at ``at_s`` simulated seconds into a recorded run."""
    at_s: float
    header: dict
    config: object                # NodeConfig the demo's node ran with (no MAVLink link)
    scenario: object
    snapshot: object              # WorldSnapshot at at_s, with the followed plan as its reference
    followed: object | None       # Plan rebuilt from the newest plan message before at_s
    followed_msg: wire.PlanMsg | None
    next_msg: wire.PlanMsg | None  # the node's first plan published after at_s
    fed: dict                     # source -> samples fed; "rejected" -> node's reject counts
    clock_epoch_utc_s: float      # a message stamped u UTC is u - epoch simulated seconds into the run


class _Sample:
    """What a Zenoh subscriber callback reads off a sample: ``payload.to_bytes()``."""

    def __init__(self, raw: bytes):
        self.payload = self
        self._raw = raw

    def to_bytes(self) -> bytes:
        return self._raw


def _header_settings(header: dict, speedup: float | None, alpha: float | None, seed: int | None,
                     node_sets=()):
    missing = [k for k in ("scenario", "vessel_id") if k not in header]
    if missing:
        raise ReplayError(f"the recording's header lacks {', '.join(missing)}: it was not made by "
                          "`asv-autonomy demo --record`")
    speedup = header.get("speedup") if speedup is None else speedup
    if speedup is None:
        raise ReplayError("the recording's header does not say the demo's speed-up: give --speedup")
    if not (isinstance(speedup, (int, float)) and speedup > 0):
        raise ReplayError(f"speed-up must be > 0, got {speedup!r}")
    return argparse.Namespace(scenario=header["scenario"], vessel_id=header["vessel_id"],
                              speedup=float(speedup), alpha=header.get("alpha") if alpha is None else alpha,
                              seed=int(header.get("seed", 0) if seed is None else seed), signing_key=None,
                              # the demo's --set (recorded since the track filter came), then the replay's
                              node_set=[str(x) for x in header.get("node_set") or ()] + [str(x) for x in node_sets])


def clock_epoch_utc_s(header: dict, records: list[dict], ownship_key: str, speedup: float) -> float:
    """The simulated clock's epoch: from the header, or (recordings made before it was written
    there) from the own-ship samples, each stamped ``epoch + t`` and arriving at wall time
    ``epoch + t / K``: ``epoch = (K * arrival - stamp) / (K - 1)``, the median over the first
    samples (delivery latency shifts it by milliseconds)."""
    if "clock_epoch_utc_s" in header:
        return float(header["clock_epoch_utc_s"])
    if speedup <= 1.0:
        raise ReplayError("the recording's header does not give the clock epoch, and at speed-up 1 it "
                          "cannot be told from the messages")
    est = []
    for rec in records:
        if rec.get("key") == ownship_key and rec.get("kind") == "put" and "utc" in rec and "text" in rec:
            try:
                stamp = float(json.loads(rec["text"])["stamp_utc_s"])
            except (ValueError, KeyError, TypeError):
                continue
            est.append((speedup * float(rec["utc"]) - stamp) / (speedup - 1.0))
            if len(est) >= 50:
                break
    if not est:
        raise ReplayError("no own-ship state in the recording")
    return float(np.median(est))


def recording_t_of_sim_s(header: dict, records: list[dict], sim_s: float, vessel_id: str | None = None) -> float:
    """A recording's ``t`` (wall seconds since it started) of simulated time ``sim_s`` of the demo
    run it recorded: the sample that arrived then (``plot --sim-at``)."""
    speedup = header.get("speedup")
    if not (isinstance(speedup, (int, float)) and speedup > 0):
        raise ReplayError("the recording's header does not say the demo's speed-up (made before it was "
                          "written there): use --at S, wall seconds since the recording started")
    vid = vessel_id or header.get("vessel_id", "")
    epoch = clock_epoch_utc_s(header, records, keys.ownship_state(vid), float(speedup))
    return epoch + float(sim_s) / float(speedup) - float(header.get("started_utc_s", 0.0))


def node_config_for(ns: argparse.Namespace, scenario, planner_overrides: dict | None = None):
    """The demo node's configuration (demo._node_config), without its MAVLink link, with
    ``planner_overrides`` applied and validated as the node validates its own."""
    from asv_autonomy.node.config import planner_settings
    from asv_autonomy_tools.demo import _node_config
    cfg = _node_config(ns, scenario, 0, "tcp:127.0.0.1:1")
    cfg = replace(cfg, mavlink=None, planner={**cfg.planner, **(planner_overrides or {})})
    planner_settings(cfg)          # raises ConfigError (a ValueError) on a bad override
    return cfg


def plan_from_msg(msg: wire.PlanMsg, datum, from_utc, targets=(), safety_radius_m: float = 0.0):
    """A :class:`Plan` from a published plan message: what the replanner holds as "served", to
    the resolution the message carries (``publish.plan_max_samples`` trajectory samples)."""
    from asv_autonomy.planning.rules.passing_sides import passing_sides
    from asv_autonomy.planning.types import Plan, Trajectory
    tr = msg.trajectory
    east, north = (np.atleast_1d(np.asarray(a, dtype=float)) for a in datum.to_enu(np.asarray(tr.lat_deg),
                                                                                   np.asarray(tr.lon_deg)))
    t_s = np.array([from_utc(u) for u in tr.t_utc_s], dtype=float)
    traj = Trajectory(t_s, east, north, np.radians(np.asarray(tr.heading_deg, dtype=float)),
                      np.asarray(tr.speed_mps, dtype=float), np.asarray(tr.curvature_1pm, dtype=float),
                      np.asarray(tr.arc_length_m, dtype=float))
    we, wn = datum.to_enu(np.array([w.lat_deg for w in msg.waypoints]), np.array([w.lon_deg for w in msg.waypoints]))
    wps = np.column_stack([np.atleast_1d(we), np.atleast_1d(wn)])
    sides = passing_sides(east, north, t_s, targets, safety_radius_m) if len(targets) else ()
    inf = float("inf")
    return Plan(msg.plan_id, from_utc(msg.snapshot_utc_s), msg.alpha, msg.beta, wps, np.column_stack([east, north]),
                traj, msg.length_m, msg.risk_integral, msg.cost, msg.hazard_mean, msg.hazard_max,
                msg.p_collision_max, msg.p_grounding_max,
                inf if msg.min_clearance_land_m is None else msg.min_clearance_land_m,
                inf if msg.min_distance_target_m is None else msg.min_distance_target_m,
                msg.planning_time_s, msg.iterations, 0, msg.smoothing,
                hazard_along=np.asarray(msg.hazard_along, dtype=float),
                relaxations=tuple(msg.fallbacks or ()),
                extra={"speed_fraction": 1.0 if msg.speed_fraction is None else float(msg.speed_fraction),
                       "passing_sides": tuple(sides), "from_message": True,
                       # read by node.replanner until it reads Plan.relaxations
                       "escape": "escape" in (msg.fallbacks or ()),
                       "side_released": "side_released" in (msg.fallbacks or ())})


class Replayer:
    """The node's ingest, fed a recording's samples in recorded order up to a time; moves only
    forward (:meth:`feed_until`), so a sweep over a run is one pass (``truth.trace``)."""

    def __init__(self, path: str | Path, *, speedup: float | None = None, alpha: float | None = None,
                 seed: int | None = None, planner_overrides: dict | None = None, node_sets=()):
        from asv_autonomy.node.app import Core, Node
        from asv_autonomy.node.clock import MessageClock
        from asv_autonomy.scenario import load_scenario

        try:
            header, records = read_recording(path)
        except RecordingError as exc:
            raise ReplayError(str(exc)) from None
        ns = _header_settings(header, speedup, alpha, seed, node_sets)
        self.header, self.records, self.speedup = header, records, ns.speedup
        self.epoch = clock_epoch_utc_s(header, records, keys.ownship_state(ns.vessel_id), ns.speedup)
        ref = Path(ns.scenario)
        if not ref.is_absolute() and not ref.exists() and (Path(path).parent / ref).exists():
            ns.scenario = str(Path(path).parent / ref)     # bench safety keeps the scene beside the recording
        self.scenario = load_scenario(ns.scenario)
        self.config = node_config_for(ns, self.scenario, planner_overrides)
        self._wall = [0.0]
        self.clock = MessageClock(ns.speedup, monotonic=lambda: self._wall[0])
        # no planner, checker or vehicle: only the node's ingest is used
        self.node = node = Node(self.config, scenario=self.scenario, clock=self.clock, core=Core(None, None, None))
        v = ns.vessel_id
        self.ownship_key, self.ais_prefix = keys.ownship_state(v), keys.ais_tracks_all(v)[:-1]
        self._handlers = {self.ownship_key: ("ownship", node._on_ownship), keys.ais_nmea(v): ("nmea", node._on_nmea)}
        self._prefixes = ((self.ais_prefix, "ais", node._on_ais),
                          (keys.radar_tracks_all(v)[:-1], "radar", node._on_radar))
        self.plan_key = keys.plan(v)
        node.replanner.poke = lambda *a, **k: None      # nothing plans while the world is rebuilt
        self.fed: dict = {"ownship": 0, "ais": 0, "radar": 0, "nmea": 0, "plan": 0}
        self.followed_msg: wire.PlanMsg | None = None
        self.followed_targets: tuple = ()               # the tracks held when followed_msg arrived
        self._i = 0

    def sim_s(self, arrival_utc: float) -> float:
        """Simulated seconds into the run at which a sample that arrived at ``arrival_utc`` was sent."""
        return (arrival_utc - self.epoch) * self.speedup

    def feed_until(self, at_s: float) -> None:
        """Feed every sample recorded up to simulated time ``at_s``; the node's clock is then at ``at_s``."""
        recs = self.records
        while self._i < len(recs):
            rec = recs[self._i]
            if rec.get("ch") != "data" or rec.get("kind") != "put" or "utc" not in rec:
                self._i += 1
                continue
            utc = float(rec["utc"])
            if self.sim_s(utc) > at_s:
                break
            self._i += 1
            self._wall[0] = utc
            raw = payload_of(rec)
            if raw is None:
                continue
            key = rec["key"]
            hit = self._handlers.get(key)
            if hit is None:
                hit = next(((name, fn) for pre, name, fn in self._prefixes if key.startswith(pre)), None)
            if hit is not None:
                self.fed[hit[0]] += 1
                hit[1](_Sample(raw))
            elif key == self.plan_key:
                try:
                    msg = wire.decode_plan(raw)
                except wire.WireError:
                    continue
                self.followed_msg = msg
                self.fed["plan"] += 1
                self.followed_targets = self.node.store.targets(self.clock.from_utc(msg.snapshot_utc_s))
        self._wall[0] = self.epoch + at_s / self.speedup    # the node's clock at T (extrapolated past the last sample)

    def next_plan_msg(self) -> wire.PlanMsg | None:
        """The node's first plan published after the samples fed so far."""
        for rec in self.records[self._i:]:
            if rec.get("ch") == "data" and rec.get("kind") == "put" and rec.get("key") == self.plan_key:
                try:
                    return wire.decode_plan(payload_of(rec))
                except wire.WireError:
                    return None
        return None

    def close(self) -> None:
        self.node.vehicle.close()


def replay_point(path: str | Path, at_s: float, *, speedup: float | None = None, alpha: float | None = None,
                 seed: int | None = None, planner_overrides: dict | None = None, node_sets=()) -> ReplayPoint:
    """The node's world ``at_s`` simulated seconds into the recorded run at ``path``.  ``node_sets``:
    ``replan.KEY=VALUE`` / ``ingest.KEY=VALUE`` items changing the node's settings (after the
    ones the demo ran with, which its recording's header gives)."""
    from asv_autonomy.node.world_model import NotReady

    if not (math.isfinite(at_s) and at_s >= 0):
        raise ReplayError(f"--at must be a time >= 0 s into the run, got {at_s!r}")
    r = Replayer(path, speedup=speedup, alpha=alpha, seed=seed, planner_overrides=planner_overrides,
                 node_sets=node_sets)
    try:
        r.feed_until(at_s)
        if r.fed["ownship"] == 0:
            raise ReplayError(f"no own-ship state recorded before t={at_s:g} s")
        try:
            snap, gv, route = r.node.world.snapshot(r.clock.now_s())
        except NotReady as exc:
            raise ReplayError(f"the node had no world to plan in at t={at_s:g} s: {exc.reason}") from None
        followed, followed_msg, scenario = None, r.followed_msg, r.scenario
        if followed_msg is not None and followed_msg.goal_id == route.goal_id:
            followed = plan_from_msg(followed_msg, scenario.datum, r.clock.from_utc, r.followed_targets,
                                     float(scenario.limits.safety_radius_m))
            snap = replace(snap, reference_path_enu_m=followed.waypoints_enu_m,
                           reference_speed_fraction=followed.speed_fraction,
                           reference_sides=tuple(followed.extra["passing_sides"]),
                           reference_lead_enu_m=_followed_lead(followed, snap))
        fed = dict(r.fed, rejected=dict(r.node.rejected))
        return ReplayPoint(float(at_s), r.header, r.config, scenario, snap, followed, followed_msg,
                           r.next_plan_msg(), fed, r.epoch)
    finally:
        r.close()


def describe(point: ReplayPoint) -> list[str]:
    """Lines on the world at T: own ship, goal, each target's range and closest approach."""
    s = point.snapshot
    o = s.ownship
    lines = [f"t={point.at_s:.1f} s: own ship ({o.east_m:.1f}, {o.north_m:.1f}) m, {o.speed_mps:.2f} m/s, "
             f"heading {math.degrees(o.heading_rad) % 360:.0f} deg; goal ({s.goal.east_m:.0f}, "
             f"{s.goal.north_m:.0f}) m; safety radius {s.limits.safety_radius_m:g} m"]
    from asv_autonomy.world.tracks import cpa
    ve, vn = o.velocity_mps
    for t in s.targets:
        te, tn = t.velocity_mps
        e, n = t.position_at(s.stamp_s)            # a track is as old as its last report
        de, dn = float(e) - o.east_m, float(n) - o.north_m
        tcpa, dcpa = (float(x) for x in cpa(de, dn, te - ve, tn - vn))
        lines.append(f"  {t.track_id}: range {math.hypot(de, dn):.1f} m, {t.speed_mps:.2f} m/s course "
                     f"{math.degrees(t.course_rad) % 360:.0f} deg, "
                     f"DCPA {dcpa:.1f} m in {tcpa:.1f} s (constant velocity)"
                     + (f", extra berth {t.berth_extra_m:g} m (turned)" if t.berth_extra_m else ""))
    f = point.fed
    rej = f.get("rejected") or {}
    lines.append("  fed: " + ", ".join(f"{k} {f[k]}" for k in ("ownship", "ais", "radar", "nmea", "plan"))
                 + (f"; rejected {sum(rej.values())} ({', '.join(f'{k} {n}' for k, n in rej.items())})" if rej else ""))
    return lines


def run(args) -> int:
    """`asv-autonomy plan RECORDING --at T`; returns the exit code."""
    import sys
    from asv_autonomy.node.app import plan_checker
    from asv_autonomy.node.config import planner_settings
    from asv_autonomy.planning import pipeline
    from asv_autonomy_tools.export import write_plan_files
    from asv_autonomy_tools.export import plan_to_dict
    from asv_autonomy.planning.types import PlanningError
    from asv_autonomy.risk.model import load_risk_model

    if args.at_s is None:
        print("error: a recording needs --at T (simulated seconds into the run, the node log's t) or --truth",
              file=sys.stderr)
        return 2
    from asv_autonomy.planning.settings import parse_section_overrides
    try:
        # planner.KEY (or a bare KEY) changes the planner; replan. / ingest. the node's other settings
        sections = parse_section_overrides(args.set, ("planner", "replan", "ingest"))
        overrides = sections["planner"]
        node_sets = [str(x) for x in args.set if _section(x) in NODE_SET_SECTIONS]
        for name, value in (("alpha", args.alpha), ("beta", args.beta), ("iterations", args.iterations),
                            ("time_budget_s", args.time_budget_s), ("hard_risk_limit", args.hard_risk_limit)):
            if value is not None:
                overrides[name] = value
        point = replay_point(args.scenario, args.at_s, speedup=args.speedup, seed=args.seed, planner_overrides=overrides,
                             node_sets=node_sets)
        settings, urgent_settings = planner_settings(point.config)
        risk = load_risk_model(args.bbn, cache_dir=args.bbn_cache)
    except (ValueError, OSError) as exc:      # ReplayError, ScenarioError, ConfigError are ValueErrors
        print(f"error: {exc}", file=sys.stderr)
        return 2
    for line in describe(point):
        print(line)
    if getattr(args, "escapes", False):
        from asv_autonomy_tools.experiments.avoidability import at_recorded_moment
        print(at_recorded_moment(point).describe())
    snap, cfg = point.snapshot, point.config
    if point.followed is not None:
        f = point.followed
        chk = plan_checker(cfg, risk, settings)(f, snap, snap.stamp_s)
        made = point.followed_msg.snapshot_utc_s - point.clock_epoch_utc_s
        verdict = "still valid" if chk.valid else f"INVALID: {chk.reason}"
        print(f"followed plan {f.plan_id} (made at t={made:.1f} s, speed fraction {f.speed_fraction:g}): {verdict}; "
              f"min distance to target {chk.min_target_distance_m:.1f} m" + (f"; later: {chk.later}" if chk.later else ""))
    else:
        print("followed plan: none (no plan of this goal was published before t)")
    if point.next_msg is not None:
        n = point.next_msg
        print(f"the node's next plan: {n.plan_id} ({n.trigger}) made at t={n.snapshot_utc_s - point.clock_epoch_utc_s:.1f} s")
    st = urgent_settings if args.urgent else settings
    seed = int(cfg.replan.seed) if args.seed is None else int(args.seed)
    # The planner's budgets are wall-clock: a first plan in a fresh process also loads the
    # compiled kernels it needs (seconds on a cold cache) and would be cut short by its own
    # budgets.  The node plans warm (the demo warms it up): so plan once here first.
    try:
        pipeline.plan(snap, st, risk, seed=seed + 1, plan_id="warm-up")
    except PlanningError:
        pass
    try:
        p = pipeline.plan(snap, st, risk, seed=seed, plan_id=f"replay-{args.at_s:g}", keep_tree=not args.no_png)
    except PlanningError as exc:
        print(f"no plan at t={args.at_s:g} s: {exc.code}: {exc.message}")
        return 3
    sc = point.scenario
    doc = plan_to_dict(p, sc.datum, scenario=sc.name, seed=seed)
    doc["replay"] = {"recording": str(args.scenario), "at_s": args.at_s, "urgent": bool(args.urgent),
                     "planner_overrides": overrides, "node_sets": node_sets,
                     "followed_plan": None if point.followed is None else point.followed.plan_id}
    wrote = write_plan_files(Path(args.out), p, doc, sc, snap, risk, png=not args.no_png, followed=point.followed,
                             title=f"{sc.name}: re-planned at t={args.at_s:g} s of {Path(args.scenario).name}")
    m = doc["metrics"]
    print(f"re-planned: D={m['D_m']:.1f} m  J={m['J']:.2f}  max h={m['hazard_max']:.3f}  min distance to target "
          f"{p.min_distance_target_m:.1f} m  speed fraction {p.speed_fraction:g}  "
          f"{1000 * m['planning_time_s']:.0f} ms ({p.iterations} it, {p.smoothing})")
    print(wrote)
    return 0


# --set sections that change the node (its ingest, its replanner) rather than the planner
NODE_SET_SECTIONS = ("replan", "ingest")


def _section(item) -> str:
    """The section of a ``SECTION.KEY=VALUE`` item ("" for a bare KEY=VALUE)."""
    key = str(item).split("=", 1)[0].strip()
    return key.split(".", 1)[0] if "." in key else ""


def parse_time_range(text: str) -> tuple[float | None, float | None, float]:
    """"FROM:TO[:STEP]" (either end may be left empty) -> (from, to, step); step defaults to 0.5 s."""
    parts = str(text).split(":")
    if len(parts) not in (2, 3):
        raise ReplayError(f"--truth wants FROM:TO or FROM:TO:STEP (simulated seconds), got {text!r}")
    try:
        vals = [float(p) if p.strip() else None for p in parts]
    except ValueError:
        raise ReplayError(f"--truth wants numbers in FROM:TO[:STEP], got {text!r}") from None
    if any(v is not None and not math.isfinite(v) for v in vals):
        raise ReplayError(f"--truth wants finite times, got {text!r}")
    step = vals[2] if len(vals) == 3 and vals[2] is not None else 0.5
    if not step > 0:
        raise ReplayError(f"--truth's STEP must be > 0 s, got {text!r}")
    return vals[0], vals[1], step


def _followed_lead(followed, snap):
    """The followed plan's standstill lead point, as far as its message tells: the plan message
    does not carry Plan.extra, so a first leg no longer than the standstill lead, with the boat
    still stopped, is taken for one (the node's own record is exact)."""
    from asv_autonomy.planning.core.problem import under_way
    from asv_autonomy.planning.turning import STANDSTILL_LEAD_M
    w = np.asarray(followed.waypoints_enu_m, dtype=float).reshape(-1, 2)
    if len(w) < 3 or under_way(snap.ownship) or not 1e-6 < float(np.hypot(*(w[1] - w[0]))) <= STANDSTILL_LEAD_M + 0.01:   # (mm on the wire)
        return None
    return float(w[1, 0]), float(w[1, 1])
