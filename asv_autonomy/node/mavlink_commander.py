"""VehicleCommander over MAVLink: validated plans become missions on the autopilot.

The node calls ``send_plan`` (non-blocking), ``hold``, ``resume``, ``status`` and
``close``.  A worker thread does all link work:

* converts the newest plan to a mission (:mod:`asv_autonomy.mavlink.mission`),
  uploads it, reads it back and compares (ArduPilot uploads are not atomic);
* if the vehicle is in AUTO, makes it continue along the *new* path from where it
  is (MAV_CMD_DO_SET_MISSION_CURRENT to the first waypoint ahead), never from the
  first waypoint; after "Mission Complete" it cycles HOLD -> AUTO, because an
  upload alone does not move ArduPilot then;
* arms and switches to AUTO only when the config allows it (``allow_arm``,
  ``allow_auto``); HOLD (Rover mode 4, or LOITER 5) is always allowed;
* when the autopilot (re)appears (reconnect, restart) it re-reads home and
  re-sends the current plan.

Config (the node's ``[mavlink]`` table), all optional::

    url = "tcp:127.0.0.1:5760"     signing_key_file = ""        allow_arm = false
    allow_auto = false             hold_mode = "hold"           xtrack_tolerance_m = 1.0
    acceptance_radius_m = 2.0      speed_step_mps = 0.25        heartbeat_timeout_s = 3.0
    mission_timeout_s = 1.5        item_timeout_s = 0.25        retries = 5
    upload_attempts = 3            command_timeout_s = 1.0      source_system = 1
    source_component = 191         signing_link_id = 1          fixed_speed_mps = (unset)
    max_leg_turn_deg = 30.0 (each mission leg heads within this of the curve it replaces)
    skip_equivalent_fraction = 0.5 (a plan whose remaining mission matches the one flown
                                    within this fraction of the tolerance is not re-uploaded)
    join_check = true (see below)

Joining from where the boat is (``join_check``, on by default): before a waypoint is made
current, and on every tick while the boat sails the mission, the commander asks
:func:`~asv_autonomy.mavlink.join.plan_join` whether the boat - where the autopilot says it is,
at its heading and speed - is on the plan it was validated on, or else whether the turn it must
make onto the leg keeps the node's land clearance (``set_join_check``) at the leg's speed or,
after braking, at the slow speed.  On the plan or passing: as before.  Passing only slowly: it commands
that speed (DO_CHANGE_SPEED) until the boat heads for the waypoint, then the leg's own speed.
Neither: the vessel is not sent along an unchecked path - HOLD, a WARNING, and the node is asked
for a plan from where the boat is (``set_join_hold_callback``); AUTO is engaged again for the next
plan, not this one.  (Safety campaign 20's channel-0 grounding: an upload that landed 4 s late
found the boat stopped 96 degrees off the new leg; at the leg's speed it came round wide into a
drying patch.)
"""

from __future__ import annotations

import logging
import math
import threading
import time
from dataclasses import dataclass, fields
from typing import Callable

from asv_autonomy.geo import Datum
from asv_autonomy.mavlink.join import Join, JoinCheck, JoinModel, VehiclePose, aligned, plan_join
from asv_autonomy.mavlink.dialect import MISSION_STATE_NAMES, ROVER_MODES, mavlink2, mode_name, vehicle_motion
from asv_autonomy.mavlink.guided import PathFollower, Setpoint
from asv_autonomy.mavlink.link import LinkDown, MavlinkLink
from asv_autonomy.mavlink.mission import (MAV_CMD_DO_CHANGE_SPEED, Mission, MissionSettings, SegmentCheck, equivalent_remaining,
                               plan_to_mission)
from asv_autonomy.mavlink.protocol import CommandError, MissionClient, MissionError
from asv_autonomy.mavlink.signing import load_key
from asv_autonomy.planning.types import Plan

log = logging.getLogger(__name__)


# Settings that moved out of [mavlink]: a config that still sets one gets told where it went.
MOVED_SETTINGS = {"start_turn_speed_mps": "planner.start_turn_speed_mps",
                  "start_turn_leg_m": "planner.start_turn_leg_m"}
# Settings of a feature measured as no better and removed.
REMOVED_SETTINGS = {k: "docs/decisions/006-removed-node-experiments.md"
                    for k in ("keep_schedule", "schedule_deadband_s", "schedule_recover_s", "schedule_period_s")}


# status last_error while AUTO / GUIDED waits for the vehicle's pose (and the EKF's position)
WAITING_FOR_POSE = "waiting for the vehicle's position and heading before engaging the autopilot"
# SET_POSITION_TARGET_*.type_mask: position, acceleration and yaw rate ignored - velocity and yaw used
GUIDED_HEADING_SPEED_MASK = (mavlink2.POSITION_TARGET_TYPEMASK_X_IGNORE | mavlink2.POSITION_TARGET_TYPEMASK_Y_IGNORE
                             | mavlink2.POSITION_TARGET_TYPEMASK_Z_IGNORE | mavlink2.POSITION_TARGET_TYPEMASK_AX_IGNORE
                             | mavlink2.POSITION_TARGET_TYPEMASK_AY_IGNORE | mavlink2.POSITION_TARGET_TYPEMASK_AZ_IGNORE
                             | mavlink2.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE)
