"""planner.release_manoeuvre_berth: when no plan keeps the extra berth of a target that has just
turned, the planner plans once more keeping the safety domain alone, says so, and the node
re-checks that plan as it was made.  The moment is safety campaign 25's turning-24 at 36.5 s:
the target turned across the bow 33 m off, the boat at 2 m/s; the node's search stalled and it
held in the target's way."""

from dataclasses import replace

import numpy as np
import pytest

from asv_autonomy.planning.pipeline import check_plan, plan, without_manoeuvre_berth
from asv_autonomy.planning.settings import PlannerSettings
from asv_autonomy.planning.types import PlanningError
from asv_autonomy.risk.model import load_risk_model
from asv_autonomy.scenario import load_scenario
from asv_autonomy.world.snapshot import OwnShipState
from asv_autonomy.world.tracks import TargetState
from repo_paths import FIXTURES

SCENE = FIXTURES / "safety/x25-speedup2/turning-24-a0.5.toml"


@pytest.fixture(scope="module")
def risk():
    return load_risk_model()


def _turned_across(berth_m=3.0):
    sc = load_scenario(SCENE)
    own = OwnShipState(-4.35, 59.31, 6.1352, 2.0, 6.1377, 0.0)
    ship = TargetState("ais:257100000", 23.31, 78.59, 1.852, 4.5466, 0.0, length_m=14.9, beam_m=3.5,
                       berth_extra_m=berth_m)
    return sc.snapshot(0.0).with_ownship(own).with_targets((ship,))


def _closest_m(p, target):
    e, n = target.position_at(p.trajectory.t_s)
    return float(np.min(np.hypot(p.trajectory.east_m - e, p.trajectory.north_m - n)))


def test_without_a_plan_that_keeps_the_berth_one_keeps_the_safety_domain_and_says_so(risk):
    snap = _turned_across()
    ship = snap.targets[0]
    # (the escape manoeuvre, on by default, comes before the ladder and so before the release)
    NO_ESCAPE = PlannerSettings(escape_manoeuvre=False)
    RELEASE = NO_ESCAPE.with_(release_manoeuvre_berth=True)
    stalled = []
    for seed in range(6):
        try:
            plan(snap, NO_ESCAPE, risk, seed=seed)
        except PlanningError as exc:
            assert exc.code == "no_solution"
            stalled.append(seed)
    assert stalled, "no seed of this moment stalls: the test no longer exercises the release"
    for seed in stalled:
        p = plan(snap, RELEASE, risk, seed=seed)
        assert p.extra["berth_released"] == ("ais:257100000",)
        # the safety domain (hull radius + own safety radius) is kept all the way
        assert _closest_m(p, ship) >= ship.radius_m + snap.limits.safety_radius_m
        assert check_plan(p, snap, risk, RELEASE).valid
    # a plan that keeps the berth is made as before and says nothing
    ok = [s for s in range(6) if s not in stalled][0]
    p = plan(snap, RELEASE, risk, seed=ok)
    assert "berth_released" not in p.extra


def test_a_plan_made_without_the_berth_is_rechecked_without_it(risk):
    snap = _turned_across()
    p = plan(without_manoeuvre_berth(snap), PlannerSettings(), risk, seed=0)
    d = _closest_m(p, snap.targets[0])
    # a berth this plan does not keep: checked with it the plan is invalid; made without it, valid
    wide = _turned_across(berth_m=d - snap.targets[0].radius_m - snap.limits.safety_radius_m + 1.0)
    released = replace(p, extra={**p.extra, "berth_released": ("ais:257100000",)})
    assert not check_plan(p, wide, risk, PlannerSettings()).valid
    assert check_plan(released, wide, risk, PlannerSettings()).valid
    # ... only for the targets it names
    other = replace(p, extra={**p.extra, "berth_released": ("ais:someone-else",)})
    assert not check_plan(other, wide, risk, PlannerSettings()).valid


def test_no_berth_to_release_leaves_the_error_as_it_was(risk):
    snap = _turned_across(berth_m=0.0)
    assert without_manoeuvre_berth(snap) is snap
    for seed in range(3):
        try:
            p = plan(snap, PlannerSettings(release_manoeuvre_berth=True), risk, seed=seed)
        except PlanningError as exc:
            assert "manoeuvre berth" not in exc.message
        else:
            assert "berth_released" not in p.extra


def test_the_switch_is_a_setting():
    assert PlannerSettings().release_manoeuvre_berth is False
    assert PlannerSettings.from_dict({"release_manoeuvre_berth": True}).release_manoeuvre_berth is True
    with pytest.raises((ValueError, TypeError)):
        PlannerSettings.from_dict({"release_manoeuvre_berth": 2.5})
