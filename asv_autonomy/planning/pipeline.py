"""The whole planning pipeline as one pure function:

    snapshot --risk--> RiskData --RA-RRT* under the rules--> raw path --refine--> path
             --lead-in, B-spline + ruckig, exact re-check--> timed trajectory --> Plan

The offline ``plan`` command, the benchmarks and the online node all call :func:`plan`.  The
only clock is the injected ``clock``, for the planner's time budget and its planning time.
Layers (docs/decisions/200-planning-in-layers.md): ``core/`` the paper's RA-RRT*, ``rules/``
the rules beyond it, ``post/`` refinement, lead-in, smoothing and timing, ``strategy`` the
attempts and the choice among candidates, ``checks`` the exact checks.
"""

from __future__ import annotations

import time

from asv_autonomy.risk.map import RiskMapGrid, risk_map
from asv_autonomy.risk.model import RiskModel
from asv_autonomy.world.snapshot import WorldSnapshot
from asv_autonomy.planning.checks import PlanCheck, check_plan, target_domain_entry
from asv_autonomy.planning.settings import PlannerSettings
from asv_autonomy.planning.setup import prepare_problem
from asv_autonomy.planning.strategy import Context, attempts, escape_plan, execute
from asv_autonomy.planning.types import Plan

__all__ = ["plan", "check_plan", "PlanCheck", "escape_plan", "prepare_problem", "risk_map", "RiskMapGrid",
           "target_domain_entry"]


def plan(snapshot: WorldSnapshot, settings: PlannerSettings, risk: RiskModel, *, seed: int = 0,
         termination=None, termination_factory=None, plan_id: str | None = None, clock=time.perf_counter,
         keep_tree: bool = False) -> Plan:
    """Plan from the own ship to the goal.  Raises PlanningError with a reason code.

    The attempts of :func:`strategy.attempts`, the first validated plan winning: the search at
    cruise speed; among traffic, the escape manoeuvre where holding would leave the boat in a
    target's domain, then each of ``settings.speed_fractions`` of cruise speed
    (``plan.speed_fraction`` says which).  ``termination_factory(settings)`` makes each search's
    termination condition (default: from the settings' budgets); ``termination``, if given, is
    used for the first search only.
    """
    ctx = Context(snapshot, settings, risk, seed, plan_id, clock, keep_tree, clock(), termination, termination_factory)
    return execute(attempts(snapshot, settings), ctx)
