"""planning.rules - each rule a unit that declares itself: the settings it owns (each setting owned
once, the rest the core's and the strategy's), the Cfg fields it contributes (their defaults leave
it out), its name in Plan.fallbacks (in the order the strategy relaxes them) and its record."""

from dataclasses import fields
from pathlib import Path

import numpy as np

from asv_autonomy.planning import strategy
from asv_autonomy.planning.core.cfg import CORE_DEFAULTS, CORE_FIELDS, RULE_FIELDS, Cfg
from asv_autonomy.planning.rules import all_rules
from asv_autonomy.planning.settings import PlannerSettings
from asv_autonomy.planning.types import FALLBACKS

REPO = Path(__file__).resolve().parents[3]
# the settings of the core (budget, tree, margins) and of the strategy (the speed ladder)
CORE_AND_STRATEGY = {"iterations", "time_budget_s", "max_iterations", "max_time_s", "stall_iterations",
                     "refine_iterations", "schedule_passes", "alpha", "beta", "step_m", "goal_bias", "risk_bias",
                     "gamma_m", "max_neighbour_radius_m", "edge_step_m", "risk_step_m", "hard_risk_limit",
                     "sample_step_m", "dt_s", "clearance_margin_m", "time_margin_s", "target_margin_m",
                     "speed_fractions", "slow_max_time_s"}


def test_every_setting_belongs_to_one_unit():
    owned = [s for r in all_rules() for s in r.settings]
    assert len(owned) == len(set(owned))
    assert not set(owned) & CORE_AND_STRATEGY
    assert set(owned) | CORE_AND_STRATEGY == {f.name for f in fields(PlannerSettings)}


def test_the_fallback_names_are_the_rules_own_in_the_strategys_order():
    rules = all_rules()
    assert tuple(r.fallback for r in rules if r.fallback) == FALLBACKS
    relaxable = [r for r in rules if r.relaxable]
    assert [r.fallback for r in relaxable] == [m.RULE.fallback for m in strategy.RELAXABLE]
    for r in rules:
        assert (REPO / "docs" / "decisions" / f"{r.record}.md").is_file(), r.name


def test_the_cfg_is_the_cores_fields_and_the_rules_and_their_defaults_leave_the_rules_out():
    declared = [f[0] for r in all_rules() for f in r.cfg_fields]
    assert [f[0] for f in RULE_FIELDS] == [f for f in declared]
    assert Cfg._fields == tuple(f[0] for f in CORE_FIELDS + CORE_DEFAULTS + RULE_FIELDS)
    from asv_autonomy.planning.rules import passing_sides, start_cone, start_turn_lag, turning_circle
    d = Cfg._field_defaults
    assert d["start_cone_cos"] < -1.0 and d["corner_radius_m"] == 0.0 and len(d["side_rays"]) == 0
    assert len(d["start_lag_s"]) == 0 and len(d["target_growth_mps"]) == 0 and d["escape_ramp_mps"] == 0.0
    defaults = Cfg(*([0.0] * len(CORE_FIELDS)))
    assert not (start_cone.active(defaults) or turning_circle.active(defaults) or passing_sides.active(defaults)
                or start_turn_lag.active(defaults))
    assert isinstance(d["target_sep0_m"], np.ndarray)
