"""Lock-step closed loop: one encounter, every participant in this process, simulated time
advancing only when each has done its work for the step.

    step k -> k+1 (DT_S = 0.05 s, the simulated autopilot's physics step):
      autopilot physics + guidance (sim_bridge.autopilot), its MAVLink telemetry
        -> the telemetry bridge (asv_autonomy.feeds.telemetry) -> own-ship state, wire-encoded
      every 0.1 s: traffic (sim_bridge.traffic, seeded AIS / NMEA / radar with noise and dropouts),
        wire-encoded; the ground truth (sim_bridge.truth)
        -> every message through the node's own ingest handlers (decode, source clocks, track store)
      the GUIDED commander: the served plan's PathFollower setpoints into the autopilot's
        MAVLink handler (SET_POSITION_TARGET_GLOBAL_INT, DO_SET_MODE, ARM: the same messages)
      the node's Replanner.step(), when its worker would run (poked, or every check period)

The planner runs in the replanner's step as in the node (``pipeline.plan`` on the node's settings)
but terminates on iteration budgets only (``bench_freeze.DETERMINISTIC``), so the same inputs give
the same plan on any machine.  Its latency is charged to simulated time: the planner computes,
then the world runs on for the :class:`LatencyModel`'s latency while the boat keeps following the
previous plan, the inputs that arrive meanwhile may supersede the plan in flight exactly as in
the node (the replanner's own ``should_abort``), and only then does the replanner see the result
and decide whether to adopt it.  Nothing reads the wall clock, so a run gives the same result
at any speed and on any machine load (``pace``: at most K times real time, to show it).

What differs from the wall-clock loop (``demo``): no sockets (MAVLink messages are handed over
as objects in the step they are sent; Zenoh samples too), the commander's GUIDED path is its
lock-step counterpart :class:`LockstepGuided` (the real one is a worker thread on a link), and
time has a 0.05 s grain (a latency is rounded up to it).
"""

from __future__ import annotations

import argparse
import math
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

DT_S = 0.05                 # the simulated autopilot's physics step (AutopilotConfig.dt_s)
TRAFFIC_EVERY = 2           # traffic, sensors and truth every 0.1 s (SimOptions.traffic_dt_s)
EPOCH_UTC_S = 1_767_225_600.0   # simulated UTC of scene time 0 (2026-01-01): fixed, so runs repeat
EKF_DELAY_S = 3.0           # the demo's default --ekf-delay-s
EXPIRE_PERIOD_S = 1.0       # the node's publish loop expires tracks this often


# --------------------------------------------------------------------------- latency
@dataclass(frozen=True)
class LatencyModel:
    """Simulated seconds from the planner's start to its result: ``fixed_s + per_iteration_s * n``
    for a plan (or failed search) of ``n`` RRT* iterations in all its tries; ``measured`` charges
    the wall time the planner took here instead (``scale`` times it) - not repeatable, for
    calibration only.  :meth:`parse` reads ``affine:A,B``, ``fixed:A``, ``measured[:SCALE]``."""

    fixed_s: float = 0.12
    per_iteration_s: float = 6.0e-5
    measured: bool = False
    scale: float = 1.0

    @classmethod
    def parse(cls, text: str) -> "LatencyModel":
        kind, _, rest = str(text).strip().partition(":")
        try:
            vals = [float(x) for x in rest.split(",") if x.strip()]
        except ValueError:
            raise ValueError(f"latency model {text!r}: numbers expected after ':'") from None
        if kind == "affine" and len(vals) == 2:
            m = cls(vals[0], vals[1])
        elif kind == "fixed" and len(vals) == 1:
            m = cls(vals[0], 0.0)
        elif kind == "measured" and len(vals) <= 1:
            m = cls(0.0, 0.0, True, vals[0] if vals else 1.0)
        else:
            raise ValueError(f"latency model {text!r}: expected affine:A,B, fixed:A or measured[:SCALE]")
        if min(m.fixed_s, m.per_iteration_s, m.scale) < 0 or not all(
                math.isfinite(x) for x in (m.fixed_s, m.per_iteration_s, m.scale)):
            raise ValueError(f"latency model {text!r}: every number must be finite and >= 0")
        return m

    def describe(self) -> str:
        if self.measured:
            return f"measured:{self.scale:g}"
        return f"affine:{self.fixed_s:g},{self.per_iteration_s:g}"

    def latency_s(self, iterations: int, measured_s: float) -> float:
        if self.measured:
            return self.scale * measured_s
        return self.fixed_s + self.per_iteration_s * max(int(iterations), 0)


