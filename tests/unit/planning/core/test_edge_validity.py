"""core.validity - what no edge, and no plan, may do: leave the chart, come closer to land than
required (a start already closer may only move away), exceed the hard risk limit; and the
kernels' parameters arrive typed as declared."""

import numpy as np
import pytest

from asv_autonomy.planning.core.problem import ESCAPE_SLOPE
from asv_autonomy.planning.pipeline import plan, prepare_problem
from asv_autonomy.planning.settings import PlannerSettings
from asv_autonomy.planning.setup import with_cfg
from asv_autonomy.planning.types import PlanningError
from asv_autonomy.world.snapshot import OwnShipState

FAST = dict(iterations=700, time_budget_s=5.0, refine_iterations=200)


def _settings(sc, **kw):
    return PlannerSettings.from_dict(sc.planner, **{**FAST, **kw})


def test_the_hard_risk_limit_holds_along_the_plan(risk, scenes):
    sc = scenes["harbour"]
    p = plan(sc.snapshot(0.0), _settings(sc, alpha=1.0, hard_risk_limit=0.2), risk, seed=2)
    assert p.hazard_max <= 0.2 + 1e-12


def test_a_ship_already_too_close_to_land_is_planned_away_from_it(risk, scenes):
    """The vessel drifted to 1.2 m from Holmen (requirement 2 m): it gets a plan that leaves -
    never closer than where it started, the full requirement once away - not 'start_invalid'."""
    sc = scenes["harbour"]
    chart = sc.chart
    ee, nn = np.meshgrid(*chart.cell_centres())
    band = (chart.clearance_m > 1.0) & (chart.clearance_m < 1.4) & (nn > 40) & (nn < 50) & (ee > 55) & (ee < 75)
    r, c = np.argwhere(band)[0]
    start = OwnShipState(float(ee[r, c]), float(nn[r, c]), 0.0, 0.0)
    p = plan(sc.snapshot(0.0).with_ownship(start), _settings(sc, alpha=0.5), risk, seed=3)
    tr = p.trajectory
    clear = chart.clearance_at(tr.east_m, tr.north_m)
    d = np.hypot(tr.east_m - start.east_m, tr.north_m - start.north_m)
    assert clear[0] < sc.limits.land_clearance_m
    ramp = clear[0] + ESCAPE_SLOPE * np.maximum(d - 1.4143 * chart.resolution_m, 0.0)
    assert np.all(clear >= np.minimum(sc.limits.land_clearance_m, ramp) - 1e-9)
    assert np.all(clear >= clear[0] - 1e-9)
    assert np.all(clear[d > 10] >= sc.limits.land_clearance_m)
    with pytest.raises(PlanningError) as e:          # truly aground: a clear error
        plan(sc.snapshot(0.0).with_ownship(OwnShipState(70.0, 62.0, 0.0, 0.0)), _settings(sc), risk)
    assert e.value.code == "start_invalid"


def test_integer_inputs_reach_the_kernels_typed_as_declared(risk, scenes):
    """numba compiles a kernel once per typing of its arguments: chart bounds, a goal or a setting
    given as integers must not make every kernel that takes a Cfg compile again."""
    import dataclasses

    import numba

    from asv_autonomy.world.chart import Bounds

    sc = scenes["harbour"]
    snap = sc.snapshot(0.0)
    b, g = snap.chart.bounds, snap.goal
    assert all(float(v).is_integer() for v in (b.east_min_m, b.east_max_m, b.north_min_m, b.north_max_m,
                                               g.east_m, g.north_m, g.radius_m))
    as_int = dataclasses.replace(
        snap, chart=dataclasses.replace(snap.chart, bounds=Bounds(*(int(v) for v in dataclasses.astuple(b)))),
        goal=dataclasses.replace(g, east_m=int(g.east_m), north_m=int(g.north_m), radius_m=int(g.radius_m)))
    st = _settings(sc, alpha=0.5)
    p_float, p_int = prepare_problem(snap, st, risk), prepare_problem(as_int, st, risk)
    assert p_int.cfg.east_max_m == p_float.cfg.east_max_m and p_int.cfg.goal_east_m == p_float.cfg.goal_east_m
    assert numba.typeof(p_int.cfg) == numba.typeof(p_float.cfg)
    # a field replaced by a value of another type (an int, an int array) is typed back
    replaced = with_cfg(p_float, p_float.cfg._replace(escape_ramp_mps=1, start_lag_s=np.array([2, 2])))
    assert numba.typeof(replaced.cfg) == numba.typeof(p_float.cfg)
    assert replaced.cfg.escape_ramp_mps == 1.0 and list(replaced.cfg.start_lag_s) == [2.0, 2.0]