EKF_POS_HORIZ_ABS, EKF_CONST_POS_MODE = 16, 128      # EKF_STATUS_FLAGS
ENGAGE_RETRY_S = 0.3          # a refused GUIDED is asked again this much later (wall seconds)
# What the commander asks the autopilot to stream (Hz of the autopilot's clock): the boat's pose
# for the setpoints and the join checks, the EKF's state before engaging, the mission's progress.
COMMANDER_RATES_HZ = {"GLOBAL_POSITION_INT": 10.0, "VFR_HUD": 5.0, "ATTITUDE": 5.0, "EKF_STATUS_REPORT": 1.0,
                      "MISSION_CURRENT": 2.0, "SYS_STATUS": 1.0, "SYSTEM_TIME": 1.0}


COMMAND_PATHS = ("guided", "mission")


@dataclass(frozen=True)
class CommanderConfig:
    url: str = "tcp:127.0.0.1:5760"
    # How plans reach the autopilot: "guided" streams heading and speed setpoints along the
    # validated trajectory in GUIDED mode; "mission" uploads it as a mission sailed in AUTO
    # (interfaces/mavlink.md, "Why GUIDED").
    command: str = "guided"
    setpoint_period_s: float = 0.2     # guided: one setpoint per this much plan-clock time
    signing_key_file: str = ""
    allow_arm: bool = False
    allow_auto: bool = False
    hold_mode: str = "hold"            # "hold" (Rover 4) or "loiter" (Rover 5)
    xtrack_tolerance_m: float = 1.0
    max_leg_turn_deg: float = 30.0     # mission legs head within this of the curve they replace
    acceptance_radius_m: float = 2.0
    speed_step_mps: float = 0.25
    fixed_speed_mps: float | None = None
    heartbeat_timeout_s: float = 3.0
    mission_timeout_s: float = 1.5
    item_timeout_s: float = 0.25
    retries: int = 5
    upload_attempts: int = 3
    command_timeout_s: float = 1.0
    source_system: int = 1
    source_component: int = 191
    signing_link_id: int = 1
    arm_retry_s: float = 2.0
    # Skip uploading a plan whose remaining mission matches the one being flown
    # (within this fraction of xtrack_tolerance_m); 0 uploads every plan.
    skip_equivalent_fraction: float = 0.5
    # Check the join from where the boat is to the leg it is sent along (module docstring).
    join_check: bool = True

    @classmethod
    def from_dict(cls, d: dict) -> "CommanderConfig":
        known = {f.name: f for f in fields(cls)}
        vals = {}
        for k, v in (d or {}).items():
            if k in REMOVED_SETTINGS:
                raise ValueError(f"mavlink.{k}: removed: measured as no better ({REMOVED_SETTINGS[k]})")
            if k in MOVED_SETTINGS:
                raise ValueError(f"mavlink.{k}: moved to {MOVED_SETTINGS[k]} (the plan is timed with it, and the "
                                 "mission commands what the plan was validated on)")
            if k not in known:
                raise ValueError(f"mavlink.{k}: unknown setting (allowed: {', '.join(sorted(known))})")
            default = known[k].default
            if isinstance(default, bool):
                if not isinstance(v, bool):
                    raise ValueError(f"mavlink.{k}: expected true/false, got {v!r}")
            elif isinstance(default, int) and not isinstance(default, bool):
                if isinstance(v, bool) or not isinstance(v, int) or v < 0:
                    raise ValueError(f"mavlink.{k}: expected a non-negative integer, got {v!r}")
            elif isinstance(default, float) or k == "fixed_speed_mps":
                zero_ok = k in ("skip_equivalent_fraction",)
                if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0 \
                        or (v == 0 and not zero_ok):
                    raise ValueError(f"mavlink.{k}: expected a number {'>=' if zero_ok else '>'} 0, got {v!r}")
                v = float(v)
            elif isinstance(default, str) and not isinstance(v, str):
                raise ValueError(f"mavlink.{k}: expected a string, got {v!r}")
            vals[k] = v
        cfg = cls(**vals)
        if not 0 < cfg.max_leg_turn_deg <= 180:
            raise ValueError(f"mavlink.max_leg_turn_deg: expected 0 < x <= 180, got {cfg.max_leg_turn_deg:g}")
        if cfg.command not in COMMAND_PATHS:
            raise ValueError(f"mavlink.command: expected one of {', '.join(COMMAND_PATHS)}, got {cfg.command!r}")
        if cfg.hold_mode not in ("hold", "loiter"):
            raise ValueError(f"mavlink.hold_mode: expected 'hold' or 'loiter', got {cfg.hold_mode!r}")
        from asv_autonomy.mavlink.link import parse_url
        try:
            parse_url(cfg.url)
        except ValueError as exc:
            raise ValueError(f"mavlink.url: {exc}") from None
        if not 0 < cfg.source_system < 256 or not 0 < cfg.source_component < 256:
            raise ValueError("mavlink.source_system/source_component: expected 1..255")
        return cfg

    def mission_settings(self) -> MissionSettings:
        return MissionSettings(xtrack_tolerance_m=self.xtrack_tolerance_m, max_leg_turn_deg=self.max_leg_turn_deg,
                               acceptance_radius_m=self.acceptance_radius_m,
                               speed_step_mps=self.speed_step_mps, fixed_speed_mps=self.fixed_speed_mps)