DEFAULT_LATENCY = LatencyModel()


class _CountingTerminations:
    """A termination factory that counts the RRT* iterations of every try (cruise, retries,
    speed ladder) of one plan: what the latency model charges, for a failed search too."""

    def __init__(self, inner):
        self.inner = inner
        self.iterations = 0

    def __call__(self, try_settings):
        term = self.inner(try_settings)
        seen = [0]

        def counted(iterations: int, has_solution: bool) -> bool:
            self.iterations += max(0, int(iterations) - seen[0])
            seen[0] = max(seen[0], int(iterations))
            return term(iterations, has_solution)
        return counted


# --------------------------------------------------------------------------- plumbing
class LockstepClock:
    """The simulator's clock interface (sim_bridge.clock.SimClock's) on the loop's step counter."""

    speedup = math.inf

    def __init__(self, epoch_utc_s: float = EPOCH_UTC_S):
        self.epoch_utc_s = float(epoch_utc_s)
        self.t_s = 0.0

    def now_s(self) -> float:
        return self.t_s

    def utc_s(self) -> float:
        return self.epoch_utc_s + self.t_s

    def wall_delay_s(self, sim_dt_s: float) -> float:
        return 0.0

    def wall_step_s(self) -> float:
        return 0.0


class _Payload:
    __slots__ = ("_b",)

    def __init__(self, b: bytes):
        self._b = b

    def to_bytes(self) -> bytes:
        return self._b


class _Sample:
    __slots__ = ("payload",)

    def __init__(self, b: bytes):
        self.payload = _Payload(b)


class InProcessBus:
    """The Zenoh session the traffic publisher and the telemetry bridge put to, delivering each
    sample to the node's ingest handler for its key at once (``put(key, payload, encoding)``)."""

    def __init__(self, node, vessel_id: str):
        from asv_autonomy.interfaces import keys
        self._exact = {keys.ownship_state(vessel_id): node._on_ownship, keys.ais_nmea(vessel_id): node._on_nmea}
        self._prefix = ((keys.ais_tracks_all(vessel_id).rstrip("*"), node._on_ais),
                        (keys.radar_tracks_all(vessel_id).rstrip("*"), node._on_radar))
        self.counts: dict[str, int] = {}

    def put(self, key: str, payload: bytes, encoding=None) -> None:
        handler = self._exact.get(key)
        if handler is None:
            handler = next((h for p, h in self._prefix if key.startswith(p)), None)
        if handler is None:
            raise KeyError(f"lock-step bus: no subscriber for {key}")
        self.counts[handler.__name__] = self.counts.get(handler.__name__, 0) + 1
        handler(_Sample(bytes(payload)))


class _LinkView:
    """What the telemetry bridge reads of a MAVLink link: subscribers and the newest of each type."""

    def __init__(self):
        self.last: dict = {}
        self._subs: list[Callable] = []

    def subscribe(self, cb) -> None:
        self._subs.append(cb)

    def deliver(self, msg) -> None:
        self.last[msg.get_type()] = msg
        for cb in self._subs:
            cb(msg)


