"""planning.settings - every setting in one of the six groups with a one-line description, a unit
where it has one and a range it is checked against; an error names the field; a removed setting
is refused with the decision record that removed it."""

import math
from dataclasses import fields
from pathlib import Path

import pytest

from asv_autonomy.planning.settings import GROUPS, REMOVED, PlannerSettings

REPO = Path(__file__).resolve().parents[3]


def test_every_setting_is_grouped_described_and_ranged():
    for f in fields(PlannerSettings):
        spec = f.metadata["setting"]
        assert spec.group in GROUPS, f.name
        assert spec.doc and "\n" not in spec.doc, f.name
        assert spec.kind in ("number", "count", "switch", "optional", "fractions"), f.name
        if spec.kind != "switch":
            assert spec.lo is not None or spec.hi is not None, f.name      # a range to check against
        # every default lies in its own range
        d = f.default
        if spec.kind in ("number", "count") or (spec.kind == "optional" and d is not None):
            assert not spec.out_of_range(d), f.name
    assert {f.metadata["setting"].group for f in fields(PlannerSettings)} == set(GROUPS)


@pytest.mark.parametrize("name", [f.name for f in fields(PlannerSettings)
                                  if f.metadata["setting"].kind in ("number", "count")])
def test_a_value_out_of_range_or_not_finite_is_refused_naming_the_field(name):
    spec = next(f for f in fields(PlannerSettings) if f.name == name).metadata["setting"]
    below = (spec.lo - 1.0) if spec.lo is not None else None
    above = (spec.hi + 1.0) if spec.hi is not None else None
    for bad in (b for b in (below, above, math.nan, math.inf, "7", True) if b is not None):
        if bad is math.inf and spec.hi is None and spec.kind != "number":
            continue
        with pytest.raises(ValueError, match=f"planner.{name}"):
            PlannerSettings(**{name: bad})


def test_validation_names_the_field():
    with pytest.raises(ValueError, match="planner.alpha"):
        PlannerSettings(alpha=1.5)
    with pytest.raises(ValueError, match="planner.warp"):
        PlannerSettings.from_dict({"warp": 1})
    with pytest.raises(ValueError, match="planner.speed_fractions"):
        PlannerSettings(speed_fractions=(0.35, 0.6))
    with pytest.raises(ValueError, match="planner.start_turn_lag"):
        PlannerSettings(start_turn_lag="yes")
    assert PlannerSettings(hard_risk_limit=None, gamma_m=None).hard_risk_limit is None
    with pytest.raises(ValueError, match="planner.hard_risk_limit"):
        PlannerSettings(hard_risk_limit=0.0)
    assert PlannerSettings.from_dict({"iterations": 700.0}).iterations == 700      # a count written as a float


@pytest.mark.parametrize("name", sorted(REMOVED))
def test_a_removed_setting_is_refused_with_its_decision_record(name):
    with pytest.raises(ValueError, match=f"planner.{name}: removed") as e:
        PlannerSettings.from_dict({name: 1})
    record = e.value.args[0].split("docs/decisions/")[1].rstrip(")")
    assert (REPO / "docs" / "decisions" / record).is_file()
    with pytest.raises(ValueError, match="removed"):
        PlannerSettings.from_dict({}, **{name: 1})
