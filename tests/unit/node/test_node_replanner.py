"""Replanner decisions with fake planner/checker and a manual clock (no threads unless stated)."""

import math
import time
from dataclasses import dataclass, replace

import numpy as np
import pytest

from asv_autonomy.node.config import ReplanConfig
from asv_autonomy.node.replanner import Replanner
from asv_autonomy.node.vehicle import NullVehicle
from asv_autonomy.node.world_model import WorldModel
from asv_autonomy.world.snapshot import OwnShipState
from asv_autonomy.world.track_store import TrackStore

from node_fakes import CHART, DATUM, LIMITS, AvoidingPlanner, domain_checker


class ManualClock:
    def __init__(self):
        self.t = 0.0

    def __call__(self):
        return self.t


class Events:
    def __init__(self):
        self.plans, self.states = [], []

    def on_plan(self, served):
        self.plans.append(served)

    def on_state(self, state, reason, alarm):
        self.states.append((state, alarm))

    def on_snapshot(self, snap):
        pass


def make(fail=False, **cfg):
    clock = ManualClock()
    store = TrackStore()
    world = WorldModel(DATUM, CHART, LIMITS, store)
    planner = AvoidingPlanner(fail)
    ev = Events()
    veh = NullVehicle()
    rp = Replanner(world, planner, domain_checker, clock, ReplanConfig(**cfg), veh, ev)
    return clock, world, store, planner, rp, ev, veh


def own(t, e=0.0, n=0.0):
    return OwnShipState(e, n, 0.0, 0.0, None, t)


def make_slow(rp, clock, world, delay_s, boat_at=(0.0, 0.0), meanwhile=None):
    """Wrap the planner: each plan takes ``delay_s`` on the plan clock, during which the boat
    ends up at ``boat_at`` (and ``meanwhile(t)`` happens, e.g. a target appears)."""
    inner = rp.planner

    def slow(snap, pid, seed, should_abort, urgent=False):
        clock.t += delay_s
        world.set_ownship(own(clock.t, *boat_at))
        if meanwhile is not None:
            meanwhile(clock.t)
        return inner(snap, pid, seed)
    rp.planner = slow


def test_waits_for_ownship_and_goal_then_plans():
    clock, world, store, planner, rp, ev, veh = make()
    assert rp.step() is None and rp.state == "waiting"
    world.set_ownship(own(0.0))
    assert rp.step() is None and rp.reason == "no_goal"
    assert world.set_route("g", [(0.0, 200.0)]) is None
    assert rp.step() == "no_plan"
    assert rp.state == "tracking" and len(ev.plans) == 1
    assert veh.calls[-1] == ("send_plan", ev.plans[0].plan.plan_id)


def test_goal_rejections_have_reasons():
    _, world, *_ = make()
    assert "outside" in world.set_route("g", [(1000.0, 0.0)])
    assert "land" in world.set_route("g", [(150.0, 150.0)])
    assert world.route() is None


def test_periodic_replan_and_no_replan_in_between():
    clock, world, store, planner, rp, ev, veh = make(period_s=1.0)
    world.set_ownship(own(0.0))
    world.set_route("g", [(0.0, 200.0)])
    rp.step()
    clock.t = 0.5
    world.set_ownship(own(0.5))
    assert rp.step() is None
    clock.t = 1.01
    world.set_ownship(own(1.0))
    assert rp.step() == "period"
    assert rp.replans == {"no_plan": 1, "period": 1}


def test_target_steered_onto_path_triggers_avoiding_plan():
    clock, world, store, planner, rp, ev, veh = make(period_s=100.0)
    world.set_ownship(own(0.0))
    world.set_route("g", [(0.0, 200.0)])
    store.update_radar("t1", 100.0, 100.0, 0.0, 0.0, 0.0)     # far to the side
    rp.step()
    first = ev.plans[-1].plan
    assert min(first.trajectory.east_m) == pytest.approx(0.0, abs=1e-6)  # straight
    clock.t = 0.2
    world.set_ownship(own(0.2))
    store.update_radar("t1", 0.0, 100.0, 0.0, 0.0, 0.2)       # now sitting on the path
    assert rp.step() == "target_changed"
    new = ev.plans[-1].plan
    assert new.plan_id != first.plan_id
    assert domain_checker(new, world.snapshot(0.2)[0], 0.2).valid


