"""OMPL's RRT* and BIT* on our problem, scored with our exact evaluator (optional comparison).

The problem is handed to OMPL (``pip install asv-autonomy[ompl]``) as a 2-D
``RealVectorStateSpace`` over the chart bounds with:

* validity per state: land clearance (with the planning margin) from our compiled
  raster lookup, and target safety domains swept over the planning time margin;
* motion checking by OMPL's discrete motion validator at ``edge_step_m`` spacing;
* objective ``alpha * length + (1 - alpha) * beta * integral of h ds`` as a
  ``MultiOptimizationObjective``: ``PathLengthOptimizationObjective`` (weight alpha)
  plus a state-cost integral of the hazard h (weight (1 - alpha) * beta).

OMPL states carry no time, so the validity checker and the hazard use an arrival-time
proxy ``t = t0 + |x - start| / cruise speed`` (straight-line distance from the start,
which is never more than the path's own distance-to-come) and, for the hazard, the own
velocity pointing at the goal.  The path OMPL returns is then re-scored by
:func:`asv_autonomy.planning.core.path.evaluate_path` with arrival times from its own arc
length and the edge's own heading - the evaluator that scores RA-RRT* and J* - so the
costs are comparable; a path that fails the exact evaluator counts as a failure.

ompl 2.x (nanobind) note: a Python ``stateCost`` override on ``StateCostIntegralObjective``
is not dispatched from C++ (the default cost of 1 is integrated instead), so the hazard
objective subclasses ``OptimizationObjective`` and implements the same trapezoidal state-cost
integral itself (in a compiled kernel, one call per motion).
"""

from __future__ import annotations

import gc
import logging
import math
import time

import numpy as np
from numba import njit

from asv_autonomy.planning.core.path import evaluate_path
from asv_autonomy.planning.core.validity import edge_valid
from asv_autonomy.planning.post.refine import refine_path
from asv_autonomy.planning.setup import prepare_problem
from asv_autonomy.risk.kernels import clearance_at, point_clear_of_targets_window, point_hazard

log = logging.getLogger(__name__)

PLANNERS = ("RRTstar", "BITstar")


@njit(cache=True)
def state_valid(rd, cfg, e, n, start_e, start_n):
    """Hard validity of one time-less state under the arrival-time proxy."""
    if e < cfg.east_min_m or e > cfg.east_max_m or n < cfg.north_min_m or n > cfg.north_max_m:
        return False
    if clearance_at(rd, e, n) < cfg.land_clearance_m:
        return False
    t = cfg.t0_s + math.hypot(e - start_e, n - start_n) / cfg.speed_mps
    return point_clear_of_targets_window(rd, e, n, t, cfg.time_margin_s)


@njit(cache=True)
def motion_valid(rd, cfg, e0, n0, e1, n1, start_e, start_n, step_m):
    """OMPL's discrete motion check (every state at <= step_m spacing, end state included;
    the start state is valid by construction), in one compiled call instead of one Python
    callback per state."""
    length = math.hypot(e1 - e0, n1 - n0)
    m = int(math.ceil(length / step_m))
    for k in range(1, m + 1):
        f = k / m
        if not state_valid(rd, cfg, e0 + f * (e1 - e0), n0 + f * (n1 - n0), start_e, start_n):
            return False
    return m >= 1 or state_valid(rd, cfg, e1, n1, start_e, start_n)


@njit(cache=True)
def state_hazard(rd, cfg, e, n, start_e, start_n):
    """h at a state: time proxy from the start, own velocity at cruise speed toward the goal."""
    t = cfg.t0_s + math.hypot(e - start_e, n - start_n) / cfg.speed_mps
    dg = math.hypot(cfg.goal_east_m - e, cfg.goal_north_m - n)
    ve = 0.0
    vn = cfg.speed_mps
    if dg > 1e-9:
        ve = cfg.speed_mps * (cfg.goal_east_m - e) / dg
        vn = cfg.speed_mps * (cfg.goal_north_m - n) / dg
    return point_hazard(rd, e, n, t, ve, vn)


