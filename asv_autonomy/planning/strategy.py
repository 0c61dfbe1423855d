"""The strategy: an ordered list of attempts run by a short executor, the way Nav2 sequences its
recovery behaviours (docs/decisions/200-planning-in-layers.md).

:func:`attempts` - the search at cruise speed; then, only among traffic, the escape manoeuvre
(``planner.escape_manoeuvre``: where even stopping leaves the boat in a target's way, slowing down
is no answer) and the speed ladder (``planner.speed_fractions``: give way by slowing down rather
than stop in the target's way; decision 215).  :func:`execute` - the first validated plan wins; a
failure a later attempt may cure (RECOVERABLE) moves on, any other ends the plan.  Each attempt
has its own cap: the first search ``max_time_s`` (``slow_max_time_s`` while the followed plan was
a slow one, or while it is held to a rule side or the turning circle), every recovery
``slow_max_time_s``.

One search (:class:`Search`) runs the tree under every rule, relaxing the relaxable ones in their
order when it finds nothing (rules.passing_sides, start_cone, turning_circle); then chooses among
its candidates - the tree's path, the followed path, the escape ramp's way out - by one rule
(:func:`choose`), and post-processes the choice (refine, lead-in, smoothing, timing, a pass on
the schedule fitted to the timed trajectory).
"""

from __future__ import annotations

import logging
import math
import threading
import uuid
from dataclasses import dataclass

import numpy as np

from asv_autonomy.planning.checks import keeps_separation, profile_curve, timed_target_margin_m
from asv_autonomy.planning.core.problem import at_speed_fraction, start_course, startup_lag_s
from asv_autonomy.planning.core.tree import RARRTStar, Termination
from asv_autonomy.planning.post.lead_in import standstill_lead_point, with_heading_lead_in
from asv_autonomy.planning.post.refine import ending_at_goal, fitted_schedule, refine_path, refined
from asv_autonomy.planning.post.timed import smooth_and_time
from asv_autonomy.planning.rules import escape, escape_manoeuvre, followed_path, passing_sides, slow_start, \
    start_cone, turning_circle
from asv_autonomy.planning.setup import PreparedProblem, on_fitted_schedule, prepare_problem, with_cfg
from asv_autonomy.planning.types import FALLBACKS, Plan, PlanningError

log = logging.getLogger(__name__)

# Failures a later attempt can cure: every route meets traffic at this speed.
RECOVERABLE = frozenset({"no_solution", "smoothing_failed"})
# The relaxable rules, in the order a search gives them up.
RELAXABLE = (passing_sides, start_cone, turning_circle)
# A candidate replaces the one preferred when that spends the margin round targets and it keeps
# this much more (decision 216).
KEPT_MARGIN_GAIN_M = 0.5


@dataclass(frozen=True)
class Context:
    """One plan() call: what every attempt plans from."""
    snapshot: object
    settings: object
    risk: object
    seed: int
    plan_id: str | None
    clock: object
    keep_tree: bool
    t_begin: float
    termination: object = None          # the first search's termination, if given
    termination_factory: object = None  # settings -> termination (default: from their budgets)

    def make_term(self, settings):
        if self.termination_factory is not None:
            return self.termination_factory(settings)
        return Termination.from_settings(settings, self.clock)


def attempts(snapshot, settings) -> tuple:
    """The ordered attempts for ``snapshot`` (module docstring)."""
    out = [Search(1.0)]
    if snapshot.targets:
        if settings.escape_manoeuvre:
            out.append(EscapeManoeuvre())
        out += [Search(f) for f in settings.speed_fractions]
    return tuple(out)