def test_new_target_and_deviation_triggers():
    clock, world, store, planner, rp, ev, veh = make(period_s=100.0, deviation_m=10.0)
    world.set_ownship(own(0.0))
    world.set_route("g", [(0.0, 200.0)])
    rp.step()
    clock.t = 0.1
    store.update_ais(257000001, 250.0, 250.0, 0.0, 0.0, 0.1)
    world.set_ownship(own(0.1))
    assert rp.step() == "new_target"
    clock.t = 0.2
    world.set_ownship(own(0.2, e=30.0, n=50.0))
    assert rp.step() == "deviation"


def test_goal_change_discards_in_flight_result():
    clock, world, store, planner, rp, ev, veh = make()
    world.set_ownship(own(0.0))
    world.set_route("g", [(0.0, 200.0)])
    inner = rp.planner

    def planner_that_sees_goal_change(snap, pid, seed, should_abort, urgent=False):
        world.set_route("g2", [(100.0, 200.0)])     # operator changes the goal mid-plan
        return inner(snap, pid, seed)

    rp.planner = planner_that_sees_goal_change
    rp.step()
    assert rp.discarded == 1 and ev.plans == [] and rp.served is None
    assert rp.planner_stats()["last_discard"].endswith(": goal changed")


def test_stale_result_is_discarded_and_previous_plan_kept():
    clock, world, store, planner, rp, ev, veh = make(max_result_age_s=0.5, period_s=1.0)
    world.set_ownship(own(0.0))
    world.set_route("g", [(0.0, 200.0)])
    rp.step()
    kept = rp.served
    make_slow(rp, clock, world, 2.0)                 # the planner took far too long (> 3 x 0.5 s)
    clock.t = 1.5
    world.set_ownship(own(1.5))
    assert rp.step() == "period"
    assert rp.discarded == 1 and rp.served is kept
    assert "s old" in rp.planner_stats()["last_discard"]         # the status says why: stale


def test_failure_with_invalid_plan_raises_alarm_and_holds_then_recovers():
    clock, world, store, planner, rp, ev, veh = make(period_s=100.0)
    world.set_ownship(own(0.0))
    world.set_route("g", [(0.0, 200.0)])
    rp.step()
    planner.fail = True
    clock.t = 0.2
    world.set_ownship(own(0.2))
    store.update_radar("t1", 0.0, 100.0, 0.0, 0.0, 0.2)
    assert rp.step() == "new_target"
    assert rp.alarm and rp.state == "alarm" and rp.served is None
    assert veh.calls[-1][0] == "hold" and "no_solution" in veh.calls[-1][1]
    assert ("alarm", True) in ev.states
    planner.fail = False
    clock.t = 0.4
    world.set_ownship(own(0.4))
    assert rp.step() == "no_plan"
    assert not rp.alarm and rp.state == "tracking"
    assert [c[0] for c in veh.calls[-2:]] == ["resume", "send_plan"]


def test_failure_with_still_valid_plan_keeps_serving():
    clock, world, store, planner, rp, ev, veh = make(period_s=1.0)
    world.set_ownship(own(0.0))
    world.set_route("g", [(0.0, 200.0)])
    rp.step()
    kept = rp.served
    planner.fail = True
    clock.t = 1.1
    world.set_ownship(own(1.1))
    assert rp.step() == "period"
    assert rp.served is kept and not rp.alarm and rp.failures == 1


def test_stale_ownship_is_an_alarm():
    clock, world, store, planner, rp, ev, veh = make()
    world.set_ownship(own(0.0))
    world.set_route("g", [(0.0, 200.0)])
    rp.step()
    clock.t = 10.0
    rp.step()
    assert rp.alarm and "stale" in rp.reason and veh.holding


