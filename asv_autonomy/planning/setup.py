"""Problem set-up: a snapshot and the settings become the problem, its risk data, the sampler and
the kernels' Cfg - the core's fields and every rule's contribution, composed here once per try
(docs/decisions/200-planning-in-layers.md)."""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from asv_autonomy.risk.map import RiskMapGrid, risk_map
from asv_autonomy.risk.model import RiskModel
from asv_autonomy.world.snapshot import WorldSnapshot
from asv_autonomy.planning.core.cfg import Cfg, typed_cfg
from asv_autonomy.planning.core.objective import RiskObjective, path_profile
from asv_autonomy.planning.core.problem import ProblemDefinition, check_reachable, startup_lag_s
from asv_autonomy.planning.core.sampler import RiskBiasedSampler
from asv_autonomy.planning.core.tree import best_goal_node, grow, init_root, new_tree
from asv_autonomy.planning.core.validity import ValidityChecker
from asv_autonomy.planning.post.refine import refine_path
from asv_autonomy.planning.rules import escape, manoeuvre_growth, start_cone, start_turn_lag, turning_circle
from asv_autonomy.planning.settings import PlannerSettings
from asv_autonomy.planning.types import PlanningError

SAMPLER_RESOLUTION_M = 2.0


@dataclass(frozen=True, eq=False)
class PreparedProblem:
    problem: ProblemDefinition
    rd: object
    cfg: Cfg
    checker: ValidityChecker
    objective: RiskObjective
    sampler: RiskBiasedSampler
    sampling_map: RiskMapGrid | None

    @property
    def escaping(self) -> np.ndarray:
        """Targets under the escape rule for this problem's start (as the planner applied it)."""
        return escape.escaping(self.cfg)


def with_cfg(prep: PreparedProblem, cfg: Cfg) -> PreparedProblem:
    """``prep`` planning under ``cfg``: its validity checker and objective rebuilt on it."""
    cfg = typed_cfg(cfg)      # a _replace'd field of another type would compile every kernel again
    return replace(prep, cfg=cfg, checker=ValidityChecker(prep.rd, cfg), objective=RiskObjective(prep.rd, cfg))


def make_cfg(problem: ProblemDefinition, settings: PlannerSettings, sampler: RiskBiasedSampler,
             time_dependent: bool, free_area_m2: float, *, exact: bool = False, lag_s: float = 0.0,
             targets: np.ndarray | None = None, escape_window_s: float | None = None) -> Cfg:
    """The kernels' parameters for ``problem``: the core's, then each rule's (rules.*.configure).
    ``exact`` drops the planning margins and every planning-only rule (for re-checks of a timed
    trajectory); ``lag_s`` is how far behind a constant-cruise schedule the timed trajectory can
    fall (acceleration from the start speed), added to the time margin.  ``escape_window_s``
    (default: rules.escape.escape_window_for, also for ``exact``) is the window over which a
    target's track near the start puts that target under the escape rule."""
    tg = np.zeros((0, 6)) if targets is None else np.asarray(targets, dtype=np.float64).reshape(-1, 6)
    window = escape.escape_window_for(problem, settings, lag_s) if escape_window_s is None else float(escape_window_s)
    gamma = settings.gamma_m
    if gamma is None:
        # Karaman & Frazzoli: gamma > 2 (1 + 1/d)^(1/d) (mu(X_free) / zeta_d)^(1/d), d = 2
        gamma = 2.0 * math.sqrt(1.5) * math.sqrt(max(free_area_m2, 1.0) / math.pi) * 1.05
    cone = start_cone.configure(problem, settings, exact)
    lag = start_turn_lag.configure(problem, exact, among_traffic=time_dependent)
    direction = {}
    if cone or lag:     # the start direction the cone and the lag measure from
        c = problem.start_course_rad if cone else problem.start_heading_rad
        direction = {"start_dir_east": math.sin(c), "start_dir_north": math.cos(c)}
    return typed_cfg(Cfg(
        alpha=float(settings.alpha), beta=float(settings.beta), step_m=float(settings.step_m),
        goal_bias=float(settings.goal_bias), gamma_m=float(gamma),
        max_radius_m=float(settings.max_neighbour_radius_m or 1.75 * settings.step_m),
        edge_step_m=float(settings.edge_step_m), risk_step_m=float(settings.risk_step_m),
        hard_risk_limit=float(settings.hard_risk_limit or -1.0),
        land_clearance_m=problem.land_clearance_m + (0.0 if exact else settings.clearance_margin_m),
        speed_mps=max(problem.speed_mps, 0.05), t0_s=problem.t0_s, schedule_speed_mps=max(problem.speed_mps, 0.05),
        east_min_m=problem.east_min_m, east_max_m=problem.east_max_m,
        north_min_m=problem.north_min_m, north_max_m=problem.north_max_m,
        goal_east_m=problem.goal_enu_m[0], goal_north_m=problem.goal_enu_m[1], goal_radius_m=problem.goal_radius_m,
        start_east_m=problem.start_enu_m[0], start_north_m=problem.start_enu_m[1],
        start_clearance_m=float(min(problem.start_clearance_m, 1e9)), time_dependent=bool(time_dependent),
        time_margin_s=0.0 if exact else float(settings.time_margin_s + lag_s),
        sw_east_min_m=sampler.east_min_m, sw_north_min_m=sampler.north_min_m, sw_resolution_m=sampler.resolution_m,
        target_margin_m=0.0 if exact else float(settings.target_margin_m),
        **direction, **cone, **lag,
        **escape.configure(problem, settings, tg, window),
        **turning_circle.configure(problem, exact),
        **manoeuvre_growth.configure(problem, settings, exact, len(tg))))