def execute(todo, ctx: Context) -> Plan:
    """The first plan of the attempts ``todo``, in order (module docstring)."""
    first, slower = None, []
    for attempt in todo:
        try:
            p = attempt.run(ctx)
        except PlanningError as exc:
            if exc.code not in RECOVERABLE:
                raise
            first = first or exc
            if isinstance(attempt, Search) and attempt.fraction < 1.0:
                slower.append(attempt.fraction)
            continue
        if p is not None:
            return p
    also = f" (also at {', '.join(f'{f:g}' for f in slower)} x cruise speed)" if slower else ""
    raise PlanningError(first.code, first.message + also)


def _capped(settings, max_time_s: float | None):
    if max_time_s is None or max_time_s >= settings.max_time_s:
        return settings
    # the soft budget too: a termination never stops before it (Termination.from_settings)
    return settings.with_(max_time_s=float(max_time_s), time_budget_s=min(settings.time_budget_s, float(max_time_s)))


def slow_settings(settings):
    """The settings of a recovery attempt: capped at ``slow_max_time_s``."""
    return settings.with_(max_time_s=min(settings.max_time_s, settings.slow_max_time_s),
                          time_budget_s=min(settings.time_budget_s, settings.slow_max_time_s))


@dataclass(frozen=True)
class Candidate:
    """A path the search may take: its kind ("tree", "followed", "escape_ramp"), the path to
    sail, the path the search gave, and its refined J on the planner's schedule."""
    kind: str
    path: np.ndarray
    raw_path: np.ndarray
    j: float


@dataclass(frozen=True)
class Sailed:
    """A candidate on to the goal, with its lead-in, smoothed and timed; and its timed margin."""
    candidate: Candidate
    path: np.ndarray
    curve: object
    traj: object
    j_timed: float
    margin_m: float


def choose(incumbent: Sailed, challengers, settings, plan_id=None) -> Sailed:
    """The one rule for choosing among candidates: the preferred one (``incumbent``) stays unless
    its timed trajectory spends the planning margin round a target (keeps_separation) and a
    challenger - made and sailed only then, in order, each against the winner so far - keeps at
    least KEPT_MARGIN_GAIN_M more.  ``challengers``: callables giving a Sailed or None."""
    for make in challengers:
        if keeps_separation(incumbent.margin_m, math.inf, settings):
            break
        c = make()
        if c is not None and c.margin_m >= incumbent.margin_m + KEPT_MARGIN_GAIN_M:
            log.info("plan %s: the %s path keeps %.1f m of the %.1f m margin round targets, the %s path %.1f m: "
                     "it is taken", plan_id, incumbent.candidate.kind, incumbent.margin_m, settings.target_margin_m,
                     c.candidate.kind, c.margin_m)
            incumbent = c
    return incumbent