def test_route_advances_and_goal_reached():
    clock, world, store, planner, rp, ev, veh = make()
    world.set_ownship(own(0.0))
    world.set_route("r", [(0.0, 100.0), (0.0, 200.0)], radius_m=5.0)
    rp.step()
    assert ev.plans[-1].snapshot.goal.north_m == 100.0
    clock.t = 1.0
    world.set_ownship(own(1.0, n=98.0))
    assert rp.step() == "goal"
    assert ev.plans[-1].snapshot.goal.north_m == 200.0
    clock.t = 2.0
    world.set_ownship(own(2.0, n=199.0))
    rp.step()
    assert rp.state == "goal_reached" and rp.served is None


def test_worker_thread_reacts_to_poke():
    clock, world, store, planner, rp, ev, veh = make(period_s=100.0, check_period_s=100.0)
    clock_t0 = time.monotonic()
    rp.clock = lambda: time.monotonic() - clock_t0
    world.set_ownship(own(0.0))
    world.set_route("g", [(0.0, 200.0)])
    rp.start()
    try:
        deadline = time.monotonic() + 5
        while not ev.plans and time.monotonic() < deadline:
            time.sleep(0.01)
        assert ev.plans, "no plan from the worker"
        world.set_ownship(own(rp.clock()))
        store.update_radar("t1", 0.0, 100.0, 0.0, 0.0, rp.clock())
        rp.poke()
        while len(ev.plans) < 2 and time.monotonic() < deadline:
            time.sleep(0.01)
        assert len(ev.plans) >= 2 and ev.plans[-1].trigger in ("new_target", "target_changed")
    finally:
        rp.stop()
    assert not rp._thread.is_alive()


def test_planner_stats():
    clock, world, store, planner, rp, ev, veh = make()
    world.set_ownship(own(0.0))
    world.set_route("g", [(0.0, 200.0)])
    rp.step()
    s = rp.planner_stats()
    assert s["runs"] == 1 and s["failures"] == 0 and s["last_time_s"] >= 0 and math.isfinite(s["mean_time_s"])
    assert s["last_discard"] is None


def test_in_flight_plan_is_superseded_by_a_changed_target_but_never_twice_in_a_row():
    from asv_autonomy.node.replanner import Superseded
    clock, world, store, planner, rp, ev, veh = make(period_s=1.0)
    world.set_ownship(own(0.0))
    world.set_route("g", [(0.0, 200.0)])
    store.update_radar("t1", 100.0, 100.0, 0.0, 0.0, 0.0)
    rp.step()
    inner = rp.planner
    seen = []

    def planner(snap, pid, seed, should_abort, urgent=False):
        seen.append(pid)
        store.update_radar("t1", 0.0, 100.0 + len(seen), 0.0, 0.0, snap.stamp_s)  # moves while we plan
        rp.poke()
        if should_abort():
            raise Superseded()
        return inner(snap, pid, seed)

    rp.planner = planner
    clock.t = 1.1
    world.set_ownship(own(1.1))
    assert rp.step() == "period"
    assert rp.superseded == 1 and len(ev.plans) == 1             # aborted, old plan still served
    clock.t = 1.2
    assert rp.step() == "target_changed"
    assert rp.superseded == 1 and len(ev.plans) == 2             # second attempt may not abort
    assert rp.planner_stats()["discarded"] == 1
    assert "superseded" in rp.planner_stats()["last_discard"]


def test_risk_rise_and_invalid_plan_trigger_replans():
    from node_fakes import Check
    clock, world, store, planner, rp, ev, veh = make(period_s=100.0, check_period_s=0.1, risk_threshold=0.3)
    verdict = {"v": Check(True, "", 0.01, 99.0)}
    rp.checker = lambda plan, snap, t: verdict["v"]
    world.set_ownship(own(0.0))
    world.set_route("g", [(0.0, 200.0)])
    rp.step()
    clock.t = 0.2
    world.set_ownship(own(0.2))
    assert rp.step() is None                                     # low risk: nothing to do
    verdict["v"] = Check(True, "", 0.45, 99.0)
    clock.t = 0.4
    world.set_ownship(own(0.4))
    assert rp.step() == "risk"
    verdict["v"] = Check(False, "land_clearance", 0.45, 99.0)
    clock.t = 0.6
    world.set_ownship(own(0.6))
    assert rp.step() == "invalid"
    # the new plan is also checked against the newest snapshot before adoption: still invalid -> discarded
    assert rp.discarded >= 1


