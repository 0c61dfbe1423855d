"""planner.turn_back: when the search finds nothing under way, the boat braking and turning back
onto its tightest circle (pipeline.turn_back_paths) is tried, checked exactly like any plan,
before there is no plan.  The moment is safety campaign 25's turning-23 at 38 s: the target had
turned across the bow from port, the boat crept on at 0.5 m/s, every search failed, and a
constant turn back would have kept 16 m of domain (experiments.avoidability)."""

import math

import numpy as np
import pytest

from asv_autonomy.geo import wrap_angle_rad
from asv_autonomy.planning.pipeline import check_plan, plan, turn_back_paths
from asv_autonomy.planning.settings import PlannerSettings
from asv_autonomy.planning.turning import braking_turn
from asv_autonomy.planning.types import PlanningError
from asv_autonomy.risk.model import load_risk_model
from asv_autonomy.scenario import load_scenario
from asv_autonomy.world.snapshot import OwnShipState
from asv_autonomy.world.tracks import TargetState
from repo_paths import FIXTURES

SCENE = FIXTURES / "safety/x25-speedup2/turning-23-a0.5.toml"


@pytest.fixture(scope="module")
def risk():
    return load_risk_model()


def _crossed(speed_mps=0.5):
    sc = load_scenario(SCENE)
    own = OwnShipState(-1.07, 54.96, 0.0162, speed_mps, 0.0, 0.0)
    ship = TargetState("ais:257100000", -24.19, 71.78, 1.995, 1.6403, 0.0, length_m=14.6, beam_m=2.0,
                       berth_extra_m=3.0)
    return sc.snapshot(0.0).with_ownship(own).with_targets((ship,))


def test_the_candidates_brake_and_come_round_on_the_tightest_circle_both_ways():
    snap = _crossed(2.0)
    paths = turn_back_paths(snap)
    assert len(paths) == 4
    radius, lead, _ = braking_turn(2.0, snap.limits)
    p0 = np.array([snap.ownship.east_m, snap.ownship.north_m])
    sides = set()
    for p in paths:
        assert np.allclose(p[0], p0) and np.allclose(p[-1], [snap.goal.east_m, snap.goal.north_m])
        first = p[1] - p0
        assert abs(math.atan2(first[0], first[1])) < math.radians(1.0)           # straight on while braking
        assert math.hypot(*first) == pytest.approx(lead, abs=1e-6)
        legs = np.diff(p[:-1], axis=0)
        heads = np.arctan2(legs[:, 0], legs[:, 1])
        turn = np.abs(wrap_angle_rad(np.diff(heads)))
        steps = np.hypot(legs[:, 0], legs[:, 1])
        # round the circle: each corner's turn is its step over the radius (1 m steps on 3.5 m)
        assert np.all(turn[:-1] <= steps[1:-1] / radius + 1e-6)
        assert abs(float(wrap_angle_rad(heads[-1]))) > math.radians(150.0)       # heading back
        sides.add(np.sign(p[len(p) // 2, 0] - p0[0]))
    assert sides == {1.0, -1.0}
    assert turn_back_paths(_crossed(0.0)) == []                                    # stopped: no turn back


def test_a_boat_the_search_leaves_without_a_plan_turns_back(risk):
    snap = _crossed()
    for seed in range(3):
        with pytest.raises(PlanningError) as exc:
            plan(snap, PlannerSettings(escape_manoeuvre=False), risk, seed=seed)
        assert exc.value.code == "no_solution"
    # (the escape manoeuvre answers this moment: stopping here meets the target)
    assert plan(snap, PlannerSettings(escape_manoeuvre=True), risk, seed=0).fallbacks == ("escape",)
    st = PlannerSettings(turn_back=True)
    p = plan(snap, st, risk, seed=0)
    assert p.extra["turn_back"] is True
    ship = snap.targets[0]
    e, n = ship.position_at(p.trajectory.t_s)
    assert float(np.min(np.hypot(p.trajectory.east_m - e, p.trajectory.north_m - n))) >= \
        ship.domain_radius_m(snap.limits.safety_radius_m)
    heads = np.asarray(p.trajectory.heading_rad)
    assert abs(float(wrap_angle_rad(heads[0] - snap.ownship.course_rad))) < math.radians(20.0)   # leaves ahead
    assert np.any(np.abs(wrap_angle_rad(heads - snap.ownship.course_rad)) > math.radians(150.0))  # then back
    assert check_plan(p, snap, risk, st).valid


def test_a_search_that_finds_a_path_is_not_turned_back(risk):
    sc = load_scenario(SCENE)
    quiet = sc.snapshot(0.0).with_ownship(OwnShipState(-1.07, 54.96, 0.0162, 2.0, 0.0, 0.0)).with_targets(())
    p = plan(quiet, PlannerSettings(turn_back=True), risk, seed=0)
    assert p.extra["turn_back"] is False