def on_fitted_schedule(cfg: Cfg, schedule: tuple[float, float]) -> Cfg:
    """``cfg`` on the schedule (t0_s, mean speed) fitted to a timed trajectory instead of the
    constant-cruise one - every rule as it was, but the start-turn lag, which the fitted schedule
    has in it already."""
    return typed_cfg(cfg._replace(t0_s=float(schedule[0]), schedule_speed_mps=max(float(schedule[1]), 0.05),
                                  **start_turn_lag.off()))


def _finite(*vals) -> bool:
    return all(isinstance(v, (int, float)) and math.isfinite(v) for v in vals)


def prepare_problem(snapshot: WorldSnapshot, settings: PlannerSettings, risk: RiskModel,
                    start_enu_m=None) -> PreparedProblem:
    own, goal = snapshot.ownship, snapshot.goal
    if not _finite(own.east_m, own.north_m, goal.east_m, goal.north_m, goal.radius_m, snapshot.stamp_s):
        raise PlanningError("bad_input", "own-ship state, goal or stamp is not finite")
    for t in snapshot.targets:
        if not _finite(t.east_m, t.north_m, t.speed_mps, t.course_rad, t.stamp_s):
            raise PlanningError("bad_input", f"target {t.track_id!r} has a non-finite state")
    problem = ProblemDefinition.from_snapshot(snapshot, start_enu_m, start_turn_lag.lags_for(snapshot, settings))
    check_reachable(snapshot.chart, problem)
    rd = risk.prepare(snapshot)
    # Never finer than the chart: a 2 m sampler grid over kilometres of chart on a 10 m grid
    # is tens of millions of risk evaluations that only repeat the chart's cells.
    sampler_res = max(SAMPLER_RESOLUTION_M, snapshot.chart.resolution_m)
    smap = risk_map(snapshot, risk, resolution_m=sampler_res, heading_mode="goal")
    sampler = RiskBiasedSampler(smap.hazard, snapshot.chart.bounds.east_min_m, snapshot.chart.bounds.north_min_m,
                                sampler_res, settings.alpha, settings.risk_bias)
    free_area = float(np.count_nonzero(snapshot.chart.clearance_m >= problem.land_clearance_m)) * snapshot.chart.resolution_m ** 2
    lag = startup_lag_s(snapshot.ownship.speed_mps, snapshot.limits)
    cfg = make_cfg(problem, settings, sampler, len(snapshot.targets) > 0, free_area, lag_s=lag, targets=rd.targets)
    ensure_compiled(rd, cfg, sampler.weights)
    return PreparedProblem(problem, rd, cfg, ValidityChecker(rd, cfg), RiskObjective(rd, cfg), sampler, smap)


def exact_problem(snapshot: WorldSnapshot, settings: PlannerSettings, risk: RiskModel, start_enu_m,
                  escape_window_s: float) -> PreparedProblem:
    """The problem the exact checks of a plan starting at ``start_enu_m`` run on (no sampler)."""
    problem = ProblemDefinition.for_check(snapshot, start_enu_m)
    rd = risk.prepare(snapshot)
    b = snapshot.chart.bounds
    dummy = RiskBiasedSampler(np.zeros((1, 1)), b.east_min_m, b.north_min_m, 1.0, 1.0, 0.0)
    cfg = make_cfg(problem, settings, dummy, len(snapshot.targets) > 0, 1.0, exact=True, targets=rd.targets,
                   escape_window_s=escape_window_s)
    return PreparedProblem(problem, rd, cfg, ValidityChecker(rd, cfg), RiskObjective(rd, cfg), dummy, None)


_COMPILED = False


def ensure_compiled(rd, cfg, sw) -> None:
    """Trigger JIT compilation (or the on-disk cache load) before any time budget starts.

    Runs every kernel once on a throw-away tree for the given problem's types."""
    global _COMPILED
    if _COMPILED:
        return
    tree = new_tree(8, 1)
    init_root(tree, cfg.east_min_m + 0.5 * (cfg.east_max_m - cfg.east_min_m),
              cfg.north_min_m + 0.5 * (cfg.north_max_m - cfg.north_min_m))
    grow(rd, cfg, sw, tree, 4)
    best_goal_node(tree)
    p = np.ascontiguousarray(tree.xy[:2])
    refine_path(rd, cfg, p, 2, np.array([np.uint64(3)]))
    z = np.zeros(1)
    path_profile(rd, cfg, z, z, z, z, z, np.empty(1), np.empty(1), np.empty(1), np.empty(1))
    _COMPILED = True