class MavlinkCommander:
    def __init__(self, config: CommanderConfig, datum: Datum, *, segment_ok: SegmentCheck | None = None,
                 segment_checker_for=None, link: MavlinkLink | None = None,
                 plan_clock: Callable[[], float] | None = None):
        self.cfg = config
        # the node's plan clock: where along a (re-)uploaded mission the boat is due now
        self._plan_clock = plan_clock
        self.datum = datum
        self._segment_ok = segment_ok
        # Optional plan -> SegmentCheck factory (e.g. land + targets at the plan's predicted times).
        self._checker_for = segment_checker_for
        key = load_key(config.signing_key_file) if config.signing_key_file else None
        self.link = link or MavlinkLink(config.url, source_system=config.source_system,
                                        source_component=config.source_component, signing_key=key,
                                        signing_link_id=config.signing_link_id,
                                        heartbeat_timeout_s=config.heartbeat_timeout_s, name="commander",
                                        message_rates_hz=COMMANDER_RATES_HZ)
        self.client = MissionClient(self.link, timeout_s=config.mission_timeout_s,
                                    item_timeout_s=config.item_timeout_s, retries=config.retries,
                                    command_timeout_s=config.command_timeout_s)
        self._lock = threading.Lock()
        self._wake = threading.Event()
        self._stop = threading.Event()
        self._pending: tuple[Plan, Datum] | None = None
        self._current: tuple[Plan, Datum] | None = None   # last plan handed to us (re-sent on reconnect)
        self._want_hold: str | None = None
        self._hold_sent = False
        self._seen_epoch = 0
        self._mission_epoch = -1      # autopilot session the current mission was uploaded in
        self._home: tuple[float, float] | None = None
        self._next_arm_try = 0.0
        self._next_engage_try = 0.0
        self._next_home_try = 0.0
        self._we_engaged = False      # we switched the vehicle to AUTO in this autopilot session
        self._override = False        # someone else changed the mode since: hands off until resume()
        self._engaged_hb_rx_s = 0.0   # when the last heartbeat before our engaging arrived
        self.mission: Mission | None = None
        self.uploaded_plan_id: str | None = None     # the plan the mission on board came from
        self.last_plan_seen: str | None = None       # newest plan handled (uploaded or found equivalent)
        # guided: the plan being followed and the last setpoint sent
        self._follower: PathFollower | None = None
        self.setpoint: Setpoint | None = None
        self._next_setpoint_s = -math.inf
        self.counters = {"plans_received": 0, "plans_followed": 0, "setpoints": 0, "uploads": 0, "uploads_skipped": 0, "upload_failures": 0, "resends": 0,
                         "set_current": 0, "holds": 0, "arm_attempts": 0, "mode_changes": 0, "mode_refusals": 0,
                         "join_slow": 0, "join_holds": 0}
        self.last_error: str | None = None
        self.last_upload_s: float | None = None
        # the node's check of the boat's join and how the boat turns (set_join_check); None: unchecked
        self._join_check: JoinCheck | None = None
        self._join_model = JoinModel()
        self._on_join_hold: Callable[[str], None] | None = None
        self._slow_join: tuple[str, Join] | None = None     # (plan id, the slow join being sailed)
        self._join_refused: str | None = None                # plan whose join failed: not engaged again
        self.last_join: str | None = None                    # the last join that was not plain following
        self._started = False
        self._thread = threading.Thread(target=self._run, name="mavlink-commander", daemon=True)

    # ------------------------------------------------------------------ VehicleCommander
    def start(self) -> "MavlinkCommander":
        if not self._started:
            self._started = True
            if not self.link._threads:
                self.link.start()
            self._thread.start()
        return self

    def send_plan(self, plan: Plan, datum: Datum) -> None:
        with self._lock:
            self._pending = (plan, datum)
            self.counters["plans_received"] += 1
        self._wake.set()

    def hold(self, reason: str) -> None:
        with self._lock:
            if self._want_hold is None:
                self._hold_sent = False
            self._want_hold = reason or "hold"
        self._wake.set()

    def resume(self) -> None:
        with self._lock:
            self._want_hold = None
            self._hold_sent = False
            self._we_engaged = False
            self._override = False
            if self._current is not None and self._pending is None:
                self._pending = self._current    # put the plan back in force
        self._wake.set()

    def engaged(self) -> bool:
        """The autopilot is armed, in the mode we drive it in (GUIDED / AUTO), sailing what we sent,
        and no one else has taken over: what the node's progress watch judges."""
        hb = self.link.last.get("HEARTBEAT")
        if hb is None or not self.link.autopilot_alive or self._override or self._want_hold is not None:
            return False
        mode = ROVER_MODES["GUIDED" if self.cfg.command == "guided" else "AUTO"]
        return bool(hb.base_mode & mavlink2.MAV_MODE_FLAG_SAFETY_ARMED) and hb.custom_mode == mode \
            and self.uploaded_plan_id is not None

    def set_segment_checker(self, segment_ok: SegmentCheck | None) -> None:
        self._segment_ok = segment_ok

    def set_plan_clock(self, plan_clock: Callable[[], float] | None) -> None:
        """The node's plan clock (the time base of its plans' trajectories)."""
        self._plan_clock = plan_clock

    def set_segment_checker_factory(self, factory) -> None:
        """``factory(plan) -> SegmentCheck | None``; None falls back to the static check."""
        self._checker_for = factory

    def set_join_check(self, check: JoinCheck | None, model: JoinModel = JoinModel()) -> None:
        """How the node checks the path from where the boat is onto a leg (mavlink.join.chart_join_check;
        None: not checked), and how the boat turns (the planner's limits)."""
        self._join_check, self._join_model = check, model

    def set_join_hold_callback(self, callback: Callable[[str], None] | None) -> None:
        """Called (worker thread) with the reason when the commander holds because the boat cannot
        join its mission from where it is: the node re-plans from there."""
        self._on_join_hold = callback

    def close(self) -> None:
        self._stop.set()
        self._wake.set()
        if self._started:
            self._thread.join(timeout=5.0)
        self.link.close()

    def status(self) -> dict:
        link = self.link.status()
        hb = self.link.last.get("HEARTBEAT")
        mc = self.link.last.get("MISSION_CURRENT")
        with self._lock:
            holding = self._want_hold
            pending = self._pending[0].plan_id if self._pending else None
        return {
            "link": "up" if link["autopilot_alive"] else ("connected" if link["connected"] else "down"),
            "url": self.cfg.url, "target": link["target"], "epoch": link["epoch"],
            "mode": mode_name(hb.custom_mode) if hb is not None else None,
            "armed": link["armed"], "holding": holding is not None, "hold_reason": holding,
            "mission_state": MISSION_STATE_NAMES.get(getattr(mc, "mission_state", 0), "UNKNOWN") if mc else None,
            "mission_seq": getattr(mc, "seq", None), "mission_total": getattr(mc, "total", None),
            "plan_id": self.uploaded_plan_id, "last_plan_id": self.last_plan_seen, "pending_plan_id": pending,
            "mission_items": len(self.mission) if self.mission else 0,
            "last_upload_s": self.last_upload_s, "last_error": link.get("signing_alarm") or self.last_error,
            "signed": link["signed"], "dropped": link["dropped"], "heartbeat_losses": link["heartbeat_losses"],
            # a reason the vehicle cannot be trusted to follow commands (the node's status raises an alarm)
            "alarm": link.get("signing_alarm"),
            "warning": None if link["signed"] else "MAVLink signing is off: anyone on the link can command the autopilot",
            "operator_override": self._override, "allow_arm": self.cfg.allow_arm, "allow_auto": self.cfg.allow_auto,
            "command": self.cfg.command, "setpoint": _setpoint_status(self.setpoint),
            "join_refused_plan_id": self._join_refused,
            "slow_join": self._slow_join is not None, "last_join": self.last_join, **self.counters,
        }

    # ------------------------------------------------------------------ worker
    def _run(self) -> None:
        while not self._stop.is_set():
            # guided setpoints and a slow join are served closely; mission uploads are not
            self._wake.wait(0.02 if self.cfg.command == "guided" else 0.05 if self._slow_join is not None else 0.1)
            self._wake.clear()
            if self._stop.is_set():
                break
            try:
                self._tick()
            except LinkDown as exc:
                self.last_error = f"link_down: {exc}"
            except (MissionError, CommandError) as exc:
                self.last_error = str(exc)
                log.warning("commander: %s", exc)
            except Exception as exc:    # keep the worker alive; the node sees last_error
                self.last_error = f"{type(exc).__name__}: {exc}"
                log.exception("commander: unexpected failure")

    def _tick(self) -> None:
        if not self.link.autopilot_alive:
            return
        if self.link.epoch != self._seen_epoch:
            # A new autopilot session (first contact, reconnect or restart): re-read home, re-send the plan.
            first = self._seen_epoch == 0
            self._seen_epoch = self.link.epoch
            self._home = None
            self._next_home_try = 0.0
            self._hold_sent = False
            self._we_engaged = False
            self._slow_join = None
            with self._lock:
                if self._current is not None and self._pending is None:
                    self._pending = self._current
                    if not first:
                        self.counters["resends"] += 1
                        log.info("commander: autopilot back (epoch %d): re-sending plan %s",
                                 self._seen_epoch, self._current[0].plan_id)
        if self._home is None and time.monotonic() >= self._next_home_try:
            # No home before the autopilot's EKF has a position: ask again later, not every tick.
            self._next_home_try = time.monotonic() + 5.0
            self._home = self.client.read_home(timeout_s=0.5)

        with self._lock:
            want_hold = self._want_hold
            job = self._pending
            self._pending = None
        if want_hold is not None:
            if job is not None:
                with self._lock:     # keep it for resume()
                    self._current = job
            if not self._hold_sent:
                self._command_hold(want_hold)
                self._we_engaged = False
            return
        guided = self.cfg.command == "guided"
        if job is not None:
            (self._adopt if guided else self._push)(*job)
        self._ensure_running()
        if guided:
            self._stream()
        else:
            self._guard_join()

    # ------------------------------------------------------------------ guided (module docstring)
    def _adopt(self, plan: Plan, datum: Datum) -> None:
        """GUIDED: follow ``plan`` from the next setpoint on."""
        if datum != self.datum:
            self.datum = datum
        with self._lock:
            self._current = (plan, datum)
        try:
            self._follower = PathFollower(plan.trajectory)
        except ValueError as exc:
            self._follower = None
            self.last_error = f"plan {plan.plan_id} cannot be followed: {exc}"
            log.warning("commander: %s", self.last_error)
            return
        self.uploaded_plan_id = self.last_plan_seen = plan.plan_id
        self._next_setpoint_s = -math.inf
        self.counters["plans_followed"] += 1

    def _stream(self) -> None:
        """GUIDED: the next heading and speed setpoint along the followed plan, once per
        ``setpoint_period_s`` of plan time (ArduPilot stops the boat 3 s after the last one)."""
        f = self._follower
        hb = self.link.last.get("HEARTBEAT")
        if f is None or hb is None or hb.custom_mode != ROVER_MODES["GUIDED"] or self._override \
                or not (hb.base_mode & mavlink2.MAV_MODE_FLAG_SAFETY_ARMED) or self._plan_clock is None:
            return
        now = float(self._plan_clock())
        if now < self._next_setpoint_s:
            return
        pose = self._pose()
        if pose is None:
            return
        self._next_setpoint_s = now + self.cfg.setpoint_period_s
        sp = f.step(pose.east_m, pose.north_m, pose.speed_mps, now)
        ts, tc = self.link.targets()
        gp = self.link.last.get("GLOBAL_POSITION_INT")
        self.link.send(setpoint_message(self.link.mav, int(getattr(gp, "time_boot_ms", 0)), ts, tc, sp))
        self.setpoint = sp
        self.counters["setpoints"] += 1

    def _command_hold(self, reason: str) -> None:
        mode = ROVER_MODES["HOLD"] if self.cfg.hold_mode == "hold" else ROVER_MODES["LOITER"]
        res = self.client.set_mode(mode)
        self.counters["holds"] += 1
        if res == "MAV_RESULT_ACCEPTED":
            self._hold_sent = True
            # arriving is the plan working; anything else is a safety action and says so loudly
            log.log(logging.INFO if reason == "goal_reached" else logging.WARNING,
                    "commander: vehicle to %s (%s)", self.cfg.hold_mode.upper(), reason)
        else:
            self.last_error = f"hold refused: {res}"

    def _vehicle_enu(self) -> tuple[float, float] | None:
        gp = self.link.last.get("GLOBAL_POSITION_INT")
        if gp is None or (gp.lat == 0 and gp.lon == 0):
            return None
        return self.datum.to_enu(gp.lat * 1e-7, gp.lon * 1e-7)

    def _push(self, plan: Plan, datum: Datum) -> None:
        if datum != self.datum:
            self.datum = datum
        check = self._segment_ok
        if self._checker_for is not None:
            try:
                check = self._checker_for(plan) or self._segment_ok
            except Exception:     # a broken checker factory must not stop the upload path
                log.exception("commander: segment checker factory failed; using the static check")
        mission = plan_to_mission(plan, datum, self._home, segment_ok=check, settings=self.cfg.mission_settings())
        if mission.invalid_segments:
            log.warning("commander: plan %s: %d curve step(s) fail the segment check; kept as planned",
                        plan.plan_id, mission.invalid_segments)
        with self._lock:
            self._current = (plan, datum)
        if self._already_flying(mission):
            self.counters["uploads_skipped"] += 1
            self.last_plan_seen = plan.plan_id
            log.debug("commander: plan %s matches the mission being flown (%s): not re-uploaded",
                      plan.plan_id, self.uploaded_plan_id)
            return
        t0 = time.perf_counter()
        try:
            rep = self.client.upload_verified(
                mission.items, attempts=self.cfg.upload_attempts,
                should_abort=lambda: self._stop.is_set() or self._want_hold is not None or self._pending is not None)
        except MissionError as exc:
            if exc.code == "aborted":       # superseded by a newer plan or a hold: not a failure
                log.info("commander: upload of %s abandoned (newer plan or hold)", plan.plan_id)
                return
            self.counters["upload_failures"] += 1
            self.last_error = f"upload of {plan.plan_id} failed: {exc}"
            log.warning("commander: %s", self.last_error)
            with self._lock:
                # Retry transient failures on the next tick, unless a newer plan (or a hold) took over.
                if self._pending is None and exc.code in ("timeout", "link_down", "no_autopilot", "readback_mismatch"):
                    self._pending = (plan, datum)
            return
        self.last_upload_s = time.perf_counter() - t0
        self.counters["uploads"] += 1
        self.mission = mission
        self._mission_epoch = self.link.epoch
        self.uploaded_plan_id = plan.plan_id
        self.last_plan_seen = plan.plan_id
        self.last_error = None
        log.info("commander: plan %s uploaded as %d items (%d waypoints, xtrack %.2f m) in %.3f s, %d attempt(s)",
                 plan.plan_id, len(mission), mission.nav_count, mission.max_xtrack_m, self.last_upload_s, rep.attempts)
        hb = self.link.last.get("HEARTBEAT")
        if hb is not None and hb.custom_mode == ROVER_MODES["AUTO"]:
            self._continue_along(mission)

    def _already_flying(self, mission: Mission) -> bool:
        """The vehicle is in AUTO on an active mission, uploaded in this autopilot
        session, that already does what ``mission`` would."""
        frac = self.cfg.skip_equivalent_fraction
        if frac <= 0 or self.mission is None or self._mission_epoch != self.link.epoch:
            return False
        hb, mc = self.link.last.get("HEARTBEAT"), self.link.last.get("MISSION_CURRENT")
        if hb is None or hb.custom_mode != ROVER_MODES["AUTO"] or mc is None or mc.mission_state != 3:
            return False
        pos = self._vehicle_enu()
        if pos is None:
            return False
        return equivalent_remaining(self.mission, mission, pos[0], pos[1], frac * self.cfg.xtrack_tolerance_m,
                                    speed_tol_mps=self.cfg.speed_step_mps)

    def _continue_along(self, mission: Mission) -> None:
        """In AUTO: make the vehicle head for the first new waypoint ahead of it - if it can get
        there from where it is (the join check): at the leg's speed, slowly, or not at all (HOLD)."""
        mc = self.link.last.get("MISSION_CURRENT")
        complete = mc is not None and mc.mission_state == 5
        if complete and not self.cfg.allow_auto:
            return      # after Mission Complete an upload does not move ArduPilot, and we may not
        seq = self._resume_seq(mission)
        join = self._decide_join(mission, seq)
        if join is not None and join.action == "hold":
            self._join_hold(mission, join)
            return
        if complete:
            # After Mission Complete an upload does not move ArduPilot: HOLD -> AUTO does.
            self.client.set_mode(ROVER_MODES["HOLD"])
            self.client.set_mode(ROVER_MODES["AUTO"])
            self.counters["mode_changes"] += 2
        if join is not None and join.action == "slow":
            # slow first (the boat may still be on the old leg), then the waypoint itself: its leg's
            # speed item would undo the slow speed
            self._command_speed(join.speed_mps)
            seq = join.seq
        self._make_current(seq)
        if join is not None and join.action == "slow":
            self._start_slow_join(mission, join)

    def _make_current(self, seq: int) -> None:
        """Make mission item ``seq`` the active one: the command, or the message form where the
        firmware refuses the command (older ArduPilot answers it UNSUPPORTED)."""
        res = self.client.set_current(seq)
        self.counters["set_current"] += 1
        if res != "MAV_RESULT_ACCEPTED":
            ts, tc = self.link.targets()
            self.link.send(self.link.mav.mission_set_current_encode(ts, tc, seq))
            log.info("commander: DO_SET_MISSION_CURRENT -> %s; sent MISSION_SET_CURRENT(%d)", res, seq)

    def _resume_seq(self, mission: Mission) -> int:
        pos = self._vehicle_enu()
        now = None
        if self._plan_clock is not None:
            try:
                now = float(self._plan_clock())
            except Exception:      # a clock that cannot tell: resume by position alone
                now = None
        return mission.resume_seq(*pos, now_s=now) if pos is not None else mission.leg_first_seqs[0]

    # ------------------------------------------------------------------ the join (module docstring)
    def _pose(self) -> VehiclePose | None:
        """Where the autopilot says the boat is and goes (GLOBAL_POSITION_INT, VFR_HUD, ATTITUDE)."""
        gp = self.link.last.get("GLOBAL_POSITION_INT")
        if gp is None or (gp.lat == 0 and gp.lon == 0):
            return None
        heading, speed, course = vehicle_motion(gp, self.link.last.get("VFR_HUD"), self.link.last.get("ATTITUDE"))
        if heading is None:
            return None
        e, n = self.datum.to_enu(gp.lat * 1e-7, gp.lon * 1e-7)
        return VehiclePose(float(e), float(n), math.radians(heading), speed,
                           None if course is None else math.radians(course))

    def _ekf_ready(self) -> bool:
        """The autopilot's EKF has an absolute horizontal position (EKF_STATUS_REPORT; an
        autopilot that does not send it is taken at its GLOBAL_POSITION_INT)."""
        ekf = self.link.last.get("EKF_STATUS_REPORT")
        if ekf is None:
            return True
        return bool(ekf.flags & EKF_POS_HORIZ_ABS) and not (ekf.flags & EKF_CONST_POS_MODE)

    def _decide_join(self, mission: Mission, seq: int) -> Join | None:
        """The join check for making ``seq`` current, or None when it does not apply (switched off,
        no check from the node, a mission that is neither the current plan's nor found equivalent to
        it, no vehicle state)."""
        if not self.cfg.join_check or self._join_check is None:
            return None
        with self._lock:
            current = self._current
        # the plan the mission came from - or a newer one found equivalent to it (not re-uploaded)
        if current is None or current[0].plan_id not in (mission.plan_id, self.last_plan_seen):
            return None
        pose = self._pose()
        if pose is None:
            return None
        plan = current[0]
        try:
            tr = plan.trajectory
            v0 = float(tr.speed_mps[0]) if tr is not None and len(tr) else None
            return plan_join(mission, pose, seq, self._join_check, self._join_model, plan.smoothed_enu_m, v0)
        except Exception:       # a broken check must not stop the upload path: behave as before
            log.exception("commander: join check failed; joining unchecked")
            return None

    def _command_speed(self, speed_mps: float) -> str:
        res = self.client.command(mavlink2.MAV_CMD_DO_CHANGE_SPEED, 1.0, float(speed_mps), -1.0)
        if res != "MAV_RESULT_ACCEPTED":
            log.warning("commander: DO_CHANGE_SPEED %.1f m/s -> %s", speed_mps, res)
        return res

    def _start_slow_join(self, mission: Mission, join: Join) -> None:
        self._slow_join = (mission.plan_id, join)
        self.counters["join_slow"] += 1
        self.last_join = f"plan {mission.plan_id}: slow join at {join.speed_mps:.1f} m/s: {join.reason}"
        log.warning("commander: %s", self.last_join)

    def _join_hold(self, mission: Mission, join: Join) -> None:
        """The boat cannot get onto its mission from where it is: hold, and ask for a plan from here."""
        self.counters["join_holds"] += 1
        self._join_refused = mission.plan_id
        self._slow_join = None
        why = f"plan {mission.plan_id}: the boat cannot join it from where it is: {join.reason}"
        self.last_join = self.last_error = why
        log.warning("commander: %s - holding until a plan from here", why)
        self._command_hold("join refused")
        self._we_engaged = False         # our own hold, not an operator's
        if self._on_join_hold is not None:
            try:
                self._on_join_hold(why)
            except Exception:
                log.exception("commander: join-hold callback failed")

    def _guard_join(self) -> None:
        """While the boat sails our mission in AUTO: end a slow join once it heads for its waypoint;
        otherwise check the join to the leg being sailed (the boat may have left the plan since the
        upload: a stale telemetry fix, a truncated old mission, a gust) and slow or hold."""
        m = self.mission
        if not self.cfg.join_check or m is None or self._mission_epoch != self.link.epoch:
            self._slow_join = None
            return
        hb, mc = self.link.last.get("HEARTBEAT"), self.link.last.get("MISSION_CURRENT")
        if hb is None or hb.custom_mode != ROVER_MODES["AUTO"] or mc is None or mc.mission_state != 3 \
                or self.uploaded_plan_id != m.plan_id or self._join_refused == m.plan_id:
            self._slow_join = None      # (refused: held already, the heartbeat may not show it yet)
            return
        k = next((i for i, q in enumerate(m.waypoint_seqs) if q >= mc.seq), None)
        if k is None:
            return
        slow = self._slow_join
        if slow is not None:
            plan_id, join = slow
            if plan_id != m.plan_id:
                self._slow_join = None      # a new mission: its own speed items command it
                return
            pose = self._pose()
            if k == join.waypoint_index and pose is not None and not aligned(pose, join.aim_enu_m):
                return
            self._slow_join = None
            if k == join.waypoint_index and math.isfinite(join.leg_speed_mps):
                # (past the waypoint, the next leg's speed item has taken over)
                self._command_speed(join.leg_speed_mps)
            log.info("commander: plan %s: joined; the leg's speed %.1f m/s again", plan_id, join.leg_speed_mps)
            return
        join = self._decide_join(m, m.leg_first_seqs[k])
        if join is None or join.action == "follow":
            return
        if join.action == "hold":
            self._join_hold(m, join)
            return
        if self._command_speed(join.speed_mps) == "MAV_RESULT_ACCEPTED":
            self._start_slow_join(m, join)

    def _ensure_running(self) -> None:
        """Arm and engage AUTO if allowed and a verified mission is on board.  If
        someone else changes the mode after we engaged AUTO (an operator taking
        over), we stop re-engaging until the node calls resume()."""
        guided = self.cfg.command == "guided"
        if (self._follower if guided else self.mission) is None or not (self.cfg.allow_arm or self.cfg.allow_auto):
            return
        hb = self.link.last.get("HEARTBEAT")
        if hb is None:
            return
        auto = ROVER_MODES["GUIDED" if guided else "AUTO"]
        if self._we_engaged and hb.custom_mode != auto and not self._override \
                and self.link.last_rx_s.get("HEARTBEAT", 0.0) > self._engaged_hb_rx_s:
            self._override = True
            log.warning("commander: mode changed to %s by someone else: not re-engaging AUTO until resume",
                        mode_name(hb.custom_mode))
        if self._override or self._join_refused == self.uploaded_plan_id:
            return      # an operator has it, or this plan cannot be joined from here (a new one can)
        armed = bool(hb.base_mode & mavlink2.MAV_MODE_FLAG_SAFETY_ARMED)
        now = time.monotonic()
        if not armed:
            if not self.cfg.allow_arm or now < self._next_arm_try:
                return
            self._next_arm_try = now + self.cfg.arm_retry_s
            self.counters["arm_attempts"] += 1
            res = self.client.arm(True)
            if res != "MAV_RESULT_ACCEPTED":
                self.last_error = f"arming refused: {res}"     # e.g. EKF not ready yet: retried
                return
            log.info("commander: armed")
        if hb.custom_mode != auto and self.cfg.allow_auto and guided:
            if self._we_engaged and self.link.last_rx_s.get("HEARTBEAT", 0.0) <= self._engaged_hb_rx_s:
                return      # engaged: the heartbeat showing it is on its way
            if self._pose() is None or not self._ekf_ready():
                self.last_error = WAITING_FOR_POSE
                return
            if self.last_error == WAITING_FOR_POSE:
                self.last_error = None
            if now < self._next_engage_try:
                return
            res = self.client.set_mode(auto)
            if res != "MAV_RESULT_ACCEPTED":
                self.counters["mode_refusals"] += 1
                # (ArduPilot refuses GUIDED for a moment after its EKF reports a position)
                self._next_engage_try = now + ENGAGE_RETRY_S
                self.last_error = f"GUIDED refused: {res}"
                return
            self.counters["mode_changes"] += 1
            log.info("commander: GUIDED engaged, following plan %s", self.uploaded_plan_id)
            self._we_engaged = True
            # a heartbeat already on its way still shows the old mode: not an operator taking over
            self._engaged_hb_rx_s = self.link.last_rx_s.get("HEARTBEAT", 0.0)
            self._next_setpoint_s = -math.inf
            return
        if hb.custom_mode != auto and self.cfg.allow_auto:
            if self.cfg.join_check and self._join_check is not None and self._pose() is None:
                # the join cannot be checked before the autopilot reports where the boat is and
                # heads: engaging now would send it off unchecked (next pass, a tenth of a second on)
                self.last_error = WAITING_FOR_POSE
                return
            if self.last_error == WAITING_FOR_POSE:
                self.last_error = None
            join = self._decide_join(self.mission, self._resume_seq(self.mission))
            if join is not None and join.action == "hold":
                self._join_hold(self.mission, join)     # not engaged along a path nobody checked
                return
            slow = join is not None and join.action == "slow"
            if slow:
                # start at the waypoint itself, past its leg's speed item: AUTO would run that first
                self._make_current(join.seq)
            res = self.client.set_mode(auto)
            if res != "MAV_RESULT_ACCEPTED":
                self.counters["mode_refusals"] += 1
                self.last_error = f"AUTO refused: {res}"
                return
            self.counters["mode_changes"] += 1
            if slow:
                # at once, not after the heartbeat shows AUTO: the boat would otherwise set off at
                # the default speed on the turn the join check found too fast (AUTO resets the
                # speed to WP_SPEED on entry, so it cannot be commanded before)
                self._command_speed(join.speed_mps)
            # Wait for the heartbeat to show AUTO before steering within the mission.
            end = time.monotonic() + 3.0
            while time.monotonic() < end and not self._stop.is_set():
                hb2 = self.link.last.get("HEARTBEAT")
                if hb2 is not None and hb2.custom_mode == auto:
                    break
                time.sleep(0.02)
            self._we_engaged = True
            self._continue_along(self.mission)