def test_a_conflict_beyond_the_check_horizon_replans_but_keeps_the_plan_and_never_holds():
    """The checker says the served plan meets a target only beyond its horizon: the node
    replans at once (trigger 'invalid'); when the planner fails, the plan stays in force - no
    alarm, no HOLD - because it is still valid for now."""
    from node_fakes import Check
    clock, world, store, planner, rp, ev, veh = make(period_s=100.0, check_period_s=0.1)
    verdict = {"v": Check(True, "", 0.01, 99.0)}
    rp.checker = lambda plan, snap, t: verdict["v"]
    world.set_ownship(own(0.0))
    world.set_route("g", [(0.0, 200.0)])
    rp.step()
    kept = rp.served
    verdict["v"] = Check(True, "", 0.01, 99.0, later="target_domain_later")
    planner.fail = True
    clock.t = 0.2
    world.set_ownship(own(0.2))
    assert rp.step() == "invalid"
    assert rp.served is kept and not rp.alarm and rp.failures == 1
    assert "hold" not in [c[0] for c in veh.calls]
    # the conflict comes within the horizon: now the plan is invalid and, with no new plan, HOLD
    verdict["v"] = Check(False, "target_domain", 0.5, 10.0)
    clock.t = 0.4
    world.set_ownship(own(0.4))
    assert rp.step() == "invalid"
    assert rp.alarm and rp.served is None and veh.calls[-1][0] == "hold"


def test_urgent_flag_for_reactive_triggers_only():
    clock, world, store, planner, rp, ev, veh = make(period_s=1.0)
    world.set_ownship(own(0.0))
    world.set_route("g", [(0.0, 200.0)])
    rp.step()                                                    # no_plan: urgent
    clock.t = 1.1
    world.set_ownship(own(1.1))
    assert rp.step() == "period"                                 # periodic: full settings
    clock.t = 1.2
    store.update_radar("t1", 0.0, 100.0, 0.0, 0.0, 1.2)
    assert rp.step() == "new_target"
    assert [c[3] for c in planner.calls] == [True, False, True]


def test_results_that_keep_arriving_stale_raise_the_alarm():
    clock, world, store, planner, rp, ev, veh = make(max_result_age_s=0.5)
    world.set_ownship(own(0.0))
    world.set_route("g", [(0.0, 200.0)])
    make_slow(rp, clock, world, 2.0)    # always slower than max_result_age_s, and than late_factor (3) times it
    for _ in range(rp.MAX_DISCARDS_WITHOUT_PLAN - 1):
        rp.step()
        assert not rp.alarm
    rp.step()
    assert rp.alarm and "stale" in rp.reason and veh.holding


@pytest.mark.parametrize("boat_at, adopted", [((0.0, 1.0), True),     # 1 m from where the plan has it
                                               ((10.0, 1.0), False),    # pushed 10 m off meanwhile
                                               ((0.0, 6.0), False)])    # ran on 4 m past it
def test_a_late_result_is_adopted_only_if_the_boat_is_still_on_it(boat_at, adopted):
    """A loaded computer plans a little slower than max_result_age_s: the result is used (after
    the check against the newest snapshot) if the boat is still where its trajectory has it."""
    clock, world, store, planner, rp, ev, veh = make(max_result_age_s=0.5)
    world.set_ownship(own(0.0))
    world.set_route("g", [(0.0, 200.0)])
    # late (> 0.5 s), but not hopeless (< 3 x 0.5 s); the plan, 2 m/s from (0, 0), has the boat at (0, 2)
    make_slow(rp, clock, world, 1.0, boat_at)
    rp.step()
    assert (rp.served is not None) is adopted
    assert rp.late_plans == int(adopted) and rp.discarded == int(not adopted)
    assert rp.planner_stats()["late_plans"] == int(adopted)


