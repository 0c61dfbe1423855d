"""core.problem - a problem the planner cannot solve is refused at once with a reason code."""

import tomllib
from importlib import resources

import pytest

from asv_autonomy.planning.pipeline import plan
from asv_autonomy.planning.settings import PlannerSettings
from asv_autonomy.planning.types import PlanningError
from asv_autonomy.scenario import parse_scenario
from asv_autonomy.world.snapshot import Goal
from asv_autonomy.world.tracks import TargetState

FAST = dict(iterations=700, time_budget_s=5.0, refine_iterations=200)


def test_goal_on_land_out_of_bounds_and_unreachable_are_clear_errors(risk, scenes):
    sc = scenes["harbour"]
    snap = sc.snapshot(0.0)
    st = PlannerSettings.from_dict(sc.planner, **FAST)
    with pytest.raises(PlanningError) as e1:
        plan(snap.with_goal(Goal(70.0, 62.0, 2.0)), st, risk)
    assert e1.value.code == "goal_on_land"
    with pytest.raises(PlanningError) as e2:
        plan(snap.with_goal(Goal(500.0, 62.0, 2.0)), st, risk)
    assert e2.value.code == "goal_out_of_bounds"
    # a lagoon enclosed by land: navigable water but no way in
    data = tomllib.loads(resources.files("asv_autonomy.scenarios").joinpath("harbour.toml").read_text())
    data["chart"]["land"].append({"name": "atoll", "polygon": [[120, 120], [150, 120], [150, 150], [120, 150]]})
    data["chart"]["depth_area"].append({"name": "lagoon", "depth_m": 5.0,
                                        "polygon": [[125, 125], [145, 125], [145, 145], [125, 145]]})
    data["chart"]["land"][-1]["polygon"] = [[118, 118], [152, 118], [152, 152], [118, 152], [118, 118],
                                            [124, 124], [124, 146], [146, 146], [146, 124], [124, 124]]
    lagoon = parse_scenario(data, "lagoon.toml")
    if bool(lagoon.chart.is_land(135.0, 135.0)):
        pytest.skip("polygon-with-hole rasterised as filled on this matplotlib")
    with pytest.raises(PlanningError) as e3:
        plan(lagoon.snapshot(0.0).with_goal(Goal(135.0, 135.0, 2.0)), st, risk)
    assert e3.value.code == "goal_unreachable"


def test_non_finite_inputs_are_rejected(risk, scenes):
    sc = scenes["harbour"]
    bad = TargetState("nan", float("nan"), 10.0, 1.0, 0.0, 0.0)
    with pytest.raises(PlanningError) as e:
        plan(sc.snapshot(0.0).with_targets([bad]), PlannerSettings.from_dict(sc.planner, **FAST), risk)
    assert e.value.code == "bad_input"