@dataclass(frozen=True)
class Search:
    """The tree's search at ``fraction`` of cruise speed, with everything after it."""
    fraction: float = 1.0

    def run(self, ctx: Context) -> Plan:
        st = ctx.settings
        if self.fraction == 1.0:
            # already slowed for traffic (the followed plan was a slow one): cruise speed is likely
            # still blocked, so its search gets the short budget too and the slow answer comes in time
            slowed = float(ctx.snapshot.reference_speed_fraction) < 1.0 and bool(st.speed_fractions)
            settings, snapshot = (slow_settings(st) if slowed else st), ctx.snapshot
            make_term = (lambda cap_s=None: ctx.termination) if ctx.termination else \
                (lambda cap_s=None: ctx.make_term(_capped(settings, cap_s)))
        else:
            settings, snapshot = slow_settings(st), at_speed_fraction(ctx.snapshot, self.fraction)
            make_term = lambda cap_s=None: ctx.make_term(_capped(settings, cap_s))       # noqa: E731
        prep = prepare_problem(snapshot, settings, ctx.risk)
        # the first search's time from after its preparation: a one-off JIT compile is not planning time
        t_begin = ctx.clock() if self.fraction == 1.0 else ctx.t_begin
        rng = np.array([np.uint64((ctx.seed * 0x5851F42D4C957F2D + 7) % (1 << 64) or 1)], dtype=np.uint64)
        s = _search_under_rules(prep, snapshot, settings, ctx.seed, make_term, rng)
        prep, result = s.prep, s.result
        horizon_s = float(settings.keep_target_horizon_s)

        def sail(c: Candidate) -> Sailed:
            path, start_dir = with_heading_lead_in(prep, snapshot, ending_at_goal(prep, c.path))
            curve, traj, j_timed = smooth_and_time(prep, snapshot, settings, path, start_dir)
            return Sailed(c, path, curve, traj, j_timed, timed_target_margin_m(prep, traj, horizon_s))

        sailed_before: dict[int, tuple] = {}      # id(candidate) -> (Sailed, None) or (None, exception)

        def sail_early(c: Candidate) -> None:
            try:
                sailed_before[id(c)] = (sail(c), None)
            except Exception as exc:              # raised where it is used, if it is
                sailed_before[id(c)] = (None, exc)

        def sailed(c: Candidate) -> Sailed:
            got = sailed_before.pop(id(c), None)
            if got is None:
                return sail(c)
            if got[1] is not None:
                raise got[1]
            return got[0]

        def sail_or_none(c: Candidate | None) -> Sailed | None:
            try:
                return None if c is None else sailed(c)
            except PlanningError:
                return None

        # the candidates in order of preference: the followed path first within the hysteresis;
        # the followed path is sailed while the tree's is refined on the other core (refine_path
        # releases the GIL and sailing draws no numbers)
        tree = followed = None
        if s.kept is not None:
            followed = Candidate("followed", s.kept[0], s.kept[0], s.kept[1])
        if result.solved:
            refining = _Background(refined, prep, result.path_enu_m, settings, rng)
            if followed is not None:
                sail_early(followed)
            path, j = refining.result()
            tree = Candidate("tree", path, result.path_enu_m, j)
        prefer_followed = followed is not None and followed_path.preferred(tree.j if tree else math.inf, followed.j,
                                                                           settings)
        order = [c for c in ((followed, tree) if prefer_followed else (tree, followed)) if c is not None]
        # the first that passes the exact checks as timed - the tree's path the last resort: a
        # followed path (margins only within keep_target_horizon_s) may fail further out
        for i, c in enumerate(order):
            try:
                chosen = sailed(c)
                break
            except PlanningError:
                if c.kind == "tree" or i == len(order) - 1:
                    raise
        others = [lambda c=c: sail_or_none(c) for c in order if c is not chosen.candidate]
        ramp = [lambda: sail_or_none(_escape_ramp_candidate(prep, snapshot, settings, ctx.seed, make_term, rng))]
        chosen = choose(chosen, others + ramp, settings, ctx.plan_id)
        raw_j, raw_d, _ = prep.objective.path_cost(chosen.candidate.raw_path)
        sailed, passes = _schedule_passes(prep, snapshot, settings, chosen, rng)
        return finish_plan(
            prep, snapshot, settings, plan_id=ctx.plan_id, path=sailed.path, raw_path=chosen.candidate.raw_path,
            raw_j=raw_j, raw_d=raw_d, curve=sailed.curve, traj=sailed.traj,
            sides=passing_sides.record(sailed.traj, snapshot, s.side_kept, s.side_rule, "side_released" in s.released),
            planning_time_s=ctx.clock() - t_begin, iterations=result.iterations, tree_size=result.tree_size,
            tree_edges=result.edges() if ctx.keep_tree else None, relaxations=s.released,
            # refined_cost: the RA-RRT* output after refinement, on the planner's (cruise) schedule -
            # the quantity the grid reference J* is comparable with.
            extra={"speed_fraction": float(self.fraction), "kept_reference": chosen.candidate.kind == "followed",
                   "standstill_lead_enu_m": standstill_lead_point(snapshot, sailed.path),
                   "refined_cost": float(chosen.candidate.j), "schedule_passes": passes,
                   "escape_ramp": chosen.candidate.kind == "escape_ramp", "stats": result.stats})


