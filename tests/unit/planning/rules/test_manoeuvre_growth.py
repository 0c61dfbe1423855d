"""rules.manoeuvre_growth - a target that just turned may go on turning: planning keeps
v sin(manoeuvre_course_deg) more clear of it per second of prediction, up to the cap; a steady
target's domain stays as it is, and so do the exact checks."""

import math

import pytest

from asv_autonomy.planning.pipeline import prepare_problem
from asv_autonomy.planning.settings import PlannerSettings
from asv_autonomy.planning.setup import exact_problem
from asv_autonomy.world.snapshot import OwnShipState
from asv_autonomy.world.tracks import TargetState


def test_a_manoeuvring_targets_domain_grows_with_the_prediction_time(risk, scenes):
    sc = scenes["open_water"]
    base = sc.snapshot(0.0)
    e0, n0 = base.ownship.east_m + 50.0, base.ownship.north_m + 20.0
    own = OwnShipState(e0, n0, 0.0, 0.0, None, 0.0)

    def clear_at(berth_m, deg, t_s, lateral_m):
        tgt = TargetState("t", e0, n0 + 60.0, 2.0, math.pi / 2, 0.0, length_m=10.0, beam_m=3.0, berth_extra_m=berth_m)
        snap = base.with_ownship(own).with_targets([tgt])
        prep = prepare_problem(snap, PlannerSettings.from_dict(sc.planner, manoeuvre_course_deg=deg), risk)
        req = tgt.radius_m + sc.limits.safety_radius_m + berth_m + prep.cfg.target_margin_m
        p = (e0 + 2.0 * t_s, n0 + 60.0 + req + lateral_m)       # abeam of where it will be
        return prep.checker.edge_valid(p, (p[0], p[1] + 0.1), t_s)

    assert clear_at(3.0, 0.0, 10.0, 3.0) and clear_at(0.0, 20.0, 10.0, 3.0)
    assert not clear_at(3.0, 20.0, 10.0, 3.0)          # 2 m/s * sin 20 * 10 s = 6.8 m, capped at 6
    assert clear_at(3.0, 20.0, 10.0, 6.5)              # beyond the cap
    assert clear_at(3.0, 20.0, 2.0, 3.0)               # 1.4 m of growth 2 s ahead
    with pytest.raises(ValueError, match="manoeuvre_course_deg"):
        PlannerSettings(manoeuvre_course_deg=120.0)


def test_the_exact_checks_carry_no_growth(risk, scenes):
    sc = scenes["open_water"]
    tgt = TargetState("t", 100.0, 150.0, 2.0, math.pi / 2, 0.0, length_m=10.0, beam_m=3.0, berth_extra_m=3.0)
    snap = sc.snapshot(0.0).with_targets([tgt])
    st = PlannerSettings.from_dict(sc.planner)
    assert len(prepare_problem(snap, st, risk).cfg.target_growth_mps) == 1
    assert len(exact_problem(snap, st, risk, (snap.ownship.east_m, snap.ownship.north_m), 3.0).cfg.target_growth_mps) == 0
