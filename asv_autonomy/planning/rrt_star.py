"""RA-RRT*, split the way OMPL splits a planner.

* :class:`ProblemDefinition` - start, goal region, bounds, plan-clock start time, speed.
* :class:`ValidityChecker`   - hard constraints: bounds, land/shallows clearance, target
  safety domains at the predicted time, optional hard risk limit.
* :class:`RiskObjective`     - J = alpha*D + (1-alpha)*beta*B with arrival-time-indexed risk.
* :class:`RiskBiasedSampler` - uniform over navigable water, thinned where the risk map is
  high (acceptance exp(-k(1-alpha) h / h_ref)), plus goal bias.
* :class:`RARRTStar`         - the tree; ``solve(termination)`` grows it in compiled chunks
  and returns a :class:`PlannerResult`.

The three modes keep their meaning: alpha = 1 is classical RRT* on length (the sampler
is then uniform), alpha = 0 minimises integrated risk only, anything between trades.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Callable

import numpy as np
from scipy import ndimage

from asv_autonomy.risk.kernels import RiskData
from asv_autonomy.world.chart import Chart
from asv_autonomy.planning import rrt_kernel as K
from asv_autonomy.planning.settings import PlannerSettings
from asv_autonomy.planning.types import PlanningError

H_REF = 0.1   # hazard at which a metre of risk weighs one metre of length when beta = 10


@dataclass(frozen=True)
class ProblemDefinition:
    start_enu_m: tuple[float, float]
    goal_enu_m: tuple[float, float]
    goal_radius_m: float
    east_min_m: float
    east_max_m: float
    north_min_m: float
    north_max_m: float
    t0_s: float
    speed_mps: float
    land_clearance_m: float
    # Clearance at the start.  A ship that is already closer to land than the requirement (it
    # drifted, or was manoeuvred there by hand) may leave: the requirement ramps up from this
    # value at ESCAPE_SLOPE metres per metre sailed (see rrt_kernel.clearance_required).
    start_clearance_m: float = float("inf")
    # The own ship's course over ground when it is under way (None at standstill): the first
    # leg must leave within PlannerSettings.max_start_turn_deg of it.
    start_course_rad: float | None = None
    # Per snapshot target: its speed if it is manoeuvring (it turned recently: the track store's
    # manoeuvre berth), else 0 - its domain grows with the prediction time (make_cfg).
    manoeuvring_speeds_mps: tuple = ()
    # Where the boat is heading at the start at any speed (start_course; None if unknown) and the
    # extra time (s) it needs to come round onto a first leg 0, 180/(K-1), ... 180 degrees off it
    # (pipeline.start_turn_lags_s; empty: none).  The tree schedules each branch that late.
    start_heading_rad: float | None = None
    start_turn_lags_s: tuple = ()
    # Under way, the tightest circle the boat sails (OwnShipLimits.min_turn_radius_m): the
    # branches' corners near the start must fit it (rrt_kernel.corner_ok).  0 at standstill.
    start_turn_radius_m: float = 0.0

    @classmethod
    def from_snapshot(cls, snapshot, start_enu_m=None, start_turn_lags_s: tuple = ()) -> "ProblemDefinition":
        b = snapshot.chart.bounds
        s = (snapshot.ownship.east_m, snapshot.ownship.north_m) if start_enu_m is None else start_enu_m
        return cls((float(s[0]), float(s[1])), (snapshot.goal.east_m, snapshot.goal.north_m), snapshot.goal.radius_m,
                   b.east_min_m, b.east_max_m, b.north_min_m, b.north_max_m, float(snapshot.stamp_s),
                   float(snapshot.limits.cruise_speed_mps),
                   float(snapshot.limits.land_clearance_m + snapshot.chart.lookup_margin_m),
                   float(snapshot.chart.clearance_at(float(s[0]), float(s[1]))),
                   start_course(snapshot.ownship) if under_way(snapshot.ownship) else None,
                   tuple(float(t.speed_mps) if t.berth_extra_m > 0 and math.isfinite(t.speed_mps) else 0.0
                         for t in snapshot.targets),
                   start_course(snapshot.ownship), tuple(float(x) for x in start_turn_lags_s),
                   float(snapshot.limits.min_turn_radius_m) if under_way(snapshot.ownship) else 0.0)


# A path's corners within this many turning radii (along it) of the start must fit the boat's
# turning circle; further out, the next replans redraw them as the boat comes closer.
START_CORNER_CHECK_RADII = 4.0

# At or below this speed a boat is treated as stopped: it turns (slowly) on the spot.
STANDSTILL_SPEED_MPS = 0.3


def under_way(own) -> bool:
    v = float(own.speed_mps)
    return math.isfinite(v) and v > STANDSTILL_SPEED_MPS


def start_course(own) -> float | None:
    """Where the boat is going: under way its course over ground, stopped where it points;
    None if that is not finite."""
    c = own.heading_rad if (own.course_rad is None or not under_way(own)) else own.course_rad
    return float(c) if c is not None and math.isfinite(c) else None


class Termination:
    """OMPL-style termination condition with an injected clock.

    Stops once a solution exists and either budget is spent; without a solution it
    carries on up to the hard caps.
    """

    def __init__(self, iterations: int, time_s: float, max_iterations: int, max_time_s: float,
                 clock: Callable[[], float] = time.perf_counter):
        self.iterations, self.time_s = iterations, time_s
        self.max_iterations, self.max_time_s = max_iterations, max_time_s
        self.clock = clock
        self.t_start = clock()

    def elapsed_s(self) -> float:
        return self.clock() - self.t_start

    def __call__(self, iterations_done: int, has_solution: bool) -> bool:
        el = self.elapsed_s()
        if iterations_done >= self.max_iterations or el >= self.max_time_s:
            return True
        return has_solution and (iterations_done >= self.iterations or el >= self.time_s)

    @classmethod
    def from_settings(cls, s: PlannerSettings, clock=time.perf_counter) -> "Termination":
        return cls(s.iterations, s.time_budget_s, max(s.max_iterations, s.iterations),
                   max(s.max_time_s, s.time_budget_s), clock)


class ValidityChecker:
    def __init__(self, rd: RiskData, cfg: K.Cfg):
        self.rd, self.cfg = rd, cfg

    def edge_valid(self, p0, p1, t0_s: float) -> bool:
        return bool(K.edge_valid(self.rd, self.cfg, float(p0[0]), float(p0[1]), float(p1[0]), float(p1[1]), float(t0_s)))


class RiskObjective:
    def __init__(self, rd: RiskData, cfg: K.Cfg):
        self.rd, self.cfg = rd, cfg
        self.alpha, self.beta = cfg.alpha, cfg.beta

    def path_cost(self, path: np.ndarray) -> tuple[float, float, float]:
        """(J, D, B) of a polyline, arrival times from its own arc length."""
        _, j, d, b = K.evaluate_path(self.rd, self.cfg, np.ascontiguousarray(path, dtype=np.float64))
        return float(j), float(d), float(b)


class RiskBiasedSampler:
    """Sampling weights on a coarse raster: w = exp(-risk_bias*(1-alpha)*h/H_REF), floored so
    that no navigable region becomes unreachable."""

    def __init__(self, hazard: np.ndarray, east_min_m: float, north_min_m: float, resolution_m: float,
                 alpha: float, risk_bias: float, floor: float = 0.05):
        k = risk_bias * (1.0 - alpha)
        self.weights = np.ascontiguousarray(np.maximum(np.exp(-k * hazard / H_REF), floor) if k > 0 else np.ones_like(hazard))
        self.east_min_m, self.north_min_m, self.resolution_m = east_min_m, north_min_m, resolution_m


@dataclass(frozen=True, eq=False)
class PlannerResult:
    path_enu_m: np.ndarray | None     # (K, 2) raw tree path (start .. goal), None if unsolved
    cost: float
    iterations: int
    tree_size: int
    stats: dict
    tree_xy: np.ndarray
    tree_parent: np.ndarray
    tree_cost: np.ndarray
    tree_dist: np.ndarray
    tree_edge_len: np.ndarray
    tree_edge_risk: np.ndarray
    tree_lag: np.ndarray              # start-turn lag (s) of each node's branch (rrt_kernel.Tree.lag)

    @property
    def solved(self) -> bool:
        return self.path_enu_m is not None

    def edges(self) -> np.ndarray:
        """(E, 2, 2) tree edges for plots."""
        idx = np.nonzero(self.tree_parent[: self.tree_size] >= 0)[0]
        return np.stack([self.tree_xy[self.tree_parent[idx]], self.tree_xy[idx]], axis=1)


def start_separations_m(targets: np.ndarray, start_enu_m, t0_s: float, tau_s: float = 0.0) -> np.ndarray:
    """Distance from the start to each target's track swept over [t0 - tau, t0 + tau]."""
    if len(targets) == 0:
        return np.zeros(0)
    e, n = start_enu_m
    dt = t0_s - targets[:, 4]
    ax = targets[:, 0] + targets[:, 2] * (dt - tau_s) - e
    ay = targets[:, 1] + targets[:, 3] * (dt - tau_s) - n
    sx, sy = 2.0 * tau_s * targets[:, 2], 2.0 * tau_s * targets[:, 3]
    l2 = sx * sx + sy * sy
    f = np.clip(np.where(l2 > 1e-12, -(ax * sx + ay * sy) / np.where(l2 > 1e-12, l2, 1.0), 0.0), 0.0, 1.0)
    return np.hypot(ax + f * sx, ay + f * sy)