@dataclass(frozen=True)
class _Searched:
    prep: PreparedProblem           # as the last search ran (its relaxations applied)
    result: object                  # core.tree.PlannerResult
    kept: tuple | None              # (path, J) of the followed path, re-joined and refined
    side_kept: tuple                # ids of the targets whose followed side was held
    side_rule: tuple                # rules-of-the-road sides held (PassingSide)
    released: frozenset             # fallback names of the rules relaxed


def _search_under_rules(prep, snapshot, settings, seed, make_term, rng) -> _Searched:
    """The tree under every rule; while it finds nothing (and no followed path is valid), the
    first relaxable rule still in force (RELAXABLE order) is relaxed and it searches again."""
    rays, side_kept, side_rule = passing_sides.sides_to_keep(prep.problem, prep.escaping, snapshot, settings)
    if rays is not None:
        prep = with_cfg(prep, prep.cfg._replace(side_rays=rays))
    released: set = set()
    while True:
        held = passing_sides.active(prep.cfg)
        # a search held to a side runs without the stall rule, one held to a rule side or the
        # turning circle gets the short cap (rules.passing_sides, rules.turning_circle)
        planner = RARRTStar(prep.problem, prep.checker, prep.objective, prep.sampler,
                            settings.with_(stall_iterations=0) if held else settings, seed)
        capped = (bool(side_rule) and held) or turning_circle.active(prep.cfg)
        # the followed path is refined on the other core while the tree grows (both compiled
        # kernels release the GIL; the search draws from its own seed, not from ``rng``)
        followed = _Background(followed_path.reference_candidate, snapshot, prep, settings, rng)
        result = planner.solve(make_term(settings.slow_max_time_s if capped else None))
        kept = followed.result()
        if result.solved or kept is not None:
            break
        rule = next((r for r in RELAXABLE if r.may_relax(prep)), None)
        if rule is None:
            break
        prep = with_cfg(prep, prep.cfg._replace(**rule.relaxed()))
        released.update(rule.RELEASES)
    if not result.solved and kept is None:
        boxed = " - the tree stopped growing (planner.stall_iterations)" if planner.stalled else ""
        raise PlanningError("no_solution", f"no valid path to the goal after {result.iterations} iterations "
                            f"({result.tree_size} nodes{boxed}); the goal may be blocked by traffic or too tight")
    return _Searched(prep, result, kept, side_kept, side_rule, frozenset(released))


class _Background:
    """``fn(*args)`` in a thread of its own; :meth:`result` waits for it and returns its value
    or raises its exception."""

    def __init__(self, fn, *args):
        self._value = self._error = None
        self._thread = threading.Thread(target=self._run, args=(fn, args), name="asv-plan-beside", daemon=True)
        self._thread.start()

    def _run(self, fn, args) -> None:
        try:
            self._value = fn(*args)
        except BaseException as exc:        # handed to the planning thread
            self._error = exc

    def result(self):
        self._thread.join()
        if self._error is not None:
            raise self._error
        return self._value


def _escape_ramp_candidate(prep, snapshot, settings, seed, make_term, rng) -> Candidate | None:
    """The way out of a search under ``prep``'s rules that must also get clear of every escaping
    target's domain (rules.escape, the ramp), refined; None with no escaping target, the ramp off,
    or no such path found within planner.slow_max_time_s."""
    if not prep.escaping.any() or settings.escape_ramp_mps <= 0.0:
        return None
    lag = startup_lag_s(snapshot.ownship.speed_mps, snapshot.limits)
    ramp = with_cfg(prep, prep.cfg._replace(**escape.ramp(settings, escape.escape_window_for(prep.problem, settings, lag),
                                                          lag)))
    result = RARRTStar(ramp.problem, ramp.checker, ramp.objective, ramp.sampler, settings,
                       seed + escape.ESCAPE_RAMP_SEED).solve(make_term(float(settings.slow_max_time_s)))
    if not result.solved:
        return None
    path, j = refined(ramp, result.path_enu_m, settings, rng)
    return Candidate("escape_ramp", path, result.path_enu_m, j)