def test_a_late_result_that_fails_the_check_against_the_newest_snapshot_is_dropped():
    clock, world, store, planner, rp, ev, veh = make(max_result_age_s=0.5)
    world.set_ownship(own(0.0))
    world.set_route("g", [(0.0, 200.0)])
    # a target stopped on the path meanwhile
    make_slow(rp, clock, world, 1.0, (0.0, 1.0), lambda t: store.update_radar("t1", 0.0, 60.0, 0.0, 0.0, t))
    rp.step()
    assert rp.served is None and rp.late_plans == 0 and rp.discarded == 1
    assert "invalid against newer snapshot" in rp.planner_stats()["last_discard"]


def test_invalid_served_plan_is_dropped_when_its_replacement_is_discarded():
    from node_fakes import Check
    clock, world, store, planner, rp, ev, veh = make(period_s=100.0, max_result_age_s=0.5)
    world.set_ownship(own(0.0))
    world.set_route("g", [(0.0, 200.0)])
    rp.step()
    rp.checker = lambda plan, snap, t: Check(False, "land_clearance", 0.5, 99.0)   # everything is now invalid
    make_slow(rp, clock, world, 1.0)
    clock.t = 0.3                                                # past check_period_s
    world.set_ownship(own(0.3))
    assert rp.step() == "invalid"
    assert rp.served is None and rp.alarm and veh.holding


def test_a_result_dropped_with_the_plan_it_replaces_gets_the_urgent_replan_not_a_hold():
    """A target moves onto the path while a routine plan is in flight: the result (planned before)
    and the followed plan go invalid together.  The urgent replan gets max_result_age_s, as while
    planning; only if its answer too is dropped after that does the boat hold (safety campaign
    40's turning-15: held 0.2 s for the replan that came next)."""
    clock, world, store, planner, rp, ev, veh = make(period_s=1.0, max_result_age_s=1.5)
    world.set_ownship(own(0.0))
    world.set_route("g", [(0.0, 200.0)])
    rp.step()
    first = rp.served.plan.plan_id
    inner = rp.planner

    def target_turns_meanwhile(snap, pid, seed, should_abort, urgent=False):
        p = inner(snap, pid, seed)                 # planned on the snapshot before the turn
        clock.t += 0.05
        world.set_ownship(own(clock.t))
        store.update_radar("t1", 0.0, 60.0, 0.0, 0.0, clock.t)     # now stopped on the path
        return p

    rp.planner = target_turns_meanwhile
    clock.t = 1.1
    world.set_ownship(own(1.1))
    assert rp.step() == "period"
    assert rp.discarded == 1 and "invalid against newer snapshot" in rp.planner_stats()["last_discard"]
    assert not rp.alarm and not veh.holding and rp.holds == 0
    assert rp.served.plan.plan_id == first and rp._forced == {"invalid"}
    rp.planner = inner
    clock.t += 0.1
    world.set_ownship(own(clock.t))
    assert rp.step(rp._forced) == "invalid"
    assert rp.served.plan.plan_id != first and not rp.alarm and rp.holds == 0
    assert domain_checker(rp.served.plan, world.snapshot(clock.t)[0], clock.t).valid
    assert not any(c[0] == "hold" for c in veh.calls)


def test_a_result_dropped_after_the_followed_plan_has_been_invalid_too_long_holds():
    from node_fakes import Check
    clock, world, store, planner, rp, ev, veh = make(period_s=100.0, max_result_age_s=0.5)
    world.set_ownship(own(0.0))
    world.set_route("g", [(0.0, 200.0)])
    rp.step()
    first = rp.served.plan.plan_id
    rp.checker = lambda plan, snap, t: Check(False, "target_domain", 0.1, 99.0)   # from now on nothing passes
    make_slow(rp, clock, world, 0.3)
    clock.t = 0.6
    world.set_ownship(own(0.6))
    assert rp.step() == "invalid"                 # found invalid at 0.6 s; its replacement dropped at 0.9 s
    assert rp.discarded == 1 and not rp.alarm and rp.served.plan.plan_id == first
    rp.step(rp._forced)                           # the next answer dropped at 1.2 s: 0.6 s invalid, > 0.5 s
    assert rp.discarded == 2 and rp.alarm and veh.holding and rp.served is None and rp.holds == 1
    assert veh.calls[-1][0] == "hold" and "stale or invalid" in veh.calls[-1][1]