# cfg.target_sep0_m for a target not under the escape rule
ESCAPE_NONE_M = 1e18


def escape_window_for(problem: ProblemDefinition, settings: PlannerSettings, lag_s: float) -> float:
    """The window (s) over which a target's track near the start puts it under the escape rule:
    the planning sweep (time margin + start-up lag) and, for a stopped boat among traffic, the
    longest start-turn lag - it may sit at the start that long while it comes round, and every
    branch must find the start clear meanwhile (rrt_kernel.edge_valid).  Without it a target
    closing on a stopped boat, just outside the sweep, blocked every branch and left no plan
    for 8 s (safety campaign 13, channel-8@0.5: 27 m ahead of a target at 2.1 m/s)."""
    turn = max(problem.start_turn_lags_s) if problem.start_turn_lags_s else 0.0
    return float(settings.time_margin_s + lag_s + turn)


def escape_mask(targets: np.ndarray, start_enu_m, t0_s: float, window_s: float, margin_m: float = 0.0) -> np.ndarray:
    """Targets under the escape rule: their track swept over [t0 - w, t0 + w] comes within
    their domain radius (+ the planning margin) of the start.  The planner and the exact checks
    of its result must use the same window and margin, or the exact check rejects the planner's
    way out."""
    tg = np.asarray(targets, dtype=np.float64).reshape(-1, 6)
    if len(tg) == 0:
        return np.zeros(0, dtype=bool)
    return start_separations_m(tg, start_enu_m, t0_s, window_s) < tg[:, 5] + margin_m