def _schedule_passes(prep, snapshot, settings, sailed: Sailed, rng) -> tuple[Sailed, int]:
    """The tree assumed a constant-cruise schedule; the timed trajectory accelerates and slows in
    turns, which moves every encounter in time.  Re-refine on the schedule fitted to the timed
    trajectory (planner.schedule_passes times, among traffic) and keep the timed result if it is
    cheaper and keeps the separation (both exactly evaluated)."""
    passes = 0
    if not snapshot.targets or settings.schedule_passes <= 0:
        return sailed, passes
    horizon_s = float(settings.keep_target_horizon_s)
    for _ in range(settings.schedule_passes):
        cfg2 = on_fitted_schedule(prep.cfg, fitted_schedule(sailed.traj))
        path2, j2 = refine_path(prep.rd, cfg2, np.ascontiguousarray(sailed.path), int(settings.refine_iterations), rng)
        if not math.isfinite(j2):
            break
        path2, start_dir2 = with_heading_lead_in(prep, snapshot, path2)   # a shortcut may have cut it
        try:
            curve2, traj2, j_timed2 = smooth_and_time(prep, snapshot, settings, path2, start_dir2)
        except PlanningError:
            break
        passes += 1
        if j_timed2 >= sailed.j_timed:
            break
        margin2 = timed_target_margin_m(prep, traj2, horizon_s)
        if not keeps_separation(margin2, sailed.margin_m, settings):
            break
        sailed = Sailed(sailed.candidate, path2, curve2, traj2, j_timed2, margin2)
    return sailed, passes


@dataclass(frozen=True)
class EscapeManoeuvre:
    """rules.escape_manoeuvre: the way out, when holding would leave the boat in a target's domain."""

    def run(self, ctx: Context) -> Plan | None:
        return escape_plan(ctx.snapshot, ctx.settings, ctx.risk, plan_id=ctx.plan_id, clock=ctx.clock,
                           t_begin=ctx.t_begin)


def escape_plan(snapshot, settings, risk, *, plan_id: str | None = None, clock=None,
                t_begin: float | None = None) -> Plan | None:
    """The escape manoeuvre: None if stopping where the boat is (what a HOLD does) keeps it
    outside every target's domain for ``settings.escape_hold_s`` after it stops (by the targets'
    predicted tracks); otherwise the candidate of rules.escape_manoeuvre.escape_paths that passes
    the exact checks of any plan and, held at its end for as long, keeps the widest margin - or
    None if none keeps one.  The plan ends short of the goal, at rest."""
    import time
    clock = clock or time.perf_counter
    t_begin = clock() if t_begin is None else t_begin
    stop = escape_manoeuvre.stop_path(snapshot)
    if stop is None or not snapshot.targets:
        return None
    try:
        prep = prepare_problem(snapshot, settings, risk)
    except PlanningError:
        return None     # (the tree's tries prepared the same problem: not expected)
    ahead = np.array([math.sin(start_course(snapshot.ownship)), math.cos(start_course(snapshot.ownship))])
    hold_s = float(settings.escape_hold_s)

    def timed(path):
        try:
            curve, traj, _ = smooth_and_time(prep, snapshot, settings, path, ahead)
        except PlanningError:
            return None
        return curve, traj, escape_manoeuvre.held_separation_m(prep.rd.targets, traj.east_m, traj.north_m,
                                                               traj.t_s, hold_s)

    stopped = timed(stop)
    if stopped is not None and stopped[2] >= 0.0:
        return None
    best = None
    for path in escape_manoeuvre.escape_paths(snapshot):
        r = timed(path)
        if r is not None and r[2] >= 0.0 and (best is None or r[2] > best[3]):
            best = (path, *r)
    if best is None:
        return None
    path, curve, traj, margin = best
    raw_j, raw_d, _ = prep.objective.path_cost(path)
    p = finish_plan(prep, snapshot, settings, plan_id=plan_id, path=path, raw_path=path, raw_j=raw_j, raw_d=raw_d,
                    curve=curve, traj=traj, sides={"passing_sides": ()}, planning_time_s=clock() - t_begin,
                    iterations=0, tree_size=0, tree_edges=None, relaxations=("escape",),
                    extra={"escape_held_margin_m": float(margin),
                           "stop_held_margin_m": -math.inf if stopped is None else float(stopped[2]),
                           "speed_fraction": 1.0, "kept_reference": False, "stats": {}})
    log.warning("plan %s is an escape manoeuvre, not a path to the goal (held %.1f m clear of the domains, "
                "stopping here %.1f m)", p.plan_id, p.extra["escape_held_margin_m"], p.extra["stop_held_margin_m"])
    return p