def test_goal_change_discard_is_not_an_alarm():
    clock, world, store, planner, rp, ev, veh = make()
    world.set_ownship(own(0.0))
    world.set_route("g", [(0.0, 200.0)])
    rp.step()
    inner = rp.planner

    def changer(snap, pid, seed, should_abort, urgent=False):
        world.set_route("g2", [(50.0, 200.0)])
        return inner(snap, pid, seed)

    rp.planner = changer
    clock.t = 1.1
    world.set_ownship(own(1.1))
    rp.step()
    assert rp.discarded == 1 and not rp.alarm


def test_the_followed_plan_goes_to_the_planner_and_a_slow_plan_is_reported():
    """The replanner hands the planner the path being followed (plan consistency) and its speed
    fraction, and says in its state when the boat is slowed for traffic."""
    clock, world, store, planner, rp, ev, veh = make()
    seen = []

    def slow_planner(snapshot, plan_id, seed, should_abort=None, urgent=False):
        seen.append((snapshot.reference_path_enu_m, snapshot.reference_speed_fraction))
        p = planner(snapshot, plan_id, seed, should_abort, urgent)
        p.extra["speed_fraction"] = 0.35
        return p
    rp.planner = slow_planner
    world.set_ownship(own(0.0))
    world.set_route("g", [(0.0, 200.0)])
    assert rp.step() == "no_plan"
    assert seen[0] == (None, 1.0)                       # nothing followed yet
    assert rp.state == "tracking" and "35% of cruise speed for traffic" in rp.reason
    first = rp.served.plan
    clock.t = 1.0
    world.set_ownship(own(1.0, 0.0, 2.0))
    assert rp.step() == "period"
    ref, frac = seen[1]
    assert ref is first.waypoints_enu_m and frac == 0.35


def test_adopted_plans_are_counted_per_rule_they_were_found_without():
    """planner_stats()["fallback_plans"]: each adopted plan counts once for every rule it relaxed
    (Plan.fallbacks); a plan that relaxed none is not counted."""
    clock, world, store, planner, rp, ev, veh = make()
    flags = [("start_cone_released", "turning_circle_released"), (), ("start_cone_released",)]

    def relaxing_planner(snapshot, plan_id, seed, should_abort=None, urgent=False):
        return replace(planner(snapshot, plan_id, seed, should_abort, urgent), relaxations=flags.pop(0))
    rp.planner = relaxing_planner
    world.set_ownship(own(0.0))
    world.set_route("g", [(0.0, 200.0)])
    rp.step()
    for t in (1.0, 2.0):
        clock.t = t
        world.set_ownship(own(t, 0.0, 2.0 * t))
        rp.step()
    assert not flags, "three plans adopted"
    assert rp.planner_stats()["fallback_plans"] == {"start_cone_released": 2, "turning_circle_released": 1}


def _watched(rp, clock, world, verdict, steps, urgent_seen):
    """A planner that takes ``steps`` ticks of 0.1 s on the plan clock, calling its hook at each
    (as the real planner's termination does), with the served plan's verdict from ``verdict``."""
    from asv_autonomy.node.replanner import Superseded
    inner = getattr(rp, "_unwatched", rp.planner)
    rp._unwatched = inner

    def planner(snap, pid, seed, should_abort, urgent=False):
        urgent_seen.append(urgent)
        for k in range(steps):
            clock.t = round(clock.t + 0.1, 6)
            world.set_ownship(own(clock.t))
            verdict["tick"](clock.t)
            if should_abort():
                raise Superseded()
        return inner(snap, pid, seed)
    rp.planner = planner