def make_cfg(problem: ProblemDefinition, settings: PlannerSettings, sampler: RiskBiasedSampler,
             time_dependent: bool, free_area_m2: float, *, exact: bool = False, lag_s: float = 0.0,
             schedule: tuple[float, float] | None = None, targets: np.ndarray | None = None,
             escape_window_s: float | None = None, side_rays: np.ndarray | None = None) -> K.Cfg:
    """Compiled-kernel parameters.  ``exact`` drops the planning margins (for re-checks of a
    timed trajectory); ``lag_s`` is how far behind a constant-cruise schedule the timed
    trajectory can fall (acceleration from the start speed), added to the time margin.
    ``schedule`` = (t0_s, mean speed) replaces the constant-cruise arrival schedule, e.g. with
    one fitted to a timed trajectory.  ``escape_window_s`` (default: :func:`escape_window_for`,
    also for ``exact``) is the window over which a target's track near the
    start puts that target under the escape rule (see :func:`escape_mask`).  ``side_rays``
    ((T, 3), planning.passing.side_rays) are rays no edge may cross; never in exact checks."""
    time_margin = 0.0 if exact else float(settings.time_margin_s + lag_s)
    tg = np.zeros((0, 6)) if targets is None else np.asarray(targets, dtype=np.float64).reshape(-1, 6)
    # A target whose swept domain already holds the start gets the escape rule.  The sweep must
    # be the planner's own: a start just outside the exact domain but inside the swept one
    # (a target closing in head-on) would otherwise block every edge - and 'no_solution'
    # leaves the boat stopped in the target's way.
    window = escape_window_for(problem, settings, lag_s) if escape_window_s is None else float(escape_window_s)
    sep0 = start_separations_m(tg, problem.start_enu_m, problem.t0_s, window)
    margin = float(settings.target_margin_m)    # the escape trigger uses it in exact checks too
    escaping = escape_mask(tg, problem.start_enu_m, problem.t0_s, window, margin)
    gamma = settings.gamma_m
    if gamma is None:
        # Karaman & Frazzoli: gamma > 2 (1 + 1/d)^(1/d) (mu(X_free) / zeta_d)^(1/d), d = 2
        gamma = 2.0 * math.sqrt(1.5) * math.sqrt(max(free_area_m2, 1.0) / math.pi) * 1.05
    return K.typed_cfg(K.Cfg(
        alpha=float(settings.alpha), beta=float(settings.beta), step_m=float(settings.step_m),
        goal_bias=float(settings.goal_bias), gamma_m=float(gamma),
        max_radius_m=float(settings.max_neighbour_radius_m or 1.75 * settings.step_m),
        edge_step_m=float(settings.edge_step_m), risk_step_m=float(settings.risk_step_m),
        hard_risk_limit=float(settings.hard_risk_limit or -1.0),
        land_clearance_m=problem.land_clearance_m + (0.0 if exact else settings.clearance_margin_m),
        speed_mps=max(problem.speed_mps, 0.05),
        t0_s=problem.t0_s if schedule is None else float(schedule[0]),
        schedule_speed_mps=max(problem.speed_mps if schedule is None else float(schedule[1]), 0.05),
        east_min_m=problem.east_min_m, east_max_m=problem.east_max_m,
        north_min_m=problem.north_min_m, north_max_m=problem.north_max_m,
        goal_east_m=problem.goal_enu_m[0], goal_north_m=problem.goal_enu_m[1], goal_radius_m=problem.goal_radius_m,
        start_east_m=problem.start_enu_m[0], start_north_m=problem.start_enu_m[1],
        start_clearance_m=float(min(problem.start_clearance_m, 1e9)),
        time_dependent=bool(time_dependent),
        target_sep0_m=np.where(escaping, sep0, ESCAPE_NONE_M) if len(tg) else np.zeros(0),
        time_margin_s=time_margin, sw_east_min_m=sampler.east_min_m, sw_north_min_m=sampler.north_min_m,
        sw_resolution_m=sampler.resolution_m, target_margin_m=0.0 if exact else margin,
        side_rays=np.zeros((0, 3)) if (exact or side_rays is None or not len(tg))
        else np.ascontiguousarray(side_rays, dtype=np.float64).reshape(len(tg), 3),
        **_start_cone(problem, settings, exact, time_dependent and schedule is None),
        **_manoeuvre_growth(problem, settings, exact, len(tg))))