def setpoint_message(mav, time_boot_ms: int, target_system: int, target_component: int, sp: Setpoint):
    """The GUIDED heading and speed setpoint as SET_POSITION_TARGET_GLOBAL_INT.  Velocity + yaw:
    ArduPilot takes |v| as the speed and yaw as the heading; vx must not be negative, or Rover
    reads it as "reverse" (GCS_MAVLINK_Rover::handle_set_position_target_*)."""
    return mav.set_position_target_global_int_encode(
        time_boot_ms, target_system, target_component, mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
        GUIDED_HEADING_SPEED_MASK, 0, 0, 0.0, float(sp.speed_mps), 0.0, 0.0, 0.0, 0.0, 0.0,
        float(_wrap_pi(sp.heading_rad)), 0.0)


def _wrap_pi(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def _setpoint_status(sp: Setpoint | None) -> dict | None:
    if sp is None:
        return None
    return {"heading_deg": round(math.degrees(sp.heading_rad) % 360.0, 1), "speed_mps": round(sp.speed_mps, 2),
            "lag_m": round(sp.lag_m, 2), "lag_s": round(sp.lag_s, 2), "xtrack_m": round(sp.xtrack_m, 2),
            "arc_m": round(sp.arc_m, 1), "done": sp.done}


def create(config_dict: dict, datum: Datum, *, segment_ok: SegmentCheck | None = None,
           segment_checker_for=None, plan_clock: Callable[[], float] | None = None) -> MavlinkCommander:
    """Factory used by the node (``[mavlink]`` table).  ``segment_ok`` is a static
    check for mission segments; ``segment_checker_for(plan)`` builds one per plan;
    ``plan_clock`` is the node's plan clock (for resuming a mission where it is due)."""
    return MavlinkCommander(CommanderConfig.from_dict(config_dict or {}), datum, segment_ok=segment_ok,
                            segment_checker_for=segment_checker_for, plan_clock=plan_clock).start()