def test_the_followed_plan_stays_under_check_while_a_slow_plan_is_in_flight():
    """A routine replan that searches for seconds: the served plan is re-checked meanwhile, and
    when it goes invalid the routine search is stopped so that the urgent replan starts at once."""
    from node_fakes import Check
    clock, world, store, planner, rp, ev, veh = make(period_s=1.0, check_period_s=0.25)
    world.set_ownship(own(0.0))
    world.set_route("g", [(0.0, 200.0)])
    rp.step()
    first = rp.served.plan.plan_id
    bad = {"ids": set()}
    rp.checker = lambda plan, snap, t: Check(plan.plan_id not in bad["ids"], "target_domain", 0.1, 99.0)
    verdict = {"tick": lambda t: bad["ids"].add(first) if t >= 1.7 else None}
    urgent_seen = []
    _watched(rp, clock, world, verdict, 30, urgent_seen)
    clock.t = 1.1
    world.set_ownship(own(1.1))
    assert rp.step() == "period"
    assert urgent_seen == [False] and clock.t < 2.1            # stopped within a check period of going invalid
    assert rp.superseded == 1 and rp.invalid_while_planning == 1 and rp.served.plan.plan_id == first
    assert "going invalid" in rp.planner_stats()["last_discard"] and rp._forced == {"invalid"}
    assert not rp.alarm
    verdict["tick"] = lambda t: None
    _watched(rp, clock, world, verdict, 2, urgent_seen)
    assert rp.step(rp._forced) == "invalid"                   # the urgent replan, at once
    assert urgent_seen[-1] is True and rp.served.plan.plan_id != first and not rp.alarm


def test_an_urgent_plan_in_flight_holds_the_boat_once_the_followed_plan_is_invalid_too_long():
    """An urgent replan is not stopped for the served plan going invalid, but the boat does not
    follow an invalid plan for longer than max_result_age_s: it holds, and resumes on the new plan."""
    from node_fakes import Check
    clock, world, store, planner, rp, ev, veh = make(period_s=100.0, check_period_s=0.25, max_result_age_s=1.5)
    world.set_ownship(own(0.0))
    world.set_route("g", [(0.0, 200.0)])
    rp.step()
    first = rp.served.plan.plan_id
    bad = {"ids": {first}}
    rp.checker = lambda plan, snap, t: Check(plan.plan_id not in bad["ids"], "target_domain", 0.1, 99.0)
    holds_at = []
    verdict = {"tick": lambda t: holds_at.append(t) if veh.holding and not holds_at else None}
    urgent_seen = []
    _watched(rp, clock, world, verdict, 25, urgent_seen)      # 2.5 s of search
    clock.t = 0.3
    world.set_ownship(own(0.3))
    assert rp.step() == "invalid"
    assert urgent_seen == [True]
    assert holds_at and 1.7 <= holds_at[0] <= 2.3              # held ~1.5 s after it was found invalid
    assert any(c[0] == "hold" and "invalid for" in c[1] for c in veh.calls)
    assert rp.invalid_while_planning == 1 and rp.holds == 1
    # the search's own answer came late, made for a boat under way, and the boat stopped: it is
    # dropped; the next step plans from where the boat is and the boat resumes on that plan
    assert rp.served is None and rp.alarm
    _watched(rp, clock, world, {"tick": lambda t: None}, 2, urgent_seen)
    assert rp.step() == "no_plan"
    assert rp.served is not None and rp.served.plan.plan_id != first and not rp.alarm
    assert [c[0] for c in veh.calls[-2:]] == ["resume", "send_plan"]


def test_a_served_plan_that_stays_valid_is_never_stopped_or_held_for():
    from node_fakes import Check
    clock, world, store, planner, rp, ev, veh = make(period_s=1.0, check_period_s=0.25)
    world.set_ownship(own(0.0))
    world.set_route("g", [(0.0, 200.0)])
    rp.step()
    checks = []
    rp.checker = lambda plan, snap, t: checks.append(t) or Check(True, "", 0.1, 99.0)
    urgent_seen = []
    _watched(rp, clock, world, {"tick": lambda t: None}, 30, urgent_seen)
    clock.t = 1.1
    world.set_ownship(own(1.1))
    assert rp.step() == "period"
    assert rp.superseded == 0 and rp.invalid_while_planning == 0 and not rp.alarm and rp.holds == 0
    assert len(checks) >= 10                                  # checked all along the 3 s search