def _manoeuvre_growth(problem: ProblemDefinition, settings: PlannerSettings, exact: bool, n_targets: int) -> dict:
    """A target that just turned may go on turning: within manoeuvre_course_deg of its course its
    position t seconds ahead can lie v t sin(manoeuvre_course_deg) off the straight prediction.
    Planning keeps that much more clear (capped), so the next track update, with the course
    turned on, does not invalidate every plan in turn (which left the boat with no validated
    plan - a HOLD - in the middle of the encounter)."""
    v = np.asarray(problem.manoeuvring_speeds_mps, dtype=np.float64)
    if exact or n_targets == 0 or len(v) != n_targets or not np.any(v > 0) or settings.manoeuvre_course_deg <= 0:
        return {}
    return {"target_growth_mps": np.ascontiguousarray(v * math.sin(math.radians(settings.manoeuvre_course_deg))),
            "target_growth_cap_m": float(settings.manoeuvre_growth_cap_m)}


def _start_cone(problem: ProblemDefinition, settings: PlannerSettings, exact: bool, with_lag: bool) -> dict:
    """The start direction's Cfg fields: the start cone and the turning circle for the corners
    near the start (none at standstill or in exact checks; the pipeline drops both when the
    start is under the escape rule and no path within them exists) and, with ``with_lag`` (planning among traffic on the cruise schedule), the
    start-turn lags of the problem."""
    out: dict = {}
    cone = not exact and problem.start_course_rad is not None and settings.max_start_turn_deg < 180.0
    lag = (not exact and with_lag and problem.start_heading_rad is not None
           and len(problem.start_turn_lags_s) >= 2)
    if cone:
        out["start_cone_cos"] = math.cos(math.radians(settings.max_start_turn_deg))
    if not exact and problem.start_turn_radius_m > 0.0:
        out["corner_radius_m"] = float(problem.start_turn_radius_m)
        out["corner_near_m"] = START_CORNER_CHECK_RADII * float(problem.start_turn_radius_m)
    if lag:
        out["start_lag_s"] = np.ascontiguousarray(problem.start_turn_lags_s, dtype=np.float64)
    if cone or lag:
        c = problem.start_course_rad if cone else problem.start_heading_rad
        out["start_dir_east"], out["start_dir_north"] = math.sin(c), math.cos(c)
    return out