@njit(cache=True)
def hazard_integral(rd, cfg, e0, n0, e1, n1, start_e, start_n, step_m):
    """Trapezoidal integral of the state hazard along a straight motion (what OMPL's
    StateCostIntegralObjective does with interpolation enabled), sampled every <= step_m."""
    length = math.hypot(e1 - e0, n1 - n0)
    if length <= 1e-12:
        return 0.0
    m = int(math.ceil(length / step_m))
    ds = length / m
    prev = state_hazard(rd, cfg, e0, n0, start_e, start_n)
    total = 0.0
    for k in range(1, m + 1):
        f = k / m
        cur = state_hazard(rd, cfg, e0 + f * (e1 - e0), n0 + f * (n1 - n0), start_e, start_n)
        total += 0.5 * (prev + cur) * ds
        prev = cur
    return total


def ompl_available() -> bool:
    try:
        import ompl.geometric  # noqa: F401
    except ImportError:
        return False
    return True


def _seed_ompl(ou, seed: int) -> None:
    """Seed OMPL's global generator.  OMPL complains (at error level) when reseeded after the
    first draw, which a benchmark loop always does; the seed still takes effect for planners
    created afterwards, so the message is muted for this call only."""
    rng_cls = getattr(ou, "RNG", None)
    if rng_cls is None or not hasattr(rng_cls, "setSeed"):
        return
    level = ou.getLogLevel()
    ou.setLogLevel(ou.LOG_NONE)
    try:
        rng_cls.setSeed(int(seed) + 1)   # OMPL ignores a seed of 0
    finally:
        ou.setLogLevel(level)