def test_an_escape_manoeuvre_is_sailed_to_its_end_while_it_stays_valid():
    """A plan that is the escape manoeuvre (Plan.extra "escape") is not replaced by a period,
    risk or target-change replan while its trajectory lasts; only its check (invalid) or a
    deviation replans it, and after its end the node plans for the goal again."""
    from node_fakes import Check
    clock, world, store, planner, rp, ev, veh = make(period_s=1.0, check_period_s=0.1, risk_threshold=0.3)
    verdict = {"v": Check(True, "", 0.01, 99.0)}
    rp.checker = lambda plan, snap, t: verdict["v"]
    marks = [{"escape": True}]

    def escaping_planner(snapshot, plan_id, seed, should_abort=None, urgent=False):
        p = planner(snapshot, plan_id, seed, should_abort, urgent)
        p.extra.update(marks.pop(0) if marks else {})
        return p
    rp.planner = escaping_planner
    world.set_ownship(own(0.0))
    world.set_route("g", [(0.0, 200.0)])
    assert rp.step() == "no_plan"
    escape = ev.plans[-1].plan
    assert rp.state == "tracking" and "escape manoeuvre" in rp.reason      # the status says so
    tr = escape.trajectory
    t_end = float(tr.t_s[-1])
    assert t_end > 10.0

    def at(t):
        clock.t = t
        world.set_ownship(own(t, float(np.interp(t, tr.t_s, tr.east_m)), float(np.interp(t, tr.t_s, tr.north_m))))
    for t in (1.5, 3.0, 4.5):
        at(t)
        assert rp.step() is None                                 # no period replan
    store.update_ais(257000001, 250.0, 250.0, 0.0, 0.0, 4.6)
    verdict["v"] = Check(True, "", 0.45, 99.0)
    at(4.7)
    assert rp.step() is None                                     # nor for a new target or a risk rise
    assert ev.plans[-1].plan is escape
    verdict["v"] = Check(False, "target_domain", 0.45, 99.0)
    at(5.0)
    assert rp.step() == "invalid"                                # its check still rules


def test_an_escape_manoeuvre_that_has_ended_is_replanned_on_the_period():
    from dataclasses import replace

    from node_fakes import Check
    clock, world, store, planner, rp, ev, veh = make(period_s=1.0)
    rp.checker = lambda plan, snap, t: Check(True, "", 0.01, 99.0)
    marks = [{"escape": True}]

    def escaping_planner(snapshot, plan_id, seed, should_abort=None, urgent=False):
        p = planner(snapshot, plan_id, seed, should_abort, urgent)
        if marks:       # the escape: the first 10 s of the straight plan, ending short of the goal
            p.extra.update(marks.pop(0))
            tr = p.trajectory
            k = int(np.searchsorted(tr.t_s, tr.t_s[0] + 10.0))
            p = replace(p, trajectory=replace(tr, **{f: getattr(tr, f)[:k] for f in (
                "t_s", "east_m", "north_m", "heading_rad", "speed_mps", "curvature_1pm", "arc_length_m")}))
        return p
    rp.planner = escaping_planner
    world.set_ownship(own(0.0))
    world.set_route("g", [(0.0, 200.0)])
    rp.step()
    tr = ev.plans[-1].plan.trajectory
    clock.t = float(tr.t_s[-1]) - 2.0
    world.set_ownship(own(clock.t, float(tr.east_m[-1]), float(tr.north_m[-1])))
    assert rp.step() is None                                     # 2 s before its end: no period replan
    t = float(tr.t_s[-1]) + 0.5
    clock.t = t
    world.set_ownship(own(t, float(tr.east_m[-1]), float(tr.north_m[-1])))
    assert rp.step() == "period"