class RARRTStar:
    CHUNK = 64

    def __init__(self, problem: ProblemDefinition, checker: ValidityChecker, objective: RiskObjective,
                 sampler: RiskBiasedSampler, settings: PlannerSettings, seed: int):
        self.problem, self.checker, self.objective, self.sampler = problem, checker, objective, sampler
        self.settings, self.seed = settings, int(seed)
        self.cfg = checker.cfg
        capacity = min(max(settings.max_iterations, settings.iterations) + 2, 200_000)
        self.tree = K.new_tree(capacity, self.seed)
        K.init_root(self.tree, *problem.start_enu_m)

    def path_to(self, node: int) -> np.ndarray:
        """The tree path from the start to ``node``, finished at the goal point itself when the
        last short hop to it is valid."""
        tree, cfg = self.tree, self.cfg
        idx = []
        i = int(node)
        while i >= 0:
            idx.append(i)
            i = int(tree.parent[i])
        path = tree.xy[idx[::-1]].copy()
        goal = np.array(self.problem.goal_enu_m)
        t_last = float(K.node_time(cfg, tree, int(node)))
        if np.hypot(*(path[-1] - goal)) > 1e-6 and self.checker.edge_valid(path[-1], goal, t_last):
            path = np.vstack([path, goal])
        return path

    def solve(self, termination: Callable[[int, bool], bool]) -> PlannerResult:
        tree, rd, cfg = self.tree, self.checker.rd, self.cfg
        # A tree that has stopped growing without reaching the goal is boxed in (a start hemmed
        # in by traffic: every edge out of it meets a target's domain in time); the search then
        # ends after stall_iterations more, not at max_iterations - a failing try must not eat
        # the time the next one (slower, relaxed, or on a fresher snapshot) needs.
        stall = int(getattr(self.settings, "stall_iterations", 0) or 0)
        grown_n, grown_at = int(tree.count[0]), 0
        self.stalled = False
        while True:
            best, _ = K.best_goal_node(tree)
            it = int(tree.stats[0])
            if termination(it, best >= 0) or tree.count[0] >= tree.xy.shape[0]:
                break
            if tree.count[0] != grown_n:
                grown_n, grown_at = int(tree.count[0]), it
            elif stall and best < 0 and it - grown_at >= stall:
                self.stalled = True
                break
            K.grow(rd, cfg, self.sampler.weights, tree, self.CHUNK)
        best, cost = K.best_goal_node(tree)
        path = None
        if best >= 0 and math.isfinite(cost):
            path = self.path_to(best)
            cost = self.objective.path_cost(path)[0]
        n = int(tree.count[0])
        stats = dict(zip(("iterations", "sample_rejects", "invalid_edges", "rewires", "added", "propagated"),
                         (int(x) for x in tree.stats)))
        return PlannerResult(path, float(cost), int(tree.stats[0]), n, stats, tree.xy[:n].copy(),
                             tree.parent[:n].copy(), tree.cost[:n].copy(), tree.dist[:n].copy(),
                             tree.edge_len[:n].copy(), tree.edge_risk[:n].copy(), tree.lag[:n].copy())