# --------------------------------------------------------------------------- the GUIDED commander
class LockstepGuided:
    """The node's VehicleCommander for the lock-step loop: MavlinkCommander's GUIDED path
    (arm when allowed, engage GUIDED once the EKF has a position, a PathFollower setpoint along
    the newest plan every ``setpoint_period_s`` of plan time, HOLD and resume), stepped by the
    loop instead of a worker thread, its retry timers on simulated time, its MAVLink messages
    handed to the autopilot's handler in the step they are sent."""

    def __init__(self, cfg, datum, link: _LinkView, handle: Callable, plan_clock: Callable[[], float],
                 scene_clock: Callable[[], float]):
        from asv_autonomy.mavlink.dialect import mavlink2
        self.cfg, self.datum, self.link, self._handle = cfg, datum, link, handle
        self._plan_clock, self._scene = plan_clock, scene_clock
        self._mav = mavlink2.MAVLink(None, srcSystem=cfg.source_system, srcComponent=cfg.source_component)
        self._pending = self._current = None
        self._want_hold: str | None = None
        self._hold_sent = False
        self._we_engaged = False
        self._engaged_hb = None
        self._next_arm_try = self._next_engage_try = -math.inf
        self._next_setpoint_s = -math.inf
        self._follower = None
        self.uploaded_plan_id: str | None = None
        self.setpoint = None
        self.last_error: str | None = None
        self.counters = {"plans_received": 0, "plans_followed": 0, "setpoints": 0, "holds": 0, "arm_attempts": 0,
                         "mode_changes": 0, "mode_refusals": 0}

    # VehicleCommander
    def send_plan(self, plan, datum) -> None:
        self._pending = plan
        self.counters["plans_received"] += 1

    def hold(self, reason: str) -> None:
        if self._want_hold is None:
            self._hold_sent = False
        self._want_hold = reason or "hold"

    def resume(self) -> None:
        self._want_hold = None
        self._hold_sent = False
        self._we_engaged = False
        if self._current is not None and self._pending is None:
            self._pending = self._current

    def engaged(self) -> bool:
        from asv_autonomy.mavlink.dialect import ROVER_MODES, mavlink2
        hb = self.link.last.get("HEARTBEAT")
        return hb is not None and self._want_hold is None and self.uploaded_plan_id is not None \
            and bool(hb.base_mode & mavlink2.MAV_MODE_FLAG_SAFETY_ARMED) and hb.custom_mode == ROVER_MODES["GUIDED"]

    def set_plan_clock(self, plan_clock) -> None:
        self._plan_clock = plan_clock

    def close(self) -> None:
        pass

    def status(self) -> dict:
        from asv_autonomy.mavlink.dialect import mode_name
        hb = self.link.last.get("HEARTBEAT")
        return {"link": "in-process", "command": "guided", "mode": mode_name(hb.custom_mode) if hb else None,
                "holding": self._want_hold is not None, "hold_reason": self._want_hold,
                "plan_id": self.uploaded_plan_id, "last_error": self.last_error, "uploads": 0, "upload_failures": 0,
                "uploads_skipped": 0, "join_slow": 0, "join_holds": 0, **self.counters}

    # the link
    def _command(self, command: int, *params: float) -> str:
        from asv_autonomy.mavlink.dialect import mavlink2
        from asv_autonomy.mavlink.dialect import command_result_name
        p = list(params) + [0.0] * (7 - len(params))
        self.link.last.pop("COMMAND_ACK", None)
        self._handle(self._mav.command_long_encode(1, 1, command, 0, *p[:7]))
        ack = self.link.last.get("COMMAND_ACK")
        if ack is None or ack.command != command:
            return "no COMMAND_ACK"
        return command_result_name(ack.result)

    def _set_mode(self, mode: int) -> str:
        from asv_autonomy.mavlink.dialect import mavlink2
        return self._command(mavlink2.MAV_CMD_DO_SET_MODE, mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, float(mode))

    def _pose(self):
        from asv_autonomy.mavlink.dialect import vehicle_motion
        gp = self.link.last.get("GLOBAL_POSITION_INT")
        if gp is None or (gp.lat == 0 and gp.lon == 0):
            return None
        heading, speed, _ = vehicle_motion(gp, self.link.last.get("VFR_HUD"), self.link.last.get("ATTITUDE"))
        if heading is None:
            return None
        e, n = self.datum.to_enu(gp.lat * 1e-7, gp.lon * 1e-7)
        return float(e), float(n), float(speed)

    def _ekf_ready(self) -> bool:
        ekf = self.link.last.get("EKF_STATUS_REPORT")
        return ekf is None or (bool(ekf.flags & 16) and not ekf.flags & 128)

    # one step
    def tick(self) -> None:
        from asv_autonomy.mavlink.dialect import ROVER_MODES, mavlink2
        from asv_autonomy.mavlink.guided import PathFollower
        from asv_autonomy.node.mavlink_commander import setpoint_message
        hb = self.link.last.get("HEARTBEAT")
        if hb is None:
            return
        job, self._pending = self._pending, None
        if self._want_hold is not None:
            if job is not None:
                self._current = job
            if not self._hold_sent:
                mode = ROVER_MODES["HOLD"] if self.cfg.hold_mode == "hold" else ROVER_MODES["LOITER"]
                self.counters["holds"] += 1
                res = self._set_mode(mode)
                self._hold_sent = res == "MAV_RESULT_ACCEPTED"
                self.last_error = None if self._hold_sent else f"hold refused: {res}"
                self._we_engaged = False
            return
        if job is not None:
            self._current = job
            try:
                self._follower = PathFollower(job.trajectory)
            except ValueError as exc:
                self._follower = None
                self.last_error = f"plan {job.plan_id} cannot be followed: {exc}"
            else:
                self.uploaded_plan_id = job.plan_id
                self._next_setpoint_s = -math.inf
                self.counters["plans_followed"] += 1
        if self._follower is None or not (self.cfg.allow_arm or self.cfg.allow_auto):
            return
        now = self._scene()
        guided = ROVER_MODES["GUIDED"]
        if not hb.base_mode & mavlink2.MAV_MODE_FLAG_SAFETY_ARMED:
            if not self.cfg.allow_arm or now < self._next_arm_try:
                return
            self._next_arm_try = now + self.cfg.arm_retry_s
            self.counters["arm_attempts"] += 1
            res = self._command(mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)
            if res != "MAV_RESULT_ACCEPTED":
                self.last_error = f"arming refused: {res}"
                return
        if hb.custom_mode != guided and self.cfg.allow_auto:
            if self._we_engaged and hb is self._engaged_hb:
                return          # engaged: the heartbeat showing it is on its way
            if self._pose() is None or not self._ekf_ready() or now < self._next_engage_try:
                return
            res = self._set_mode(guided)
            if res != "MAV_RESULT_ACCEPTED":
                self.counters["mode_refusals"] += 1
                self._next_engage_try = now + 0.3          # mavlink_commander.ENGAGE_RETRY_S
                self.last_error = f"GUIDED refused: {res}"
                return
            self.counters["mode_changes"] += 1
            self._we_engaged, self._engaged_hb = True, hb
            self._next_setpoint_s = -math.inf
            return
        if hb.custom_mode != guided or not hb.base_mode & mavlink2.MAV_MODE_FLAG_SAFETY_ARMED:
            return
        plan_now = float(self._plan_clock())
        if plan_now < self._next_setpoint_s:
            return
        pose = self._pose()
        if pose is None:
            return
        self._next_setpoint_s = plan_now + self.cfg.setpoint_period_s
        sp = self._follower.step(pose[0], pose[1], pose[2], plan_now)
        gp = self.link.last.get("GLOBAL_POSITION_INT")
        self._handle(setpoint_message(self._mav, int(getattr(gp, "time_boot_ms", 0)), 1, 1, sp))
        self.setpoint = sp
        self.counters["setpoints"] += 1


