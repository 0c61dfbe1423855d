"""Asynchronous replanning: a worker thread off the ingest path.

Ingest only writes the :class:`WorldModel` and calls :meth:`Replanner.poke`; the
worker wakes, builds a snapshot, decides whether to replan (triggers below),
runs the injected planner, and adopts the result only if

* the snapshot it was planned from is still fresh (``max_result_age_s``),
* the goal did not change meanwhile, and
* it still passes the checker against the newest snapshot.

Meanwhile the previously validated plan keeps being served -- but only while the
checker still accepts it.  When there is no plan the node can stand behind
(planning failed or results keep arriving stale/invalid, and the served plan is
invalid or absent; own-ship state stale), it raises an alarm and asks the vehicle
to hold; the next adopted plan resumes it.

Reactive triggers (``URGENT_TRIGGERS``) ask the planner for its quick settings; a
plan in flight is superseded (via ``should_abort``) when a target appears or
changes or the goal moves, never twice in a row.

Triggers: ``no_plan``, ``goal`` (goal/route changed), ``period``, ``new_target``,
``target_changed`` (a target's prediction moved more than ``target_change_m``
since plan time), ``risk`` (hazard along the rest of the path rose above
``risk_threshold``), ``invalid`` (checker rejects the rest of the path),
``deviation`` (own ship off the trajectory by more than ``deviation_m``), ``behind`` (the boat is
later on its plan's schedule than ``behind_s``: planned again from where it is), ``join`` (the
vehicle could not get onto its mission from where it is and holds: mavlink.join).  A boat that
makes no headway while its plans ask for way is not following (node/progress.py): an alarm and
HOLD, and a new try after ``not_following_retry_s``.

Planner and checker are injected callables so this module runs (and is tested)
without the real pipeline; the node wires in ``planning.pipeline``.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections import Counter
from dataclasses import dataclass, replace
from typing import Any, Callable, Protocol

import numpy as np

from asv_autonomy.planning.types import Plan, PlanningError
from asv_autonomy.world.snapshot import WorldSnapshot
from asv_autonomy.node.config import ReplanConfig
from asv_autonomy.node.progress import Progress, ProgressSettings, ProgressWatch
from asv_autonomy.node.vehicle import VehicleCommander
from asv_autonomy.node.world_model import NotReady, Route, WorldModel

log = logging.getLogger(__name__)

# (snapshot, plan_id, seed, should_abort, urgent) -> Plan.  A planner may call should_abort() now
# and then and raise Superseded when it returns True (the real pipeline does, from its termination
# hook); ``urgent`` asks for the quick settings (a reaction to traffic / an invalid plan).
Planner = Callable[[WorldSnapshot, str, int, Callable[[], bool], bool], Plan]

# Triggers where a fast answer matters more than the last percent of cost.
URGENT_TRIGGERS = frozenset({"no_plan", "new_target", "target_changed", "invalid", "risk", "deviation", "join",
                             "behind"})
Checker = Callable[[Plan, WorldSnapshot, float], Any]           # -> object with valid, reason, hazard_max


class Superseded(Exception):
    """The inputs of an in-flight plan changed (new/changed target, goal): stop it early."""


def abortable_terminations(should_abort: Callable[[], bool]):
    """``termination_factory`` for ``planning.pipeline.plan``: each try (of the speed ladder)
    gets the budgets of its settings, and raises Superseded once ``should_abort()`` is true."""
    from asv_autonomy.planning.core.tree import Termination    # lazy: keeps numba off the node's import path

    def factory(try_settings):
        base = Termination.from_settings(try_settings)

        def termination(iterations: int, has_solution: bool) -> bool:
            if should_abort():
                raise Superseded()
            return base(iterations, has_solution)
        return termination
    return factory


@dataclass(frozen=True)
class ServedPlan:
    plan: Plan
    snapshot: WorldSnapshot
    goal_id: str
    goal_version: int
    trigger: str
    adopted_s: float             # plan clock


class ReplanEvents(Protocol):
    def on_plan(self, served: ServedPlan) -> None: ...
    def on_state(self, state: str, reason: str, alarm: bool) -> None: ...
    def on_snapshot(self, snapshot: WorldSnapshot) -> None: ...


class _NoEvents:
    def on_plan(self, served):
        pass

    def on_state(self, state, reason, alarm):
        pass

    def on_snapshot(self, snapshot):
        pass


class Replanner:
    def __init__(self, world: WorldModel, planner: Planner, checker: Checker | None, clock: Callable[[], float],
                 config: ReplanConfig | None = None, vehicle: VehicleCommander | None = None,
                 events: ReplanEvents | None = None, wait_scale: float = 1.0, datum=None,
                 perf_clock: Callable[[], float] = time.perf_counter):
        self.world = world
        self.planner = planner
        self.checker = checker
        self.clock = clock
        self.config = config or ReplanConfig()
        self.vehicle = vehicle
        self.events = events or _NoEvents()
        self.wait_scale = wait_scale            # real seconds per plan-clock second (1/speed-up)
        self.datum = datum if datum is not None else world.datum
        self.perf_clock = perf_clock
        self._cond = threading.Condition()
        self._poked = True             # evaluate once straight away
        self._forced: set[str] = set()
        self._stop = False
        self._thread: threading.Thread | None = None
        self._lock = threading.Lock()           # guards the fields below (read by the status publisher)
        self.served: ServedPlan | None = None
        self.state = "starting"
        self.reason = "starting"
        self.alarm = False
        self.replans: Counter = Counter()
        self.runs = 0
        self.failures = 0
        self.discarded = 0
        self.last_discard: str | None = None   # why the newest dropped result was dropped (status)
        self.times_s: list[float] = []
        self.last_error: str | None = None
        self._plan_seq = 0
        self._last_start_s = -math.inf
        self._last_check_s = -math.inf
        self._holding = False
        self.superseded = 0
        self._discards_in_row = 0
        self._abort_check_s = -math.inf
        self._served_invalid_since: float | None = None   # plan clock when the served plan was first found invalid
        self.invalid_while_planning = 0   # in-flight plans stopped, or holds, because the served plan went invalid
        self._abort_reason: str | None = None
        self._last_was_superseded = False
        self._last_fail_log: tuple[str, float] = ("", -math.inf)
        self.holds = 0                 # HOLD commands sent (no validated plan, stale own ship, goal done)
        self.slow_plans = 0            # adopted plans below cruise speed (the planner's speed ladder)
        self.late_plans = 0            # adopted after max_result_age_s: the boat was still on them
        self.fallback_plans: dict[str, int] = {}   # adopted plans per rule relaxed to find them (Plan.fallbacks)
        c = self.config
        self.progress_watch = ProgressWatch(ProgressSettings(behind_s=c.behind_s, stall_s=c.not_following_s,
                                                             retry_s=c.not_following_retry_s))
        self.progress: Progress | None = None        # the newest verdict on the followed plan
        self.not_following_alarms = 0
        self._not_following_until = -math.inf        # after a "not following" alarm: no new try until then
        self._last_behind_s = -math.inf

    # ------------------------------------------------------------------ control
    def start(self) -> None:
        self._thread = threading.Thread(target=self._run, name="replanner", daemon=True)
        self._thread.start()

    def stop(self, timeout_s: float = 5.0) -> None:
        with self._cond:
            self._stop = True
            self._cond.notify_all()
        if self._thread is not None:
            self._thread.join(timeout_s)

    def poke(self, trigger: str | None = None) -> None:
        """Wake the worker (cheap; many pokes coalesce into one evaluation)."""
        with self._cond:
            if trigger:
                self._forced.add(trigger)
            if not self._poked:
                self._poked = True
                self._cond.notify()

    # ------------------------------------------------------------------ worker
    def _run(self) -> None:
        while True:
            with self._cond:
                if not self._poked and not self._stop:
                    self._cond.wait(self._wait_time_s())
                if self._stop:
                    return
                self._poked = False
                forced, self._forced = self._forced, set()
            try:
                self.step(forced)
            except Exception:      # the node must survive any planner/checker bug
                log.exception("replanner step failed")
                with self._lock:
                    self.failures += 1
            # debounce bursts of pokes
            time.sleep(self.config.min_interval_s * self.wait_scale)

    def _wait_time_s(self) -> float:
        return max(0.005, min(self.config.check_period_s, self.config.period_s) * self.wait_scale)

    def step(self, forced: set[str] = frozenset()) -> str | None:
        """One evaluation (also called directly by tests).  Returns the trigger acted on."""
        now = self.clock()
        try:
            snap, gv, route = self.world.snapshot(now)
        except NotReady as exc:
            self._not_ready(exc.reason)
            return None
        own = snap.ownship
        adv = self.world.advance(own.east_m, own.north_m)
        if adv == "reached":
            self._set_state("goal_reached", f"goal {route.goal_id} reached", False)
            with self._lock:
                self.served = None
            self._hold("goal_reached")
            return None
        if adv == "next":
            snap, gv, route = self.world.snapshot(now)
        self.events.on_snapshot(snap)
        if now < self._not_following_until:
            return None         # the vehicle did not follow: holding, alarm raised, until the retry
        trigger = self._decide(snap, gv, now, forced)
        if trigger is None:
            return None
        self._replan(snap, gv, route, trigger)
        return trigger

    # ------------------------------------------------------------------ triggers
    def _decide(self, snap: WorldSnapshot, gv: int, now: float, forced: set[str]) -> str | None:
        served = self.served
        c = self.config
        if served is None:
            return "no_plan"
        if served.goal_version != gv:
            return "goal"
        if forced:
            return sorted(forced)[0]
        # An escape manoeuvre (no path to the goal was valid) is sailed to its end while it stays
        # valid: a path to the goal found meanwhile from the turning boat, and dropped again a
        # moment later, swings it between ways out and slows it at every switch (the commander's
        # joins) until it sits in the target's way (safety campaign 31's first arm: turning-24).
        escaping = bool((served.plan.extra or {}).get("escape")) and len(served.plan.trajectory) > 0 \
            and now < float(served.plan.trajectory.t_s[-1])
        t = None if escaping else self._target_trigger(served, snap, now)
        if t:
            return t
        if self._deviation_m(served.plan, snap) > c.deviation_m:
            return "deviation"
        o = snap.ownship
        engaged = getattr(self.vehicle, "engaged", None)
        if self._holding or (engaged is not None and not engaged()):
            # held on purpose (giving way, a hold request), or the vehicle not (yet) driven on our
            # plans (waiting for its EKF, arming, an operator's mode): no headway expected of it
            self.progress_watch.reset()
            p = self.progress = None
        else:
            self.progress = p = self.progress_watch.update(served.plan, o.east_m, o.north_m, now)
        if p is None:
            pass
        elif p.state == "stalled":
            self._not_following(p, now)
            return None
        # (behind: at most once per period, a new plan starts from the boat and its schedule afresh)
        elif p.state == "behind" and now - self._last_behind_s >= c.period_s:
            self._last_behind_s = now
            log.warning("plan %s: %s: planning from where the boat is", served.plan.plan_id, p.describe())
            return "behind"
        if self.checker is not None and now - self._last_check_s >= c.check_period_s:
            self._last_check_s = now
            chk = self.checker(served.plan, snap, now)
            if not chk.valid:
                log.info("plan %s no longer valid: %s", served.plan.plan_id, chk.reason)
                if self._served_invalid_since is None:
                    self._served_invalid_since = now
                return "invalid"
            self._served_invalid_since = None
            if chk.later:     # still valid for now: followed while the replan looks for a way clear
                log.debug("plan %s: %s; replanning", served.plan.plan_id, chk.later)
                return "invalid"
            baseline = float(served.plan.hazard_max) if math.isfinite(served.plan.hazard_max) else 0.0
            if not escaping and chk.hazard_max > max(c.risk_threshold, 1.2 * baseline):
                return "risk"
        if escaping:
            return None
        if now - self._last_start_s >= c.period_s:
            return "period"
        return None

    def _target_trigger(self, served: ServedPlan, snap: WorldSnapshot, now: float) -> str | None:
        return self._targets_changed(served.snapshot, snap, now)

    def _targets_changed(self, then: WorldSnapshot, snap: WorldSnapshot, now: float) -> str | None:
        before = {t.track_id: t for t in then.targets}
        for t in snap.targets:
            prev = before.get(t.track_id)
            if prev is None:
                return "new_target"
            e0, n0 = prev.position_at(now)
            e1, n1 = t.position_at(now)
            if math.hypot(float(e1) - float(e0), float(n1) - float(n0)) > self.config.target_change_m:
                return "target_changed"
        return None

    @staticmethod
    def _deviation_m(plan: Plan, snap: WorldSnapshot) -> float:
        tr = plan.trajectory
        if len(tr) == 0:
            return 0.0
        o = snap.ownship
        return float(np.min(np.hypot(tr.east_m - o.east_m, tr.north_m - o.north_m)))

    # ------------------------------------------------------------------ planning
    def _replan(self, snap: WorldSnapshot, gv: int, route: Route, trigger: str) -> None:
        with self._lock:
            self._plan_seq += 1
            seq = self._plan_seq
            self.replans[trigger] += 1
            first = self.served is None and not self.alarm
        if first:
            self._set_state("planning", f"first plan ({trigger})", False)
        self._last_start_s = snap.stamp_s
        plan_id = f"{route.goal_id}-{seq}"
        t0 = self.perf_clock()
        # never abort twice in a row: a target that keeps changing must not starve planning
        may_abort = not self._last_was_superseded
        self._last_was_superseded = False
        # Plan consistency: the planner keeps to the path being followed unless a new one is
        # clearly better (PlannerSettings.path_hysteresis).
        served = self.served
        snap_in = snap
        if served is not None and served.goal_version == gv:
            snap_in = replace(snap, reference_path_enu_m=served.plan.waypoints_enu_m,
                              reference_speed_fraction=served.plan.speed_fraction,
                              reference_sides=tuple(served.plan.extra.get("passing_sides", ())),
                              reference_lead_enu_m=served.plan.extra.get("standstill_lead_enu_m"))
        urgent = trigger in URGENT_TRIGGERS
        try:
            plan = self.planner(snap_in, plan_id, self.config.seed + seq,
                                lambda: self._in_flight(snap, gv, may_abort, urgent), urgent)
        except Superseded:
            why, self._abort_reason = self._abort_reason or "newer input", None
            log.debug("plan %s superseded by %s", plan_id, why)
            with self._lock:
                self.superseded += 1
                self.last_discard = f"plan {plan_id}: superseded by {why} while planning"
            self._last_was_superseded = True
            self.poke()
            return
        except PlanningError as exc:
            self._planning_failed(exc.code, exc.message)
            return
        except Exception as exc:    # a planner bug is a planning failure too: keep the plan only while valid
            log.exception("planner raised")
            self._planning_failed("planner_error", f"{type(exc).__name__}: {exc}")
            return
        finally:
            dt = self.perf_clock() - t0
            with self._lock:
                self.runs += 1
                self.times_s.append(dt)
                if len(self.times_s) > 1000:
                    del self.times_s[:500]
        now = self.clock()
        if self.world.goal_version != gv:
            log.info("discarding plan %s: goal changed", plan_id)
            self._discarded(f"plan {plan_id}: goal changed", goal_changed=True)
            return
        try:
            newest, gv2 = self.world.snapshot(now)[:2]
        except NotReady:
            newest, gv2 = snap, gv
        late = now - snap.stamp_s > self.config.max_result_age_s
        if late:
            why = self._too_late(plan, snap, newest, now)
            if why:
                log.info("discarding plan %s: %s", plan_id, why)
                self._discarded(f"plan {plan_id}: {why}")
                return
        if self.checker is not None:
            if gv2 == gv and newest is not snap:    # (a late result always has a newer one)
                chk = self.checker(plan, newest, now)
                if not chk.valid:
                    log.info("discarding plan %s: invalid against newer snapshot (%s)", plan_id, chk.reason)
                    self._discarded(f"plan {plan_id}: invalid against newer snapshot ({chk.reason})")
                    return
        served = ServedPlan(plan, snap, route.goal_id, gv, trigger, now)
        if late:
            log.info("plan %s adopted late (snapshot %.2f s old): the boat is still on it and it passed the "
                     "check against the newest snapshot", plan_id, now - snap.stamp_s)
        with self._lock:
            self.late_plans += int(late)
            self.served = served
            self._served_invalid_since = None
            self.last_error = None
            self._discards_in_row = 0
        frac = plan.speed_fraction
        slowed = f", at {frac:.0%} of cruise speed for traffic" if frac < 1.0 else ""
        with self._lock:
            self.slow_plans += int(frac < 1.0)
            for k in plan.fallbacks:
                self.fallback_plans[k] = self.fallback_plans.get(k, 0) + 1
        # a monitor must see that the boat is turning away, not making for the goal
        escape = ": an escape manoeuvre, no path to the goal was valid" if plan.extra.get("escape") else ""
        self._set_state("tracking", f"plan {plan_id} ({trigger}){slowed}{escape}", False)
        self._last_check_s = now
        if self.vehicle is not None:
            if self._holding:
                self.vehicle.resume()
                self._holding = False
            self.vehicle.send_plan(plan, self.datum)
        self.events.on_plan(served)

    def _too_late(self, plan: Plan, snap: WorldSnapshot, newest: WorldSnapshot, now: float) -> str:
        """Why a result older than max_result_age_s cannot be used ("" if it can, after the check):
        far too old, or the boat, which sailed on meanwhile, is no longer where its trajectory
        has it now."""
        c = self.config
        age = now - snap.stamp_s
        if age > c.late_factor * c.max_result_age_s or newest is snap:
            return f"snapshot {age:.2f} s old"
        tr = plan.trajectory
        if len(tr) == 0 or not tr.t_s[0] <= now <= tr.t_s[-1]:
            return f"snapshot {age:.2f} s old (the plan does not cover now)"
        o = newest.ownship
        e = float(np.interp(now, tr.t_s, tr.east_m))
        n = float(np.interp(now, tr.t_s, tr.north_m))
        off = math.hypot(e - o.east_m, n - o.north_m)
        if off > c.late_offset_m:
            return f"snapshot {age:.2f} s old and the boat is {off:.1f} m from where the plan has it now"
        return ""

    def _in_flight(self, snap: WorldSnapshot, gv: int, may_abort: bool, urgent: bool) -> bool:
        """The in-flight plan's hook (called from inside the planner, or from the process
        executor's wait): True stops the plan (Superseded).  Besides new input (_should_abort)
        it keeps the served plan under its check while the planner works - a search that
        finds nothing can take seconds, and the boat must not follow an unchecked plan
        meanwhile (ArduPilot's avoidance: a result is used only while it matches and is fresh)."""
        if may_abort and self._should_abort(snap, gv):
            return True
        return self._watch_served(may_abort and not urgent)

    def _watch_served(self, may_abort: bool) -> bool:
        """Re-check the served plan every check_period_s while a plan is in flight.  Found
        invalid: a routine (non-urgent) plan is stopped so that the urgent replan for it starts
        now; an urgent plan goes on, and if the served plan stays invalid for longer than
        max_result_age_s (what the answer may take before it is stale anyway) the boat holds
        ("no validated plan") until a plan passes.  True stops the in-flight plan."""
        served = self.served
        if served is None or self.checker is None:
            return False
        now = self.clock()
        if now - self._last_check_s < self.config.check_period_s:
            return False
        self._last_check_s = now
        chk = self._served_check(served)
        if chk is None:               # stale own ship, a goal change: the next step / _should_abort deal with it
            return False
        if chk.valid:
            self._served_invalid_since = None
            return False
        first = self._served_invalid_since is None
        if first:
            self._served_invalid_since = now
        if may_abort:
            log.info("plan %s no longer valid while re-planning (%s): replanning at once", served.plan.plan_id,
                     chk.reason)
            with self._lock:
                self.invalid_while_planning += 1
            with self._cond:
                self._forced.add("invalid")
            self._abort_reason = f"the followed plan {served.plan.plan_id} going invalid ({chk.reason})"
            return True
        if first:
            log.info("plan %s no longer valid while re-planning (%s): the urgent replan goes on",
                     served.plan.plan_id, chk.reason)
        invalid_for = now - self._served_invalid_since
        if invalid_for > self.config.max_result_age_s:
            with self._lock:
                self.invalid_while_planning += 1
            self._alarm(f"no validated plan: {served.plan.plan_id} invalid for {invalid_for:.1f} s while "
                        f"re-planning ({chk.reason})")
        return False

    def _should_abort(self, snap: WorldSnapshot, gv: int) -> bool:
        """Called from inside the planner: has a target appeared/changed or the goal moved
        since ``snap``?  Cheap unless new input arrived (then at most every 10 ms)."""
        if self._stop:
            return True
        if not self._poked:
            return False
        t = self.perf_clock()
        if t - self._abort_check_s < 0.01:
            return False
        self._abort_check_s = t
        if self.world.goal_version != gv:
            return True
        try:
            newest, _, _ = self.world.snapshot(self.clock())
        except NotReady:
            return False
        return self._targets_changed(snap, newest, newest.stamp_s) is not None

    def _planning_failed(self, code: str, message: str) -> None:
        with self._lock:
            self.failures += 1
            self.last_error = f"{code}: {message}"[:500]
        last_code, last_t = self._last_fail_log
        t = self.perf_clock()
        if code != last_code or t - last_t > 10.0:     # a stuck planner would otherwise log at 10 Hz
            log.warning("planning failed: %s: %s", code, message)
            self._last_fail_log = (code, t)
        # The served plan stays if it is still valid; otherwise nothing is safe to follow.
        if not self._served_still_valid():
            self._alarm(f"no validated plan: {code}")

    # A plan that cannot be adopted (stale, goal changed, invalid on arrival) is dropped; the
    # served one stays only while it is still valid, and without any plan for several attempts
    # in a row the node raises the alarm rather than wait silently.
    MAX_DISCARDS_WITHOUT_PLAN = 3

    def _discarded(self, why: str, goal_changed: bool = False) -> None:
        with self._lock:
            self.discarded += 1
            self.last_discard = why[:500]
            self._discards_in_row += 0 if goal_changed else 1
            n = self._discards_in_row
        just_now = False
        if not goal_changed and not self._served_still_valid():
            # A served plan that has only just gone invalid (the track update that dropped the
            # result dropped it too) gets the urgent replan for it, as while planning
            # (_watch_served): max_result_age_s, then the hold.  Holding at once stopped the boat
            # for the 0.2 s that replan took when a target turned with a routine plan in flight
            # (safety campaign 40's turning-15@0.2, read in its node log).
            now = self.clock()
            if self.served is not None and self._served_invalid_since is None:
                self._served_invalid_since = now
            just_now = self.served is not None and now - self._served_invalid_since <= self.config.max_result_age_s
            if just_now:
                log.info("plan %s no longer valid either; the urgent replan for it goes on", self.served.plan.plan_id)
            elif self.served is not None or n >= self.MAX_DISCARDS_WITHOUT_PLAN:
                self._alarm("no validated plan: results keep arriving stale or invalid")
        self.poke("invalid" if just_now else None)

    def _served_check(self, served: ServedPlan):
        """The served plan's check against the newest snapshot, or None when there is nothing to
        check it on (own ship not ready, the goal changed since)."""
        now = self.clock()
        try:
            snap, gv, _ = self.world.snapshot(now)
        except NotReady:
            return None
        if gv != served.goal_version:
            return None
        return self.checker(served.plan, snap, now)

    def _served_still_valid(self) -> bool:
        served = self.served
        if served is None:
            return False
        if self.checker is None:
            return True
        chk = self._served_check(served)
        return chk is not None and bool(chk.valid)

    def _not_following(self, p: Progress, now: float) -> None:
        """The vehicle makes no headway on the plans it is given: say so loudly and hold; a new plan
        and a new try after not_following_retry_s."""
        with self._lock:
            self.not_following_alarms += 1
        log.error("%s: HOLD; trying again in %.0f s", p.describe(), self.config.not_following_retry_s)
        self._alarm(p.describe())
        self.progress_watch.reset()
        self._not_following_until = now + self.config.not_following_retry_s

    def _alarm(self, reason: str) -> None:
        with self._lock:
            self.served = None
        self._set_state("alarm", reason, True)
        self._hold(reason)

    def _not_ready(self, reason: str) -> None:
        if reason in ("no_ownship", "no_goal"):
            if self.served is not None and reason == "no_goal":
                with self._lock:
                    self.served = None
                self._set_state("holding", "goal cleared", False)
                self._hold("goal cleared")
            elif self.state not in ("holding", "alarm"):
                self._set_state("waiting", reason, False)
        elif reason == "ownship_stale":
            if self.served is not None or self.state != "alarm":
                with self._lock:
                    self.served = None
                self._set_state("alarm", "own-ship state is stale", True)
                self._hold("own-ship state is stale")
        elif reason == "operator_hold":
            if self.served is not None or self.state != "holding":
                with self._lock:
                    self.served = None
                self._set_state("holding", f"operator hold: {self.world.hold_reason}", False)
                self._hold(f"operator hold: {self.world.hold_reason}")
        elif reason == "goal_reached":
            pass

    def _hold(self, reason: str) -> None:
        if self.vehicle is not None and not self._holding:
            self.vehicle.hold(reason)
            self._holding = True
            with self._lock:
                self.holds += 1

    def _set_state(self, state: str, reason: str, alarm: bool) -> None:
        with self._lock:
            changed = (state, alarm) != (self.state, self.alarm)
            self.state, self.reason, self.alarm = state, reason, alarm
        if changed:
            self.events.on_state(state, reason, alarm)

    # ------------------------------------------------------------------ status
    def planner_stats(self) -> dict:
        with self._lock:
            ts = list(self.times_s)
            return {"runs": self.runs, "failures": self.failures, "discarded": self.discarded + self.superseded,
                    "holds": self.holds, "slow_plans": self.slow_plans, "late_plans": self.late_plans,
                    "invalid_while_planning": self.invalid_while_planning,
                    "not_following_alarms": self.not_following_alarms,
                    "fallback_plans": dict(self.fallback_plans),
                    "last_time_s": ts[-1] if ts else None,
                    "mean_time_s": float(np.mean(ts)) if ts else None,
                    "max_time_s": float(np.max(ts)) if ts else None,
                    "last_error": self.last_error, "last_discard": self.last_discard}