def navigable_components(chart: Chart, land_clearance_m: float) -> tuple[np.ndarray, int]:
    free = chart.clearance_m >= land_clearance_m
    labels, n = ndimage.label(free)
    return labels, n


def check_reachable(chart: Chart, problem: ProblemDefinition) -> None:
    """Fail fast, with a reason, when start and goal are in different bodies of water."""
    labels, _ = navigable_components(chart, problem.land_clearance_m)
    rs, cs, ins = chart.index(*problem.start_enu_m)
    rg, cg, ing = chart.index(*problem.goal_enu_m)
    if not bool(ins):
        raise PlanningError("start_out_of_bounds", f"start {problem.start_enu_m} is outside the chart bounds")
    if not bool(ing):
        raise PlanningError("goal_out_of_bounds", f"goal {problem.goal_enu_m} is outside the chart bounds")
    if bool(chart.land[rg, cg]):
        raise PlanningError("goal_on_land", f"goal {problem.goal_enu_m} is on land")
    ls, lg = labels[rs, cs], labels[rg, cg]
    if ls == 0:
        if not problem.start_clearance_m > 0.0:
            raise PlanningError("start_invalid", f"start {problem.start_enu_m} is on land or in water shallower "
                                "than the draught")
        # closer to land than required but afloat: join the body of water the escape ramp reaches
        reach_m = problem.land_clearance_m * (1.0 + 1.0 / K.ESCAPE_SLOPE)
        r = int(np.ceil(reach_m / chart.resolution_m))
        win = labels[max(rs - r, 0): rs + r + 1, max(cs - r, 0): cs + r + 1]
        if not np.any(win > 0):
            raise PlanningError("start_invalid", f"start {problem.start_enu_m} has {problem.start_clearance_m:.1f} m "
                                f"clearance and no water with {problem.land_clearance_m:.1f} m clearance within {reach_m:.0f} m")
        rr, cc = np.nonzero(win > 0)
        k = int(np.argmin((rr - min(rs, r)) ** 2 + (cc - min(cs, r)) ** 2))
        ls = win[rr[k], cc[k]]
    if lg == 0:
        # the goal point itself is too close to land, but the goal region may still be reachable
        r = max(1, int(problem.goal_radius_m / chart.resolution_m))
        win = labels[max(rg - r, 0): rg + r + 1, max(cg - r, 0): cg + r + 1]
        if not np.any(win == ls):
            raise PlanningError("goal_unreachable", f"goal {problem.goal_enu_m} has less than "
                                f"{problem.land_clearance_m:.1f} m clearance to land or shallow water")
        return
    if ls != lg:
        raise PlanningError("goal_unreachable", "no navigable water connects start and goal "
                            f"(clearance {problem.land_clearance_m:.1f} m)")