# --------------------------------------------------------------------------- the loop
class LockstepRun:
    """One encounter in lock-step (see the module docstring).  ``scenario``: a Scenario;
    ``node_set``: the node's ``--set SECTION.KEY=VALUE`` overrides as the demo takes them."""

    def __init__(self, scenario, *, alpha: float | None = None, seed: int = 0, node_set=(),
                 latency: LatencyModel = DEFAULT_LATENCY, timeout_s: float = 300.0, pace: float | None = None,
                 vessel_id: str = "asv1", sensors: dict | None = None):
        from asv_autonomy.node.app import Core, Node, pipeline_core
        from asv_autonomy.node.clock import MessageClock
        from asv_autonomy.node.config import planner_settings
        from asv_autonomy.node.mavlink_commander import CommanderConfig
        from asv_autonomy.risk.model import load_risk_model
        from asv_autonomy_tools import demo
        from asv_autonomy_tools.experiments.bench_freeze import DETERMINISTIC
        from asv_autonomy.feeds.telemetry import TelemetryBridge
        from sim_bridge.autopilot import AutopilotConfig, SimAutopilot
        from sim_bridge.runner import vessel_params_for
        from sim_bridge.traffic import SensorConfig, TrafficModel, TrafficPublisher
        from sim_bridge.truth import TruthRecorder
        from sim_bridge.vessel import VesselState

        if pace is not None and not pace > 0:
            raise ValueError(f"pace must be > 0 (times real time), got {pace!r}")
        self.sc, self.latency, self.timeout_s, self.pace = scenario, latency, float(timeout_s), pace
        self.clock = LockstepClock()
        self.k = 0
        sc = scenario
        # the demo's node configuration at speed-up 1 (the freshness limits of a real-time boat),
        # the planner on iteration budgets only
        self._tmp = tempfile.TemporaryDirectory(prefix="asv-lockstep-")
        det = [f"planner.{k}={'nan' if v is None else repr(float(v))}" for k, v in DETERMINISTIC.items() if v is not None]
        args = argparse.Namespace(node_set=list(det) + [str(x) for x in node_set], alpha=alpha, speedup=1.0, seed=int(seed),
                                  vessel_id=vessel_id, scenario=sc.name, signing_key=None)
        cfg = demo._node_config(args, sc, 0, "tcp:127.0.0.1:1",   # never connected: no link in lock-step
                                 keys_file=demo._new_operator_key(Path(self._tmp.name)))
        if cfg.planner.get("deadline_s") is not None:
            raise ValueError("lock-step: planner.deadline_s is a wall-clock budget; lock-step plans on iterations only")
        self.cfg = cfg
        # the simulated autopilot, as the demo's simulator process makes it
        ap_cfg = AutopilotConfig(wp_speed_mps=sc.limits.cruise_speed_mps, wp_radius_m=min(3.0, 0.5 * sc.goal.radius_m),
                                 ekf_delay_s=EKF_DELAY_S)
        start = VesselState(sc.start.east_m, sc.start.north_m, sc.start.heading_rad % (2 * math.pi), sc.start.speed_mps)
        self.autopilot = SimAutopilot(self.clock, sc.datum, start, vessel=vessel_params_for(sc.limits), config=ap_cfg)
        self.link = _LinkView()
        handle = self.autopilot.connect_inprocess(self.link.deliver)
        # the node, with its own ingest, world model and replanner; our planner and commander
        self.node_clock = MessageClock(1.0, monotonic=self.clock.now_s)
        self.commander = LockstepGuided(CommanderConfig.from_dict(cfg.mavlink), sc.datum, self.link, handle,
                                        self.node_clock.now_s, self.clock.now_s)
        real = pipeline_core(cfg, sc.chart)
        self._settings = planner_settings(cfg)
        self._risk = load_risk_model()
        self.plans: list[dict] = []            # per planner call: iterations, measured and charged seconds
        core = Core(self._planner, real.checker, None, real.close, real.check_disagreements)
        self.node = Node(cfg, scenario=sc, clock=self.node_clock, vehicle=self.commander, core=core)
        self.node.replanner.perf_clock = self.clock.now_s      # its rate limits and planning times: simulated
        self.bus = InProcessBus(self.node, vessel_id)
        self.bridge = TelemetryBridge(self.link, self.bus, vessel_id, rate_hz=5.0, utc_clock=self.clock.utc_s,
                                      source="sim")
        self.model = TrafficModel.from_scenario(sc)
        sensors = dict(sensors or {})
        detect_after_s = float(sensors.pop("detect_after_s", 0.0))
        self.publisher = TrafficPublisher(self.bus, vessel_id, sc.datum, self.model, self.clock, SensorConfig(**sensors),
                                          ownship_enu=lambda: (self.autopilot.state.east_m, self.autopilot.state.north_m),
                                          seed=int(seed))
        if detect_after_s > 0:
            self.publisher.delay_first_reports(detect_after_s)
        lim = sc.limits
        self.truth = TruthRecorder(sc.chart, (sc.goal.east_m, sc.goal.north_m), sc.goal.radius_m,
                                   0.5 * math.hypot(lim.length_m, lim.beam_m), lim.safety_radius_m)
        self._next_eval_s = 0.0          # the replanner worker's next look (poked, or its wait ran out)
        self._idle_until_s = 0.0         # ... not before its debounce after the last step
        self._next_expire_s = EXPIRE_PERIOD_S
        self._in_flight = False
        self._wall0 = None

    # the planner as the node runs it, its latency charged to simulated time
    def _planner(self, snap, plan_id, seed, should_abort=lambda: False, urgent=False):
        from asv_autonomy.node.replanner import Superseded, abortable_terminations
        from asv_autonomy.planning import pipeline
        from asv_autonomy.planning.types import PlanningError
        st = self._settings[1] if urgent else self._settings[0]
        counter = _CountingTerminations(abortable_terminations(should_abort))
        t0 = self.clock.now_s()
        w0 = time.perf_counter()
        result = error = None
        try:
            result = pipeline.plan(snap, st, self._risk, seed=seed, plan_id=plan_id, termination_factory=counter)
        except PlanningError as exc:
            error = exc
        measured = time.perf_counter() - w0
        charged = self.latency.latency_s(counter.iterations, measured)
        rec = {"t_s": round(t0, 2), "iterations": counter.iterations, "measured_s": round(measured, 4),
               "charged_s": round(charged, 4), "urgent": bool(urgent), "ok": error is None}
        self.plans.append(rec)
        # the world runs on while the planner "works": the boat follows the plan it has, new input
        # may supersede this one (the replanner's own hook, as from inside the planner)
        self._in_flight = True
        try:
            end_k = self.k + max(1, math.ceil(charged / DT_S - 1e-9))
            while self.k < end_k:
                self._world_step()
                if should_abort():
                    rec["superseded_s"] = round(self.clock.now_s(), 2)
                    raise Superseded()
        finally:
            self._in_flight = False
        if error is not None:
            raise error
        return result

    # one step of everything but the replanner
    def _world_step(self) -> None:
        self.k += 1
        self.clock.t_s = self.k * DT_S
        ap = self.autopilot
        ap.advance(DT_S)            # physics, guidance, telemetry -> bridge -> node (own ship)
        t = self.clock.t_s
        if self.k % TRAFFIC_EVERY == 0:
            self.model.advance(DT_S * TRAFFIC_EVERY)
            if ap.ekf_ready:
                self.truth.update(t, ap.state.east_m, ap.state.north_m, self.model.targets)
            self.publisher.tick(t)
        self.commander.tick()
        if t >= self._next_expire_s:
            self.node.store.expire(self.node_clock.now_s())
            self._next_expire_s = t + EXPIRE_PERIOD_S
        if self.pace is not None:
            if self._wall0 is None:
                self._wall0 = time.monotonic() - t / self.pace
            wait = self._wall0 + t / self.pace - time.monotonic()
            if wait > 0:
                time.sleep(wait)

    def _replanner_due(self) -> frozenset | None:
        """The replanner worker's turn (node/replanner.py _run): poked, or its wait over, and not
        within its debounce; returns the forced triggers it takes, or None."""
        rp = self.node.replanner
        t = self.clock.t_s
        if t + 1e-9 < self._idle_until_s:
            return None
        with rp._cond:
            if not rp._poked and t + 1e-9 < self._next_eval_s:
                return None
            rp._poked = False
            forced, rp._forced = rp._forced, set()
        return frozenset(forced)

    def run(self) -> dict:
        rp = self.node.replanner
        wall0 = time.monotonic()
        arrived_at = departure = None
        c = rp.config
        try:
            while True:
                forced = self._replanner_due()
                if forced is not None:
                    try:
                        rp.step(set(forced))
                    except Exception:          # as the worker: the loop survives a planner bug
                        import logging
                        logging.getLogger(__name__).exception("replanner step failed")
                        rp.failures += 1
                    t = self.clock.t_s
                    self._idle_until_s = t + c.min_interval_s
                    self._next_eval_s = self._idle_until_s + max(0.005, min(c.check_period_s, c.period_s))
                t = self.clock.t_s
                if rp.state == "goal_reached" and arrived_at is None:
                    arrived_at = t
                if arrived_at is not None and t - arrived_at > 3.0:
                    break
                if departure is None:
                    departure = self._departure(t)
                if t > self.timeout_s:
                    break
                self._world_step()
            return self._report(time.monotonic() - wall0, arrived_at, departure)
        finally:
            self.node.core.close()
            self._tmp.cleanup()

    def _departure(self, t: float):
        served = self.node.replanner.served
        st = self.commander.status()
        if served is None or st.get("mode") != "GUIDED" or not self.commander.engaged():
            return None
        tr = served.plan.trajectory
        if len(tr) == 0 or served.plan.extra.get("escape"):
            return None
        return t, max(0.0, float(tr.t_s[-1]) - self.node_clock.now_s())

    def _report(self, wall_s: float, arrived_at, departure) -> dict:
        truth = self.truth.report()
        ap = self.autopilot.snapshot()
        from asv_autonomy.mavlink.dialect import mode_name
        from asv_autonomy_tools import demo
        truth["autopilot"] = {"uploads": ap["uploads"], "reached": len(ap["reached"]), "mission_state": ap["mission_state"],
                              "mode": mode_name(ap["mode"]), "armed": ap["armed"],
                              "final_enu_m": [round(ap["east_m"], 2), round(ap["north_m"], 2)]}
        rp = self.node.replanner
        v = self.commander.status()
        replans = dict(rp.replans)
        nstatus = self.node.status_msg()
        meas = [p["measured_s"] for p in self.plans]
        return {
            "scenario": self.sc.name, "speedup": None, "lockstep": True, "latency_model": self.latency.describe(),
            "wall_time_s": round(wall_s, 2), "sim_time_s": round(self.clock.t_s, 2),
            **demo.truth_fields(truth, self.sc),
            "wall_clock_steps": [], "stops": truth.get("stops"),
            "sailed_s": None if departure is None or arrived_at is None else round(arrived_at - departure[0], 2),
            "planned_s": None if departure is None else round(departure[1], 2),
            "replans": sum(replans.values()), "replans_by_trigger": replans,
            "command": "guided", "mode_changes": v["mode_changes"], "vehicle_holds": v["holds"],
            "setpoints": v["setpoints"], "plans_followed": v["plans_followed"],
            "rejected": dict(nstatus.rejected), "received": dict(nstatus.received), "clocks": nstatus.clocks,
            "uploads": 0, "upload_failures": 0, "uploads_skipped": 0, "join_slow": 0, "join_holds": 0,
            "planner": rp.planner_stats(), "node_stalls": 0,
            "check_disagreements": dict(self.node.core.check_disagreements),
            "planning_calls": len(self.plans),
            "planning_iterations": sum(p["iterations"] for p in self.plans),
            "planning_measured_s": round(sum(meas), 3),
            "planning_measured_ms_p50": round(1e3 * _quantile(meas, 0.5), 1) if meas else None,
            "planning_measured_ms_p95": round(1e3 * _quantile(meas, 0.95), 1) if meas else None,
            "planning_charged_s": round(sum(p["charged_s"] for p in self.plans), 3),
            # calls the model charged less than they took here (the model's coverage, per run)
            "planning_undercharged": sum(p["measured_s"] > p["charged_s"] for p in self.plans),
            "plans_log": self.plans,
            "autopilot": truth.get("autopilot"), "traffic": dict(self.publisher.counts),
        }


def _quantile(xs, q: float) -> float:
    import numpy as np
    return float(np.quantile(np.asarray(xs, dtype=float), q))


def run_lockstep(scenario, **kwargs) -> dict:
    """One encounter in lock-step: the report (demo.format_report's keys, and the planner's calls)."""
    return LockstepRun(scenario, **kwargs).run()