def run_ompl(snapshot, settings, risk, planner_name: str, time_budget_s: float, seed: int, *,
             prep=None, compiled_motion_check: bool = True, range_m: float | None = None,
             clock=time.perf_counter) -> dict:
    """Solve with OMPL's ``planner_name`` for ``time_budget_s`` and score the path exactly.

    Returns ``{"ok", "J", "time_s", "path", "reason", "D", "B", "iterations", "ompl_cost"}``
    (``ompl_cost``: the planner's own cost under the time proxy); ``ok`` is False (and J inf)
    when OMPL finds no exact solution or its path fails our exact evaluator.  ``prep`` may be
    passed to reuse a :func:`prepare_problem` result across runs of one problem.
    ``compiled_motion_check`` replaces OMPL's DiscreteMotionValidator (one Python callback per
    state) by a validator doing the same checks at the same resolution in one compiled call
    per motion; False keeps OMPL's own validator.  ``range_m`` sets RRT*'s steering range
    (None: OMPL's default, a fifth of the space's extent).
    """
    import ompl.base as ob
    import ompl.geometric as og
    import ompl.util as ou

    if planner_name not in PLANNERS:
        raise ValueError(f"planner_name must be one of {PLANNERS}, got {planner_name!r}")
    ou.setLogLevel(ou.LOG_ERROR)   # BIT* warns on every run that the informed sampler has no heuristic
    prep = prep if prep is not None else prepare_problem(snapshot, settings, risk)
    rd, cfg = prep.rd, prep.cfg
    # OMPL's motions are timed by distance to come, without our per-branch start-turn lag: score
    # its paths on the same lag-free schedule (as the grid reference J* is)
    cfg = cfg._replace(start_lag_s=np.zeros(0))
    se, sn = (float(v) for v in prep.problem.start_enu_m)
    ge, gn = (float(v) for v in prep.problem.goal_enu_m)
    alpha, beta = float(cfg.alpha), float(cfg.beta)
    _seed_ompl(ou, seed)
    # JIT-compile (or load) the callbacks now: a compile is not planning time.
    motion_valid(rd, cfg, se, sn, ge, gn, se, sn, cfg.edge_step_m)
    hazard_integral(rd, cfg, se, sn, ge, gn, se, sn, cfg.risk_step_m)

    space = ob.RealVectorStateSpace(2)
    bounds = ob.RealVectorBounds(2)
    bounds.setLow(0, cfg.east_min_m)
    bounds.setHigh(0, cfg.east_max_m)
    bounds.setLow(1, cfg.north_min_m)
    bounds.setHigh(1, cfg.north_max_m)
    space.setBounds(bounds)
    ss = og.SimpleSetup(space)
    si = ss.getSpaceInformation()

    class Validity(ob.StateValidityChecker):
        def isValid(self, s):
            return bool(state_valid(rd, cfg, s[0], s[1], se, sn))

    class Hazard(ob.OptimizationObjective):
        def stateCost(self, s):
            return ob.Cost(float(state_hazard(rd, cfg, s[0], s[1], se, sn)))

        def motionCost(self, s1, s2):
            return ob.Cost(float(hazard_integral(rd, cfg, s1[0], s1[1], s2[0], s2[1], se, sn, cfg.risk_step_m)))

    class Motion(ob.MotionValidator):
        def checkMotion(self, s1, s2):
            return bool(motion_valid(rd, cfg, s1[0], s1[1], s2[0], s2[1], se, sn, cfg.edge_step_m))

    checker = Validity(si)
    ss.setStateValidityChecker(checker)
    extent = space.getMaximumExtent()
    si.setStateValidityCheckingResolution(min(max(cfg.edge_step_m / extent, 1e-6), 1.0))
    motion = Motion(si) if compiled_motion_check else None
    if motion is not None:
        si.setMotionValidator(motion)
    length_obj = ob.PathLengthOptimizationObjective(si)
    hazard_obj = Hazard(si)
    objective = ob.MultiOptimizationObjective(si)
    objective.addObjective(length_obj, alpha)
    objective.addObjective(hazard_obj, (1.0 - alpha) * beta)
    # Risk >= 0, so alpha * (distance to the goal region) never overestimates the cost-to-go;
    # BIT* uses it to order and prune its search.
    goal_r = float(prep.problem.goal_radius_m)

    def cost_to_go(s, _goal):
        return ob.Cost(alpha * max(math.hypot(s[0] - ge, s[1] - gn) - goal_r, 0.0))

    try:
        objective.setCostToGoHeuristic(cost_to_go)
    except (TypeError, AttributeError):   # binding without std::function support: no heuristic
        log.debug("OMPL objective does not take a Python cost-to-go heuristic")
    ss.setOptimizationObjective(objective)
    start = space.allocState()
    start[0], start[1] = se, sn
    goal = space.allocState()
    goal[0], goal[1] = ge, gn
    ss.setStartAndGoalStates(start, goal, goal_r)
    planner = getattr(og, planner_name)(si)
    if range_m is not None and hasattr(planner, "setRange"):
        planner.setRange(float(range_m))
    ss.setPlanner(planner)

    result = {"ok": False, "J": math.inf, "D": math.nan, "B": math.nan, "time_s": math.nan, "path": None, "reason": "",
              "iterations": 0, "ompl_cost": math.inf}
    try:
        t0 = clock()
        status = ss.solve(float(time_budget_s))
        result["time_s"] = clock() - t0
        result["iterations"] = int(planner.numIterations())
        result["ompl_cost"] = float(planner.bestCost().value())
        if not (bool(status) and ss.haveExactSolutionPath()):
            result["reason"] = f"no exact solution ({status})"
            return result
        sol = ss.getSolutionPath()
        path = np.array([[sol.getState(i)[0], sol.getState(i)[1]] for i in range(sol.getStateCount())], dtype=np.float64)
        # Same convention as RA-RRT*: finish on the goal point when the last short hop is valid.
        if math.hypot(path[-1, 0] - ge, path[-1, 1] - gn) > 1e-6:
            d_to_come = float(np.sum(np.hypot(*np.diff(path, axis=0).T)))
            if edge_valid(rd, cfg, path[-1, 0], path[-1, 1], ge, gn, cfg.t0_s + d_to_come / cfg.speed_mps):
                path = np.vstack([path, [ge, gn]])
        path = np.ascontiguousarray(path)
        result["path"] = path
        valid, j, d, b = evaluate_path(rd, cfg, path)
        result.update(D=float(d), B=float(b))
        if not valid:
            result["reason"] = "invalid under the exact evaluator (arrival times from arc length)"
            return result
        result.update(ok=True, J=float(j))
        return result
    finally:
        # Break the Python <-> C++ reference cycles now (planner, checker and objective hold
        # the SpaceInformation), so repeated runs do not accumulate OMPL objects.
        ss.clear()
        del ss, planner, objective, hazard_obj, length_obj, checker, motion, si, space
        gc.collect()