def finish_plan(prep, snapshot, settings, *, plan_id, path, raw_path, raw_j: float, raw_d: float, curve, traj,
                sides: dict, planning_time_s: float, iterations: int, tree_size: int, tree_edges, relaxations,
                extra: dict) -> Plan:
    """The Plan of a validated, timed curve: its statistics along the curve (hazard over arc
    length), the rules relaxed to find it, and ``extra`` on top of the keys every plan carries."""
    pts = curve.points_enu_m
    s = curve.arc_length_m
    t_at_s = np.interp(s, traj.arc_length_m, traj.t_s)
    pc, pg, dtarget, clear = profile_curve(prep, pts[:, 0], pts[:, 1], t_at_s, curve.heading_rad)
    h = prep.objective.hazard(pc, pg)
    d_smooth = float(curve.length_m)
    j_smooth, b_smooth = prep.objective.curve_cost(d_smooth, s, h)
    relaxed = tuple(k for k in FALLBACKS if k in set(relaxations))
    course = start_course(snapshot.ownship)
    return Plan(
        plan_id=plan_id or uuid.uuid4().hex[:12],
        snapshot_stamp_s=float(snapshot.stamp_s), alpha=settings.alpha, beta=settings.beta,
        waypoints_enu_m=np.asarray(path), smoothed_enu_m=pts, trajectory=traj,
        length_m=d_smooth, risk_integral=b_smooth, cost=j_smooth,
        hazard_mean=float(np.mean(h)), hazard_max=float(np.max(h)),
        p_collision_max=float(np.max(pc)), p_grounding_max=float(np.max(pg)),
        min_clearance_land_m=float(np.min(clear)),
        min_distance_target_m=float(np.min(dtarget)) if snapshot.targets else float("inf"),
        planning_time_s=float(planning_time_s), iterations=int(iterations), tree_size=int(tree_size),
        smoothing=curve.method, raw_length_m=float(raw_d), raw_cost=float(raw_j), hazard_along=h,
        tree_edges_enu_m=tree_edges, relaxations=relaxed,
        # the course the boat was on (None if unknown); start_turn: the slow start the trajectory
        # was timed with ({"leg_m", "speed_mps"}, None if none) - plan_to_mission commands it;
        # escape_window_s / escape_margin_m: the escape rule as the plan was made (checks.check_plan)
        extra={"start_course_rad": course,
               "start_turn": slow_start.start_turn_record(curve, course, settings),
               "cruise_speed_mps": float(snapshot.limits.cruise_speed_mps),
               "escape_window_s": escape.escape_window_for(prep.problem, settings, startup_lag_s(
                   snapshot.ownship.speed_mps, snapshot.limits)), "escape_margin_m": float(settings.target_margin_m),
               "raw_path_enu_m": raw_path, "p_collision_along": pc, "p_grounding_along": pg,
               # read outside the planner until it reads Plan.relaxations (node.replanner, node.app)
               "escape": "escape" in relaxed, "side_released": "side_released" in relaxed,
               **sides, **extra},
    )