def refine_cost(prep, settings, path: np.ndarray, seed: int) -> float:
    """J after the same local post-optimisation RA-RRT*'s output gets (for a like-for-like column)."""
    rng = np.array([np.uint64((seed * 0x5851F42D4C957F2D + 7) % (1 << 64) or 1)], dtype=np.uint64)
    cfg = prep.cfg._replace(start_lag_s=np.zeros(0))      # lag-free, as run_ompl scores
    _, j = refine_path(prep.rd, cfg, np.ascontiguousarray(path), int(settings.refine_iterations), rng)
    return float(j)


BUDGETS_S = (0.1, 0.5)


def bench_rows(scene: str, snapshot, settings, risk, j_star: float, runs: int, *,
               budgets_s=BUDGETS_S, planners=PLANNERS, on_run=None) -> list[dict]:
    """``runs`` seeded runs of each OMPL planner at each budget on one scene/alpha.

    Per row: success (exact solution that is also valid under our evaluator), J/J* of the
    raw OMPL path (median, p95), J/J* after our path refinement, median wall time of solve.
    ``on_run`` is called after every run (progress bars)."""
    from asv_autonomy_tools.experiments.stats import median, p95

    prep = prepare_problem(snapshot, settings, risk)
    rows = []
    for name in planners:
        for budget in budgets_s:
            ratios, refined, times, iters, reasons = [], [], [], [], {}
            for seed in range(runs):
                r = run_ompl(snapshot, settings, risk, name, budget, seed, prep=prep)
                times.append(r["time_s"])
                iters.append(r["iterations"])
                if r["ok"]:
                    ratios.append(r["J"] / j_star)
                    refined.append(refine_cost(prep, settings, r["path"], seed) / j_star)
                else:
                    key = r["reason"].split(" (")[0]
                    reasons[key] = reasons.get(key, 0) + 1
                if on_run is not None:
                    on_run()
            rows.append({"scene": scene, "alpha": float(settings.alpha), "planner": f"OMPL {name}", "budget_s": float(budget),
                         "runs": runs, "success": len(ratios), "J_ratio_median": median(ratios), "J_ratio_p95": p95(ratios),
                         "J_refined_ratio_median": median(refined), "time_median_ms": 1000 * median(times),
                         "iterations_median": median(iters),
                         "failures": "; ".join(f"{k}: {v}" for k, v in sorted(reasons.items()))})
    return rows


def markdown(rows: list[dict]) -> str:
    md = ["| scene | alpha | planner | budget [s] | success | J/J* median | J/J* p95 | refined J/J* median | "
          "time median [ms] | iterations median | failures |",
          "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        budget = r["budget_s"] if isinstance(r["budget_s"], str) else f"{r['budget_s']:g}"
        md.append(f"| {r['scene']} | {r['alpha']:g} | {r['planner']} | {budget} | {r['success']}/{r['runs']} | "
                  f"{r['J_ratio_median']:.3f} | {r['J_ratio_p95']:.3f} | {r['J_refined_ratio_median']:.3f} | "
                  f"{r['time_median_ms']:.0f} | {r['iterations_median']:.0f} | {r.get('failures', '') or '-'} |")
    return "\n".join(md)
